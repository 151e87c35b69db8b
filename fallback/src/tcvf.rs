//! Temporal Convolution Voxel Filtering (paper Section 2.5, Algorithm 1): a voxel passes only if
//! it is occupied in every one of the last `k` voxelised clouds (already aligned to the map frame).
//!
//! Twin of `shaders/tcvf.wgsl`. The clouds' voxel keys are marked in one occupancy bitset per cloud
//! over the intersection of their bounding boxes (a voxel outside it cannot be in all clouds);
//! then every voxel of the smallest cloud is tested against all `k` bitsets: an occupancy AND, cost
//! `O(n·k)` for `n` voxels of the smallest cloud (plus `O(total)` to mark). Pure integer work.
#![expect(
    clippy::needless_range_loop,
    reason = "keeps the code easily comparable to shaders/tcvf.wgsl"
)]

use crate::KernelError;

/// Largest history.
pub const MAX_CLOUDS: u32 = 32;
/// Largest bitsets, bits of all clouds together (`k` × grid cells; 128 MiB, one storage binding
/// on every GPU adapter).
pub const MAX_BITS: u64 = 1 << 30;
/// Largest number of voxels of all clouds together (16 bytes each on the GPU: 128 MiB).
pub const MAX_VOXELS: u64 = 1 << 23;

/// Per-dispatch parameters. Kept in sync with `TcvfParams` in `shaders/tcvf.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct TcvfParams {
    /// Smallest key of the grid, per axis.
    pub origin: [i32; 3],
    /// Number of clouds `k`.
    pub num_clouds: u32,
    /// Grid size per axis, voxels.
    pub dims: [u32; 3],
    /// `u32` words per bitset.
    pub words_per_cloud: u32,
    /// Voxels of all clouds, concatenated.
    pub num_voxels: u32,
    /// First voxel of the smallest cloud in the concatenation.
    pub smallest_offset: u32,
    /// Voxels of the smallest cloud.
    pub smallest_len: u32,
    /// Padding.
    pub _pad: u32,
}

/// Grid bit of `key`, or `None` outside the grid.
#[inline]
pub fn bit_of(p: &TcvfParams, key: [i32; 3]) -> Option<u32> {
    let mut r = [0u32; 3];
    for c in 0..3 {
        let d = key[c].wrapping_sub(p.origin[c]);
        if d < 0 || d as u32 >= p.dims[c] {
            return None;
        }
        r[c] = d as u32;
    }
    Some((r[0] * p.dims[1] + r[1]) * p.dims[2] + r[2])
}

/// Plans the grid for `clouds` (each a list of voxel keys). `Ok(None)` when some cloud is empty
/// or the bounding boxes do not intersect: then nothing passes.
pub fn plan(clouds: &[&[[i32; 3]]]) -> Result<Option<TcvfParams>, KernelError> {
    let k = clouds.len();
    if k == 0 || k > MAX_CLOUDS as usize {
        return Err(KernelError::OutOfRange {
            name: "history size",
            value: k as i64,
            range: "1..=32",
        });
    }
    let mut lo = [i32::MIN; 3];
    let mut hi = [i32::MAX; 3];
    for cloud in clouds {
        if cloud.is_empty() {
            return Ok(None);
        }
        for c in 0..3 {
            let (mn, mx) = cloud
                .iter()
                .fold((i32::MAX, i32::MIN), |(a, b), v| (a.min(v[c]), b.max(v[c])));
            lo[c] = lo[c].max(mn);
            hi[c] = hi[c].min(mx);
        }
    }
    if (0..3).any(|c| lo[c] > hi[c]) {
        return Ok(None);
    }
    let dims = [0, 1, 2].map(|c| (i64::from(hi[c]) - i64::from(lo[c]) + 1) as u64);
    // Saturating: boxes as wide as i32 allows overflow u64 and are refused below.
    let bits = dims[0].saturating_mul(dims[1]).saturating_mul(dims[2]);
    // Per cloud, rounded up to whole words, as the bitsets are laid out.
    let all_bits = bits
        .div_ceil(32)
        .saturating_mul(32)
        .saturating_mul(k as u64);
    if all_bits > MAX_BITS {
        return Err(KernelError::OutOfRange {
            name: "TCVF grid bits (history size x grid cells)",
            value: i64::try_from(all_bits).unwrap_or(i64::MAX),
            range: "<= 2^30",
        });
    }
    let total: usize = clouds.iter().map(|c| c.len()).sum();
    if total as u64 > MAX_VOXELS {
        return Err(KernelError::OutOfRange {
            name: "TCVF voxels (all clouds)",
            value: total as i64,
            range: "<= 2^23",
        });
    }
    let (smallest, _) = clouds
        .iter()
        .enumerate()
        .min_by_key(|(i, c)| (c.len(), *i))
        .unwrap_or((0, &clouds[0]));
    let offset: usize = clouds[..smallest].iter().map(|c| c.len()).sum();
    Ok(Some(TcvfParams {
        origin: lo,
        num_clouds: k as u32,
        dims: dims.map(|d| d as u32),
        words_per_cloud: bits.div_ceil(32) as u32,
        num_voxels: total as u32,
        smallest_offset: offset as u32,
        smallest_len: clouds[smallest].len() as u32,
        _pad: 0,
    }))
}

/// The clouds concatenated as `[kx, ky, kz, cloud index]`, the shader's input.
pub fn concat(clouds: &[&[[i32; 3]]]) -> Vec<[i32; 4]> {
    clouds
        .iter()
        .enumerate()
        .flat_map(|(j, c)| c.iter().map(move |k| [k[0], k[1], k[2], j as i32]))
        .collect()
}

/// Pass 1: sets the bit of every voxel of every cloud in its cloud's bitset.
pub fn mark(p: &TcvfParams, voxels: &[[i32; 4]], bits: &mut [u32]) {
    for i in 0..p.num_voxels as usize {
        let v = voxels[i];
        if let Some(b) = bit_of(p, [v[0], v[1], v[2]]) {
            let word = v[3] as usize * p.words_per_cloud as usize + (b >> 5) as usize;
            bits[word] |= 1 << (b & 31);
        }
    }
}

/// Pass 2: indices (into the smallest cloud) of its voxels set in every bitset, ascending.
pub fn test_all(p: &TcvfParams, voxels: &[[i32; 4]], bits: &[u32], out: &mut Vec<u32>) {
    out.clear();
    for i in 0..p.smallest_len as usize {
        let v = voxels[p.smallest_offset as usize + i];
        let Some(b) = bit_of(p, [v[0], v[1], v[2]]) else {
            continue;
        };
        let mut all = true;
        for j in 0..p.num_clouds as usize {
            let word = j * p.words_per_cloud as usize + (b >> 5) as usize;
            if bits[word] & (1 << (b & 31)) == 0 {
                all = false;
            }
        }
        if all {
            out.push(i as u32);
        }
    }
}

/// The keys occupied in every cloud, sorted (CPU backend).
pub fn tcvf(clouds: &[&[[i32; 3]]]) -> Result<Vec<[i32; 3]>, KernelError> {
    let Some(p) = plan(clouds)? else {
        return Ok(Vec::new());
    };
    let voxels = concat(clouds);
    let mut bits = vec![0u32; p.words_per_cloud as usize * p.num_clouds as usize];
    mark(&p, &voxels, &mut bits);
    let mut out = Vec::new();
    test_all(&p, &voxels, &bits, &mut out);
    Ok(keys_of(&p, &voxels, &mut out))
}

/// Sorted keys of the passing indices (shared by both backends).
pub fn keys_of(p: &TcvfParams, voxels: &[[i32; 4]], passing: &mut [u32]) -> Vec<[i32; 3]> {
    let mut keys: Vec<[i32; 3]> = passing
        .iter()
        .map(|&i| {
            let v = voxels[(p.smallest_offset + i) as usize];
            [v[0], v[1], v[2]]
        })
        .collect();
    keys.sort_unstable();
    keys.dedup();
    keys
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn passes_only_voxels_in_every_cloud() {
        let a = [[0, 0, 0], [1, 0, 0], [5, 5, 5]];
        let b = [[1, 0, 0], [0, 0, 0], [9, 9, 9], [2, 2, 2]];
        let c = [[0, 0, 0], [1, 0, 0], [2, 2, 2], [-3, 0, 0]];
        assert_eq!(tcvf(&[&a, &b, &c]).unwrap(), vec![[0, 0, 0], [1, 0, 0]]);
        assert_eq!(tcvf(&[&a]).unwrap(), vec![[0, 0, 0], [1, 0, 0], [5, 5, 5]]);
        assert!(tcvf(&[&a, &[]]).unwrap().is_empty());
        assert!(tcvf(&[&[[0, 0, 0]], &[[100, 0, 0]]]).unwrap().is_empty());
    }

    use std::collections::HashSet;

    use crate::rng::SplitMix64 as Rng;

    /// The intersection of the clouds' key sets, sorted.
    fn reference(clouds: &[&[[i32; 3]]]) -> Vec<[i32; 3]> {
        let mut common: HashSet<[i32; 3]> = clouds[0].iter().copied().collect();
        for c in &clouds[1..] {
            let s: HashSet<[i32; 3]> = c.iter().copied().collect();
            common.retain(|k| s.contains(k));
        }
        let mut v: Vec<[i32; 3]> = common.into_iter().collect();
        v.sort();
        v
    }

    #[test]
    fn tcvf_equals_the_hashset_intersection() {
        let mut rng = Rng(17);
        let mut passed = 0;
        for case in 0..400 {
            let k = 1 + rng.below(6) as usize;
            // Small boxes make intersections common; sides above 32 cells cross bitset words.
            let side = [2, 3, 5, 9, 40][case % 5] as u64;
            let clouds: Vec<Vec<[i32; 3]>> = (0..k)
                .map(|_| {
                    let n = rng.below(if case % 7 == 0 { 3 } else { 60 }) as usize;
                    let shift = rng.below(3) as i32 - 1;
                    (0..n)
                        .map(|_| {
                            [
                                rng.below(side) as i32 - 2 + shift,
                                rng.below(side.min(6)) as i32 - 3,
                                rng.below(side.min(4)) as i32 * 1000 - 1000,
                            ]
                        })
                        .collect()
                })
                .collect();
            let refs: Vec<&[[i32; 3]]> = clouds.iter().map(|c| c.as_slice()).collect();
            let got = tcvf(&refs).unwrap();
            assert_eq!(got, reference(&refs), "case {case}");
            passed += got.len();
        }
        assert!(passed > 500, "{passed}");
    }

    #[test]
    fn plan_fields() {
        let a: &[[i32; 3]] = &[[0, 0, 0], [4, 1, 7], [2, 2, 2]];
        let b: &[[i32; 3]] = &[[1, -5, 3], [3, 9, 3]];
        let c: &[[i32; 3]] = &[[-1, 0, 1], [9, 1, 2], [5, 5, 5]];
        let p = plan(&[a, b, c]).unwrap().unwrap();
        assert_eq!(
            p,
            TcvfParams {
                origin: [1, 0, 3],
                num_clouds: 3,
                dims: [3, 3, 1],
                words_per_cloud: 1,
                num_voxels: 8,
                smallest_offset: 3,
                smallest_len: 2,
                _pad: 0
            }
        );
        // Ties of size: the first smallest cloud.
        let p = plan(&[a, c, b, b]).unwrap().unwrap();
        assert_eq!((p.smallest_offset, p.smallest_len), (6, 2));
        let p = plan(&[a, c]).unwrap().unwrap();
        assert_eq!((p.smallest_offset, p.smallest_len), (0, 3));
        let p = plan(&[c, a]).unwrap().unwrap();
        assert_eq!((p.smallest_offset, p.smallest_len), (0, 3));
        // A grid of 33 cells takes two words.
        let p = plan(&[&[[0, 0, 0], [32, 0, 0]]]).unwrap().unwrap();
        assert_eq!((p.dims, p.words_per_cloud), ([33, 1, 1], 2));
        let p = plan(&[&[[0, 0, 0], [31, 0, 0]]]).unwrap().unwrap();
        assert_eq!((p.dims, p.words_per_cloud), ([32, 1, 1], 1));
        // Disjoint boxes, or an empty cloud: nothing passes.
        for clouds in [
            [a, &[[5, 0, 3]]],
            [a, &[[0, 3, 3]]],
            [a, &[[0, 0, 8]]],
            [a, &[[-1, 0, 3]]],
            [a, &[]],
        ] {
            assert_eq!(plan(&clouds), Ok(None), "{clouds:?}");
            assert_eq!(tcvf(&clouds), Ok(vec![]));
        }
        // Boxes touching in one cell per axis.
        let p = plan(&[a, &[[4, 2, 7]]]).unwrap().unwrap();
        assert_eq!((p.origin, p.dims), ([4, 2, 7], [1, 1, 1]));
        // Only the intersection of the boxes is planned.
        let far: &[[i32; 3]] = &[
            [i32::MIN, i32::MIN, i32::MIN],
            [i32::MAX, i32::MAX, i32::MAX],
        ];
        let wide: &[[i32; 3]] = &[[-(1 << 20); 3], [1 << 20; 3]];
        assert!(plan(&[wide]).is_err());
        assert_eq!(tcvf(&[far, &[[i32::MAX; 3]]]), Ok(vec![[i32::MAX; 3]]));
        assert_eq!(tcvf(&[&[[i32::MIN; 3]], far]), Ok(vec![[i32::MIN; 3]]));
    }

    #[test]
    fn plan_limits() {
        let one: &[[i32; 3]] = &[[0, 0, 0]];
        let err = |clouds: &[&[[i32; 3]]]| match plan(clouds) {
            Err(KernelError::OutOfRange { name, value, .. }) => (name, value),
            other => panic!("{other:?}"),
        };
        assert_eq!(err(&[]), ("history size", 0));
        assert!(plan(&[one; 32]).unwrap().is_some());
        assert_eq!(err(&[one; 33]), ("history size", 33));
        // 2^30 bits: 1024^3 cells for one cloud, 2^29 cells for two.
        let cube: &[[i32; 3]] = &[[0, 0, 0], [1023, 1023, 1023]];
        assert!(plan(&[cube]).unwrap().is_some());
        let name = "TCVF grid bits (history size x grid cells)";
        assert_eq!(err(&[cube, cube]), (name, 1 << 31));
        let wide: &[[i32; 3]] = &[[0, 0, 0], [1024, 1023, 1023]];
        assert_eq!(err(&[wide]), (name, 1025 << 20));
        let half: &[[i32; 3]] = &[[0, 0, 0], [511, 1023, 1023]];
        assert!(plan(&[half, half]).unwrap().is_some());
        // Rounded up to whole words per cloud: 3 clouds of 2^28 + 1 cells.
        let odd: &[[i32; 3]] = &[[0, 0, 0], [1 << 28, 0, 0]];
        assert!(plan(&[odd, odd, odd]).unwrap().is_some());
        assert_eq!(err(&[odd, odd, odd, odd]), (name, 4 * ((1 << 28) + 32)));
        // 2^23 voxels in all: accepted; one more: refused.
        let many = vec![[0, 0, 0]; (1 << 23) + 1];
        assert!(plan(&[&many[..1 << 22], &many[..1 << 22]])
            .unwrap()
            .is_some());
        assert_eq!(
            err(&[&many[..1 << 22], &many[..(1 << 22) + 1]]),
            ("TCVF voxels (all clouds)", (1 << 23) + 1)
        );
    }

    #[test]
    fn bits_and_passes() {
        let p = TcvfParams {
            origin: [-1, 2, 10],
            num_clouds: 2,
            dims: [3, 4, 5],
            words_per_cloud: 2,
            num_voxels: 0,
            smallest_offset: 0,
            smallest_len: 0,
            _pad: 0,
        };
        assert_eq!(bit_of(&p, [-1, 2, 10]), Some(0));
        assert_eq!(bit_of(&p, [-1, 2, 11]), Some(1));
        assert_eq!(bit_of(&p, [-1, 3, 10]), Some(5));
        assert_eq!(bit_of(&p, [0, 2, 10]), Some(20));
        assert_eq!(bit_of(&p, [1, 5, 14]), Some(59));
        for k in [
            [-2, 2, 10],
            [2, 2, 10],
            [-1, 1, 10],
            [-1, 6, 10],
            [-1, 2, 9],
            [-1, 2, 15],
            [i32::MAX, 2, 10],
            [i32::MIN, 2, 10],
        ] {
            assert_eq!(bit_of(&p, k), None, "{k:?}");
        }
        // mark sets one bit per voxel in its cloud's words; test_all ANDs them.
        let voxels = [
            [1, 5, 14, 0],
            [-1, 2, 10, 0],
            [0, 2, 10, 0],
            [1, 5, 14, 1],
            [-1, 2, 10, 1],
            [9, 9, 9, 1],
        ];
        let p = TcvfParams {
            num_voxels: 6,
            smallest_offset: 0,
            smallest_len: 3,
            ..p
        };
        let mut bits = vec![0u32; 4];
        mark(&p, &voxels, &mut bits);
        assert_eq!(bits, vec![1 | 1 << 20, 1 << 27, 1, 1 << 27]);
        let mut out = vec![9];
        test_all(&p, &voxels, &bits, &mut out);
        assert_eq!(out, vec![0, 1]);
        let mut passing = out.clone();
        assert_eq!(
            keys_of(&p, &voxels, &mut passing),
            vec![[-1, 2, 10], [1, 5, 14]]
        );
        let p2 = TcvfParams {
            smallest_offset: 3,
            smallest_len: 3,
            ..p
        };
        test_all(&p2, &voxels, &bits, &mut out);
        assert_eq!(out, vec![0, 1]);
        assert_eq!(
            keys_of(&p2, &voxels, &mut out),
            vec![[-1, 2, 10], [1, 5, 14]]
        );
        // Duplicates are reported once.
        assert_eq!(
            keys_of(&p, &voxels, &mut [1, 0, 1]),
            vec![[-1, 2, 10], [1, 5, 14]]
        );
        assert_eq!(
            concat(&[&[[1, 2, 3]], &[], &[[4, 5, 6], [7, 8, 9]]]),
            vec![[1, 2, 3, 0], [4, 5, 6, 2], [7, 8, 9, 2]]
        );
    }

    /// Found by mutation testing: `plan` multiplied the grid size in unchecked `u64`, so boxes
    /// of more than about 2^64 / (32 · k) cells overflowed (a panic with overflow checks, a
    /// wrapped, wrong size without). It saturates now and refuses them.
    #[test]
    fn huge_boxes_are_refused_not_overflowed() {
        let wide: &[[i32; 3]] = &[[-(1 << 20); 3], [1 << 20; 3]];
        assert!(plan(&[wide, wide]).is_err());
        let far: &[[i32; 3]] = &[[i32::MIN; 3], [i32::MAX; 3]];
        assert!(plan(&[far]).is_err());
    }
}
