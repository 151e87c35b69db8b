//! The recognition model file that `aerograsp train` writes and `aerograsp run --model`
//! reads: one JSON document with its format name and version, the feature settings, the
//! vocabulary and the SVMs (paper Section 2.8).
//!
//! ```json
//! {"format": "aerograsp-model", "version": 2,
//!  "features": {"patch": "hull", "grow_px": 3.0, "descriptor_size": 8.0, "max_corners": 200,
//!               "min_distance": 3.0, "quality": 0.01, "norm": "l2", "grey_bins": 16,
//!               "grey_weight": 1.0},
//!  "words": [[128 numbers], ...],
//!  "classifiers": [{"granularity": "objects", "classes": ["cola", ..., "not_an_object"],
//!                   "gamma": 1.0, "support": [[...], ...],
//!                   "machines": [{"first": 0, "second": 1, "terms": [[sv, coef], ...],
//!                                 "rho": 0.1, "a": -2.3, "b": 0.01}, ...],
//!                   "heights": [[0.122], ..., []]}],
//!  "training": {"seed": 0, "views": 24, "samples": 500}}
//! ```
//!
//! Plain data: the CLI turns it into the stages' vocabulary and SVMs, which check that the
//! parts fit together. Numbers are written so that they read back bit for bit, and the same
//! model always gives the same bytes. The reader checks the format name and the version
//! before anything else, then that every number is finite; a cut or corrupt file is an error
//! naming the file and the line.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::write_atomic;
use crate::{Error, Result};

/// The `format` field of a model file.
pub const MODEL_FORMAT: &str = "aerograsp-model";
/// The version this build writes and reads (2: each classifier's class heights).
pub const MODEL_VERSION: u32 = 2;

/// The feature settings of a model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FeatureSettings {
    /// `"hull"` or `"bounding_box"`.
    pub patch: String,
    /// Pixels the patch grows by.
    pub grow_px: f64,
    /// SIFT keypoint diameter, pixels.
    pub descriptor_size: f32,
    /// Corners per patch at most.
    pub max_corners: usize,
    /// Smallest distance between corners, pixels.
    pub min_distance: f64,
    /// Corner quality fraction.
    pub quality: f64,
    /// Histogram normalisation, `"l2"` or `"l1"`.
    pub norm: String,
    /// Bins of the grey-level histogram appended to the words (0: none; absent in files
    /// written before it, which had none).
    #[serde(default)]
    pub grey_bins: usize,
    /// Weight of the grey-level histogram.
    #[serde(default = "one")]
    pub grey_weight: f32,
}

/// The default weight of the grey-level histogram.
fn one() -> f32 {
    1.0
}

/// One machine of an SVM: a pair of classes (the fields of `stages::svm::PairMachine`, which
/// this layer does not see: formats stay apart from the computation).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MachineRecord {
    /// Class of positive decision values.
    pub first: usize,
    /// The other class.
    pub second: usize,
    /// `(support vector index, coefficient)`.
    pub terms: Vec<(usize, f64)>,
    /// Offset.
    pub rho: f64,
    /// Sigmoid slope.
    pub a: f64,
    /// Sigmoid offset.
    pub b: f64,
}

/// One SVM: its classes, kernel width, support vectors and machines.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClassifierRecord {
    /// `"objects"` or `"categories"`.
    pub granularity: String,
    /// Class names in index order.
    pub classes: Vec<String>,
    /// RBF width.
    pub gamma: f64,
    /// Support vectors.
    pub support: Vec<Vec<f32>>,
    /// Machines, one per pair of classes.
    pub machines: Vec<MachineRecord>,
    /// Per class, the heights of its objects, metres (`stages::recognition::Classifier`'s
    /// `heights`; empty: unknown).
    pub heights: Vec<Vec<f64>>,
    /// Per class, the category it belongs to (`stages::recognition::Classifier`'s
    /// `categories`; an objects classifier's, absent in a model trained before it: empty).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub categories: Vec<String>,
}

/// How the model was trained (for the record; nothing reads it back into computation).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainingRecord {
    /// The seed of the renders, the vocabulary and the folds.
    pub seed: u64,
    /// Views per object.
    pub views: usize,
    /// Training samples in all, negatives included.
    pub samples: usize,
}

/// A model file's contents.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelFile {
    /// Always [`MODEL_FORMAT`].
    pub format: String,
    /// Always [`MODEL_VERSION`] for what this build writes.
    pub version: u32,
    /// Feature settings.
    pub features: FeatureSettings,
    /// The vocabulary's words.
    pub words: Vec<Vec<f32>>,
    /// The SVMs, one per granularity.
    pub classifiers: Vec<ClassifierRecord>,
    /// How it was trained.
    pub training: TrainingRecord,
}

#[derive(Deserialize)]
struct Header {
    format: Option<String>,
    version: Option<serde_json::Value>,
}

/// Writes `model` to `path` (replacing it atomically: a failed write leaves the old file).
///
/// # Errors
/// [`Error::Parse`] when a number is not finite (JSON has no NaN), [`Error::Io`] when the
/// file cannot be written.
pub fn write_model(path: &Path, model: &ModelFile) -> Result<()> {
    check_finite(path, model)?;
    let mut text = serde_json::to_string(model)
        .map_err(|e| Error::parse(path, 0, format!("cannot encode: {e}")))?;
    text.push('\n');
    write_atomic(path, text.as_bytes())
}

/// Reads a model file.
///
/// # Errors
/// [`Error::Io`] when it cannot be read; [`Error::Parse`] naming the file (and the line where
/// JSON breaks) when it is not JSON, is cut short, is not an aerograsp model, has another
/// version than [`MODEL_VERSION`], misses or adds a field, or holds a non-finite number.
pub fn read_model(path: &Path) -> Result<ModelFile> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let text = text.strip_prefix('\u{feff}').unwrap_or(&text);
    // Where a JSON error stands, as a byte offset (line and column count from 1).
    let at_end = |e: &serde_json::Error| {
        let start: usize = text
            .split_inclusive('\n')
            .take(e.line().saturating_sub(1))
            .map(str::len)
            .sum();
        start + e.column() >= text.trim_end().len()
    };
    let json_error = |e: serde_json::Error| {
        // A missing field is reported at the end of its object: that is not a cut.
        let what = if e.is_eof() || (e.is_syntax() && at_end(&e)) {
            format!("the file ends too early (cut short?): {e}")
        } else {
            e.to_string()
        };
        Error::parse(path, e.line(), what)
    };
    let header: Header = serde_json::from_str(text).map_err(json_error)?;
    match header.format.as_deref() {
        Some(MODEL_FORMAT) => {}
        Some(other) => {
            return Err(Error::file(
                path,
                format!(
                    "not an aerograsp model (its \"format\" is {other:?}, expected \
                     {MODEL_FORMAT:?})"
                ),
            ))
        }
        None => {
            return Err(Error::file(
                path,
                format!("not an aerograsp model (no \"format\": {MODEL_FORMAT:?})"),
            ))
        }
    }
    match &header.version {
        Some(v) if v.as_u64() == Some(u64::from(MODEL_VERSION)) => {}
        other => {
            let v = other
                .as_ref()
                .map_or_else(|| "missing".to_string(), |v| v.to_string());
            return Err(Error::file(
                path,
                format!(
                    "model version {v}, this build reads version {MODEL_VERSION}: train it \
                     again with `aerograsp train`"
                ),
            ));
        }
    }
    let model: ModelFile = serde_json::from_str(text).map_err(|e| {
        // A value of the wrong type in a one-line file is "at column 1866104": name its field.
        let field = e
            .is_data()
            .then(|| serde_json::from_str::<serde_json::Value>(text).ok())
            .flatten()
            .and_then(|v| misfit_field(&v));
        match field {
            Some(f) => Error::parse(path, e.line(), format!("field {f}: {e}")),
            None => json_error(e),
        }
    })?;
    check_finite(path, &model)?;
    Ok(model)
}

/// The first field of a model file's JSON `v` whose value does not read as its type
/// (`classifiers[1].categories`, say), where the file as a whole did not.
fn misfit_field(v: &serde_json::Value) -> Option<String> {
    /// A field's name and whether a value reads as its type.
    type Check = (&'static str, fn(&serde_json::Value) -> bool);
    fn fits<T: serde::de::DeserializeOwned>(v: &serde_json::Value) -> bool {
        T::deserialize(v).is_ok()
    }
    let top = v.as_object()?;
    let checks: [Check; 3] = [
        ("features", fits::<FeatureSettings>),
        ("words", fits::<Vec<Vec<f32>>>),
        ("training", fits::<TrainingRecord>),
    ];
    for (name, ok) in checks {
        if top.get(name).is_some_and(|x| !ok(x)) {
            return Some(name.into());
        }
    }
    let classifiers = top.get("classifiers")?;
    let Some(list) = classifiers.as_array() else {
        return Some("classifiers".into());
    };
    for (i, c) in list.iter().enumerate() {
        if fits::<ClassifierRecord>(c) {
            continue;
        }
        let Some(fields) = c.as_object() else {
            return Some(format!("classifiers[{i}]"));
        };
        let checks: [Check; 7] = [
            ("granularity", fits::<String>),
            ("classes", fits::<Vec<String>>),
            ("gamma", fits::<f64>),
            ("support", fits::<Vec<Vec<f32>>>),
            ("machines", fits::<Vec<MachineRecord>>),
            ("heights", fits::<Vec<Vec<f64>>>),
            ("categories", fits::<Vec<String>>),
        ];
        for (name, ok) in checks {
            if fields.get(name).is_some_and(|x| !ok(x)) {
                return Some(format!("classifiers[{i}].{name}"));
            }
        }
        return Some(format!("classifiers[{i}]"));
    }
    None
}

fn check_finite(path: &Path, m: &ModelFile) -> Result<()> {
    let bad = |what: String| Err(Error::file(path, format!("{what} is not finite")));
    let f = &m.features;
    if ![
        f.grow_px,
        f64::from(f.descriptor_size),
        f.min_distance,
        f.quality,
    ]
    .iter()
    .all(|v| v.is_finite())
    {
        return bad("a feature setting".into());
    }
    if let Some(i) = m
        .words
        .iter()
        .position(|w| w.iter().any(|v| !v.is_finite()))
    {
        return bad(format!("word {i}"));
    }
    for c in &m.classifiers {
        if !c.gamma.is_finite() {
            return bad(format!("the {} classifier's gamma", c.granularity));
        }
        if let Some(i) = c
            .support
            .iter()
            .position(|s| s.iter().any(|v| !v.is_finite()))
        {
            return bad(format!(
                "support vector {i} of the {} classifier",
                c.granularity
            ));
        }
        for (k, mr) in c.machines.iter().enumerate() {
            let finite = [mr.rho, mr.a, mr.b]
                .iter()
                .chain(mr.terms.iter().map(|(_, v)| v))
                .all(|v| v.is_finite());
            if !finite {
                return bad(format!(
                    "a value of machine {k} of the {} classifier",
                    c.granularity
                ));
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> ModelFile {
        ModelFile {
            format: MODEL_FORMAT.into(),
            version: MODEL_VERSION,
            features: FeatureSettings {
                patch: "hull".into(),
                grow_px: 3.0,
                descriptor_size: 8.0,
                max_corners: 200,
                min_distance: 3.0,
                quality: 0.01,
                norm: "l2".into(),
                grey_bins: 16,
                grey_weight: 0.5,
            },
            words: vec![vec![0.1f32; 128], vec![1.0 / 3.0; 128]],
            classifiers: vec![ClassifierRecord {
                granularity: "objects".into(),
                classes: vec!["cola".into(), "not_an_object".into()],
                gamma: 1.0,
                support: vec![vec![0.5, std::f32::consts::PI], vec![1e-30, -7.0]],
                machines: vec![MachineRecord {
                    first: 0,
                    second: 1,
                    terms: vec![(0, 1.0 / 7.0), (1, -1.0 / 7.0)],
                    rho: 0.1,
                    a: -2.5,
                    b: 1e-300,
                }],
                heights: vec![vec![0.122], Vec::new()],
                categories: vec!["can".into(), "not_an_object".into()],
            }],
            training: TrainingRecord {
                seed: u64::MAX,
                views: 24,
                samples: 2,
            },
        }
    }

    fn dir(test: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("aerograsp-model-{}-{test}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn round_trip_is_bit_exact_and_the_bytes_are_stable() {
        let d = dir("round");
        let (a, b) = (d.join("a.json"), d.join("b.json"));
        let m = sample();
        write_model(&a, &m).unwrap();
        let back = read_model(&a).unwrap();
        assert_eq!(back, m);
        write_model(&b, &back).unwrap();
        assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
        std::fs::remove_dir_all(&d).ok();
    }

    #[test]
    fn cut_corrupt_foreign_and_other_versions_are_clear_errors() {
        let d = dir("bad");
        std::fs::create_dir_all(&d).unwrap();
        let good = d.join("good.json");
        write_model(&good, &sample()).unwrap();
        let text = std::fs::read_to_string(&good).unwrap();
        let p = d.join("m.json");
        let err = |content: &str| {
            std::fs::write(&p, content).unwrap();
            let e = read_model(&p).unwrap_err().to_string();
            assert!(e.contains("m.json"), "{e}");
            e
        };
        for cut in [1, 10, text.len() / 2, text.len() - 3] {
            let e = err(&text[..cut]);
            assert!(
                e.contains("cut short") || e.contains("format"),
                "cut at {cut}: {e}"
            );
        }
        assert!(err("").contains("cut short"));
        assert!(err("{\"format\": \"something\"}").contains("not an aerograsp model"));
        assert!(err("[1, 2]").contains("m.json"));
        let v2 = text.replace("\"version\":2", "\"version\":1");
        assert!(err(&v2).contains("model version 1, this build reads version 2"));
        let nov = text.replace("\"version\":2,", "");
        assert!(err(&nov).contains("model version missing"));
        let vs = text.replace("\"version\":2", "\"version\":\"2\"");
        assert!(err(&vs).contains("model version \"2\", this build"));
        let nof = text.replace("\"format\":\"aerograsp-model\",", "");
        assert!(err(&nof).contains("no \"format\""));
        // A file written before the grey-level histogram has none, and reads as such.
        let old = text.replace(",\"grey_bins\":16,\"grey_weight\":0.5", "");
        assert_ne!(old, text);
        std::fs::write(&p, &old).unwrap();
        let f = read_model(&p).unwrap().features;
        assert_eq!((f.grey_bins, f.grey_weight), (0, 1.0));
        let nowords = text.replace("\"words\"", "\"wordz\"");
        let e = err(&nowords);
        assert!(!e.contains("cut short"), "{e}");
        let extra = text.replace("\"words\"", "\"extra\":1,\"words\"");
        assert!(err(&extra).contains("unknown field"));
        let garbage = text.replace("\"rho\":0.1", "\"rho\":\"x\"");
        let e = err(&garbage);
        assert!(
            e.contains("invalid type") && e.contains("field classifiers[0].machines"),
            "{e}"
        );
        // A value of the wrong type names its field (the file is one line).
        for (from, to, field) in [
            (
                "\"categories\":[\"can\",\"not_an_object\"]",
                "\"categories\":5",
                "classifiers[0].categories",
            ),
            (
                "\"heights\":[[0.122],[]]",
                "\"heights\":\"tall\"",
                "classifiers[0].heights",
            ),
            ("\"seed\":", "\"seed\":-", "training"),
            ("\"grow_px\":", "\"grow_px\":\"3\",\"y\":", "features"),
        ] {
            let bad = text.replacen(from, to, 1);
            assert_ne!(bad, text, "{from}");
            let e = err(&bad);
            assert!(e.contains(&format!("field {field}:")), "{field}: {e}");
        }
        let huge = text.replace("\"rho\":0.1", "\"rho\":1e999");
        err(&huge);
        let mut m = sample();
        m.words[1][5] = f32::NAN;
        assert!(write_model(&d.join("nan.json"), &m).is_err());
        let missing = read_model(&d.join("none.json")).unwrap_err().to_string();
        assert!(missing.contains("none.json"), "{missing}");
        std::fs::remove_dir_all(&d).ok();
    }
}
