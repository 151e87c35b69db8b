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
    let bits = dims[0] * dims[1] * dims[2];
    // Per cloud, rounded up to whole words, as the bitsets are laid out.
    let all_bits = bits.div_ceil(32) * 32 * k as u64;
    if all_bits > MAX_BITS {
        return Err(KernelError::OutOfRange {
            name: "TCVF grid bits (history size x grid cells)",
            value: all_bits as i64,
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
}
