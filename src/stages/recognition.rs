//! Recognition features (paper Section 2.8): the SIFT descriptors of the Shi–Tomasi corners
//! inside a candidate's patch, and the patch itself, the pixels inside the convex hull of its
//! reprojected points (a mask, not the box around it, which let the floor in and which the
//! paper's results section blames for its weak scores).
//!
//! A patch is described on a crop of the image around its mask, wide enough that every
//! descriptor sees the same pixels it would in the whole image.

use super::bow::Descriptor;
use super::corners::{self, CornerParams};
use super::sift::{self, Keypoint, SiftImage, SIZE_RANGE};
use crate::compute::Engine;
use crate::fallback::GrayImage;
use crate::geometry::polygon::{fill_convex, MAX_COORD};
use crate::{Error, Result};

/// Most bins of the grey-level histogram ([`FeatureParams::grey_bins`]): one per level.
pub const MAX_GREY_BINS: usize = 256;
/// Largest weight of the grey-level histogram ([`FeatureParams::grey_weight`]).
pub const MAX_GREY_WEIGHT: f32 = 100.0;

/// Which pixels make a candidate's patch.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PatchShape {
    /// The convex hull of the reprojected points, grown by [`FeatureParams::grow_px`].
    Hull,
    /// The bounding box of the hull, grown likewise (the paper's square patch, for comparison).
    BoundingBox,
}

/// How a patch is described.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FeatureParams {
    /// Which pixels make the patch.
    pub patch: PatchShape,
    /// Pixels the hull grows by on every side, `0..=64`.
    pub grow_px: f64,
    /// SIFT keypoint diameter, pixels (a descriptor cell is 1.5 times it), `1..=64`.
    pub descriptor_size: f32,
    /// Corners per patch at most, `1..=10000`.
    pub max_corners: usize,
    /// Smallest distance between corners, pixels.
    pub min_distance: f64,
    /// Corner quality as a fraction of the patch's best corner, `(0, 1]`.
    pub quality: f64,
    /// Bins of the patch's grey-level histogram appended to the word histogram, `0..=256`
    /// (0: none, the paper's features). The images are grey, so this is what stands for the
    /// colour the paper suggests for its look-alikes ([`grey_histogram`]). Default 16: over
    /// seeds 0–7 it raised the objects' F-score in seven of the eight scenario-and-seed-set
    /// means (the laboratory's look-alikes most: 0.469 → 0.718 and 0.537 → 0.686; README,
    /// "Recognition").
    pub grey_bins: usize,
    /// Weight of the grey-level histogram against the word histogram (both have norm 1),
    /// `0..=100`.
    pub grey_weight: f32,
}

impl Default for FeatureParams {
    fn default() -> Self {
        Self {
            patch: PatchShape::Hull,
            grow_px: 3.0,
            descriptor_size: 8.0,
            max_corners: 200,
            min_distance: 3.0,
            quality: 0.01,
            grey_bins: 16,
            grey_weight: 1.0,
        }
    }
}

impl FeatureParams {
    /// Checks the ranges above.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming the field out of range.
    pub fn validate(&self) -> Result<()> {
        if !(0.0..=64.0).contains(&self.grow_px) {
            return Err(Error::param(
                "grow_px",
                format!("must be in [0, 64], got {}", self.grow_px),
            ));
        }
        if !(1.0..=64.0).contains(&self.descriptor_size)
            || !SIZE_RANGE.contains(&self.descriptor_size)
        {
            return Err(Error::param(
                "descriptor_size",
                format!("must be in [1, 64], got {}", self.descriptor_size),
            ));
        }
        if !(1..=10_000).contains(&self.max_corners) {
            return Err(Error::param(
                "max_corners",
                format!("must be in 1..=10000, got {}", self.max_corners),
            ));
        }
        if !(self.min_distance.is_finite() && (0.0..=1000.0).contains(&self.min_distance)) {
            return Err(Error::param(
                "min_distance",
                format!("must be in [0, 1000], got {}", self.min_distance),
            ));
        }
        if !(self.quality > 0.0 && self.quality <= 1.0) {
            return Err(Error::param(
                "quality",
                format!("must be in (0, 1], got {}", self.quality),
            ));
        }
        if self.grey_bins > MAX_GREY_BINS {
            return Err(Error::param(
                "grey_bins",
                format!("must be in 0..={MAX_GREY_BINS}, got {}", self.grey_bins),
            ));
        }
        if !(0.0..=MAX_GREY_WEIGHT).contains(&self.grey_weight) {
            return Err(Error::param(
                "grey_weight",
                format!(
                    "must be in [0, {MAX_GREY_WEIGHT}], got {}",
                    self.grey_weight
                ),
            ));
        }
        Ok(())
    }

    /// Values of a patch's feature vector for a vocabulary of `words`.
    pub fn dim(&self, words: usize) -> usize {
        words + self.grey_bins
    }
}

/// The grey-level histogram of the patch `mask` (non-zero pixels) of `img`: `bins` equal bins
/// over 0..=255 (level `v` in bin `v · bins / 256`), scaled to norm 1 (all zeros for an empty
/// mask or `bins = 0`). A SIFT descriptor is normalised and blind to how bright the print is;
/// this is not.
///
/// # Errors
/// [`Error::SizeMismatch`] when the mask's size is not the image's.
pub fn grey_histogram(img: &GrayImage, mask: &GrayImage, bins: usize) -> Result<Vec<f32>> {
    if (img.width(), img.height()) != (mask.width(), mask.height()) {
        return Err(Error::size_mismatch(
            (img.width(), img.height()),
            (mask.width(), mask.height()),
        ));
    }
    let mut counts = vec![0u64; bins];
    if bins > 0 {
        for (&v, _) in img.data().iter().zip(mask.data()).filter(|(_, &m)| m != 0) {
            counts[usize::from(v) * bins / 256] += 1;
        }
    }
    let norm = counts.iter().map(|&c| (c * c) as f64).sum::<f64>().sqrt();
    Ok(counts
        .iter()
        .map(|&c| {
            if norm > 0.0 {
                (c as f64 / norm) as f32
            } else {
                0.0
            }
        })
        .collect())
}

/// The patch mask of a hull (counter-clockwise image points, as
/// [`crate::geometry::polygon::convex_hull`] gives them) in an image of `width × height`: the
/// hull grown by [`FeatureParams::grow_px`], or its bounding box grown by as much on every
/// side.
///
/// # Errors
/// [`Error::InvalidParameter`] for parameters out of range, and as
/// [`crate::geometry::polygon::fill_convex`] for the hull and the size.
pub fn patch_mask(
    width: u32,
    height: u32,
    hull: &[[f64; 2]],
    p: &FeatureParams,
) -> Result<GrayImage> {
    p.validate()?;
    let (w, h) = (width as usize, height as usize);
    let data = match p.patch {
        PatchShape::Hull => fill_convex(w, h, hull, p.grow_px)?,
        PatchShape::BoundingBox => {
            if let Some(v) = hull
                .iter()
                .find(|q| !q.iter().all(|v| v.abs() <= MAX_COORD))
            {
                return Err(Error::param(
                    "hull",
                    format!("vertex {v:?} is not finite or beyond ±{MAX_COORD} px"),
                ));
            }
            let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
            for q in hull {
                for k in 0..2 {
                    lo[k] = lo[k].min(q[k]);
                    hi[k] = hi[k].max(q[k]);
                }
            }
            let g = p.grow_px;
            let boxed = if hull.is_empty() {
                Vec::new()
            } else {
                let (x0, y0, x1, y1) = (lo[0] - g, lo[1] - g, hi[0] + g, hi[1] + g);
                vec![[x0, y0], [x1, y0], [x1, y1], [x0, y1]]
            };
            // A box grows with square corners: its grown corners are the polygon.
            fill_convex(w, h, &boxed, 0.0)?
        }
    };
    Ok(GrayImage::new(width, height, data)?)
}

/// The descriptors of the patch `mask` (non-zero pixels) of `img`: Shi–Tomasi corners inside
/// it, each described by SIFT at [`FeatureParams::descriptor_size`] and its dominant
/// orientation (corners on flat ground without one are skipped). An empty mask has none.
///
/// # Errors
/// [`Error::InvalidParameter`] for parameters out of range; [`Error::SizeMismatch`] when the
/// mask's size is not the image's.
pub fn describe_patch(
    engine: &mut Engine,
    img: &GrayImage,
    mask: &GrayImage,
    p: &FeatureParams,
) -> Result<Vec<Descriptor>> {
    p.validate()?;
    if (img.width(), img.height()) != (mask.width(), mask.height()) {
        return Err(Error::size_mismatch(
            (img.width(), img.height()),
            (mask.width(), mask.height()),
        ));
    }
    let (w, h) = (img.width() as usize, img.height() as usize);
    let (mut x0, mut y0, mut x1, mut y1) = (usize::MAX, usize::MAX, 0usize, 0usize);
    for (i, &m) in mask.data().iter().enumerate() {
        if m != 0 {
            let (x, y) = (i % w, i / w);
            x0 = x0.min(x);
            y0 = y0.min(y);
            x1 = x1.max(x);
            y1 = y1.max(y);
        }
    }
    if x0 == usize::MAX {
        return Ok(Vec::new());
    }
    // Every sample of a descriptor lies within 1.5 size · (4 + 1) / 2 · √2 of its centre.
    let margin =
        (f64::from(p.descriptor_size) * 1.5 * 2.5 * std::f64::consts::SQRT_2).ceil() as usize + 4;
    let (cx0, cy0) = (x0.saturating_sub(margin), y0.saturating_sub(margin));
    let (cx1, cy1) = ((x1 + margin).min(w - 1), (y1 + margin).min(h - 1));
    let (cw, ch) = (cx1 - cx0 + 1, cy1 - cy0 + 1);
    let crop = |src: &GrayImage| -> Result<GrayImage> {
        let mut data = Vec::with_capacity(cw * ch);
        for y in cy0..=cy1 {
            data.extend_from_slice(&src.data()[y * w + cx0..=y * w + cx1]);
        }
        Ok(GrayImage::new(cw as u32, ch as u32, data)?)
    };
    let (ci, cm) = (crop(img)?, crop(mask)?);
    let params = CornerParams {
        max_corners: p.max_corners,
        quality: p.quality,
        min_distance: p.min_distance,
        ..CornerParams::default()
    };
    let found = corners::detect(engine, &ci, Some(&cm), &params)?;
    let s = SiftImage::new(&ci);
    let size = p.descriptor_size;
    let window = sift::OrientationWindow::new(&s, size)?;
    let mut out = Vec::with_capacity(found.len());
    for c in &found {
        let (x, y) = (c.x as f32, c.y as f32);
        if let Some(angle) = sift::orientation_in(&s, &window, x, y)? {
            out.push(sift::describe(&s, &Keypoint { x, y, size, angle })?);
        }
    }
    Ok(out)
}

/// What a classifier tells apart.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Granularity {
    /// The objects, one class each.
    Objects,
    /// The objects' categories.
    Categories,
}

impl Granularity {
    /// `"objects"` or `"categories"`.
    pub fn name(self) -> &'static str {
        match self {
            Granularity::Objects => "objects",
            Granularity::Categories => "categories",
        }
    }
}

/// The name of the negative class, the last class of every classifier.
pub const NOT_AN_OBJECT: &str = "not_an_object";

/// One SVM with its class names.
#[derive(Clone, Debug, PartialEq)]
pub struct Classifier {
    /// What it tells apart.
    pub granularity: Granularity,
    /// Class names in the SVM's index order, [`NOT_AN_OBJECT`] last.
    pub classes: Vec<String>,
    /// The machine.
    pub svm: super::svm::Svm,
    /// Per class, in the same order, the heights (metres, standing on the floor) of the
    /// objects it stands for: one for an object, those of its objects for a category, none
    /// for [`NOT_AN_OBJECT`]. Empty when unknown (no height cue).
    pub heights: Vec<Vec<f64>>,
    /// An objects classifier's: per class, in the same order, the category of the object
    /// (a class of the categories classifier, when the recogniser has one), and
    /// [`NOT_AN_OBJECT`] for [`NOT_AN_OBJECT`]. A kept candidate's label is then the most
    /// probable object of its category (see `recognition.label_within_category`). Empty for a
    /// categories classifier and in a model trained before it (labels as before).
    pub categories: Vec<String>,
}

/// Largest object height a model may hold, metres.
pub const MAX_OBJECT_HEIGHT: f64 = 100.0;

/// How well a measured height `h` (metres: a candidate's top above its support plane) fits a
/// class whose objects have the heights `of`, as a log-likelihood: `-ln²(h / ĥ) / (2 spread²)`
/// for the best of them, where `ĥ = √(height² + noise²)` is the height the map measures of an
/// object of that height (its points' depth noise stretches a flat object most). 0 (no
/// evidence) when `of` is empty, `spread` is 0 or `h` is not a positive number. In the log, so
/// that a narrow spread ranks the classes by their fit instead of underflowing them all to 0.
pub fn height_log_likelihood(h: f64, of: &[f64], noise: f64, spread: f64) -> f64 {
    if of.is_empty() || spread <= 0.0 || !(h.is_finite() && h > 0.0) {
        return 0.0;
    }
    of.iter()
        .map(|&t| {
            let expected = (t * t + noise * noise).sqrt();
            let z = (h / expected).ln() / spread;
            -0.5 * z * z
        })
        .fold(f64::NEG_INFINITY, f64::max)
}

/// A classifier's heights, when it has any: one list per class, at least one height in
/// (0, [`MAX_OBJECT_HEIGHT`]] m for every object class, none for [`NOT_AN_OBJECT`].
fn check_heights(c: &Classifier) -> Result<()> {
    let g = c.granularity.name();
    let bad = |what: String| {
        Err(Error::param(
            "heights",
            format!("the {g} classifier: {what}"),
        ))
    };
    if c.heights.len() != c.classes.len() {
        return bad(format!(
            "{} lists of heights for {} classes (one per class, or none at all)",
            c.heights.len(),
            c.classes.len()
        ));
    }
    for (name, of) in c.classes.iter().zip(&c.heights) {
        if name == NOT_AN_OBJECT {
            if !of.is_empty() {
                return bad(format!(
                    "{NOT_AN_OBJECT:?} has heights {of:?}, it takes none"
                ));
            }
        } else if of.is_empty() {
            return bad(format!("class {name:?} has no height"));
        } else if let Some(h) = of
            .iter()
            .find(|h| !(h.is_finite() && **h > 0.0 && **h <= MAX_OBJECT_HEIGHT))
        {
            return bad(format!(
                "class {name:?} has the height {h:?} m, not in (0, {MAX_OBJECT_HEIGHT}]"
            ));
        }
    }
    Ok(())
}

/// A classifier's categories (see [`Classifier::categories`]): one per class, the negative's
/// [`NOT_AN_OBJECT`] and no other, none empty; only an objects classifier has them. With a
/// categories classifier, each is one of its classes and each of its classes (the negative
/// aside) is the category of some object, so that a label chosen within its category exists.
fn check_categories(c: &Classifier, known: Option<&[String]>) -> Result<()> {
    let bad = |what: String| Err(Error::param("categories", what));
    if c.granularity != Granularity::Objects {
        return bad(format!(
            "the {} classifier lists categories; only the objects classifier does",
            c.granularity.name()
        ));
    }
    if c.categories.len() != c.classes.len() {
        return bad(format!(
            "{} categories for the objects classifier's {} classes (one per class, or none at all)",
            c.categories.len(),
            c.classes.len()
        ));
    }
    for (name, cat) in c.classes.iter().zip(&c.categories) {
        // As the messages show them.
        let (class, category) = (brief(name), brief(cat));
        if (name == NOT_AN_OBJECT) != (cat == NOT_AN_OBJECT) {
            return bad(format!(
                "class {class:?} has the category {category:?} ({NOT_AN_OBJECT:?} is the category of {NOT_AN_OBJECT:?} alone)"
            ));
        }
        if cat.is_empty() {
            return bad(format!("class {class:?} has an empty category"));
        }
        if let Some(k) = known.filter(|k| !k.contains(cat)) {
            return bad(format!(
                "class {class:?} has the category {category:?}, which the categories classifier does not tell ({})",
                k.iter().map(|c| brief(c)).collect::<Vec<_>>().join(", ")
            ));
        }
    }
    if let Some(k) = known {
        if let Some(lonely) = k
            .iter()
            .find(|k| *k != NOT_AN_OBJECT && !c.categories.contains(k))
        {
            return bad(format!(
                "the category {:?} is the category of no object of the objects classifier",
                brief(lonely)
            ));
        }
    }
    Ok(())
}

/// `name` for a message: itself, or its first 40 characters and "…" when longer.
fn brief(name: &str) -> std::borrow::Cow<'_, str> {
    match name.char_indices().nth(40) {
        None => name.into(),
        Some((i, _)) => format!("{}…", &name[..i]).into(),
    }
}

/// A trained recogniser: how patches are described, the vocabulary and the classifiers.
#[derive(Clone, Debug, PartialEq)]
pub struct Recogniser {
    /// Patch and descriptor settings.
    pub features: FeatureParams,
    /// Histogram normalisation.
    pub norm: super::bow::Norm,
    /// The visual words.
    pub vocabulary: super::bow::Vocabulary,
    /// One classifier per granularity trained.
    pub classifiers: Vec<Classifier>,
}

impl Recogniser {
    /// Checks that the parts fit: valid features, at least one classifier, every classifier's
    /// samples as long as the vocabulary, one distinct class name per SVM class, the last one
    /// [`NOT_AN_OBJECT`], at most one classifier per granularity, heights and categories
    /// that fit their classes.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming what does not fit.
    pub fn validate(&self) -> Result<()> {
        self.features.validate()?;
        if self.classifiers.is_empty() {
            return Err(Error::param(
                "classifiers",
                "a recogniser needs at least one classifier",
            ));
        }
        // The categories an objects classifier's categories must be among, if told.
        let known_categories = self
            .classifiers
            .iter()
            .find(|o| o.granularity == Granularity::Categories)
            .map(|o| o.classes.as_slice());
        for (i, c) in self.classifiers.iter().enumerate() {
            let dim = self.features.dim(self.vocabulary.len());
            if c.svm.dim() != dim {
                return Err(Error::param(
                    "classifiers",
                    format!(
                        "the {} classifier takes {} values, the vocabulary has {} words and the grey histogram {} bins",
                        c.granularity.name(),
                        c.svm.dim(),
                        self.vocabulary.len(),
                        self.features.grey_bins
                    ),
                ));
            }
            if c.classes.len() != c.svm.classes() {
                return Err(Error::param(
                    "classes",
                    format!(
                        "{} names for the {} classifier's {} classes",
                        c.classes.len(),
                        c.granularity.name(),
                        c.svm.classes()
                    ),
                ));
            }
            if !c.heights.is_empty() {
                check_heights(c)?;
            }
            if !c.categories.is_empty() {
                check_categories(c, known_categories)?;
            }
            if c.classes.last().map(String::as_str) != Some(NOT_AN_OBJECT) {
                return Err(Error::param(
                    "classes",
                    format!(
                        "the {} classifier's last class must be {NOT_AN_OBJECT:?}",
                        c.granularity.name()
                    ),
                ));
            }
            if let Some(k) = (1..c.classes.len()).find(|&k| c.classes[..k].contains(&c.classes[k]))
            {
                return Err(Error::param(
                    "classes",
                    format!(
                        "the {} classifier names class {:?} twice",
                        c.granularity.name(),
                        c.classes[k]
                    ),
                ));
            }
            if self.classifiers[..i]
                .iter()
                .any(|o| o.granularity == c.granularity)
            {
                return Err(Error::param(
                    "classifiers",
                    format!("two {} classifiers", c.granularity.name()),
                ));
            }
        }
        Ok(())
    }

    /// The word histogram of a patch's descriptors.
    pub fn histogram(&self, descriptors: &[Descriptor]) -> Vec<f32> {
        self.vocabulary.histogram(descriptors, self.norm)
    }

    /// A patch's feature vector: its word histogram, then, with
    /// [`FeatureParams::grey_bins`], its grey-level histogram times the weight.
    pub fn features_of(&self, descriptors: &[Descriptor], grey: &[f32]) -> Vec<f32> {
        feature_vector(
            self.vocabulary.histogram(descriptors, self.norm),
            grey,
            &self.features,
        )
    }
}

/// The word histogram `words` followed by the grey-level histogram `grey` times
/// [`FeatureParams::grey_weight`] (nothing when [`FeatureParams::grey_bins`] is 0), as training
/// and recognition both build it.
pub fn feature_vector(mut words: Vec<f32>, grey: &[f32], p: &FeatureParams) -> Vec<f32> {
    if p.grey_bins > 0 {
        words.extend(grey.iter().map(|g| g * p.grey_weight));
    }
    words
}

#[cfg(test)]
mod tests {
    use super::*;

    fn count(m: &GrayImage) -> usize {
        m.data().iter().filter(|&&v| v != 0).count()
    }

    #[test]
    fn boxes_grow_square_and_hulls_round_even_when_degenerate() {
        let boxed = FeatureParams {
            patch: PatchShape::BoundingBox,
            ..FeatureParams::default()
        };
        let hull = FeatureParams::default();
        assert_eq!(boxed.grow_px, 3.0);
        // A point grows into a 7 x 7 box, or a disc of radius 3 (29 pixel centres).
        assert_eq!(
            count(&patch_mask(20, 20, &[[10.0, 10.0]], &boxed).unwrap()),
            49
        );
        assert_eq!(
            count(&patch_mask(20, 20, &[[10.0, 10.0]], &hull).unwrap()),
            29
        );
        // A horizontal segment of 5 pixels: an 11 x 7 box.
        let seg = [[5.0, 10.0], [9.0, 10.0]];
        assert_eq!(count(&patch_mask(20, 20, &seg, &boxed).unwrap()), 77);
        // A triangle's box holds more than the triangle.
        let tri = [[4.0, 4.0], [14.0, 4.0], [4.0, 14.0]];
        let (b, h) = (
            count(&patch_mask(20, 20, &tri, &boxed).unwrap()),
            count(&patch_mask(20, 20, &tri, &hull).unwrap()),
        );
        assert_eq!(b, 17 * 17);
        assert!(h < b, "{h} {b}");
        assert_eq!(count(&patch_mask(20, 20, &[], &boxed).unwrap()), 0);
    }

    #[test]
    fn bad_settings_and_hulls_are_errors() {
        let nan = [[f64::NAN, 0.0], [1.0, 1.0], [0.0, 1.0]];
        for patch in [PatchShape::Hull, PatchShape::BoundingBox] {
            let p = FeatureParams {
                patch,
                ..FeatureParams::default()
            };
            assert!(patch_mask(5, 5, &nan, &p).is_err(), "{patch:?}");
            for grow_px in [-2.0, f64::NAN, 1e300] {
                let q = FeatureParams { grow_px, ..p };
                assert!(patch_mask(5, 5, &[[1.0, 1.0]], &q).is_err(), "{q:?}");
            }
            assert!(patch_mask(u32::MAX, u32::MAX, &[[1.0, 1.0]], &p).is_err());
        }
        for (bins, weight) in [(257, 1.0), (16, f32::NAN), (16, -1.0), (16, 101.0)] {
            let p = FeatureParams {
                grey_bins: bins,
                grey_weight: weight,
                ..FeatureParams::default()
            };
            let e = p.validate().unwrap_err().to_string();
            assert!(e.contains("grey_"), "{e}");
        }
    }

    /// Only the masked pixels count, level `v` lands in bin `v · bins / 256` (0 and 255 in the
    /// first and last), the histogram has norm 1, and an empty mask, no bins or a mask of
    /// another size give zeros, nothing and an error; the feature vector appends it weighted.
    #[test]
    fn the_grey_histogram_counts_the_patch_levels() {
        let img = GrayImage::new(4, 2, vec![0, 63, 64, 255, 128, 128, 127, 9]).unwrap();
        let mut mask = vec![1u8; 8];
        mask[7] = 0;
        let mask = GrayImage::new(4, 2, mask).unwrap();
        let h = grey_histogram(&img, &mask, 4).unwrap();
        // Bins of 64 levels: {0, 63, 9 masked out} -> 2, {64, 127} -> 2, {128, 128} -> 2, {255} -> 1.
        let n = (4.0f32 + 4.0 + 4.0 + 1.0).sqrt();
        let want = [2.0 / n, 2.0 / n, 2.0 / n, 1.0 / n];
        for (a, b) in h.iter().zip(want) {
            assert!((a - b).abs() < 1e-6, "{h:?}");
        }
        assert_eq!(grey_histogram(&img, &mask, 256).unwrap().len(), 256);
        // One level a bin: counts 1, 1, 1, 1, 1 and 2 (128), norm 3.
        let fine = grey_histogram(&img, &mask, 256).unwrap();
        assert_eq!((fine[255], fine[128], fine[9]), (1.0 / 3.0, 2.0 / 3.0, 0.0));
        let none = GrayImage::new(4, 2, vec![0; 8]).unwrap();
        assert_eq!(grey_histogram(&img, &none, 3).unwrap(), vec![0.0; 3]);
        assert!(grey_histogram(&img, &mask, 0).unwrap().is_empty());
        let other = GrayImage::new(2, 4, vec![1; 8]).unwrap();
        assert!(grey_histogram(&img, &other, 4).is_err());
        let words = vec![0.6, 0.8];
        let off = FeatureParams {
            grey_bins: 0,
            ..FeatureParams::default()
        };
        assert_eq!(feature_vector(words.clone(), &h, &off), words);
        let on = FeatureParams {
            grey_bins: 4,
            grey_weight: 2.0,
            ..off
        };
        let v = feature_vector(words.clone(), &h, &on);
        assert_eq!(v.len(), 6);
        assert_eq!(v[2..], h.iter().map(|x| 2.0 * x).collect::<Vec<_>>()[..]);
        assert_eq!(on.dim(2), 6);
    }
}
