//! The local map of paper Section 2.5 / Algorithm 1: aligned clouds are voxelised, kept in a
//! history of the last `k`, and a voxel joins the map only when Temporal Convolution Voxel
//! Filtering finds it occupied in all of them.

use std::collections::{BTreeMap, VecDeque};

use crate::fallback::voxelize::Voxel;
use crate::{Engine, Error, Result};

/// A voxel map fed through TCVF.
#[derive(Clone, Debug)]
pub struct LocalMap {
    leaf: f64,
    history_size: usize,
    history: VecDeque<Vec<Voxel>>,
    voxels: BTreeMap<[i32; 3], [f64; 3]>,
}

impl LocalMap {
    /// An empty map with voxels of side `leaf` (map units; Appendix A: 0.005–0.03 m) and a TCVF
    /// history of `history_size` clouds (Appendix A: 2–4).
    pub fn new(leaf: f64, history_size: usize) -> Result<Self> {
        if !(leaf.is_finite() && leaf > 0.0) {
            return Err(Error::param("leaf", format!("{leaf} is not > 0")));
        }
        if !(1..=crate::fallback::tcvf::MAX_CLOUDS as usize).contains(&history_size) {
            return Err(Error::param(
                "history_size",
                format!("{history_size} is not in 1..=32"),
            ));
        }
        Ok(Self {
            leaf,
            history_size,
            history: VecDeque::new(),
            voxels: BTreeMap::new(),
        })
    }

    /// Adds one cloud, already aligned to the map frame. Until the history is full nothing joins
    /// the map; afterwards every voxel occupied in all of the last `k` clouds does, with the
    /// centroid of the newest cloud's points in it (an existing map voxel is updated). Returns the
    /// number of voxels that passed the filter.
    pub fn integrate(&mut self, engine: &mut Engine, points: &[[f32; 3]]) -> Result<usize> {
        let voxels = engine.voxelize(points, self.leaf)?;
        // The last `history_size` clouds with this one; the map changes only once both kernels
        // succeeded, so an engine error (a lost GPU) leaves it as it was.
        let drop_first = usize::from(self.history.len() == self.history_size);
        if self.history.len() - drop_first + 1 < self.history_size {
            self.history.push_back(voxels);
            return Ok(0);
        }
        let keys: Vec<Vec<[i32; 3]>> = self
            .history
            .iter()
            .skip(drop_first)
            .chain(std::iter::once(&voxels))
            .map(|c| c.iter().map(|v| v.key).collect())
            .collect();
        let refs: Vec<&[[i32; 3]]> = keys.iter().map(|k| k.as_slice()).collect();
        let passing = engine.tcvf(&refs)?;
        if drop_first == 1 {
            self.history.pop_front();
        }
        self.history.push_back(voxels);
        let newest = self.history.back().map(Vec::as_slice).unwrap_or(&[]);
        for key in &passing {
            // Voxel lists are sorted by key.
            if let Ok(i) = newest.binary_search_by(|v| v.key.cmp(key)) {
                self.voxels.insert(*key, newest[i].centroid);
            }
        }
        Ok(passing.len())
    }

    /// The map's points: one centroid per voxel, in key order.
    pub fn points(&self) -> Vec<[f32; 3]> {
        self.voxels.values().map(|c| c.map(|v| v as f32)).collect()
    }

    /// Number of voxels in the map.
    pub fn len(&self) -> usize {
        self.voxels.len()
    }

    /// True before any voxel joined the map.
    pub fn is_empty(&self) -> bool {
        self.voxels.is_empty()
    }

    /// Voxel side, map units.
    pub fn leaf(&self) -> f64 {
        self.leaf
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Backend;

    #[test]
    fn only_voxels_seen_in_every_cloud_of_the_history_join() {
        let mut engine = Engine::new(Backend::Cpu).unwrap();
        let mut map = LocalMap::new(0.01, 3).unwrap();
        let stable = [[0.005f32, 0.005, 0.005], [0.105, 0.005, 0.005]];
        let noise = |i: f32| [0.5 + i, 0.5, 0.5];
        for i in 0..2 {
            let mut pts = stable.to_vec();
            pts.push(noise(i as f32 * 0.1));
            assert_eq!(map.integrate(&mut engine, &pts).unwrap(), 0);
        }
        assert!(map.is_empty());
        let mut pts = stable.to_vec();
        pts.push(noise(0.7));
        assert_eq!(map.integrate(&mut engine, &pts).unwrap(), 2);
        assert_eq!(map.len(), 2);
        // The noise voxels never joined.
        assert!(map.points().iter().all(|p| p[0] < 0.2));
        assert!(LocalMap::new(0.0, 3).is_err() && LocalMap::new(0.01, 0).is_err());
    }
}
