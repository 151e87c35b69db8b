//! The SVM against libsvm (scikit-learn 1.9.1's `SVC`, the oracle in `tests/data/svm`, made by
//! `make_svm_oracle.py` there): the same training samples, `C` and `gamma` give the same
//! decision values and the same predicted classes; the probabilities, fitted on
//! cross-validation folds drawn by another generator, agree closely.

mod common;

use aerograsp::stages::svm::{argmax, Svm, SvmParams};

fn read(name: &str) -> Vec<Vec<f64>> {
    let path = common::data(&format!("svm/{name}"));
    std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .lines()
        .filter(|l| !l.starts_with('#'))
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect()
}

fn samples(name: &str) -> (Vec<Vec<f32>>, Vec<usize>) {
    read(name)
        .into_iter()
        .map(|r| (r[1..].iter().map(|&v| v as f32).collect(), r[0] as usize))
        .unzip()
}

/// libsvm's class by one-against-one voting (ties to the lowest class).
fn votes(dec: &[f64], classes: usize) -> usize {
    let mut v = vec![0usize; classes];
    let mut m = 0;
    for a in 0..classes {
        for b in a + 1..classes {
            v[if dec[m] > 0.0 { a } else { b }] += 1;
            m += 1;
        }
    }
    (0..classes).fold(0, |best, c| if v[c] > v[best] { c } else { best })
}

/// Measured: decision values within 3.6e-7 of libsvm's (tolerance 1e-7 both), every voted class
/// the same; probabilities within 0.105 (mean 0.011) of libsvm's, whose folds differ, and the
/// same most probable class for 99 of the 100 test samples.
#[test]
fn decision_values_and_classes_are_libsvms() {
    let (x, y) = samples("train.csv");
    let (xt, _) = samples("test.csv");
    let oracle = read("libsvm.csv");
    let classes = 4;
    let pairs = classes * (classes - 1) / 2;
    let svm = Svm::train(
        &x,
        &y,
        classes,
        &SvmParams {
            c: 10.0,
            gamma: 0.5,
            tolerance: 1e-7,
            ..SvmParams::default()
        },
    )
    .unwrap();
    let sv = svm.support().len();
    assert_eq!(sv, 104, "libsvm has 104 support vectors");
    let (mut worst_dec, mut worst_p, mut sum_p, mut n_p) = (0.0f64, 0.0f64, 0.0f64, 0usize);
    let mut same_argmax = 0;
    for (s, o) in xt.iter().zip(&oracle) {
        let dec = svm.decision_values(s).unwrap();
        for (a, b) in dec.iter().zip(&o[..pairs]) {
            worst_dec = worst_dec.max((a - b).abs());
        }
        let p = svm.probabilities(s).unwrap();
        for (a, b) in p.iter().zip(&o[pairs..]) {
            worst_p = worst_p.max((a - b).abs());
            sum_p += (a - b).abs();
            n_p += 1;
        }
        assert_eq!(votes(&dec, classes), votes(&o[..pairs], classes));
        same_argmax += usize::from(argmax(&p).0 == argmax(&o[pairs..]).0);
    }
    let mean_p = sum_p / n_p as f64;
    eprintln!(
        "decision values within {worst_dec:.2e}; probabilities within {worst_p:.3} (mean \
         {mean_p:.4}), the same most probable class for {same_argmax} of {}",
        xt.len()
    );
    assert!(same_argmax >= 97, "{same_argmax}");
    assert!(worst_dec < 1e-5, "{worst_dec}");
    assert!(worst_p < 0.15 && mean_p < 0.02, "{worst_p} {mean_p}");
}
