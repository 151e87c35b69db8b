//! epipolar_ssd (in progress)
