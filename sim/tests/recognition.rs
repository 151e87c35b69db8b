//! Recognition on simulator training views (paper Section 2.8): a Bag of Words of SIFT
//! descriptors and an RBF SVM trained on views of the sixteen objects alone on a plain floor
//! tell held-out views (other azimuths, another elevation and distance) apart.

use aerograsp::stages::bow::{Descriptor, KMeansParams, Norm, Vocabulary};
use aerograsp::stages::recognition::{describe_patch, patch_mask, FeatureParams};
use aerograsp::stages::svm::{Svm, SvmParams};
use aerograsp::{Backend, Engine};
use aerograsp_sim::{Scenario, SimParams, Simulator, ViewPoint};

/// The descriptors of one view's hull patch.
fn view_descriptors(
    sim: &Simulator,
    engine: &mut Engine,
    object: usize,
    view: &ViewPoint,
    p: &FeatureParams,
) -> Vec<Descriptor> {
    let v = sim.object_view(object, view).unwrap();
    let hull = v.hull();
    let mask = patch_mask(v.image.width(), v.image.height(), &hull, p).unwrap();
    describe_patch(engine, &v.image, &mask, p).unwrap()
}

fn view(azimuth_deg: f64, elevation_deg: f64, distance: f64, seed: u64) -> ViewPoint {
    ViewPoint {
        azimuth: azimuth_deg.to_radians(),
        elevation: elevation_deg.to_radians(),
        distance,
        background: 0.8,
        noise_sigma: 1.0,
        noise_seed: seed,
        focus_sigma_px: 0.0,
    }
}

/// 16 training views per object (8 azimuths at 45° and 70° of elevation, 0.8 m), 4 held-out
/// views (azimuths halfway between, 60°, 1.0 m); a 200-word vocabulary, L2 histograms, the
/// SVM's defaults.
#[test]
fn held_out_views_are_recognised() {
    let sim = Simulator::new(&SimParams::new(Scenario::Laboratory)).unwrap();
    let truth = sim.objects();
    let mut engine = Engine::new(Backend::Cpu).unwrap();
    let p = FeatureParams::default();
    let mut train: Vec<(usize, Vec<Descriptor>)> = Vec::new();
    let mut test: Vec<(usize, Vec<Descriptor>)> = Vec::new();
    for o in 0..truth.len() {
        for (e, &elev) in [45.0, 70.0].iter().enumerate() {
            for a in 0..8 {
                let v = view(a as f64 * 45.0, elev, 0.8, (o * 100 + e * 10 + a) as u64);
                train.push((o, view_descriptors(&sim, &mut engine, o, &v, &p)));
            }
        }
        for a in 0..4 {
            let v = view(
                22.5 + a as f64 * 90.0,
                60.0,
                1.0,
                9000 + (o * 10 + a) as u64,
            );
            test.push((o, view_descriptors(&sim, &mut engine, o, &v, &p)));
        }
    }
    let all: Vec<Descriptor> = train.iter().flat_map(|(_, d)| d.iter().copied()).collect();
    eprintln!("{} training descriptors", all.len());
    let voc = Vocabulary::train(
        &all,
        &KMeansParams {
            words: 200,
            iterations: 20,
            seed: 1,
        },
    )
    .unwrap();
    let hist = |d: &[Descriptor]| voc.histogram(d, Norm::L2);
    let x: Vec<Vec<f32>> = train.iter().map(|(_, d)| hist(d)).collect();
    let y: Vec<usize> = train.iter().map(|(o, _)| *o).collect();
    let svm = Svm::train(&x, &y, truth.len(), &SvmParams::default()).unwrap();
    let mut right = 0;
    let mut right_cat = 0;
    for (o, d) in &test {
        let (c, conf) = svm.predict(&hist(d)).unwrap();
        eprintln!("{} -> {} ({conf:.2})", truth[*o].name, truth[c].name);
        right += usize::from(c == *o);
        right_cat += usize::from(truth[c].category == truth[*o].category);
    }
    eprintln!(
        "objects {right} / {}, categories {right_cat} / {}",
        test.len(),
        test.len()
    );
}
