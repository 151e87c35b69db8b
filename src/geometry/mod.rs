//! Geometry shared by the stages and the formats: camera models, the rectified stereo pair,
//! rectification maths, rigid transforms and point clouds.

pub mod camera;
pub mod polygon;
pub mod rectification;
pub mod rigid;
pub mod stereo;

pub use camera::PinholeCamera;
pub use rectification::{Rectification, StereoCalibration};
pub use stereo::{RectifiedStereo, RightMotion};

/// A point cloud: positions as `f32` triples, as PCL and PLY store them. Units are the data's
/// (aerograsp itself works in metres; frames are named where clouds are produced).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PointCloud {
    /// The points, in file or pipeline order.
    pub points: Vec<[f32; 3]>,
}

impl PointCloud {
    /// Drops the points with a NaN or infinite coordinate, keeping the order of the others, and
    /// returns how many were dropped (PCL's `removeNaNFromPointCloud`, infinities included).
    /// Every stage ignores such points; the CLI drops them here, once, and says how many.
    pub fn retain_finite(&mut self) -> usize {
        let before = self.points.len();
        self.points.retain(|p| p.iter().all(|v| v.is_finite()));
        before - self.points.len()
    }

    /// A cloud holding `points`.
    pub fn new(points: Vec<[f32; 3]>) -> Self {
        Self { points }
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// True when the cloud has no points.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// The points at `indices`, in that order.
    pub fn select(&self, indices: &[usize]) -> PointCloud {
        PointCloud {
            points: indices
                .iter()
                .filter_map(|&i| self.points.get(i).copied())
                .collect(),
        }
    }
}
