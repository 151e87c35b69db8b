//! A recogniser to and from its model file: the glue between `formats::model` (plain data)
//! and the stages' vocabulary and SVMs, which check that the parts fit.

use std::path::Path;

use aerograsp::formats::model::{
    ClassifierRecord, FeatureSettings, MachineRecord, ModelFile, TrainingRecord, MODEL_FORMAT,
    MODEL_VERSION,
};
use aerograsp::stages::bow::{Descriptor, Norm, Vocabulary};
use aerograsp::stages::recognition::{
    Classifier, FeatureParams, Granularity, PatchShape, Recogniser,
};
use aerograsp::stages::sift::DESCRIPTOR_LEN;
use aerograsp::stages::svm::{PairMachine, Svm};
use aerograsp::{Error, Result};

/// The model file of `r`.
pub fn to_file(r: &Recogniser, training: TrainingRecord) -> ModelFile {
    let f = &r.features;
    ModelFile {
        format: MODEL_FORMAT.into(),
        version: MODEL_VERSION,
        features: FeatureSettings {
            patch: match f.patch {
                PatchShape::Hull => "hull",
                PatchShape::BoundingBox => "bounding_box",
            }
            .into(),
            grow_px: f.grow_px,
            descriptor_size: f.descriptor_size,
            max_corners: f.max_corners,
            min_distance: f.min_distance,
            quality: f.quality,
            grey_bins: f.grey_bins,
            grey_weight: f.grey_weight,
            norm: match r.norm {
                Norm::L2 => "l2",
                Norm::L1 => "l1",
            }
            .into(),
        },
        words: r.vocabulary.words().iter().map(|w| w.to_vec()).collect(),
        classifiers: r
            .classifiers
            .iter()
            .map(|c| ClassifierRecord {
                granularity: c.granularity.name().into(),
                classes: c.classes.clone(),
                gamma: c.svm.gamma(),
                support: c.svm.support().to_vec(),
                machines: c
                    .svm
                    .pairs()
                    .iter()
                    .map(|m| MachineRecord {
                        first: m.first,
                        second: m.second,
                        terms: m.terms.clone(),
                        rho: m.rho,
                        a: m.a,
                        b: m.b,
                    })
                    .collect(),
                heights: c.heights.clone(),
                categories: c.categories.clone(),
            })
            .collect(),
        training,
    }
}

/// The option named `value` of a field, or an error listing the names.
fn pick<T: Copy>(field: &'static str, value: &str, options: &[(&str, T)]) -> Result<T> {
    options
        .iter()
        .find(|(name, _)| *name == value)
        .map(|(_, v)| *v)
        .ok_or_else(|| {
            let names: Vec<String> = options.iter().map(|(n, _)| format!("{n:?}")).collect();
            Error::param(
                field,
                format!("{value:?} is not one of {}", names.join(", ")),
            )
        })
}

/// The recogniser of a model file read from `path` (named in every error).
pub fn from_file(m: &ModelFile, path: &Path) -> Result<Recogniser> {
    let err = |e: Error| e.in_file(path);
    let f = &m.features;
    let patch = pick(
        "patch",
        &f.patch,
        &[
            ("hull", PatchShape::Hull),
            ("bounding_box", PatchShape::BoundingBox),
        ],
    )
    .map_err(err)?;
    let norm = pick("norm", &f.norm, &[("l2", Norm::L2), ("l1", Norm::L1)]).map_err(err)?;
    let mut words: Vec<Descriptor> = Vec::with_capacity(m.words.len());
    for (i, w) in m.words.iter().enumerate() {
        let d: Descriptor = w.as_slice().try_into().map_err(|_| {
            err(Error::param(
                "words",
                format!("word {i} has {} values, not {DESCRIPTOR_LEN}", w.len()),
            ))
        })?;
        words.push(d);
    }
    let vocabulary = Vocabulary::from_words(words).map_err(err)?;
    let mut classifiers = Vec::new();
    for c in &m.classifiers {
        let granularity = pick(
            "granularity",
            &c.granularity,
            &[
                ("objects", Granularity::Objects),
                ("categories", Granularity::Categories),
            ],
        )
        .map_err(err)?;
        let pairs = c
            .machines
            .iter()
            .map(|r| PairMachine {
                first: r.first,
                second: r.second,
                terms: r.terms.clone(),
                rho: r.rho,
                a: r.a,
                b: r.b,
            })
            .collect();
        let svm = Svm::from_parts(
            c.classes.len(),
            vocabulary.len().saturating_add(f.grey_bins),
            c.gamma,
            c.support.clone(),
            pairs,
        )
        .map_err(err)?;
        classifiers.push(Classifier {
            granularity,
            classes: c.classes.clone(),
            svm,
            heights: c.heights.clone(),
            categories: c.categories.clone(),
        });
    }
    let r = Recogniser {
        features: FeatureParams {
            patch,
            grow_px: f.grow_px,
            descriptor_size: f.descriptor_size,
            max_corners: f.max_corners,
            min_distance: f.min_distance,
            quality: f.quality,
            grey_bins: f.grey_bins,
            grey_weight: f.grey_weight,
        },
        norm,
        vocabulary,
        classifiers,
    };
    r.validate().map_err(err)?;
    Ok(r)
}

#[cfg(test)]
mod tests {
    use super::*;
    use aerograsp::formats::model::{read_model, write_model};
    use aerograsp::stages::bow::KMeansParams;
    use aerograsp::stages::recognition::NOT_AN_OBJECT;
    use aerograsp::stages::svm::SvmParams;

    /// A small recogniser over seeded descriptors.
    fn recogniser() -> Recogniser {
        let mut s = 7u64;
        let mut next = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 40) as f32 / (1u64 << 24) as f32
        };
        let descs: Vec<Descriptor> = (0..60)
            .map(|_| [0; DESCRIPTOR_LEN].map(|_| next()))
            .collect();
        let vocabulary = Vocabulary::train(
            &descs,
            &KMeansParams {
                words: 8,
                iterations: 5,
                seed: 3,
            },
        )
        .unwrap();
        let x: Vec<Vec<f32>> = descs
            .chunks(5)
            .map(|c| vocabulary.histogram(c, Norm::L2))
            .collect();
        let y: Vec<usize> = (0..x.len()).map(|i| i % 3).collect();
        let svm = Svm::train(&x, &y, 3, &SvmParams::default()).unwrap();
        Recogniser {
            features: FeatureParams {
                grey_bins: 0,
                ..FeatureParams::default()
            },
            norm: Norm::L2,
            vocabulary,
            classifiers: vec![Classifier {
                granularity: Granularity::Objects,
                classes: vec!["cola".into(), "beer".into(), NOT_AN_OBJECT.into()],
                svm,
                heights: vec![vec![0.122], vec![0.12], Vec::new()],
                categories: vec!["can".into(), "can".into(), NOT_AN_OBJECT.into()],
            }],
        }
    }

    #[test]
    fn a_recogniser_survives_its_file_bit_for_bit() {
        let dir = std::env::temp_dir().join(format!("aerograsp-cli-model-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("model.json");
        let r = recogniser();
        let training = TrainingRecord {
            seed: 3,
            views: 0,
            samples: 12,
        };
        write_model(&path, &to_file(&r, training.clone())).unwrap();
        let back = from_file(&read_model(&path).unwrap(), &path).unwrap();
        assert_eq!(back, r);
        // Parts that do not fit are errors naming the file.
        let mut m = to_file(&r, training);
        m.classifiers[0].classes.pop();
        let e = from_file(&m, &path).unwrap_err().to_string();
        assert!(e.contains("model.json"), "{e}");
        let mut m = to_file(&r, m.training.clone());
        m.words[0].pop();
        assert!(from_file(&m, &path).is_err());
        let mut m = to_file(&r, m.training.clone());
        m.features.patch = "circle".into();
        assert!(from_file(&m, &path)
            .unwrap_err()
            .to_string()
            .contains("circle"));
        let mut m = to_file(&r, m.training.clone());
        m.classifiers[0].classes[2] = "cola".into();
        assert!(from_file(&m, &path).is_err(), "no negative class");
        let mut m = to_file(&r, m.training.clone());
        m.classifiers.clear();
        assert!(from_file(&m, &path)
            .unwrap_err()
            .to_string()
            .contains("at least one"));
        let mut m = to_file(&r, m.training.clone());
        m.classifiers[0].classes[1] = "cola".into();
        assert!(from_file(&m, &path)
            .unwrap_err()
            .to_string()
            .contains("twice"));
        // Heights: none at all is a model without the cue; otherwise one list a class, the
        // negative's empty, every height in (0, 100] m.
        let mut m = to_file(&r, m.training.clone());
        m.classifiers[0].heights.clear();
        assert!(from_file(&m, &path).unwrap().classifiers[0]
            .heights
            .is_empty());
        for bad in [
            vec![vec![0.122], vec![0.12]],
            vec![vec![0.122], vec![0.12], vec![0.1]],
            vec![vec![0.122], vec![-0.12], Vec::new()],
            vec![vec![0.0], vec![0.12], Vec::new()],
            vec![vec![101.0], vec![0.12], Vec::new()],
            vec![Vec::new(), vec![0.12], Vec::new()],
        ] {
            let mut m = to_file(&r, m.training.clone());
            m.classifiers[0].heights = bad.clone();
            let e = from_file(&m, &path).unwrap_err().to_string();
            assert!(
                e.contains("heights") && e.contains("model.json"),
                "{bad:?}: {e}"
            );
        }
        // The message says what is wrong, and where.
        let said = |h: Vec<Vec<f64>>| {
            let mut m = to_file(&r, m.training.clone());
            m.classifiers[0].heights = h;
            from_file(&m, &path).unwrap_err().to_string()
        };
        for (h, needle) in [
            (
                vec![vec![0.1], vec![0.1]],
                "2 lists of heights for 3 classes",
            ),
            (
                vec![Vec::new(), vec![0.1], Vec::new()],
                "\"cola\" has no height",
            ),
            (
                vec![vec![0.1], vec![-0.5], Vec::new()],
                "\"beer\" has the height -0.5",
            ),
            (vec![vec![0.1], vec![0.1], vec![0.2]], "takes none"),
        ] {
            let e = said(h);
            assert!(e.contains(needle), "{needle}: {e}");
        }
        // Categories: none at all is a model trained before them (labels as before);
        // otherwise one a class, "not an object" the negative's alone, none empty, each one
        // the categories classifier tells.
        let mut m = to_file(&r, m.training.clone());
        m.classifiers[0].categories.clear();
        assert!(from_file(&m, &path).unwrap().classifiers[0]
            .categories
            .is_empty());
        let cats = |c: &[&str]| c.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        for (bad, needle) in [
            (
                cats(&["can", "can"]),
                "2 categories for the objects classifier's 3",
            ),
            (
                cats(&["can", "can", "can"]),
                "\"not_an_object\" has the category \"can\"",
            ),
            (
                cats(&["can", NOT_AN_OBJECT, NOT_AN_OBJECT]),
                "\"beer\" has the category",
            ),
            (
                cats(&["can", "", NOT_AN_OBJECT]),
                "\"beer\" has an empty category",
            ),
        ] {
            let mut m = to_file(&r, m.training.clone());
            m.classifiers[0].categories = bad.clone();
            let e = from_file(&m, &path).unwrap_err().to_string();
            assert!(
                e.contains(needle) && e.contains("categories") && e.contains("model.json"),
                "{bad:?}: {e}"
            );
        }
        // A category the categories classifier does not tell, and categories on it.
        let mut two = r.clone();
        let mut c = two.classifiers[0].clone();
        c.granularity = Granularity::Categories;
        c.classes = cats(&["can", "box", NOT_AN_OBJECT]);
        c.heights.clear();
        c.categories.clear();
        two.classifiers.push(c);
        two.classifiers[0].categories = cats(&["can", "box", NOT_AN_OBJECT]);
        let m = to_file(&two, m.training.clone());
        assert_eq!(from_file(&m, &path).unwrap(), two);
        let mut bad = m.clone();
        bad.classifiers[0].categories = cats(&["can", "bottle", NOT_AN_OBJECT]);
        let e = from_file(&bad, &path).unwrap_err().to_string();
        assert!(e.contains("\"bottle\"") && e.contains("can, box"), "{e}");
        // Every category the categories classifier tells has an object.
        let mut bad = m.clone();
        bad.classifiers[1].classes = cats(&["can", "bottle", NOT_AN_OBJECT]);
        let e = from_file(&bad, &path).unwrap_err().to_string();
        assert!(
            e.contains("\"box\"") && e.contains("does not tell (can, bottle"),
            "{e}"
        );
        bad.classifiers[0].categories = cats(&["can", "can", NOT_AN_OBJECT]);
        let e = from_file(&bad, &path).unwrap_err().to_string();
        assert!(e.contains("\"bottle\" is the category of no object"), "{e}");
        // A long name is cut short in the message.
        let mut bad = m.clone();
        bad.classifiers[0].categories[1] = "x".repeat(100_000);
        let e = from_file(&bad, &path).unwrap_err().to_string();
        assert!(
            e.len() < 400 && e.contains(&format!("{}…", "x".repeat(40))),
            "{e}"
        );
        let mut bad = m.clone();
        bad.classifiers[1].categories = cats(&["can", "box", NOT_AN_OBJECT]);
        let e = from_file(&bad, &path).unwrap_err().to_string();
        assert!(e.contains("only the objects classifier"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }
}
