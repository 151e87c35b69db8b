//! A Bag of Visual Words (paper Section 2.8): a vocabulary of SIFT descriptors learned by
//! k-means with k-means++ seeding, and the normalised word histogram of a patch's
//! descriptors, which the classifier takes.
//!
//! Exactness: the generator is SplitMix64 from the given seed, every sum runs in one fixed
//! order, and every tie (nearest word, farthest descriptor) goes to the lowest index, so one
//! seed gives one vocabulary, bit for bit, on every machine.
//!
//! Histograms are L2-normalised by default ([`Norm::L2`]): the classifier's RBF kernel works
//! on Euclidean distances, and between unit vectors the Euclidean distance is a function of
//! the cosine, so a patch with many descriptors and one with few compare by their mix of words,
//! not by their count. L1 (a distribution over words) is an option for kernels made for it.

use super::sift::DESCRIPTOR_LEN;
use crate::fallback::rng::SplitMix64;
use crate::{Error, Result};

/// A descriptor, as [`super::sift::describe`] returns it.
pub type Descriptor = [f32; DESCRIPTOR_LEN];

/// Parameters of [`Vocabulary::train`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct KMeansParams {
    /// Words, at least 1.
    pub words: usize,
    /// Lloyd iterations at most (it stops earlier when no assignment changes).
    pub iterations: usize,
    /// Seed of the k-means++ seeding.
    pub seed: u64,
}

/// How a word histogram is normalised.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Norm {
    /// Euclidean norm 1 (the default; see the module docs).
    L2,
    /// Sum 1.
    L1,
}

/// A visual vocabulary: its words are cluster centres of descriptors.
#[derive(Clone, Debug, PartialEq)]
pub struct Vocabulary {
    words: Vec<Descriptor>,
    /// The words component by component in blocks of [`LANES`] (block `b`, component `k`: the
    /// `k`-th values of words `LANES·b..LANES·(b + 1)`, +∞ past the last word), so that
    /// [`Self::nearest`] sums the distances of [`LANES`] words at once, each in index order
    /// as [`dist2`] sums it.
    lanes: Vec<[f32; LANES]>,
}

/// Words whose distances [`Vocabulary::nearest`] sums side by side.
const LANES: usize = 8;

/// [`Vocabulary::lanes`] of `words`.
fn lanes_of(words: &[Descriptor]) -> Vec<[f32; LANES]> {
    let mut out = vec![[f32::INFINITY; LANES]; words.len().div_ceil(LANES) * DESCRIPTOR_LEN];
    for (i, w) in words.iter().enumerate() {
        let block = &mut out[i / LANES * DESCRIPTOR_LEN..][..DESCRIPTOR_LEN];
        for (lane, &v) in block.iter_mut().zip(w) {
            lane[i % LANES] = v;
        }
    }
    out
}

/// Squared Euclidean distance, summed in index order.
fn dist2(a: &Descriptor, b: &Descriptor) -> f32 {
    let mut s = 0.0f32;
    for k in 0..DESCRIPTOR_LEN {
        let d = a[k] - b[k];
        s += d * d;
    }
    s
}

/// Uniform in `0..n` (`n >= 1`), Lemire's multiply-shift.
fn below(rng: &mut SplitMix64, n: usize) -> usize {
    ((u128::from(rng.next()) * n as u128) >> 64) as usize
}

impl Vocabulary {
    /// A vocabulary of the given words (a model file's, say).
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] when there is no word or a word has a non-finite value.
    pub fn from_words(words: Vec<Descriptor>) -> Result<Self> {
        if words.is_empty() {
            return Err(Error::param(
                "words",
                "a vocabulary needs at least one word",
            ));
        }
        if let Some(i) = words.iter().position(|w| w.iter().any(|v| !v.is_finite())) {
            return Err(Error::param(
                "words",
                format!("word {i} has a non-finite value"),
            ));
        }
        Ok(Self {
            lanes: lanes_of(&words),
            words,
        })
    }

    /// Learns `p.words` words from `descriptors`: k-means++ seeding (each next centre drawn
    /// with probability proportional to its squared distance to the nearest chosen one), then
    /// Lloyd's iterations. A word left without descriptors moves to the descriptor farthest
    /// from its word.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] when `p.words` is 0, a descriptor has a non-finite value,
    /// or there are fewer distinct descriptors than words.
    pub fn train(descriptors: &[Descriptor], p: &KMeansParams) -> Result<Self> {
        let k = p.words;
        if k == 0 {
            return Err(Error::param("words", "must be at least 1"));
        }
        if let Some(i) = descriptors
            .iter()
            .position(|d| d.iter().any(|v| !v.is_finite()))
        {
            return Err(Error::param(
                "descriptors",
                format!("descriptor {i} has a non-finite value"),
            ));
        }
        if descriptors.len() < k {
            return Err(Error::param(
                "words",
                format!(
                    "{k} words need at least as many descriptors, got {}",
                    descriptors.len()
                ),
            ));
        }
        let n = descriptors.len();
        let mut rng = SplitMix64(p.seed);
        // k-means++ seeding.
        let mut words: Vec<Descriptor> = vec![descriptors[below(&mut rng, n)]];
        let mut nearest: Vec<f32> = descriptors.iter().map(|d| dist2(d, &words[0])).collect();
        while words.len() < k {
            let total: f64 = nearest.iter().map(|&v| f64::from(v)).sum();
            if total <= 0.0 {
                return Err(Error::param(
                    "words",
                    format!(
                        "{k} words need as many distinct descriptors; these have {}",
                        words.len()
                    ),
                ));
            }
            // The first descriptor whose cumulative weight exceeds a uniform draw.
            let target = (rng.next() >> 11) as f64 / (1u64 << 53) as f64 * total;
            let mut acc = 0.0f64;
            let mut pick = None;
            for (i, &v) in nearest.iter().enumerate() {
                acc += f64::from(v);
                if v > 0.0 && acc > target {
                    pick = Some(i);
                    break;
                }
            }
            // Rounding can leave the draw past the last sum: take the last one with weight.
            let pick = pick
                .or_else(|| nearest.iter().rposition(|&v| v > 0.0))
                .unwrap_or(0);
            let w = descriptors[pick];
            for (d, m) in descriptors.iter().zip(nearest.iter_mut()) {
                *m = m.min(dist2(d, &w));
            }
            words.push(w);
        }
        let mut voc = Self {
            lanes: lanes_of(&words),
            words,
        };
        // Lloyd's iterations.
        let mut assign: Vec<usize> = descriptors.iter().map(|d| voc.nearest(d)).collect();
        for _ in 0..p.iterations {
            let mut sums = vec![[0.0f64; DESCRIPTOR_LEN]; k];
            let mut counts = vec![0usize; k];
            for (d, &a) in descriptors.iter().zip(&assign) {
                counts[a] += 1;
                for (s, &v) in sums[a].iter_mut().zip(d) {
                    *s += f64::from(v);
                }
            }
            for w in 0..k {
                if counts[w] > 0 {
                    for (dst, &s) in voc.words[w].iter_mut().zip(&sums[w]) {
                        *dst = (s / counts[w] as f64) as f32;
                    }
                } else {
                    // The descriptor farthest from its word (lowest index on a tie).
                    let mut far = 0;
                    let mut far_d = -1.0f32;
                    for (i, (d, &a)) in descriptors.iter().zip(&assign).enumerate() {
                        let dd = dist2(d, &voc.words[a]);
                        if dd > far_d {
                            far = i;
                            far_d = dd;
                        }
                    }
                    voc.words[w] = descriptors[far];
                    assign[far] = w;
                }
            }
            voc.lanes = lanes_of(&voc.words);
            let next: Vec<usize> = descriptors.iter().map(|d| voc.nearest(d)).collect();
            if next == assign {
                break;
            }
            assign = next;
        }
        Ok(voc)
    }

    /// The words.
    pub fn words(&self) -> &[Descriptor] {
        &self.words
    }

    /// The number of words.
    pub fn len(&self) -> usize {
        self.words.len()
    }

    /// Always false: a vocabulary has at least one word.
    pub fn is_empty(&self) -> bool {
        self.words.is_empty()
    }

    /// The word nearest to `d` (the lowest index among equally near ones).
    pub fn nearest(&self, d: &Descriptor) -> usize {
        let mut best = 0;
        let mut best_d = f32::INFINITY;
        for (b, block) in self.lanes.chunks_exact(DESCRIPTOR_LEN).enumerate() {
            // Each lane is one word's `dist2`: the same differences and squares, added in
            // the same order (padding lanes reach +∞ or NaN, neither below any distance).
            let mut acc = [0.0f32; LANES];
            for (&a, w) in d.iter().zip(block) {
                for (s, &v) in acc.iter_mut().zip(w) {
                    let e = a - v;
                    *s += e * e;
                }
            }
            for (l, &dd) in acc.iter().enumerate() {
                if dd < best_d {
                    best = b * LANES + l;
                    best_d = dd;
                }
            }
        }
        best
    }

    /// The normalised histogram of the words of `descriptors`, one value per word; all zeros
    /// when there is no descriptor (a patch without corners).
    pub fn histogram(&self, descriptors: &[Descriptor], norm: Norm) -> Vec<f32> {
        let mut h = vec![0.0f32; self.words.len()];
        for d in descriptors {
            h[self.nearest(d)] += 1.0;
        }
        let s = match norm {
            Norm::L1 => h.iter().sum::<f32>(),
            Norm::L2 => h.iter().map(|v| v * v).sum::<f32>().sqrt(),
        };
        if s > 0.0 {
            for v in &mut h {
                *v /= s;
            }
        }
        h
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `n` descriptors around each of `centres` (a centre's value in its own three components),
    /// with seeded noise.
    fn blobs(centres: usize, n: usize, seed: u64) -> Vec<Descriptor> {
        let mut rng = SplitMix64(seed);
        let mut out = Vec::new();
        for c in 0..centres {
            for _ in 0..n {
                let mut d = [0.0f32; DESCRIPTOR_LEN];
                for (k, v) in d.iter_mut().enumerate() {
                    let base = if k / 3 == c { 200.0 } else { 10.0 };
                    *v = base + 8.0 * (rng.unit() - 0.5);
                }
                out.push(d);
            }
        }
        out
    }

    /// The nearest word as plainly as possible: each word's `dist2`, the first least one.
    fn nearest_reference(v: &Vocabulary, d: &Descriptor) -> usize {
        let mut best = 0;
        let mut best_d = f32::INFINITY;
        for (i, w) in v.words().iter().enumerate() {
            let dd = dist2(d, w);
            if dd < best_d {
                best = i;
                best_d = dd;
            }
        }
        best
    }

    #[test]
    fn the_lanes_find_the_nearest_word_as_the_reference() {
        let mut rng = SplitMix64(11);
        // Vocabularies of 1 to 17 words (blocks full, partial and one), coarse values so that
        // ties are common, and descriptors with NaN and infinities.
        for words in 1..=17 {
            let voc = Vocabulary::from_words(
                (0..words)
                    .map(|_| std::array::from_fn(|_| rng.below(3) as f32))
                    .collect(),
            )
            .unwrap();
            for t in 0..200 {
                let mut d: Descriptor = std::array::from_fn(|_| rng.below(3) as f32);
                match t % 50 {
                    0 => d[5] = f32::NAN,
                    1 => d[0] = f32::INFINITY,
                    2 => d[127] = f32::NEG_INFINITY,
                    3 => d = voc.words()[t % words],
                    _ => {}
                }
                assert_eq!(
                    voc.nearest(&d),
                    nearest_reference(&voc, &d),
                    "{words} words, {t}"
                );
            }
        }
    }

    #[test]
    fn separated_blobs_give_one_word_each_and_one_seed_one_vocabulary() {
        let data = blobs(6, 40, 7);
        let p = KMeansParams {
            words: 6,
            iterations: 20,
            seed: 3,
        };
        let v = Vocabulary::train(&data, &p).unwrap();
        assert_eq!(v.len(), 6);
        let mut seen = std::collections::HashSet::new();
        for c in 0..6 {
            let w = v.nearest(&data[c * 40]);
            assert!(
                data[c * 40..(c + 1) * 40].iter().all(|d| v.nearest(d) == w),
                "blob {c}"
            );
            seen.insert(w);
        }
        assert_eq!(seen.len(), 6);
        assert_eq!(Vocabulary::train(&data, &p).unwrap(), v);
        // Another seed: other words, the same partition.
        let other = Vocabulary::train(&data, &KMeansParams { seed: 99, ..p }).unwrap();
        for c in 0..6 {
            let w = other.nearest(&data[c * 40]);
            assert!(data[c * 40..(c + 1) * 40]
                .iter()
                .all(|d| other.nearest(d) == w));
        }
    }

    #[test]
    fn histograms_are_normalised_and_an_empty_patch_is_zero() {
        let data = blobs(3, 10, 1);
        let v = Vocabulary::train(
            &data,
            &KMeansParams {
                words: 3,
                iterations: 10,
                seed: 5,
            },
        )
        .unwrap();
        let patch = [&data[0..6], &data[10..12]].concat();
        let l2 = v.histogram(&patch, Norm::L2);
        let l1 = v.histogram(&patch, Norm::L1);
        assert!((l2.iter().map(|x| x * x).sum::<f32>() - 1.0).abs() < 1e-6);
        assert!((l1.iter().sum::<f32>() - 1.0).abs() < 1e-6);
        assert!((l1[v.nearest(&data[0])] - 0.75).abs() < 1e-6);
        assert!(v.histogram(&[], Norm::L2).iter().all(|&x| x == 0.0));
    }

    #[test]
    fn ties_go_to_the_lowest_index_and_bad_input_is_a_typed_error() {
        let a = [1.0f32; DESCRIPTOR_LEN];
        let b = [3.0f32; DESCRIPTOR_LEN];
        let v = Vocabulary::from_words(vec![a, b, a]).unwrap();
        assert_eq!(v.nearest(&[2.0; DESCRIPTOR_LEN]), 0);
        assert_eq!(v.nearest(&a), 0);
        let p = KMeansParams {
            words: 2,
            iterations: 5,
            seed: 0,
        };
        assert!(Vocabulary::train(&[a, b], &KMeansParams { words: 0, ..p }).is_err());
        assert!(Vocabulary::train(&[a], &p).is_err());
        // Two descriptors, one of them twice: two words need two distinct ones.
        assert!(Vocabulary::train(&[a, a, a], &p).is_err());
        assert!(Vocabulary::train(&[a, a, b], &p).is_ok());
        let mut nan = a;
        nan[5] = f32::NAN;
        assert!(Vocabulary::train(&[a, b, nan], &p).is_err());
        assert!(Vocabulary::from_words(vec![]).is_err());
        assert!(Vocabulary::from_words(vec![nan]).is_err());
    }
}
