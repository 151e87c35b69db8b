//! The stages on fuzzed parameters, on the CPU backend: the cloud stages (voxel grid and the
//! TCVF local map, statistical outlier removal, RANSAC plane, Euclidean clusters, ICP) on a small
//! fuzzed cloud, and the stereo front end (corners, epipolar matching, SIFT descriptors) on a
//! small fuzzed image pair, and recognition (patch masks, patch descriptors, the SVM) on a small
//! fuzzed image and samples. Every call gives `Ok` or a typed `Err`, never a panic, hang or unbounded allocation.
//!
//! Iteration counts are kept small (the work they ask for is legitimate, only slow); every
//! other parameter may be anything, NaN and infinities included.
#![no_main]

use aerograsp::fallback::GrayImage;
use aerograsp::geometry::{PointCloud, RectifiedStereo};
use aerograsp::stages::clusters::{euclidean_clusters, ClusterParams};
use aerograsp::stages::corners::{self, CornerParams, Roi};
use aerograsp::stages::icp::{self, IcpMode, IcpParams, Rejection};
use aerograsp::stages::local_map::LocalMap;
use aerograsp::stages::outliers::{remove_outliers, OutlierParams};
use aerograsp::stages::plane::{ransac_plane, PlaneParams};
use aerograsp::stages::recognition::{describe_patch, patch_mask, FeatureParams, PatchShape};
use aerograsp::stages::sift::{self, Keypoint, SiftImage};
use aerograsp::stages::svm::{Svm, SvmParams};
use aerograsp::stages::stereo::{self, MatchParams};
use aerograsp::{Backend, Engine};
use libfuzzer_sys::fuzz_target;
use nalgebra::Matrix4;

/// Reads the fuzz input front to back; past its end every read is zero.
struct Bytes<'a>(&'a [u8]);

impl Bytes<'_> {
    fn u8(&mut self) -> u8 {
        match self.0.split_first() {
            Some((&b, rest)) => {
                self.0 = rest;
                b
            }
            None => 0,
        }
    }
    fn u16(&mut self) -> u16 {
        u16::from_le_bytes([self.u8(), self.u8()])
    }
    fn u32(&mut self) -> u32 {
        u32::from_le_bytes([self.u8(), self.u8(), self.u8(), self.u8()])
    }
    fn i32(&mut self) -> i32 {
        self.u32() as i32
    }
    fn u64(&mut self) -> u64 {
        u64::from(self.u32()) | (u64::from(self.u32()) << 32)
    }
    /// Any `usize` now and then, otherwise below 256.
    fn count(&mut self) -> usize {
        if self.u8() < 16 {
            self.u64() as usize
        } else {
            usize::from(self.u8())
        }
    }
    /// Any `f64` bit pattern now and then (NaN, infinities, subnormals), otherwise a value in
    /// `lo..=hi`.
    fn f64(&mut self, lo: f64, hi: f64) -> f64 {
        if self.u8() < 32 {
            f64::from_bits(self.u64())
        } else {
            lo + (hi - lo) * f64::from(self.u16()) / f64::from(u16::MAX)
        }
    }
    /// A coordinate: any `f32` bit pattern now and then, otherwise a value in -1..=1.
    fn coord(&mut self) -> f32 {
        if self.u8() < 8 {
            f32::from_bits(self.u32())
        } else {
            f32::from(self.u16() as i16) / 32768.0
        }
    }
    fn cloud(&mut self, max: u8) -> Vec<[f32; 3]> {
        let n = self.u8() % max;
        (0..n)
            .map(|_| [self.coord(), self.coord(), self.coord()])
            .collect()
    }
    fn image(&mut self, width: u32, height: u32) -> Option<GrayImage> {
        let seed = self.u64();
        let mut state = seed;
        let data = (0..width * height)
            .map(|_| {
                // SplitMix64 from the fuzzed seed: textured images from few input bytes.
                state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
                let mut z = state;
                z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
                z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
                (z >> 56) as u8
            })
            .collect();
        GrayImage::new(width, height, data).ok()
    }
}

fn cloud_stages(b: &mut Bytes<'_>, engine: &mut Engine) {
    let points = b.cloud(64);
    let cloud = PointCloud {
        points: points.clone(),
    };

    let leaf = b.f64(0.0, 0.5);
    let _ = engine.voxelize(&points, leaf);
    let history = usize::from(b.u8() % 40);
    if let Ok(mut map) = LocalMap::new(leaf, history) {
        for _ in 0..history.min(3) {
            let _ = map.integrate(engine, &points);
        }
        let _ = map.points();
    }

    let sor = OutlierParams {
        mean_k: b.count(),
        std_dev_mul: b.f64(-1.0, 5.0),
    };
    let _ = remove_outliers(&cloud, &sor);

    let expected_normal = if b.u8() % 2 == 0 {
        None
    } else {
        Some([b.f64(-1.0, 1.0), b.f64(-1.0, 1.0), b.f64(-1.0, 1.0)])
    };
    let plane = PlaneParams {
        threshold: b.f64(-0.01, 0.2),
        iterations: usize::from(b.u8()),
        probability: b.f64(-0.1, 1.1),
        seed: b.u64(),
        expected_normal,
        angle_tolerance_deg: b.f64(-10.0, 190.0),
    };
    let _ = ransac_plane(&cloud, &plane);

    let clusters = ClusterParams {
        tolerance: b.f64(-0.01, 0.5),
        min_size: b.count(),
        max_size: b.count(),
    };
    let _ = euclidean_clusters(&cloud, &clusters);

    let map = b.cloud(64);
    let mut init = Matrix4::identity();
    init[(0, 3)] = b.f64(-1.0, 1.0);
    init[(1, 3)] = b.f64(-1.0, 1.0);
    init[(2, 3)] = b.f64(-1.0, 1.0);
    let rejection = if b.u8() % 2 == 0 {
        Rejection::NONE
    } else {
        Rejection {
            max_fitness: b.f64(0.0, 1.0),
            max_translation: b.f64(0.0, 1.0),
            max_rotation_deg: b.f64(0.0, 180.0),
        }
    };
    let icp = IcpParams {
        max_correspondence: b.f64(-0.1, 2.0),
        iterations: usize::from(b.u8() % 32),
        epsilon: b.f64(-1e-6, 1e-3),
        rotation_epsilon: b.f64(-1e-6, 1e-3),
        rejection,
        mode: if b.u8() % 2 == 0 {
            IcpMode::Rigid
        } else {
            IcpMode::TranslationOnly
        },
        median_factor: if b.u8() % 2 == 0 {
            None
        } else {
            Some(b.f64(-1.0, 10.0))
        },
    };
    let _ = icp::align(engine, &points, &map, &init, &icp);
}

fn stereo_front_end(b: &mut Bytes<'_>, engine: &mut Engine) {
    let width = u32::from(b.u8() % 80);
    let height = u32::from(b.u8() % 48);
    let Some(left) = b.image(width, height) else {
        return;
    };
    // SIFT at a fuzzed keypoint of the left image, with its orientation and with any angle.
    let s = SiftImage::new(&left);
    let (x, y) = (b.f64(-20.0, 100.0) as f32, b.f64(-20.0, 70.0) as f32);
    let size = b.f64(-1.0, 64.0) as f32;
    if let Ok(Some(angle)) = sift::orientation(&s, x, y, size) {
        let _ = sift::describe(&s, &Keypoint { x, y, size, angle });
    }
    let angle = b.f64(-720.0, 720.0) as f32;
    let _ = sift::describe(&s, &Keypoint { x, y, size, angle });
    // Now and then a right image of another size.
    let (rw, rh) = if b.u8() < 16 {
        (u32::from(b.u8() % 80), u32::from(b.u8() % 48))
    } else {
        (width, height)
    };
    let Some(right) = b.image(rw, rh) else {
        return;
    };
    let mask = if b.u8() < 32 {
        b.image(width, height)
    } else {
        None
    };
    let roi = if b.u8() < 64 {
        Some(Roi {
            x: u32::from(b.u8()),
            y: u32::from(b.u8()),
            width: u32::from(b.u8()),
            height: u32::from(b.u8()),
        })
    } else {
        None
    };
    let cp = CornerParams {
        max_corners: b.count(),
        quality: b.f64(-0.1, 1.1),
        min_distance: b.f64(-1.0, 20.0),
        block_size: u32::from(b.u8() % 16),
        roi,
    };
    let found = match corners::detect(engine, &left, mask.as_ref(), &cp) {
        Ok(found) => found,
        // Matching still runs, on no corners.
        Err(_) => Vec::new(),
    };

    let mp = MatchParams {
        template: u32::from(b.u8() % 32),
        min_disparity: b.i32() % 200,
        max_disparity: b.i32() % 200,
        max_score: b.f64(-0.1, 2.0),
        uniqueness: u32::from(b.u8()),
        lr_check: b.u8() % 2 == 0,
        lr_tolerance: u32::from(b.u8() % 8),
        min_depth: b.f64(-1.0, 10.0),
        max_depth: b.f64(0.0, 100.0),
    };
    let calib = RectifiedStereo {
        width: if b.u8() < 16 {
            u32::from(b.u8())
        } else {
            width
        },
        height,
        focal: b.f64(-10.0, 1000.0),
        cx_left: b.f64(-10.0, 100.0),
        cx_right: b.f64(-10.0, 100.0),
        cy: b.f64(-10.0, 60.0),
        baseline: b.f64(-0.1, 1.0),
    };
    let _ = stereo::match_corners(engine, &left, &right, &found, &mp, &calib);
}

/// A patch of a fuzzed hull described with fuzzed settings; an SVM trained on a few fuzzed
/// samples and asked about a fuzzed one.
fn recognition(b: &mut Bytes<'_>, engine: &mut Engine) {
    let width = u32::from(b.u8() % 80);
    let height = u32::from(b.u8() % 48);
    let Some(img) = b.image(width, height) else {
        return;
    };
    let hull: Vec<[f64; 2]> = (0..b.u8() % 8)
        .map(|_| [b.f64(-20.0, 100.0), b.f64(-20.0, 70.0)])
        .collect();
    let p = FeatureParams {
        patch: if b.u8() % 2 == 0 {
            PatchShape::Hull
        } else {
            PatchShape::BoundingBox
        },
        grow_px: b.f64(-1.0, 70.0),
        descriptor_size: b.f64(-1.0, 70.0) as f32,
        max_corners: b.count(),
        min_distance: b.f64(-1.0, 20.0),
        quality: b.f64(-0.1, 1.1),
    };
    if let Ok(mask) = patch_mask(width, height, &hull, &p) {
        let _ = describe_patch(engine, &img, &mask, &p);
    }

    let dim = usize::from(b.u8() % 4);
    let classes = usize::from(b.u8() % 5);
    let samples: Vec<Vec<f32>> = (0..b.u8() % 12)
        .map(|_| (0..dim).map(|_| b.coord()).collect())
        .collect();
    let labels: Vec<usize> = samples.iter().map(|_| usize::from(b.u8() % 5)).collect();
    let sp = SvmParams {
        c: b.f64(0.0, 100.0),
        gamma: b.f64(0.0, 10.0),
        tolerance: b.f64(1e-6, 1.0),
        probability_folds: usize::from(b.u8() % 8),
        seed: b.u64(),
    };
    if let Ok(svm) = Svm::train(&samples, &labels, classes, &sp) {
        let x: Vec<f32> = (0..dim).map(|_| b.coord()).collect();
        if let Ok(p) = svm.probabilities(&x) {
            let sum: f64 = p.iter().sum();
            assert!((sum - 1.0).abs() < 1e-6, "probabilities {p:?}");
        }
    }
}

fuzz_target!(|data: &[u8]| {
    let Ok(mut engine) = Engine::new(Backend::Cpu) else {
        return;
    };
    let mut b = Bytes(data);
    match b.u8() % 3 {
        0 => cloud_stages(&mut b, &mut engine),
        1 => stereo_front_end(&mut b, &mut engine),
        _ => recognition(&mut b, &mut engine),
    }
});
