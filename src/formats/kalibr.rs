//! EuRoC / Kalibr camera `sensor.yaml` files: raw pinhole cameras and stereo pairs of them.

use std::path::Path;

use crate::formats::parse_u32_positive;
use crate::formats::yaml::Yaml;
use crate::geometry::{PinholeCamera, StereoCalibration};
use crate::{Error, Result};

/// Reads an EuRoC / Kalibr-style camera `sensor.yaml`: `T_BS` (`rows: 4`, `cols: 4`,
/// `data: [16 values, row-major]`, sensor to body, metres), `resolution: [width, height]`,
/// `camera_model: pinhole`, `intrinsics: [fu, fv, cu, cv]` (pixels),
/// `distortion_model: radial-tangential` (or `radtan`) and
/// `distortion_coefficients: [k1, k2, p1, p2]`. `sensor_type`, if present, must be `camera`;
/// other keys (`comment`, `rate_hz`, ...) are ignored.
///
/// The YAML is read by [`crate::formats::yaml`]. Errors name the file and the 1-based line (0 for
/// a missing key) and say what is wrong.
pub fn read_kalibr(path: &Path) -> Result<PinholeCamera> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    parse_kalibr(path, &text)
}

/// Parses the text of a Kalibr camera `sensor.yaml`, like [`read_kalibr`].
pub fn parse_kalibr(path: &Path, text: &str) -> Result<PinholeCamera> {
    parse_kalibr_yaml(path, &Yaml::parse(path, text)?)
}

/// The camera of a parsed camera `sensor.yaml`.
pub fn parse_kalibr_yaml(path: &Path, doc: &Yaml<'_>) -> Result<PinholeCamera> {
    doc.sensor_type("camera")?;
    let (model, line) = doc.scalar("camera_model")?;
    if model != "pinhole" {
        return Err(Error::calib(
            path,
            line,
            format!("camera_model {model:?} is not supported; only \"pinhole\" is"),
        ));
    }
    let (dist_model, line) = doc.scalar("distortion_model")?;
    if dist_model != "radial-tangential" && dist_model != "radtan" {
        return Err(Error::calib(
            path,
            line,
            format!(
                "distortion_model {dist_model:?} is not supported; only \"radial-tangential\" \
                 (\"radtan\") is"
            ),
        ));
    }

    let (res, _) = doc.list("resolution", 2)?;
    let width = parse_u32_positive(path, res[0].1, "resolution", &res[0].0)?;
    let height = parse_u32_positive(path, res[1].1, "resolution", &res[1].0)?;

    let ([fx, fy, cx, cy], line) = doc.numbers::<4>("intrinsics")?;
    if fx <= 0.0 || fy <= 0.0 {
        return Err(Error::calib(
            path,
            line,
            format!("intrinsics: focal lengths must be positive, got fu = {fx}, fv = {fy}"),
        ));
    }
    if !((0.0..=f64::from(width)).contains(&cx) && (0.0..=f64::from(height)).contains(&cy)) {
        return Err(Error::calib(
            path,
            line,
            format!(
                "intrinsics: the principal point ({cx}, {cy}) lies outside the {width}x{height} image"
            ),
        ));
    }
    let (distortion, _) = doc.numbers::<4>("distortion_coefficients")?;
    Ok(PinholeCamera {
        width,
        height,
        fx,
        fy,
        cx,
        cy,
        distortion,
        t_bs: doc.t_bs()?,
    })
}

/// Reads the left and right camera from EuRoC / Kalibr `sensor.yaml` files ([`read_kalibr`])
/// and checks that they form a horizontal stereo pair
/// ([`StereoCalibration::geometry_problem`]); a problem is reported against `right`.
pub fn read_kalibr_pair(left: &Path, right: &Path) -> Result<StereoCalibration> {
    let text = |p: &Path| std::fs::read_to_string(p).map_err(|e| Error::io(p, e));
    parse_kalibr_pair(left, &text(left)?, right, &text(right)?)
}

/// Parses the texts of a left and a right camera `sensor.yaml` into a stereo pair, like
/// [`read_kalibr_pair`]; `left` and `right` name the texts in errors.
pub fn parse_kalibr_pair(
    left: &Path,
    left_text: &str,
    right: &Path,
    right_text: &str,
) -> Result<StereoCalibration> {
    let pair = StereoCalibration {
        left: parse_kalibr(left, left_text)?,
        right: parse_kalibr(right, right_text)?,
    };
    let (l, r) = (&pair.left, &pair.right);
    if (l.width, l.height) != (r.width, r.height) {
        return Err(Error::size_mismatch(
            (l.width, l.height),
            (r.width, r.height),
        ));
    }
    if let Some(problem) = pair.geometry_problem() {
        return Err(Error::calib(right, 0, problem));
    }
    Ok(pair)
}
