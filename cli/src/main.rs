//! The `aerograsp` command-line tool.

mod demo_data;

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use aerograsp::fallback::GrayImage;
use aerograsp::formats::Calibration;
use aerograsp::geometry::RectifiedStereo;
use aerograsp::stages::corners::{self, CornerParams, Roi};
use aerograsp::stages::rectify::Rectifier;
use aerograsp::stages::stereo::MatchParams;
use aerograsp::stages::{icp, stereo};
use aerograsp::{Backend, Engine, Error, Result};
use clap::{Args, Parser, Subcommand};

/// Object extraction for aerial manipulation with low-cost stereo cameras (Ramon Soria et al.,
/// Sensors 2016). Every kernel runs on the CPU or, through wgpu, on a GPU with identical results.
#[derive(Parser, Debug)]
#[command(name = "aerograsp", version)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Shi–Tomasi corners of an image as CSV `x,y,score`, strongest first (score: OpenCV's
    /// minimum eigenvalue for 8-bit input).
    Corners {
        /// Image file (PNG, JPEG, PGM, …); colour is converted to grey as OpenCV does.
        image: PathBuf,
        #[command(flatten)]
        corners: CornerArgs,
        #[command(flatten)]
        backend: BackendArg,
    },
    /// Corners of the left image matched along the epipolar line in the right image and
    /// triangulated, as CSV `x,y,disparity,score,X,Y,Z` (rectified left pixels; metres in the
    /// rectified left camera frame: x right, y down, z forward).
    Match {
        /// Left image.
        left: PathBuf,
        /// Right image.
        right: PathBuf,
        /// Middlebury 2014 `calib.txt` (rectified pair), or with --right-calib the left camera's
        /// Kalibr/EuRoC `sensor.yaml` (the pair is then rectified first).
        #[arg(long)]
        calib: PathBuf,
        /// The right camera's Kalibr/EuRoC `sensor.yaml`.
        #[arg(long)]
        right_calib: Option<PathBuf>,
        #[command(flatten)]
        matching: MatchArgs,
        #[command(flatten)]
        corners: CornerArgs,
        #[command(flatten)]
        backend: BackendArg,
    },
    /// Statistical outlier removal (PCL semantics): writes the kept points and prints
    /// `kept N` and `removed M`.
    Outliers {
        /// Input cloud, `.ply` or `.pcd`.
        input: PathBuf,
        /// Output cloud, `.ply` or `.pcd`.
        output: PathBuf,
        /// Neighbours whose mean distance is measured per point.
        #[arg(long, default_value_t = 20)]
        mean_k: usize,
        /// Points farther than mean + std-dev · σ are removed.
        #[arg(long, default_value_t = 2.0)]
        std_dev: f64,
    },
    /// Voxel grid: writes one point per occupied voxel (the centroid of its points) and prints
    /// `voxels N`.
    Voxel {
        /// Input cloud, `.ply` or `.pcd`.
        input: PathBuf,
        /// Output cloud, `.ply` or `.pcd`.
        output: PathBuf,
        /// Voxel side, in the cloud's units (metres: 0.005–0.03).
        #[arg(long, default_value_t = 0.005)]
        leaf: f64,
        #[command(flatten)]
        backend: BackendArg,
    },
    /// Point-to-point ICP of SOURCE to TARGET. Prints the 4x4 source→target transform
    /// (row-major, one line), then `fitness F`, `iterations N`, `converged true|false`, and
    /// `rejected REASON` when a rejection threshold is exceeded.
    Icp {
        /// Cloud to move, `.ply` or `.pcd`.
        source: PathBuf,
        /// Cloud to align to, `.ply` or `.pcd`.
        target: PathBuf,
        /// Largest correspondence distance, cloud units.
        #[arg(long, default_value_t = 0.1)]
        max_correspondence: f64,
        /// Largest number of iterations.
        #[arg(long, default_value_t = 30)]
        iterations: usize,
        /// Convergence: squared translation of an iteration at most this.
        #[arg(long, default_value_t = 1e-8)]
        epsilon: f64,
        /// Initial guess, 16 numbers row-major.
        #[arg(
            long,
            num_args = 16,
            allow_negative_numbers = true,
            value_delimiter = ' '
        )]
        init: Option<Vec<f64>>,
        /// Reject when the fitness score exceeds this (cloud units²).
        #[arg(long)]
        max_fitness: Option<f64>,
        /// Reject when the result is farther than this from the guess (cloud units).
        #[arg(long)]
        max_translation: Option<f64>,
        /// Reject when the result turns more than this from the guess (degrees).
        #[arg(long)]
        max_rotation: Option<f64>,
        #[command(flatten)]
        backend: BackendArg,
    },
    /// RANSAC plane: prints `a b c d` (unit normal, ax + by + cz + d = 0) and `inliers N`.
    Plane {
        /// Input cloud, `.ply` or `.pcd`.
        input: PathBuf,
        /// Largest point-to-plane distance of an inlier, cloud units.
        #[arg(long, default_value_t = 0.01)]
        threshold: f64,
        /// RANSAC iterations.
        #[arg(long, default_value_t = 1000)]
        iterations: usize,
        /// Seed of the sampling: equal seeds give equal planes.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Expected normal `x,y,z` (e.g. the floor's); planes farther than --angle are ignored.
        #[arg(long, value_parser = parse_vec3)]
        normal: Option<[f64; 3]>,
        /// Angle tolerance around --normal, degrees.
        #[arg(long, default_value_t = 15.0)]
        angle: f64,
        /// Write the inliers to this cloud file.
        #[arg(long)]
        inliers: Option<PathBuf>,
        /// Write the points off the plane to this cloud file.
        #[arg(long)]
        outliers: Option<PathBuf>,
    },
    /// Euclidean clusters: writes OUTDIR/cluster_000.ply, … and prints one line per cluster,
    /// `index points cx cy cz`, largest first.
    Cluster {
        /// Input cloud, `.ply` or `.pcd`.
        input: PathBuf,
        /// Folder for the cluster files (created if missing).
        outdir: PathBuf,
        /// Largest distance between neighbours of one cluster, cloud units (Appendix A: 0.035 m).
        #[arg(long, default_value_t = 0.035)]
        tolerance: f64,
        /// Smallest cluster kept, points.
        #[arg(long, default_value_t = 15)]
        min: usize,
        /// Largest cluster kept, points.
        #[arg(long, default_value_t = 5000)]
        max: usize,
    },
    /// Renders one of the paper's four test scenarios as a EuRoC-layout recording (stereo images,
    /// IMU, ground truth of the drone and the objects) and prints a summary.
    Simulate {
        /// laboratory, street1, street2 or testbed (paper Table 1).
        #[arg(long)]
        scenario: String,
        /// Output folder; it must not hold a recording (`mav0/`) already.
        #[arg(long)]
        out: PathBuf,
        /// Seed: equal seeds give byte-identical recordings.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Length, seconds.
        #[arg(long, default_value_t = 15.0)]
        seconds: f64,
        /// Frame rate of each camera, hertz.
        #[arg(long, default_value_t = 20.0)]
        fps: f64,
        /// An image that replaces the floor texture.
        #[arg(long)]
        floor_texture: Option<PathBuf>,
        /// A folder of images that replace the objects' printed skins.
        #[arg(long)]
        skins: Option<PathBuf>,
    },
    /// Runs corners, matching and triangulation on the built-in Middlebury "Motorcycle" pair and
    /// prints a summary with the accuracy against its ground truth.
    Demo {
        #[command(flatten)]
        backend: BackendArg,
    },
}

#[derive(Args, Debug)]
struct BackendArg {
    /// Compute backend: auto (a hardware GPU if present, else CPU), cpu, or gpu (any adapter,
    /// software ones included). A GPU must pass a start-up self-test against the CPU first.
    /// Default: $AEROGRASP_BACKEND, else auto.
    #[arg(long)]
    backend: Option<String>,
}

#[derive(Args, Debug)]
struct CornerArgs {
    /// Keep at most this many corners (0: all).
    #[arg(long, default_value_t = 2000)]
    max_corners: usize,
    /// Minimal score as a fraction of the best one, in (0, 1].
    #[arg(long, default_value_t = 0.01)]
    quality: f64,
    /// Minimal distance between corners, pixels.
    #[arg(long, default_value_t = 5.0)]
    min_distance: f64,
    /// Window of the gradient sums, pixels (1..=31).
    #[arg(long, default_value_t = 5)]
    block_size: u32,
    /// Region of interest `x,y,width,height`: corners only inside it.
    #[arg(long, value_parser = parse_roi)]
    roi: Option<Roi>,
    /// Mask image of the same size: corners only where it is non-zero.
    #[arg(long)]
    mask: Option<PathBuf>,
}

#[derive(Args, Debug)]
struct MatchArgs {
    /// Smallest disparity searched, pixels.
    #[arg(long, default_value_t = 50, allow_negative_numbers = true)]
    min_disparity: i32,
    /// Largest disparity searched, pixels; at most 1024 disparities in all.
    #[arg(long, default_value_t = 300, allow_negative_numbers = true)]
    max_disparity: i32,
    /// Template side, odd, 1..=15 pixels.
    #[arg(long, default_value_t = 11)]
    template: u32,
    /// Largest normalised SSD score SSD / (N² · 255²) accepted.
    #[arg(long, default_value_t = 0.01)]
    max_score: f64,
    /// Uniqueness margin in percent (second best must be this much worse), 0..=100.
    #[arg(long, default_value_t = 10)]
    uniqueness: u32,
    /// Skip the left–right consistency check.
    #[arg(long)]
    no_lr_check: bool,
    /// Largest disparity difference of the left–right check, pixels.
    #[arg(long, default_value_t = 1)]
    lr_tolerance: u32,
    /// Nearest depth kept, metres.
    #[arg(long, default_value_t = 0.0)]
    min_depth: f64,
    /// Farthest depth kept, metres.
    #[arg(long, default_value_t = f64::INFINITY)]
    max_depth: f64,
}

fn parse_vec3(s: &str) -> std::result::Result<[f64; 3], String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|p| {
            p.trim()
                .parse::<f64>()
                .map_err(|_| format!("'{p}' is not a number"))
        })
        .collect::<std::result::Result<_, _>>()?;
    match v[..] {
        [x, y, z] => Ok([x, y, z]),
        _ => Err("expected x,y,z".into()),
    }
}

fn parse_roi(s: &str) -> std::result::Result<Roi, String> {
    let v: Vec<u32> = s
        .split(',')
        .map(|p| {
            p.trim()
                .parse::<u32>()
                .map_err(|_| format!("'{p}' is not a pixel count"))
        })
        .collect::<std::result::Result<_, _>>()?;
    match v[..] {
        [x, y, width, height] if width > 0 && height > 0 => Ok(Roi {
            x,
            y,
            width,
            height,
        }),
        _ => Err("expected x,y,width,height with width, height > 0".into()),
    }
}

impl CornerArgs {
    fn params(&self) -> CornerParams {
        CornerParams {
            max_corners: self.max_corners,
            quality: self.quality,
            min_distance: self.min_distance,
            block_size: self.block_size,
            roi: self.roi,
        }
    }

    fn mask(&self) -> Result<Option<GrayImage>> {
        self.mask
            .as_deref()
            .map(aerograsp::formats::image::load_gray)
            .transpose()
    }
}

impl MatchArgs {
    fn params(&self) -> MatchParams {
        MatchParams {
            template: self.template,
            min_disparity: self.min_disparity,
            max_disparity: self.max_disparity,
            max_score: self.max_score,
            uniqueness: self.uniqueness,
            lr_check: !self.no_lr_check,
            lr_tolerance: self.lr_tolerance,
            min_depth: self.min_depth,
            max_depth: self.max_depth,
        }
    }
}

fn engine(arg: &BackendArg) -> Result<Engine> {
    let backend = match &arg.backend {
        Some(b) => b.parse()?,
        None => Backend::from_env()?.unwrap_or_default(),
    };
    let engine = Engine::new(backend)?;
    if let Some(w) = engine.warning() {
        eprintln!("aerograsp: warning: {w}");
    }
    match engine.self_test_time() {
        Some(t) => eprintln!(
            "aerograsp: backend {backend} -> {} (self-test passed in {:.1} ms)",
            engine.description(),
            t.as_secs_f64() * 1e3
        ),
        None => eprintln!("aerograsp: backend {backend} -> {}", engine.description()),
    }
    Ok(engine)
}

/// Writes CSV rows to stdout; a closed pipe ends the output quietly.
fn emit(mut lines: impl Iterator<Item = String>) -> Result<()> {
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    let res = lines
        .try_for_each(|l| writeln!(out, "{l}"))
        .and_then(|_| out.flush());
    match res {
        Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => Err(Error::io("<stdout>", e)),
        _ => Ok(()),
    }
}

fn load_pair(left: &Path, right: &Path) -> Result<(GrayImage, GrayImage)> {
    Ok((
        aerograsp::formats::image::load_gray(left)?,
        aerograsp::formats::image::load_gray(right)?,
    ))
}

/// Rectifies the pair when the calibration asks for it and returns the rectified pair and the
/// geometry to triangulate with.
fn prepare(
    engine: &Engine,
    calib: &Calibration,
    left: GrayImage,
    right: GrayImage,
) -> Result<(GrayImage, GrayImage, RectifiedStereo)> {
    match calib {
        Calibration::Rectified(r) => Ok((left, right, *r)),
        Calibration::Stereo(s) => {
            let rect = s.rectify()?;
            let (l, r) = Rectifier::new(engine, &rect)?.rectify_pair(&left, &right)?;
            Ok((l, r, rect.rectified))
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Corners {
            image,
            corners,
            backend,
        } => {
            let img = aerograsp::formats::image::load_gray(&image)?;
            let mask = corners.mask()?;
            let params = corners.params();
            let mut engine = engine(&backend)?;
            let list = corners::detect(&mut engine, &img, mask.as_ref(), &params)?;
            let header = std::iter::once("x,y,score".to_string());
            emit(
                header.chain(
                    list.iter()
                        .map(|c| format!("{},{},{:.9e}", c.x, c.y, params.eigenvalue(c.score))),
                ),
            )
        }
        Command::Match {
            left,
            right,
            calib,
            right_calib,
            matching,
            corners,
            backend,
        } => {
            let calib = Calibration::load(&calib, right_calib.as_deref())?;
            let (l, r) = load_pair(&left, &right)?;
            let mask = corners.mask()?;
            let mut engine = engine(&backend)?;
            let (l, r, geometry) = prepare(&engine, &calib, l, r)?;
            let found = corners::detect(&mut engine, &l, mask.as_ref(), &corners.params())?;
            let matches =
                stereo::match_corners(&mut engine, &l, &r, &found, &matching.params(), &geometry)?;
            eprintln!(
                "aerograsp: {} corners, {} matches",
                found.len(),
                matches.len()
            );
            let header = std::iter::once("x,y,disparity,score,X,Y,Z".to_string());
            emit(header.chain(matches.iter().map(|m| {
                format!(
                    "{},{},{:.4},{:.6},{:.6},{:.6},{:.6}",
                    m.x, m.y, m.disparity, m.score, m.point[0], m.point[1], m.point[2]
                )
            })))
        }
        Command::Outliers {
            input,
            output,
            mean_k,
            std_dev,
        } => {
            use aerograsp::formats::cloud as io;
            use aerograsp::stages::outliers;
            let cloud = io::read_cloud(&input)?;
            let (kept, _) = outliers::remove_outliers(
                &cloud,
                &outliers::OutlierParams {
                    mean_k,
                    std_dev_mul: std_dev,
                },
            )?;
            io::write_cloud(&kept, &output)?;
            emit(
                [
                    format!("kept {}", kept.len()),
                    format!("removed {}", cloud.len() - kept.len()),
                ]
                .into_iter(),
            )
        }
        Command::Voxel {
            input,
            output,
            leaf,
            backend,
        } => {
            use aerograsp::formats::cloud as io;
            use aerograsp::geometry::PointCloud;
            let cloud = io::read_cloud(&input)?;
            let mut engine = engine(&backend)?;
            let voxels = engine.voxelize(&cloud.points, leaf)?;
            let out = PointCloud::new(
                voxels
                    .iter()
                    .map(|v| v.centroid.map(|c| c as f32))
                    .collect(),
            );
            io::write_cloud(&out, &output)?;
            emit(std::iter::once(format!("voxels {}", out.len())))
        }
        Command::Icp {
            source,
            target,
            max_correspondence,
            iterations,
            epsilon,
            init,
            max_fitness,
            max_translation,
            max_rotation,
            backend,
        } => {
            use aerograsp::formats::cloud as io;
            use aerograsp::stages::icp::{IcpParams, Rejection};
            let src = io::read_cloud(&source)?;
            let tgt = io::read_cloud(&target)?;
            let init = match init {
                Some(v) => nalgebra::Matrix4::from_row_slice(&v),
                None => nalgebra::Matrix4::identity(),
            };
            let rejection = Rejection {
                max_fitness: max_fitness.unwrap_or(f64::INFINITY),
                max_translation: max_translation.unwrap_or(f64::INFINITY),
                max_rotation_deg: max_rotation.unwrap_or(f64::INFINITY),
            };
            let params = IcpParams {
                max_correspondence,
                iterations,
                epsilon,
                rejection,
            };
            let mut engine = engine(&backend)?;
            let r = icp::align(&mut engine, &src.points, &tgt.points, &init, &params)?;
            let m: Vec<String> = (0..4)
                .flat_map(|i| (0..4).map(move |j| (i, j)))
                .map(|(i, j)| format!("{:.9}", r.transform[(i, j)]))
                .collect();
            let mut lines = vec![
                m.join(" "),
                format!("fitness {:.9e}", r.fitness),
                format!("iterations {}", r.iterations),
                format!("converged {}", r.converged),
            ];
            if let Some(why) = r.rejected {
                lines.push(format!("rejected {why}"));
            }
            emit(lines.into_iter())
        }
        Command::Plane {
            input,
            threshold,
            iterations,
            seed,
            normal,
            angle,
            inliers,
            outliers,
        } => {
            use aerograsp::formats::cloud as io;
            use aerograsp::stages::plane;
            let cloud = io::read_cloud(&input)?;
            let p = plane::PlaneParams {
                threshold,
                iterations,
                seed,
                expected_normal: normal,
                angle_tolerance_deg: angle,
            };
            let m = plane::ransac_plane(&cloud, &p)?;
            if let Some(path) = inliers {
                io::write_cloud(&cloud.select(&m.inliers), &path)?;
            }
            if let Some(path) = outliers {
                io::write_cloud(&plane::remove_indices(&cloud, &m.inliers), &path)?;
            }
            let [a, b, c] = m.normal;
            emit(
                [
                    format!("{a:.9} {b:.9} {c:.9} {:.9}", m.d),
                    format!("inliers {}", m.inliers.len()),
                ]
                .into_iter(),
            )
        }
        Command::Cluster {
            input,
            outdir,
            tolerance,
            min,
            max,
        } => {
            use aerograsp::formats::cloud as io;
            use aerograsp::stages::clusters as cluster;
            let cloud = io::read_cloud(&input)?;
            let clusters = cluster::euclidean_clusters(
                &cloud,
                &cluster::ClusterParams {
                    tolerance,
                    min_size: min,
                    max_size: max,
                },
            )?;
            std::fs::create_dir_all(&outdir).map_err(|e| Error::io(&outdir, e))?;
            let mut lines = Vec::new();
            for (i, idx) in clusters.iter().enumerate() {
                io::write_cloud(
                    &cloud.select(idx),
                    &outdir.join(format!("cluster_{i:03}.ply")),
                )?;
                let c = cluster::centroid(&cloud, idx);
                lines.push(format!(
                    "{i} {} {:.6} {:.6} {:.6}",
                    idx.len(),
                    c[0],
                    c[1],
                    c[2]
                ));
            }
            emit(lines.into_iter())
        }
        Command::Simulate {
            scenario,
            out,
            seed,
            seconds,
            fps,
            floor_texture,
            skins,
        } => {
            use aerograsp_sim::{simulate, SimParams};
            let params = SimParams {
                scenario: scenario.parse()?,
                seed,
                seconds,
                fps,
                floor_texture,
                skins,
            };
            let r = simulate(&params, &out)?;
            emit(
                [
                    format!("scenario {}", r.scenario),
                    format!("frames {} per camera, {} images", r.frames, r.images),
                    format!("imu samples {}", r.imu_samples),
                    format!("objects {}", r.objects),
                    format!(
                        "seconds setup {:.2} render {:.2} total {:.2}",
                        r.setup_seconds, r.render_seconds, r.total_seconds
                    ),
                    format!("written to {}", out.display()),
                ]
                .into_iter(),
            )
        }
        Command::Demo { backend } => demo(&backend),
    }
}

fn demo(backend: &BackendArg) -> Result<()> {
    use crate::demo_data as d;
    let left = d::image(d::LEFT_PNG, "built-in im0.png")?;
    let right = d::image(d::RIGHT_PNG, "built-in im1.png")?;
    let calib = d::calibration()?;
    let gt = d::ground_truth()?;
    let mut engine = engine(backend)?;
    let cp = CornerParams::default();
    let mp = d::match_params();
    // One warm-up frame (pipelines, buffers), then timed frames.
    let corners = corners::detect(&mut engine, &left, None, &cp)?;
    stereo::match_corners(&mut engine, &left, &right, &corners, &mp, &calib)?;
    let frames = 10;
    let (mut t_corners, mut t_match) = (0.0, 0.0);
    let mut matches = Vec::new();
    for _ in 0..frames {
        let t0 = Instant::now();
        let c = corners::detect(&mut engine, &left, None, &cp)?;
        let t1 = Instant::now();
        matches = stereo::match_corners(&mut engine, &left, &right, &c, &mp, &calib)?;
        let t2 = Instant::now();
        t_corners += (t1 - t0).as_secs_f64();
        t_match += (t2 - t1).as_secs_f64();
    }
    let s = demo_data::score_against(&matches, &gt);
    println!(
        "Middlebury 2014 Motorcycle (quarter size, {}x{}), backend {}",
        left.width(),
        left.height(),
        engine.description()
    );
    println!(
        "corners: {} (max {}, quality {}, min distance {} px, block {})",
        corners.len(),
        cp.max_corners,
        cp.quality,
        cp.min_distance,
        cp.block_size
    );
    println!(
        "matches: {} (template {}, disparities {}..={}, max score {}, left-right check ±{})",
        matches.len(),
        mp.template,
        mp.min_disparity,
        mp.max_disparity,
        mp.max_score,
        mp.lr_tolerance
    );
    println!(
        "ground truth known at {} matches; within 1 px: {} ({:.1} %); median |error| {:.3} px",
        s.known,
        s.within_1px,
        100.0 * s.fraction(),
        s.median_error
    );
    if let (Some(near), Some(far)) = (
        matches.iter().map(|m| m.point[2]).reduce(f64::min),
        matches.iter().map(|m| m.point[2]).reduce(f64::max),
    ) {
        println!("depth range of the points: {near:.3} m .. {far:.3} m");
    }
    println!(
        "time per frame (mean of {frames}): corners {:.2} ms, matching + triangulation {:.2} ms",
        1e3 * t_corners / frames as f64,
        1e3 * t_match / frames as f64
    );
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("aerograsp: error: {e}");
            ExitCode::FAILURE
        }
    }
}
