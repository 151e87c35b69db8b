//! Voxelisation: points to occupied voxels and their centroids (PCL's `VoxelGrid`), in exact
//! integer arithmetic after one correctly rounded `f32` multiply per coordinate.
//!
//! Twin of `shaders/voxelize.wgsl`; the passes below are its entry points:
//! 1. [`clear`]: empties the hash table;
//! 2. [`quantize`]: `q = floor(p · inv_quantum)` per coordinate, where the quantum is
//!    `leaf / 1024` ([`OFFSET_BITS`]); the bounds of the voxel keys `q >> 10`; a point whose
//!    `|p · inv_quantum|` is not below 2^30 (or is NaN) raises [`ERROR_RANGE`];
//! 3. [`insert`]: the key relative to the minimum, packed into 32 bits (11 + 11 + 10 bits: a cloud
//!    spans at most 2048 x 2048 x 1024 voxels, else [`ERROR_EXTENT`]), inserted into an
//!    open-addressing table (linear probing), and the point's count and in-voxel offsets
//!    `q & 1023` added to the slot;
//! 4. [`compact`]: occupied slots appended to the output.
//!
//! The host sorts the records by key ([`finish`]); the table's slot order depends on insertion
//! order on a GPU, the sorted list does not. Every sum is an exact `u32`: at most
//! [`MAX_POINTS`] = 2^22 points, each adding at most 1023.
//!
//! WGSL rounds `f32` multiplication correctly, and a lone product cannot be contracted into a
//! fused multiply-add, so `q` is the same on every GPU and on the CPU.
#![expect(
    clippy::needless_range_loop,
    reason = "keeps the code easily comparable to shaders/voxelize.wgsl"
)]

use crate::KernelError;

/// Fractional bits of the quantised coordinates: the quantum is `leaf / 2^10`.
pub const OFFSET_BITS: u32 = 10;
/// Bits of the relative voxel key per axis (x, y, z).
pub const KEY_BITS: [u32; 3] = [11, 11, 10];
/// Largest number of points per call.
pub const MAX_POINTS: u32 = 1 << 22;
/// An empty table slot.
pub const EMPTY: u32 = u32::MAX;
/// Largest accepted `|p · inv_quantum|` (exclusive).
pub const Q_LIMIT: f32 = 1_073_741_824.0;
/// Error flag: a coordinate is NaN or too far from the origin for the leaf size.
pub const ERROR_RANGE: u32 = 1;
/// Error flag: the cloud spans more voxels than the 32-bit key holds.
pub const ERROR_EXTENT: u32 = 2;
/// Error flag: a key probed [`MAX_PROBES`] occupied slots. With at most half the slots used
/// and a full-avalanche hash this does not happen in practice; it keeps the work of one GPU
/// invocation bounded (lavapipe caps an invocation's loop iterations and then exits the loop
/// silently), and turns what would be a wrong table into an error on both backends.
pub const ERROR_PROBES: u32 = 4;
/// Largest number of occupied slots probed for one key.
pub const MAX_PROBES: u32 = 4096;

/// Per-dispatch parameters. Kept in sync with `VoxelParams` in `shaders/voxelize.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct VoxelParams {
    /// Number of points.
    pub num_points: u32,
    /// `1024 / leaf`, as `f32`, in 1 / (units of the points).
    pub inv_quantum: f32,
    /// Table capacity − 1 (the capacity is a power of two).
    pub table_mask: u32,
    /// Padding.
    pub _pad: u32,
}

/// Bounds and counters, shared by the passes. Kept in sync with `VoxelState` in the shader.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct VoxelState {
    /// Smallest voxel key per axis.
    pub min_key: [i32; 3],
    /// Error flags (`ERROR_*`).
    pub error: u32,
    /// Largest voxel key per axis.
    pub max_key: [i32; 3],
    /// Number of occupied voxels written by `compact`.
    pub voxels: u32,
}

impl VoxelState {
    /// The state before `quantize`.
    pub fn initial() -> Self {
        Self {
            min_key: [i32::MAX; 3],
            error: 0,
            max_key: [i32::MIN; 3],
            voxels: 0,
        }
    }
}

/// One table slot and one output record: the packed relative key, the number of points and the
/// sums of their in-voxel offsets. Kept in sync with `VoxelSlot` in the shader.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct VoxelSlot {
    /// Packed key `rx << 21 | ry << 10 | rz`, relative to `min_key`, or [`EMPTY`].
    pub key: u32,
    /// Points in the voxel.
    pub count: u32,
    /// Sums of `q & 1023` per axis.
    pub sum: [u32; 3],
}

/// Table capacity for `n` points: the next power of two of `2n`, at least 64.
pub fn table_capacity(n: usize) -> usize {
    (2 * n).next_power_of_two().max(64)
}

/// The slot where probing for `key` starts: a full-avalanche 32-bit mix, so that
/// grid-structured keys spread like random ones.
#[inline]
pub fn hash(key: u32, mask: u32) -> u32 {
    let mut x = key;
    x ^= x >> 16;
    x = x.wrapping_mul(0x7feb_352d);
    x ^= x >> 15;
    x = x.wrapping_mul(0x846c_a68b);
    x ^= x >> 16;
    x & mask
}

/// Pass 1.
pub fn clear(table: &mut [VoxelSlot]) {
    for s in table.iter_mut() {
        *s = VoxelSlot {
            key: EMPTY,
            count: 0,
            sum: [0; 3],
        };
    }
}

/// `floor(v · inv_quantum)` as `i32`, or `None` out of range.
#[inline]
pub fn quantize_coord(v: f32, inv_quantum: f32) -> Option<i32> {
    let s = v * inv_quantum;
    if s.abs() < Q_LIMIT {
        Some(s.floor() as i32)
    } else {
        None
    }
}

/// Pass 2: quantised points (`[qx, qy, qz, 0]`) and key bounds.
pub fn quantize(p: &VoxelParams, points: &[f32], q: &mut [[i32; 4]], state: &mut VoxelState) {
    for i in 0..p.num_points as usize {
        let mut qi = [0i32; 4];
        for c in 0..3 {
            match quantize_coord(points[3 * i + c], p.inv_quantum) {
                Some(v) => qi[c] = v,
                None => state.error |= ERROR_RANGE,
            }
        }
        for c in 0..3 {
            let k = qi[c] >> OFFSET_BITS;
            state.min_key[c] = state.min_key[c].min(k);
            state.max_key[c] = state.max_key[c].max(k);
        }
        q[i] = qi;
    }
}

/// Pass 3: inserts every point into the table.
pub fn insert(p: &VoxelParams, q: &[[i32; 4]], table: &mut [VoxelSlot], state: &mut VoxelState) {
    let offset_mask = (1i32 << OFFSET_BITS) - 1;
    for i in 0..p.num_points as usize {
        let mut rel = [0u32; 3];
        let mut ok = true;
        for c in 0..3 {
            let r = (q[i][c] >> OFFSET_BITS).wrapping_sub(state.min_key[c]);
            if r < 0 || r >= (1 << KEY_BITS[c]) {
                ok = false;
            }
            rel[c] = r as u32;
        }
        if !ok {
            state.error |= ERROR_EXTENT;
            continue;
        }
        let key = (rel[0] << (KEY_BITS[1] + KEY_BITS[2])) | (rel[1] << KEY_BITS[2]) | rel[2];
        let mut slot = hash(key, p.table_mask);
        // The table holds at most n keys in 2n slots, so probing ends; past MAX_PROBES the cloud
        // is refused, as the shader does.
        let mut probes = 0;
        let found = loop {
            let s = &mut table[slot as usize];
            if s.key == EMPTY {
                s.key = key;
            }
            if s.key == key {
                break true;
            }
            probes += 1;
            if probes >= MAX_PROBES {
                break false;
            }
            slot = (slot + 1) & p.table_mask;
        };
        if !found {
            state.error |= ERROR_PROBES;
            continue;
        }
        let s = &mut table[slot as usize];
        s.count += 1;
        for c in 0..3 {
            s.sum[c] += (q[i][c] & offset_mask) as u32;
        }
    }
}

/// Pass 4: occupied slots, in slot order.
pub fn compact(table: &[VoxelSlot], out: &mut Vec<VoxelSlot>, state: &mut VoxelState) {
    out.clear();
    for s in table {
        if s.key != EMPTY {
            out.push(*s);
        }
    }
    state.voxels = out.len() as u32;
}

/// An occupied voxel.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Voxel {
    /// Integer voxel coordinates: `floor(p / leaf)` per axis (up to the quantisation).
    pub key: [i32; 3],
    /// Number of points in it.
    pub count: u32,
    /// Centroid of its points, in the points' units.
    pub centroid: [f64; 3],
}

/// Unpacks, sorts by key and converts sums to centroids. Identical for both backends.
pub fn finish(records: &mut [VoxelSlot], state: &VoxelState, leaf: f64) -> Vec<Voxel> {
    records.sort_unstable_by_key(|r| r.key);
    let quantum = leaf / f64::from(1u32 << OFFSET_BITS);
    records
        .iter()
        .map(|r| {
            let rel = [
                r.key >> (KEY_BITS[1] + KEY_BITS[2]),
                (r.key >> KEY_BITS[2]) & ((1 << KEY_BITS[1]) - 1),
                r.key & ((1 << KEY_BITS[2]) - 1),
            ];
            let mut key = [0i32; 3];
            let mut centroid = [0f64; 3];
            for c in 0..3 {
                key[c] = state.min_key[c] + rel[c] as i32;
                // floor() moved every point down by half a quantum on average: add it back.
                let q = f64::from(key[c]) * f64::from(1u32 << OFFSET_BITS)
                    + f64::from(r.sum[c]) / f64::from(r.count)
                    + 0.5;
                centroid[c] = q * quantum;
            }
            Voxel {
                key,
                count: r.count,
                centroid,
            }
        })
        .collect()
}

/// Checks the parameters and the leaf for a cloud of `num_points`.
pub fn params(num_points: usize, leaf: f64) -> Result<VoxelParams, KernelError> {
    if num_points > MAX_POINTS as usize {
        return Err(KernelError::OutOfRange {
            name: "points",
            value: num_points as i64,
            range: "0..=4194304",
        });
    }
    if !(leaf.is_finite() && leaf > 0.0) {
        return Err(KernelError::OutOfRange {
            name: "leaf",
            value: 0,
            range: "finite and > 0",
        });
    }
    Ok(VoxelParams {
        num_points: num_points as u32,
        inv_quantum: (f64::from(1u32 << OFFSET_BITS) / leaf) as f32,
        table_mask: table_capacity(num_points) as u32 - 1,
        _pad: 0,
    })
}

/// Why a cloud cannot be voxelised.
pub fn state_error(state: &VoxelState) -> Option<&'static str> {
    if state.error & ERROR_RANGE != 0 {
        Some("a coordinate is NaN or farther than 2^20 leaf sizes from the origin")
    } else if state.error & ERROR_EXTENT != 0 {
        Some("the cloud spans more than 2048 x 2048 x 1024 voxels")
    } else if state.error & ERROR_PROBES != 0 {
        Some("the voxel hash table probed 4096 slots for one voxel")
    } else {
        None
    }
}

/// The error for a refused cloud.
pub fn refusal(leaf: f64, reason: &'static str) -> KernelError {
    KernelError::Unrepresentable {
        kernel: format!("voxelise at leaf {leaf}"),
        reason,
    }
}

/// The whole kernel on the CPU: voxels sorted by key.
pub fn voxelize(points: &[[f32; 3]], leaf: f64) -> Result<Vec<Voxel>, KernelError> {
    let p = params(points.len(), leaf)?;
    let flat: &[f32] = bytemuck::cast_slice(points);
    let mut q = vec![[0i32; 4]; points.len()];
    let mut state = VoxelState::initial();
    let mut table = vec![VoxelSlot::default(); table_capacity(points.len())];
    clear(&mut table);
    quantize(&p, flat, &mut q, &mut state);
    if let Some(e) = state_error(&state) {
        return Err(refusal(leaf, e));
    }
    insert(&p, &q, &mut table, &mut state);
    if let Some(e) = state_error(&state) {
        return Err(refusal(leaf, e));
    }
    let mut out = Vec::new();
    compact(&table, &mut out, &mut state);
    Ok(finish(&mut out, &state, leaf))
}

impl Default for VoxelSlot {
    fn default() -> Self {
        Self {
            key: EMPTY,
            count: 0,
            sum: [0; 3],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_voxels_and_centroids() {
        let pts = [
            [0.001f32, 0.001, 0.001],
            [0.003, 0.003, 0.003],
            [0.012, 0.0, 0.0],
        ];
        let v = voxelize(&pts, 0.01).unwrap();
        assert_eq!(v.len(), 2);
        assert_eq!(v[0].key, [0, 0, 0]);
        assert_eq!(v[0].count, 2);
        for c in 0..3 {
            assert!((v[0].centroid[c] - 0.002).abs() < 0.01 / 1000.0);
        }
        assert_eq!(v[1].key, [1, 0, 0]);
    }

    #[test]
    fn negative_coordinates_floor() {
        let v = voxelize(&[[-0.0001f32, 0.0, 0.0]], 0.01).unwrap();
        assert_eq!(v[0].key, [-1, 0, 0]);
    }

    #[test]
    fn range_errors_are_reported() {
        assert!(voxelize(&[[f32::NAN, 0.0, 0.0]], 0.01).is_err());
        assert!(voxelize(&[[1e9, 0.0, 0.0]], 0.01).is_err());
        assert!(voxelize(&[[0.0, 0.0, 0.0], [0.0, 0.0, 10.25]], 0.01).is_err());
        assert!(voxelize(&[[0.0, 0.0, 0.0], [0.0, 0.0, 10.2]], 0.01).is_ok());
    }
}
