//! Rectification of raw stereo pairs: the two remap tables of a [`Rectification`] held by the
//! [`Engine`]'s backend and applied to every frame with the `rectify` kernel.

use crate::compute::{Engine, Remap};
use crate::fallback::GrayImage;
use crate::geometry::Rectification;
use crate::{Error, Result};

/// Remaps raw stereo pairs into rectified ones.
#[derive(Debug)]
pub struct Rectifier {
    left: Remap,
    right: Remap,
}

impl Rectifier {
    /// Uploads both tables of `rect` to `engine`'s backend.
    pub fn new(engine: &Engine, rect: &Rectification) -> Result<Self> {
        let params = rect.remap_params();
        Ok(Self {
            left: engine.remap(&params, &rect.left_map)?,
            right: engine.remap(&params, &rect.right_map)?,
        })
    }

    /// The rectified left and right images.
    pub fn rectify_pair(
        &self,
        left: &GrayImage,
        right: &GrayImage,
    ) -> Result<(GrayImage, GrayImage)> {
        if (left.width(), left.height()) != (right.width(), right.height()) {
            return Err(Error::size_mismatch(
                (left.width(), left.height()),
                (right.width(), right.height()),
            ));
        }
        self.left.apply_pair(left, &self.right, right)
    }
}
