//! Voxelisation: points to occupied voxels and their centroids (PCL's `VoxelGrid`), in exact
//! integer arithmetic after one correctly rounded `f32` multiply per coordinate.
//!
//! Twin of `shaders/voxelize.wgsl`; the passes below are its entry points:
//! 1. [`clear`]: empties the hash table;
//! 2. [`quantize`]: `q = floor(p · inv_quantum)` per coordinate, where the quantum is
//!    `leaf / 1024` ([`OFFSET_BITS`]); the bounds of the voxel keys `q >> 10`; a point whose
//!    `|p · inv_quantum|` is not below 2^30 (or is NaN) raises [`ERROR_RANGE`];
//! 3. [`insert`]: the key relative to the minimum, packed into 32 bits (11 + 11 + 10 bits: a cloud
//!    spans at most 2048 x 2048 x 1023 voxels, else [`ERROR_EXTENT`]; z stops one short of its
//!    10 bits because the all-ones key is [`EMPTY`]), inserted into an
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
/// Voxels per axis a cloud may span: `2^KEY_BITS`, except z, one short, so that no packed key
/// is [`EMPTY`].
pub const KEY_LIMITS: [i32; 3] = [1 << KEY_BITS[0], 1 << KEY_BITS[1], (1 << KEY_BITS[2]) - 1];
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
            if r < 0 || r >= KEY_LIMITS[c] {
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
        return Err(KernelError::InvalidValue {
            name: "leaf",
            value: format!("{leaf:?}"),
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
        Some("the cloud spans more than 2048 x 2048 x 1023 voxels")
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

    use std::collections::BTreeMap;

    use crate::rng::SplitMix64 as Rng;

    /// A voxel grid in a BTreeMap: key `floor(q / 1024)`, centroid the mean of `(q + 0.5)` times
    /// the quantum, with `q = floor(p · inv_quantum)` as the kernel rounds it.
    /// `((key, count), centroid)` per voxel, sorted by key.
    type Reference = Vec<(([i64; 3], u32), [f64; 3])>;

    fn reference(points: &[[f32; 3]], leaf: f64) -> Reference {
        let inv = (1024.0 / leaf) as f32;
        let mut grid: BTreeMap<[i64; 3], (u32, [f64; 3])> = BTreeMap::new();
        for p in points {
            let q = p.map(|v| (v * inv).floor() as i64);
            let e = grid.entry(q.map(|v| v.div_euclid(1024))).or_default();
            e.0 += 1;
            for c in 0..3 {
                e.1[c] += q[c] as f64 + 0.5;
            }
        }
        grid.into_iter()
            .map(|(k, (n, s))| ((k, n), s.map(|v| v / f64::from(n) * leaf / 1024.0)))
            .collect()
    }

    fn check_against_reference(points: &[[f32; 3]], leaf: f64) -> usize {
        let got = voxelize(points, leaf).unwrap();
        let want = reference(points, leaf);
        assert_eq!(got.len(), want.len(), "leaf {leaf}");
        for (g, ((k, n), c)) in got.iter().zip(&want) {
            assert_eq!(g.key.map(i64::from), *k);
            assert_eq!(g.count, *n);
            for a in 0..3 {
                assert!(
                    (g.centroid[a] - c[a]).abs() <= 1e-9 * leaf.max(c[a].abs()),
                    "{g:?} {c:?}"
                );
            }
        }
        got.len()
    }

    #[test]
    fn voxelize_equals_the_btreemap_reference() {
        let mut rng = Rng(5);
        for case in 0..60 {
            let n = [1, 2, 10, 200, 1500][case % 5];
            let leaf = [0.01, 0.05, 0.2, 1.0, 0.006][case % 5];
            let (scale, offset) =
                [(1.0f32, 0.0f32), (0.3, -0.15), (5.0, -10.0), (0.05, 3.0)][case % 4];
            let mut pts: Vec<[f32; 3]> = (0..n)
                .map(|_| [0; 3].map(|_| rng.unit() * scale + offset))
                .collect();
            // Points exactly on voxel boundaries, and duplicates.
            let l = leaf as f32;
            pts.push([offset, offset - l, offset + 2.0 * l]);
            pts.push(pts[0]);
            let voxels = check_against_reference(&pts, leaf);
            assert!(voxels >= 1);
        }
    }

    #[test]
    fn extent_limits_per_axis() {
        // Leaf 1: keys are floor(p). A span of 2048 (x, y) or 1023 (z) voxels fits, one more does
        // not.
        let span = |c: usize, v: f32| {
            let mut far = [0.5f32; 3];
            far[c] = v;
            voxelize(&[[0.5; 3], far], 1.0)
        };
        for (c, bits) in [(0, 2048.0f32), (1, 2048.0), (2, 1023.0)] {
            let v = span(c, bits - 0.5).unwrap();
            assert_eq!(v.len(), 2);
            let mut k = [0; 3];
            k[c] = bits as i32 - 1;
            assert_eq!(v[1].key, k);
            assert_eq!(
                span(c, bits + 0.5),
                Err(KernelError::Unrepresentable {
                    kernel: "voxelise at leaf 1".into(),
                    reason: "the cloud spans more than 2048 x 2048 x 1023 voxels"
                }),
                "axis {c}"
            );
            // Negative side too.
            assert!(span(c, -(bits - 1.5)).is_ok());
            assert!(span(c, -(bits - 0.5)).is_err());
        }
        // Large relative keys unpack on every axis (x and y span 2048 voxels).
        let v = voxelize(&[[-3.5, -2.5, -1.5], [2043.5, 2044.5, 1020.5]], 1.0).unwrap();
        assert_eq!(v[0].key, [-4, -3, -2]);
        assert_eq!(v[1].key, [2043, 2044, 1020]);
        let q = 1.0 / 2048.0;
        assert_eq!(v[1].centroid, [2043.5 + q, 2044.5 + q, 1020.5 + q]);
    }

    #[test]
    fn range_limit_is_2_to_the_30_quanta() {
        assert_eq!(quantize_coord(1073741824.0, 1.0), None);
        assert_eq!(quantize_coord(-1073741824.0, 1.0), None);
        assert_eq!(quantize_coord(1073741760.0, 1.0), Some(1073741760));
        assert_eq!(quantize_coord(-1073741760.0, 1.0), Some(-1073741760));
        assert_eq!(quantize_coord(f32::NAN, 1.0), None);
        assert_eq!(quantize_coord(f32::INFINITY, 1.0), None);
        assert_eq!(quantize_coord(-2.5, 2.0), Some(-5));
        assert_eq!(quantize_coord(-2.6, 2.0), Some(-6));
        assert_eq!(quantize_coord(2.6, 2.0), Some(5));
        // The flag is raised by any coordinate.
        for c in 0..3 {
            let mut pt = [0.0f32; 3];
            pt[c] = f32::NAN;
            assert_eq!(
                voxelize(&[pt], 0.01),
                Err(KernelError::Unrepresentable {
                    kernel: "voxelise at leaf 0.01".into(),
                    reason: "a coordinate is NaN or farther than 2^20 leaf sizes from the origin"
                })
            );
        }
        // 2^20 leaves: out; just inside: in.
        assert!(voxelize(&[[1048576.0, 0.0, 0.0]], 1.0).is_err());
        assert!(voxelize(&[[1048575.0, 0.0, 0.0]], 1.0).is_ok());
    }

    #[test]
    fn quantize_bounds_and_flags() {
        let p = params(3, 1.0).unwrap();
        let pts = [0.5f32, -1.0, 2047.0, -0.001, 3.0, 1.5, 10.0, -5.0, 0.0];
        let mut q = vec![[9; 4]; 3];
        let mut st = VoxelState::initial();
        quantize(&p, &pts, &mut q, &mut st);
        assert_eq!(
            q,
            vec![
                [512, -1024, 2047 * 1024, 0],
                [-2, 3072, 1536, 0],
                [10240, -5120, 0, 0]
            ]
        );
        assert_eq!(st.min_key, [-1, -5, 0]);
        assert_eq!(st.max_key, [10, 3, 2047]);
        assert_eq!(st.error, 0);
        let mut st = VoxelState::initial();
        quantize(
            &p,
            &[1.0, f32::NAN, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0],
            &mut q,
            &mut st,
        );
        assert_eq!(st.error, ERROR_RANGE);
        assert_eq!(q[0], [1024, 0, 2048, 0]);
        assert_eq!(
            VoxelState::initial(),
            VoxelState {
                min_key: [i32::MAX; 3],
                error: 0,
                max_key: [i32::MIN; 3],
                voxels: 0
            }
        );
    }

    #[test]
    fn probe_limit_is_exact() {
        // A table of 8192 slots whose key-0 probe sequence starts at hash(0) = 0; the first `busy`
        // slots hold other keys.
        let p = VoxelParams {
            num_points: 1,
            inv_quantum: 1.0,
            table_mask: 8191,
            _pad: 0,
        };
        assert_eq!(hash(0, p.table_mask), 0);
        let run = |busy: usize| {
            let mut table = vec![VoxelSlot::default(); 8192];
            for (i, s) in table.iter_mut().take(busy).enumerate() {
                s.key = 1 + i as u32;
            }
            let mut st = VoxelState::initial();
            st.min_key = [0; 3];
            insert(&p, &[[5, 6, 7, 0]], &mut table, &mut st);
            (st.error, table[busy])
        };
        // Found at the 4096th slot visited (4095 probes of other keys): inserted.
        assert_eq!(
            run(4095),
            (
                0,
                VoxelSlot {
                    key: 0,
                    count: 1,
                    sum: [5, 6, 7]
                }
            )
        );
        // The 4097th slot would be needed: refused.
        let (error, slot) = run(4096);
        assert_eq!(error, ERROR_PROBES);
        assert_eq!(slot, VoxelSlot::default());
        // Probing wraps around the end of the table.
        let p4 = VoxelParams { table_mask: 3, ..p };
        let mut table = vec![VoxelSlot::default(); 4];
        let mut st = VoxelState::initial();
        st.min_key = [0; 3];
        // Four distinct keys fill the table; the fifth cannot be placed.
        let q: Vec<[i32; 4]> = (0..5).map(|i| [i << 10, 0, 0, 0]).collect();
        insert(
            &VoxelParams {
                num_points: 4,
                ..p4
            },
            &q,
            &mut table,
            &mut st,
        );
        assert_eq!(st.error, 0);
        let mut keys: Vec<u32> = table.iter().map(|s| s.key).collect();
        keys.sort();
        assert_eq!(keys, vec![0, 1 << 21, 2 << 21, 3 << 21]);
        insert(
            &VoxelParams {
                num_points: 1,
                ..p4
            },
            &q[4..],
            &mut table,
            &mut st,
        );
        assert_eq!(st.error, ERROR_PROBES);
        assert_eq!(
            state_error(&st),
            Some("the voxel hash table probed 4096 slots for one voxel")
        );
    }

    #[test]
    fn insert_accumulates_offsets_and_flags_extent() {
        let p = VoxelParams {
            num_points: 4,
            inv_quantum: 1.0,
            table_mask: 63,
            _pad: 0,
        };
        let mut table = vec![VoxelSlot::default(); 64];
        let mut st = VoxelState::initial();
        st.min_key = [-1, 0, 2];
        let q = [
            [-1, 5, 2048 + 1023, 0],
            [-1024, 1023, 2048, 0],
            [0, 0, 3072, 0],
            [-1025, 0, 3072, 0],
        ];
        insert(&p, &q, &mut table, &mut st);
        // The last point is left of min_key: extent error, not inserted.
        assert_eq!(st.error, ERROR_EXTENT);
        let mut out = Vec::new();
        compact(&table, &mut out, &mut st);
        assert_eq!(st.voxels, 2);
        out.sort_by_key(|s| s.key);
        assert_eq!(
            out,
            vec![
                VoxelSlot {
                    key: 0,
                    count: 2,
                    sum: [1023, 5 + 1023, 1023]
                },
                VoxelSlot {
                    key: (1 << 21) | 1,
                    count: 1,
                    sum: [0, 0, 0]
                }
            ]
        );
        let v = finish(&mut out, &st, 1024.0);
        assert_eq!(v[0].key, [-1, 0, 2]);
        assert_eq!(v[0].count, 2);
        assert_eq!(v[0].centroid, [-1024.0 + 512.0, 514.5, 2048.0 + 512.0]);
        assert_eq!(v[1].key, [0, 0, 3]);
        assert_eq!(v[1].centroid, [0.5, 0.5, 3072.5]);
        // Relative keys at the top of each axis' bits.
        let mut table = vec![VoxelSlot::default(); 64];
        let mut st = VoxelState::initial();
        st.min_key = [0; 3];
        // (2047, 2047, 1023) would pack to EMPTY, so z stops at 1022.
        let top = [
            [2047 << 10, 2047 << 10, 1022 << 10, 0],
            [2048 << 10, 0, 0, 0],
            [0, 2048 << 10, 0, 0],
            [0, 0, 1023 << 10, 0],
        ];
        insert(
            &VoxelParams { num_points: 1, ..p },
            &top,
            &mut table,
            &mut st,
        );
        assert_eq!(st.error, 0);
        for q in &top[1..] {
            let mut st2 = st;
            insert(
                &VoxelParams { num_points: 1, ..p },
                &[*q],
                &mut table,
                &mut st2,
            );
            assert_eq!(st2.error, ERROR_EXTENT, "{q:?}");
        }
        let mut out = Vec::new();
        compact(&table, &mut out, &mut st);
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].key, u32::MAX - 1);
        let v = finish(&mut out, &st, 1024.0);
        assert_eq!(v[0].key, [2047, 2047, 1022]);
    }

    /// Found by mutation testing: the relative key (2047, 2047, 1023) packs to `0xffff_ffff` =
    /// [`EMPTY`], which `compact` would drop. The z extent stops one voxel short, so the far
    /// corner of the largest accepted cloud is kept and the next one is refused.
    #[test]
    fn corner_voxel_of_the_largest_extent_is_kept() {
        let v = voxelize(&[[0.5, 0.5, 0.5], [2047.5, 2047.5, 1022.5]], 1.0).unwrap();
        assert_eq!(v.len(), 2, "{v:?}");
        assert_eq!(v[1].key, [2047, 2047, 1022]);
        assert!(voxelize(&[[0.5, 0.5, 0.5], [2047.5, 2047.5, 1023.5]], 1.0).is_err());
    }

    #[test]
    fn errors_in_priority_order() {
        let mut st = VoxelState::initial();
        assert_eq!(state_error(&st), None);
        st.error = ERROR_PROBES;
        assert_eq!(
            state_error(&st),
            Some("the voxel hash table probed 4096 slots for one voxel")
        );
        st.error = ERROR_PROBES | ERROR_EXTENT;
        assert_eq!(
            state_error(&st),
            Some("the cloud spans more than 2048 x 2048 x 1023 voxels")
        );
        st.error = ERROR_PROBES | ERROR_EXTENT | ERROR_RANGE;
        assert_eq!(
            state_error(&st),
            Some("a coordinate is NaN or farther than 2^20 leaf sizes from the origin")
        );
        st.error = ERROR_RANGE;
        assert!(state_error(&st).unwrap().starts_with("a coordinate"));
        assert_eq!(
            refusal(0.5, "why"),
            KernelError::Unrepresentable {
                kernel: "voxelise at leaf 0.5".into(),
                reason: "why"
            }
        );
    }

    #[test]
    fn params_and_table_capacity() {
        assert_eq!(table_capacity(0), 64);
        assert_eq!(table_capacity(32), 64);
        assert_eq!(table_capacity(33), 128);
        assert_eq!(table_capacity(100), 256);
        assert_eq!(table_capacity(1 << 22), 1 << 23);
        assert_eq!(
            params(1000, 0.5).unwrap(),
            VoxelParams {
                num_points: 1000,
                inv_quantum: 2048.0,
                table_mask: 2047,
                _pad: 0
            }
        );
        assert_eq!(
            params(MAX_POINTS as usize, 1.0).unwrap().num_points,
            MAX_POINTS
        );
        assert_eq!(
            params(MAX_POINTS as usize + 1, 1.0),
            Err(KernelError::OutOfRange {
                name: "points",
                value: MAX_POINTS as i64 + 1,
                range: "0..=4194304"
            })
        );
        for leaf in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            assert_eq!(
                params(1, leaf),
                Err(KernelError::InvalidValue {
                    name: "leaf",
                    value: format!("{leaf:?}"),
                    range: "finite and > 0"
                })
            );
            assert!(voxelize(&[[0.0; 3]], leaf).is_err());
        }
        assert!(params(1, f64::MIN_POSITIVE).is_ok());
        assert_eq!(voxelize(&[], 0.1), Ok(vec![]));
    }

    #[test]
    fn hash_values_and_clear() {
        // The mix written out in 64-bit arithmetic, truncated to 32 bits after each multiply.
        let reference = |k: u32| {
            let mut x = u64::from(k);
            x ^= x >> 16;
            x = (x * 0x7feb_352d) & 0xffff_ffff;
            x ^= x >> 15;
            x = (x * 0x846c_a68b) & 0xffff_ffff;
            x ^= x >> 16;
            x as u32
        };
        for k in [
            0u32,
            1,
            2,
            1023,
            1 << 10,
            1 << 21,
            12345,
            0xdead_beef,
            u32::MAX - 1,
        ] {
            for mask in [63, 1023, u32::MAX] {
                assert_eq!(hash(k, mask), reference(k) & mask, "{k:#x}");
            }
        }
        assert_ne!(hash(1, u32::MAX), 1);
        let mut table = vec![
            VoxelSlot {
                key: 3,
                count: 4,
                sum: [1, 2, 3]
            };
            5
        ];
        clear(&mut table);
        assert_eq!(table, vec![VoxelSlot::default(); 5]);
        assert_eq!(
            VoxelSlot::default(),
            VoxelSlot {
                key: EMPTY,
                count: 0,
                sum: [0; 3]
            }
        );
        // compact keeps slot order.
        table[4].key = 1;
        table[1].key = 2;
        let mut out = vec![VoxelSlot::default(); 9];
        let mut st = VoxelState::initial();
        compact(&table, &mut out, &mut st);
        assert_eq!(out.iter().map(|s| s.key).collect::<Vec<_>>(), vec![2, 1]);
        assert_eq!(st.voxels, 2);
    }
}
