//! Middlebury 2014 stereo calibration files (`calib.txt`) for already rectified pairs.

use std::collections::HashMap;
use std::path::Path;

use crate::formats::{parse_f64, parse_u32_positive};
use crate::geometry::RectifiedStereo;
use crate::{Error, Result};

/// Reads a Middlebury 2014 `calib.txt`: `key=value` lines with `cam0=[f 0 cx0; 0 f cy; 0 0 1]`,
/// `cam1=[f 0 cx1; 0 f cy; 0 0 1]`, `doffs=` (pixels, must equal `cx1 - cx0`), `baseline=`
/// (millimetres), `width=` and `height=` (pixels). Other keys (`ndisp`, `vmin`, ...) are
/// ignored. cam0 is the left camera.
///
/// Errors name the file and the 1-based line (0 for a missing key) and say what is wrong.
pub fn read_middlebury(path: &Path) -> Result<RectifiedStereo> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    // Editors on Windows start UTF-8 files with a byte-order mark; it is not part of a key.
    parse_middlebury(path, text.strip_prefix('\u{feff}').unwrap_or(&text))
}

/// Tolerance for values that a rectified calibration requires to be equal.
fn nearly_equal(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-9 * a.abs().max(b.abs()).max(1.0)
}

/// `[a b c; d e f; g h i]` into rows.
fn parse_matrix3(path: &Path, line: usize, key: &str, text: &str) -> Result<[[f64; 3]; 3]> {
    let inner = text
        .trim()
        .strip_prefix('[')
        .and_then(|s| s.strip_suffix(']'))
        .ok_or_else(|| {
            Error::calib(
                path,
                line,
                format!("{key}: expected a matrix [a b c; d e f; g h i]"),
            )
        })?;
    let rows: Vec<&str> = inner.split(';').collect();
    if rows.len() != 3 {
        return Err(Error::calib(
            path,
            line,
            format!(
                "{key}: expected 3 rows separated by ';', got {}",
                rows.len()
            ),
        ));
    }
    let mut m = [[0.0; 3]; 3];
    for (r, row) in rows.iter().enumerate() {
        let values: Vec<&str> = row.split_whitespace().collect();
        if values.len() != 3 {
            return Err(Error::calib(
                path,
                line,
                format!(
                    "{key}: row {} has {} values, expected 3",
                    r + 1,
                    values.len()
                ),
            ));
        }
        for (c, v) in values.iter().enumerate() {
            m[r][c] = parse_f64(path, line, key, v)?;
        }
    }
    Ok(m)
}

/// A Middlebury camera matrix: `(f, cx, cy)`.
fn middlebury_camera(
    path: &Path,
    line: usize,
    key: &str,
    m: &[[f64; 3]; 3],
) -> Result<(f64, f64, f64)> {
    let structural_zeros = [m[0][1], m[1][0], m[2][0], m[2][1]];
    if structural_zeros.iter().any(|&v| v != 0.0) || m[2][2] != 1.0 {
        return Err(Error::calib(
            path,
            line,
            format!("{key} is not of the form [f 0 cx; 0 f cy; 0 0 1]"),
        ));
    }
    let (fx, fy) = (m[0][0], m[1][1]);
    if fx <= 0.0 || fy <= 0.0 {
        return Err(Error::calib(
            path,
            line,
            format!("{key}: focal length must be positive, got fx = {fx}, fy = {fy}"),
        ));
    }
    if !nearly_equal(fx, fy) {
        return Err(Error::calib(
            path,
            line,
            format!("{key}: fx = {fx} and fy = {fy} differ; a rectified pair needs fx = fy"),
        ));
    }
    Ok((fx, m[0][2], m[1][2]))
}

/// Parses the text of a Middlebury 2014 `calib.txt`, like [`read_middlebury`]; `path` names it in errors.
pub fn parse_middlebury(path: &Path, text: &str) -> Result<RectifiedStereo> {
    let mut entries: HashMap<&str, (&str, usize)> = HashMap::new();
    for (i, raw) in text.lines().enumerate() {
        let line = i + 1;
        let content = raw.trim();
        if content.is_empty() || content.starts_with('#') {
            continue;
        }
        let Some((key, value)) = content.split_once('=') else {
            return Err(Error::calib(
                path,
                line,
                format!("expected key=value, got {content:?}"),
            ));
        };
        let key = key.trim();
        if key.is_empty() {
            return Err(Error::calib(path, line, "empty key before '='"));
        }
        if let Some((_, first)) = entries.insert(key, (value.trim(), line)) {
            return Err(Error::calib(
                path,
                line,
                format!("duplicate key {key} (first on line {first})"),
            ));
        }
    }
    let get = |key: &'static str| -> Result<(&str, usize)> {
        let (value, line) = entries
            .get(key)
            .copied()
            .ok_or_else(|| Error::calib(path, 0, format!("missing key {key}")))?;
        if value.is_empty() {
            return Err(Error::calib(path, line, format!("{key}: empty value")));
        }
        Ok((value, line))
    };

    let (cam0_text, cam0_line) = get("cam0")?;
    let (f0, cx0, cy0) = middlebury_camera(
        path,
        cam0_line,
        "cam0",
        &parse_matrix3(path, cam0_line, "cam0", cam0_text)?,
    )?;
    let (cam1_text, cam1_line) = get("cam1")?;
    let (f1, cx1, cy1) = middlebury_camera(
        path,
        cam1_line,
        "cam1",
        &parse_matrix3(path, cam1_line, "cam1", cam1_text)?,
    )?;
    if !nearly_equal(f0, f1) {
        return Err(Error::calib(
            path,
            cam1_line,
            format!(
                "cam0 and cam1 have different focal lengths ({f0} and {f1}); not a rectified pair"
            ),
        ));
    }
    if !nearly_equal(cy0, cy1) {
        return Err(Error::calib(
            path,
            cam1_line,
            format!("cam0 and cam1 have different cy ({cy0} and {cy1}); not a rectified pair"),
        ));
    }

    let (doffs_text, doffs_line) = get("doffs")?;
    let doffs = parse_f64(path, doffs_line, "doffs", doffs_text)?;
    // Middlebury prints three decimals, so allow a little more than the rounding of three values.
    if (doffs - (cx1 - cx0)).abs() > 0.01 {
        return Err(Error::calib(
            path,
            doffs_line,
            format!("doffs = {doffs} disagrees with cx1 - cx0 = {}", cx1 - cx0),
        ));
    }
    let (baseline_text, baseline_line) = get("baseline")?;
    let baseline_mm = parse_f64(path, baseline_line, "baseline", baseline_text)?;
    if baseline_mm <= 0.0 {
        return Err(Error::calib(
            path,
            baseline_line,
            format!("baseline must be positive (millimetres), got {baseline_mm}"),
        ));
    }
    let (width_text, width_line) = get("width")?;
    let width = parse_u32_positive(path, width_line, "width", width_text)?;
    let (height_text, height_line) = get("height")?;
    let height = parse_u32_positive(path, height_line, "height", height_text)?;

    Ok(RectifiedStereo {
        width,
        height,
        focal: f0,
        cx_left: cx0,
        cx_right: cx1,
        cy: cy0,
        baseline: baseline_mm / 1000.0,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p() -> &'static Path {
        Path::new("test.yaml")
    }

    #[test]
    fn middlebury_parses_and_checks() {
        let good = "cam0=[100 0 50; 0 100 40; 0 0 1]\ncam1=[100 0 60; 0 100 40; 0 0 1]\n\
                    doffs=10\nbaseline=200\nwidth=120\nheight=80\nndisp=64\n";
        let r = parse_middlebury(p(), good).unwrap();
        assert_eq!(r.focal, 100.0);
        assert_eq!(r.baseline, 0.2);
        assert_eq!(r.doffs(), 10.0);
        let bad = good.replace("doffs=10", "doffs=11");
        let err = parse_middlebury(p(), &bad).unwrap_err().to_string();
        assert!(err.starts_with("test.yaml:3: doffs"), "{err}");
    }
}
