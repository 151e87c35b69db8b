//! The `aerograsp` command-line tool: one file per command under `commands/`, each with its
//! arguments and its `run`; defaults come from the library's `Default` impls.

mod commands;
mod common;
mod demo_data;
mod model;
mod overlay;
mod plot;
mod zenoh_io;

use std::process::ExitCode;

use clap::{Parser, Subcommand};
use commands::*;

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
    Corners(corners::CornersArgs),
    /// Corners of the left image matched along the epipolar line in the right image and
    /// triangulated, as CSV `x,y,disparity,score,X,Y,Z` (rectified left pixels; metres in the
    /// rectified left camera frame: x right, y down, z forward).
    Match(matching::MatchCommandArgs),
    /// Statistical outlier removal (PCL semantics): writes the kept points and prints
    /// `kept N` and `removed M`.
    Outliers(outliers::OutliersArgs),
    /// Voxel grid: writes one point per occupied voxel (the centroid of its points) and prints
    /// `voxels N`.
    Voxel(voxel::VoxelArgs),
    /// Point-to-point ICP of SOURCE to TARGET. Prints the 4x4 source→target transform
    /// (row-major, one line), then `fitness F`, `iterations N`, `converged true|false`, and
    /// `rejected REASON` when a rejection threshold is exceeded.
    Icp(icp::IcpArgs),
    /// RANSAC plane: prints `a b c d` (unit normal, ax + by + cz + d = 0) and `inliers N`.
    Plane(plane::PlaneArgs),
    /// Euclidean clusters: writes OUTDIR/cluster_000.ply, … and prints one line per cluster,
    /// `index points cx cy cz`, largest first.
    Cluster(cluster::ClusterArgs),
    /// Renders one of the paper's four test scenarios as a EuRoC-layout recording (stereo images,
    /// IMU, ground truth of the drone and the objects) and prints a summary.
    Simulate(simulate::SimulateArgs),
    /// Replays a EuRoC-layout stereo + IMU recording through the whole loop of the paper's
    /// Fig. 2 and writes OUT/objects.json (candidates with grasp data, world frame),
    /// OUT/trajectory.txt (TUM), OUT/frames.jsonl (one report per pair), OUT/timings.csv,
    /// OUT/map.ply and OUT/overlays/NNNNNN.png; prints a one-line summary. What the loop
    /// survives (refused IMU samples, a lost GPU: it goes on on the CPU) is a warning line and
    /// the frame's `faults`; AEROGRASP_GPU_LOSS_AT_FRAME=N simulates losing the GPU at pair N
    /// (a warning says so when no pair from N on used the GPU).
    Run(run::RunArgs),
    /// Subscribes to Zenoh (feature `zenoh`) and prints one JSON line per sample,
    /// `{"key": K, "payload": P}`: what `run --publish` sends (aerograsp/ROBOT/frame, the
    /// frames.jsonl lines; aerograsp/ROBOT/objects, objects.json after each frame).
    Listen(listen::ListenArgs),
    /// Compares a run's outputs with the recording's ground truth: aligns the trajectory
    /// (Umeyama, SE(3); --align yaw: yaw and translation), matches the candidates to the true objects the left camera saw, and
    /// prints ATE RMSE, precision / recall / F-score and centroid and axis errors (the paper's
    /// Table 3); writes OUT/eval.json and OUT/errors.png.
    Eval(eval::EvalArgs),
    /// Trains the recognition model (Bag of Words of SIFT descriptors + RBF SVMs, paper
    /// Section 2.8) on simulator renders: each object alone on a plain floor from many
    /// viewpoints, the objects in other scenes of the four scenarios, and floor patches of
    /// those scenes as "not an object"; writes one versioned model file for `run --model`. The
    /// same seed gives the same file.
    Train(train::TrainArgs),
    /// The pipeline's configuration: `--default` prints the defaults (the paper's Appendix A)
    /// with a comment per key; `--check FILE` validates a file.
    Config(config::ConfigArgs),
    /// Simulates a scenario (default street1, 15 s), runs the whole loop on it and prints the
    /// evaluation against its ground truth; `--stereo`: corners, matching and triangulation on
    /// the built-in Middlebury "Motorcycle" pair with their accuracy.
    Demo(demo::DemoArgs),
    /// Times the whole loop per stage (median, min, max) and in frames per second on the CPU
    /// and the GPU, on a simulated recording rendered in memory (default street1, 200 pairs)
    /// or a given recording read into memory first; with both backends, the GPU/CPU speed-up
    /// and whether their reports are identical. --json and --plot write the same results.
    Bench(bench::BenchArgs),
}

fn main() -> ExitCode {
    let result = match Cli::parse().command {
        Command::Corners(a) => corners::run(a),
        Command::Match(a) => matching::run(a),
        Command::Outliers(a) => outliers::run(a),
        Command::Voxel(a) => voxel::run(a),
        Command::Icp(a) => icp::run(a),
        Command::Plane(a) => plane::run(a),
        Command::Cluster(a) => cluster::run(a),
        Command::Simulate(a) => simulate::run(a),
        Command::Demo(a) => demo::run(a),
        Command::Bench(a) => bench::run(a),
        Command::Run(a) => run::run(a),
        Command::Listen(a) => listen::run(a),
        Command::Config(a) => config::run(a),
        Command::Eval(a) => eval::run(a),
        Command::Train(a) => train::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("aerograsp: error: {e}");
            ExitCode::FAILURE
        }
    }
}
