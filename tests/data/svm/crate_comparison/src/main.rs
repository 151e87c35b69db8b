//! Training time and accuracy of aerograsp's SVM against smartcore and linfa-svm on the same
//! samples (the libsvm oracle set beside this folder, and seeded word histograms). Not part of
//! the workspace: `cargo run --release` here. Results are in the docs of `stages::svm`.
use std::time::Instant;
use aerograsp::stages::svm::{Svm, SvmParams};
use aerograsp::fallback::rng::SplitMix64;
use smartcore::linalg::basic::matrix::DenseMatrix;
use smartcore::svm::svc::{MultiClassSVC, SVCParameters};
use smartcore::svm::Kernels;
use linfa::prelude::*;
use linfa::composing::MultiClassModel;
use linfa_svm::Svm as LSvm;
use ndarray::{Array1, Array2};

fn read(p: &str) -> (Vec<Vec<f32>>, Vec<usize>) {
    std::fs::read_to_string(p).unwrap().lines().map(|l| {
        let v: Vec<f64> = l.split(',').map(|s| s.parse().unwrap()).collect();
        (v[1..].iter().map(|&x| x as f32).collect(), v[0] as usize)
    }).unzip()
}

/// Histogram-like data: per class a sparse Dirichlet-ish word profile, samples draw 30 words, L2-normalised.
fn hist(classes: usize, per: usize, dim: usize, seed: u64) -> (Vec<Vec<f32>>, Vec<usize>) {
    let mut rng = SplitMix64(7);
    let profiles: Vec<Vec<f32>> = (0..classes).map(|_| (0..dim).map(|_| { let u = rng.unit(); u*u }).collect()).collect();
    let mut rng = SplitMix64(seed);
    let mut x = Vec::new(); let mut y = Vec::new();
    for c in 0..classes { for _ in 0..per {
        let tot: f32 = profiles[c].iter().sum();
        let mut h = vec![0f32; dim];
        for _ in 0..12 { let mut r = rng.unit()*tot; let mut k = 0; while k+1 < dim && r > profiles[c][k] { r -= profiles[c][k]; k += 1; } h[k] += 1.0; }
        let n = h.iter().map(|v| v*v).sum::<f32>().sqrt(); for v in &mut h { *v /= n; }
        x.push(h); y.push(c);
    }}
    (x, y)
}

fn run(name: &str, x: &[Vec<f32>], y: &[usize], xt: &[Vec<f32>], yt: &[usize], classes: usize, c: f64, gamma: f64) {
    let acc = |p: &[usize]| p.iter().zip(yt).filter(|(a,b)| a==b).count() as f64 / yt.len() as f64;
    // ours
    let mut best = f64::MAX; let mut a = 0.0;
    for _ in 0..3 { let t = Instant::now();
        let svm = Svm::train(x, y, classes, &SvmParams { c, gamma, ..SvmParams::default() }).unwrap();
        best = best.min(t.elapsed().as_secs_f64());
        let p: Vec<usize> = xt.iter().map(|s| svm.predict(s).unwrap().0).collect(); a = acc(&p); }
    println!("{name}: aerograsp (OvO + Platt probabilities): train {:.3} s, accuracy {:.3}", best, a);
    // smartcore
    let xm = DenseMatrix::from_2d_vec(&x.iter().map(|r| r.iter().map(|&v| v as f64).collect()).collect::<Vec<Vec<f64>>>()).unwrap();
    let xtm = DenseMatrix::from_2d_vec(&xt.iter().map(|r| r.iter().map(|&v| v as f64).collect()).collect::<Vec<Vec<f64>>>()).unwrap();
    let ys: Vec<i32> = y.iter().map(|&v| v as i32).collect();
    let mut best = f64::MAX; let mut a = 0.0;
    for _ in 0..3 { let t = Instant::now();
        let params = SVCParameters::default().with_c(c).with_kernel(Kernels::rbf().with_gamma(gamma)).with_seed(Some(1));
        let m = MultiClassSVC::fit(&xm, &ys, &params).unwrap();
        best = best.min(t.elapsed().as_secs_f64());
        let p: Vec<usize> = m.predict(&xtm).unwrap().iter().map(|v| *v as usize).collect(); a = acc(&p); }
    println!("{name}: smartcore 0.4.10 MultiClassSVC (OvO votes, no probabilities): train {:.3} s, accuracy {:.3}", best, a);
    // linfa
    let dim = x[0].len();
    let xa = Array2::from_shape_vec((x.len(), dim), x.iter().flatten().map(|&v| v as f64).collect()).unwrap();
    let xta = Array2::from_shape_vec((xt.len(), dim), xt.iter().flatten().map(|&v| v as f64).collect()).unwrap();
    let ds = Dataset::new(xa, Array1::from(y.to_vec()));
    let mut best = f64::MAX; let mut a = 0.0;
    for _ in 0..3 { let t = Instant::now();
        let params = LSvm::<f64, Pr>::params().pos_neg_weights(c, c).gaussian_kernel(1.0 / gamma);
        let model = ds.one_vs_all().unwrap().into_iter().map(|(l, d)| (l, params.fit(&d).unwrap())).collect::<MultiClassModel<_, _>>();
        best = best.min(t.elapsed().as_secs_f64());
        let p = model.predict(&xta); a = acc(p.as_slice().unwrap()); }
    println!("{name}: linfa-svm 0.8.1 (one-vs-all, Platt): train {:.3} s, accuracy {:.3}", best, a);
}

fn main() {
    let (x, y) = read(concat!(env!("CARGO_MANIFEST_DIR"), "/../train.csv"));
    let (xt, yt) = read(concat!(env!("CARGO_MANIFEST_DIR"), "/../test.csv"));
    run("libsvm oracle set (4 classes, 160 x 8)", &x, &y, &xt, &yt, 4, 10.0, 0.5);
    let (x, y) = hist(17, 60, 200, 1);
    let (xt, yt) = hist(17, 30, 200, 2);
    run("histograms (17 classes, 1020 x 200)", &x, &y, &xt, &yt, 17, 10.0, 1.0);
}
