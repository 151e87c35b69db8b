//! `aerograsp train`: the recognition model (paper Section 2.8) from simulator renders: each
//! object alone on a plain floor from many viewpoints, as the paper trained, the objects in
//! other scenes of the four scenarios, and negatives ("not an object") from patches of those
//! scenes' floors.

use std::path::PathBuf;
use std::time::Instant;

use aerograsp::fallback::rng::SplitMix64;
use aerograsp::fallback::GrayImage;
use aerograsp::formats::model::{write_model, TrainingRecord};
use aerograsp::geometry::polygon::convex_hull;
use aerograsp::stages::bow::{Descriptor, KMeansParams, Norm, Vocabulary};
use aerograsp::stages::recognition::{
    describe_patch, feature_vector, grey_histogram, patch_mask, Classifier, FeatureParams,
    Granularity, PatchShape, Recogniser, MAX_GREY_BINS, MAX_GREY_WEIGHT, NOT_AN_OBJECT,
};
use aerograsp::stages::svm::{Svm, SvmParams};
use aerograsp::{Backend, Engine, Result};
use aerograsp_sim::{mask_hull, Scenario, SimParams, Simulator, ViewPoint};
use clap::{Args, ValueEnum};
use nalgebra::{Quaternion, UnitQuaternion};

use crate::common::{check_out_file, emit};
use crate::model::to_file;

/// `--granularity`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum GranularityArg {
    /// One class per object.
    Objects,
    /// One class per category.
    Categories,
    /// Both classifiers.
    Both,
}

/// `--patch`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum PatchArg {
    /// The convex hull of the object's pixels.
    Hull,
    /// Its bounding box (the paper's patch, for comparison).
    Box,
}

/// Arguments of `train`.
#[derive(Args, Debug)]
pub struct TrainArgs {
    /// The model file to write (JSON, versioned).
    #[arg(long)]
    out: PathBuf,
    /// Which classifiers to train.
    #[arg(long, value_enum, default_value_t = GranularityArg::Both)]
    granularity: GranularityArg,
    /// Training views per object.
    #[arg(long, default_value_t = 24, value_parser = clap::value_parser!(u32).range(1..=1000), allow_negative_numbers = true)]
    views: u32,
    /// Frames per scenario of scenes with the same objects elsewhere (another placement and
    /// flight): the objects wholly in view are samples too, and 2 floor patches a frame are
    /// the negatives.
    #[arg(long, default_value_t = 30, value_parser = clap::value_parser!(u32).range(1..=1000), allow_negative_numbers = true)]
    scene_frames: u32,
    /// Seed of the renders, the vocabulary and the SVMs' folds; the objects are those of the
    /// simulator with this seed. The same seed gives the same file, byte for byte.
    #[arg(long, default_value_t = 0, allow_negative_numbers = true)]
    seed: u64,
    /// Words of the vocabulary.
    #[arg(long, default_value_t = 200, value_parser = clap::value_parser!(u32).range(2..=10000), allow_negative_numbers = true)]
    words: u32,
    /// SVM cost C, in [1e-6, 1e6].
    #[arg(long, default_value_t = SvmParams::default().c, value_parser = svm_c, allow_negative_numbers = true)]
    c: f64,
    /// RBF width gamma, in [1e-9, 1e9].
    #[arg(long, default_value_t = SvmParams::default().gamma, value_parser = svm_gamma, allow_negative_numbers = true)]
    gamma: f64,
    /// The patch: the hull of the object's pixels, or its bounding box.
    #[arg(long, value_enum, default_value_t = PatchArg::Hull)]
    patch: PatchArg,
    /// Bins of the patch's grey-level histogram appended to its word histogram, 0..=256 (0:
    /// none, the paper's features; the images are grey, so this stands for the colour the
    /// paper suggests for look-alikes).
    #[arg(long, default_value_t = FeatureParams::default().grey_bins, value_parser = clap::builder::TypedValueParser::map(clap::value_parser!(u16).range(0..=MAX_GREY_BINS as i64), usize::from), allow_negative_numbers = true)]
    grey_bins: usize,
    /// Weight of the grey-level histogram against the word histogram (both of norm 1), in
    /// [0, 100].
    #[arg(long, default_value_t = FeatureParams::default().grey_weight, value_parser = grey_weight, allow_negative_numbers = true)]
    grey_weight: f32,
}

/// A number in `range`, for the options below.
fn in_range(s: &str, range: std::ops::RangeInclusive<f64>) -> std::result::Result<f64, String> {
    match crate::common::finite(s)? {
        v if range.contains(&v) => Ok(v),
        _ => {
            let show = |v: f64| match v.abs() {
                a if a == 0.0 || (1e-3..1e4).contains(&a) => format!("{v}"),
                _ => format!("{v:e}"),
            };
            Err(format!(
                "must be in [{}, {}]",
                show(*range.start()),
                show(*range.end())
            ))
        }
    }
}

/// `--c`: [`aerograsp::stages::svm::MIN_C`]..=[`aerograsp::stages::svm::MAX_C`].
fn svm_c(s: &str) -> std::result::Result<f64, String> {
    in_range(
        s,
        aerograsp::stages::svm::MIN_C..=aerograsp::stages::svm::MAX_C,
    )
}

/// `--gamma`: [`aerograsp::stages::svm::GAMMA_RANGE`].
fn svm_gamma(s: &str) -> std::result::Result<f64, String> {
    in_range(s, aerograsp::stages::svm::GAMMA_RANGE)
}

/// `--grey-weight`: 0..=100.
fn grey_weight(s: &str) -> std::result::Result<f32, String> {
    in_range(s, 0.0..=f64::from(MAX_GREY_WEIGHT)).map(|v| v as f32)
}

/// Distances of the training views, metres: the cameras see the objects from 0.5-2 m above
/// the floor, 70° down, so from about 0.9 to 2.6 m.
const DISTANCE_M: [f64; 2] = [0.9, 2.6];

/// Elevations of the training views, degrees.
const ELEVATION_DEG: [f64; 2] = [40.0, 88.0];

/// Focus blur of the training views up to this, pixels (the cameras hunt for focus).
const MAX_FOCUS_SIGMA_PX: f64 = 1.0;

/// Floor patches per scene frame: with 6 the negatives outnumbered each object class ten to
/// one and took over (measured on seed 1: objects F 0.29 / 0.30 on laboratory / street1, 0.50 /
/// 0.48 with 2).
const PATCHES_PER_FRAME: usize = 2;

/// Layout stream of the training scenes: another floor, placement and flight than the
/// recordings of the same seed, so that no recorded scene is seen in training.
const SCENE_STREAM: u64 = 0x6e65_6761_7469_7665;

/// Pixels an object needs in a scene frame to be a training sample.
const MIN_SCENE_PIXELS: usize = 300;

/// A sample: its class (an object index, or `None` for "not an object"), descriptors and
/// grey-level histogram.
struct Sample {
    object: Option<usize>,
    descriptors: Vec<Descriptor>,
    grey: Vec<f32>,
}

impl Sample {
    /// The sample of the patch `mask` of `img`.
    fn new(
        object: Option<usize>,
        engine: &mut Engine,
        img: &GrayImage,
        mask: &GrayImage,
        features: &FeatureParams,
    ) -> Result<Self> {
        Ok(Self {
            object,
            descriptors: describe_patch(engine, img, mask, features)?,
            grey: grey_histogram(img, mask, features.grey_bins)?,
        })
    }
}

/// An object's height standing as placed: its box's extent along the world's vertical,
/// `Σ |R₂ₖ| · sizeₖ` for the rotation `R` of its orientation `[w, x, y, z]`.
fn standing_height(o: &aerograsp::formats::euroc::ObjectTruth) -> f64 {
    let [w, x, y, z] = o.orientation;
    let r = UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z)).to_rotation_matrix();
    (0..3).map(|k| r[(2, k)].abs() * o.size[k]).sum()
}

/// `lo + (hi - lo) * u`.
fn range(rng: &mut SplitMix64, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * f64::from(rng.unit())
}

/// Views of every object of `sim`, each described.
fn object_samples(
    sim: &Simulator,
    engine: &mut Engine,
    views: usize,
    features: &FeatureParams,
    rng: &mut SplitMix64,
) -> Result<Vec<Sample>> {
    let mut out = Vec::new();
    for object in 0..sim.objects().len() {
        for k in 0..views {
            let view = ViewPoint {
                azimuth: std::f64::consts::TAU * (k as f64 + range(rng, 0.0, 1.0)) / views as f64,
                elevation: range(rng, ELEVATION_DEG[0], ELEVATION_DEG[1]).to_radians(),
                distance: range(rng, DISTANCE_M[0], DISTANCE_M[1]),
                background: range(rng, 0.25, 0.9),
                noise_sigma: 1.0,
                noise_seed: rng.next(),
                focus_sigma_px: range(rng, 0.0, MAX_FOCUS_SIGMA_PX),
            };
            let v = sim.object_view(object, &view)?;
            let mask = patch_mask(v.image.width(), v.image.height(), &v.hull(), features)?;
            out.push(Sample::new(
                Some(object),
                engine,
                &v.image,
                &mask,
                features,
            )?);
        }
    }
    Ok(out)
}

/// Frames of the four scenarios in other scenes than the recordings' (the same objects,
/// another floor, placement and flight): every object wholly in view is a sample of its class,
/// and patches of floor away from the objects (at most a tenth of a patch on one) are samples
/// of "not an object".
fn scene_samples(
    seed: u64,
    engine: &mut Engine,
    frames: usize,
    features: &FeatureParams,
    rng: &mut SplitMix64,
) -> Result<(Vec<Sample>, Vec<Sample>)> {
    let (mut objects_out, mut floor_out) = (Vec::new(), Vec::new());
    for scenario in [
        Scenario::Laboratory,
        Scenario::Street1,
        Scenario::Street2,
        Scenario::Testbed,
    ] {
        let params = SimParams {
            seed,
            ..SimParams::new(scenario)
        };
        let sim = Simulator::with_layout(&params, seed ^ SCENE_STREAM)?;
        for _ in 0..frames {
            // A frame as the recording exposes it (motion blur, rolling shutter), at a
            // random pair.
            let index = rng.below(sim.frame_count() as u64) as usize;
            let Some(spec) = sim.frame(0, index) else {
                continue;
            };
            let img = sim.render(0, spec.t, &spec.options);
            let masks = sim.object_masks(0, spec.t);
            let (w, h) = (img.width() as usize, img.height() as usize);
            for (object, (mask, pixels)) in masks.iter().enumerate() {
                if *pixels < MIN_SCENE_PIXELS {
                    continue;
                }
                let touches_border = mask.data().iter().enumerate().any(|(i, &m)| {
                    let (x, y) = (i % w, i / w);
                    m != 0 && (x == 0 || y == 0 || x + 1 == w || y + 1 == h)
                });
                if touches_border {
                    continue;
                }
                let patch = patch_mask(img.width(), img.height(), &mask_hull(mask), features)?;
                objects_out.push(Sample::new(Some(object), engine, &img, &patch, features)?);
            }
            // Where any object is seen: the union of the objects' masks.
            let mut any = vec![false; w * h];
            for (mask, _) in masks.iter().filter(|(_, n)| *n > 0) {
                for (a, &m) in any.iter_mut().zip(mask.data()) {
                    *a |= m != 0;
                }
            }
            let (fw, fh) = (w as f64, h as f64);
            let mut found = 0;
            for _ in 0..PATCHES_PER_FRAME * 20 {
                if found == PATCHES_PER_FRAME {
                    break;
                }
                // A random convex blob, 30 to 140 px across.
                let (cx, cy) = (range(rng, 0.0, fw), range(rng, 0.0, fh));
                let (rx, ry) = (range(rng, 15.0, 70.0), range(rng, 15.0, 70.0));
                let pts: Vec<[f64; 2]> = (0..9)
                    .map(|_| {
                        let a = range(rng, 0.0, std::f64::consts::TAU);
                        let r = range(rng, 0.6, 1.0);
                        [cx + rx * r * a.cos(), cy + ry * r * a.sin()]
                    })
                    .collect();
                let patch = patch_mask(img.width(), img.height(), &convex_hull(&pts), features)?;
                let (inside, on_objects) = patch
                    .data()
                    .iter()
                    .zip(&any)
                    .filter(|(m, _)| **m != 0)
                    .fold((0usize, 0usize), |(a, b), (_, o)| {
                        (a + 1, b + usize::from(*o))
                    });
                if inside < 400 || on_objects * 10 > inside {
                    continue;
                }
                found += 1;
                floor_out.push(Sample::new(None, engine, &img, &patch, features)?);
            }
        }
    }
    Ok((objects_out, floor_out))
}

/// What `train` did.
pub struct TrainSummary {
    /// The recogniser.
    pub recogniser: Recogniser,
    /// Object samples (plain views and scene views).
    pub positives: usize,
    /// Of them, views in scenes.
    pub scene_views: usize,
    /// Negative samples.
    pub negatives: usize,
    /// Descriptors the vocabulary was learned from.
    pub descriptors: usize,
}

/// Renders, describes and trains.
pub fn train(a: &TrainArgs) -> Result<TrainSummary> {
    let features = FeatureParams {
        patch: match a.patch {
            PatchArg::Hull => PatchShape::Hull,
            PatchArg::Box => PatchShape::BoundingBox,
        },
        grey_bins: a.grey_bins,
        grey_weight: a.grey_weight,
        ..FeatureParams::default()
    };
    features.validate()?;
    let svm_params = SvmParams {
        c: a.c,
        gamma: a.gamma,
        seed: a.seed,
        ..SvmParams::default()
    };
    // Check the SVM's parameters before minutes of rendering.
    svm_params.validate()?;
    let mut engine = Engine::new(Backend::Cpu)?;
    let mut rng = SplitMix64(a.seed);
    let sim = Simulator::new(&SimParams {
        seed: a.seed,
        ..SimParams::new(Scenario::Laboratory)
    })?;
    let truth = sim.objects();
    let mut samples = object_samples(&sim, &mut engine, a.views as usize, &features, &mut rng)?;
    let (in_scenes, floor) = scene_samples(
        a.seed,
        &mut engine,
        a.scene_frames as usize,
        &features,
        &mut rng,
    )?;
    let scene_views = in_scenes.len();
    samples.extend(in_scenes);
    let positives = samples.len();
    samples.extend(floor);
    let negatives = samples.len() - positives;
    let all: Vec<Descriptor> = samples
        .iter()
        .flat_map(|s| s.descriptors.iter().copied())
        .collect();
    let vocabulary = Vocabulary::train(
        &all,
        &KMeansParams {
            words: a.words as usize,
            iterations: 25,
            seed: a.seed,
        },
    )?;
    let norm = Norm::L2;
    let x: Vec<Vec<f32>> = samples
        .iter()
        .map(|s| {
            feature_vector(
                vocabulary.histogram(&s.descriptors, norm),
                &s.grey,
                &features,
            )
        })
        .collect();
    let mut categories: Vec<String> = Vec::new();
    for o in &truth {
        if !categories.contains(&o.category) {
            categories.push(o.category.clone());
        }
    }
    let mut classifiers = Vec::new();
    let wanted: &[Granularity] = match a.granularity {
        GranularityArg::Objects => &[Granularity::Objects],
        GranularityArg::Categories => &[Granularity::Categories],
        GranularityArg::Both => &[Granularity::Objects, Granularity::Categories],
    };
    for &g in wanted {
        let mut classes: Vec<String> = match g {
            Granularity::Objects => truth.iter().map(|o| o.name.clone()).collect(),
            Granularity::Categories => categories.clone(),
        };
        let negative = classes.len();
        let y: Vec<usize> = samples
            .iter()
            .map(|s| match s.object {
                None => negative,
                Some(o) => match g {
                    Granularity::Objects => o,
                    Granularity::Categories => categories
                        .iter()
                        .position(|c| *c == truth[o].category)
                        .unwrap_or(negative),
                },
            })
            .collect();
        // Each class's heights: its object's, or its category's objects'.
        let mut heights: Vec<Vec<f64>> = match g {
            Granularity::Objects => truth.iter().map(|o| vec![standing_height(o)]).collect(),
            Granularity::Categories => categories
                .iter()
                .map(|c| {
                    truth
                        .iter()
                        .filter(|o| o.category == *c)
                        .map(standing_height)
                        .collect()
                })
                .collect(),
        };
        heights.push(Vec::new());
        classes.push(NOT_AN_OBJECT.into());
        // An object's category, for a label consistent with the candidate's category.
        let categories_of: Vec<String> = match g {
            Granularity::Objects => truth
                .iter()
                .map(|o| o.category.clone())
                .chain([NOT_AN_OBJECT.to_string()])
                .collect(),
            Granularity::Categories => Vec::new(),
        };
        let svm = Svm::train(&x, &y, classes.len(), &svm_params)?;
        classifiers.push(Classifier {
            granularity: g,
            classes,
            svm,
            heights,
            categories: categories_of,
        });
    }
    let recogniser = Recogniser {
        features,
        norm,
        vocabulary,
        classifiers,
    };
    recogniser.validate()?;
    Ok(TrainSummary {
        recogniser,
        positives,
        scene_views,
        negatives,
        descriptors: all.len(),
    })
}

/// Trains and writes the model; prints a summary.
pub fn run(a: TrainArgs) -> Result<()> {
    // Refuse a bad --out before minutes of rendering.
    check_out_file(&a.out, "--out names the model file")?;
    let t0 = Instant::now();
    let s = train(&a)?;
    let training = TrainingRecord {
        seed: a.seed,
        views: a.views as usize,
        samples: s.positives + s.negatives,
    };
    write_model(&a.out, &to_file(&s.recogniser, training))?;
    let classes: Vec<String> = s
        .recogniser
        .classifiers
        .iter()
        .map(|c| format!("{} {} classes", c.granularity.name(), c.classes.len()))
        .collect();
    emit(
        [
            format!(
                "samples {} object views ({} in scenes), {} floor patches; {} descriptors",
                s.positives, s.scene_views, s.negatives, s.descriptors
            ),
            format!(
                "vocabulary {} words; {}",
                s.recogniser.vocabulary.len(),
                classes.join(", ")
            ),
            format!("seconds {:.1}", t0.elapsed().as_secs_f64()),
            format!("written to {}", a.out.display()),
        ]
        .into_iter(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn object(orientation: [f64; 4], size: [f64; 3]) -> aerograsp::formats::euroc::ObjectTruth {
        aerograsp::formats::euroc::ObjectTruth {
            id: 1,
            name: "can".into(),
            category: "can".into(),
            position: [0.0; 3],
            orientation,
            size,
            dominant_axis: [0.0, 0.0, 1.0],
        }
    }

    #[test]
    fn the_standing_height_is_the_vertical_extent() {
        let size = [0.06, 0.04, 0.12];
        // Upright, turned about the vertical (any yaw): the box's own z.
        let h = std::f64::consts::FRAC_PI_8;
        for q in [[1.0, 0.0, 0.0, 0.0], [h.cos(), 0.0, 0.0, h.sin()]] {
            assert!(
                (standing_height(&object(q, size)) - 0.12).abs() < 1e-12,
                "{q:?}"
            );
        }
        // Laid on its side (a quarter turn about x): its y; unnormalised quaternions alike.
        let s = std::f64::consts::FRAC_1_SQRT_2;
        assert!((standing_height(&object([s, s, 0.0, 0.0], size)) - 0.04).abs() < 1e-12);
        assert!((standing_height(&object([2.0, 2.0, 0.0, 0.0], size)) - 0.04).abs() < 1e-12);
        // About y: its x.
        assert!((standing_height(&object([s, 0.0, s, 0.0], size)) - 0.06).abs() < 1e-12);
    }
}
