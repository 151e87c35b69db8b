//! Calibration readers and stereo rectification.
//!
//! Two kinds of calibration reach the pipeline:
//!
//! * an already rectified pair, as the Middlebury 2014 stereo data sets describe it in
//!   `calib.txt` ([`read_middlebury`] gives a [`RectifiedStereo`]);
//! * two raw pinhole cameras with radial-tangential distortion and their poses in a common body
//!   frame, as EuRoC / Kalibr `sensor.yaml` files describe them ([`read_kalibr`] gives a
//!   [`PinholeCamera`], [`StereoCalibration::from_kalibr_pair`] a pair of them), which
//!   [`StereoCalibration::rectify`] turns into a [`RectifiedStereo`] and two remap tables for
//!   [`aerograsp_fallback::rectify::rectify`].
//!
//! Conventions: pixel coordinates have their origin at the centre of the top-left pixel, x to the
//! right, y down; camera frames have x right, y down, z forward (optical axis); lengths are in
//! metres unless a field says otherwise.

use std::collections::HashMap;
use std::path::Path;

use aerograsp_fallback::rectify::{RemapParams, REMAP_FRAC_BITS, REMAP_OUTSIDE};
use nalgebra::{Matrix3, Matrix4, Rotation3, Vector3};

use crate::{Error, Result};

// ---------------------------------------------------------------------------------------------
// Rectified pairs
// ---------------------------------------------------------------------------------------------

/// What triangulation of a rectified stereo pair needs.
///
/// Both images are `width` x `height` pixels, rows are epipolar lines (a point on row `y` of the
/// left image is on row `y` of the right one), both cameras have the same focal length `focal`
/// (pixels, fx = fy) and principal row `cy`; their principal columns may differ (Middlebury's
/// `doffs`). The disparity of a point is `d = x_left - x_right` in pixels, and its depth is
/// `Z = baseline * focal / (d + doffs)` with `doffs = cx_right - cx_left`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RectifiedStereo {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Focal length of both rectified cameras, pixels (fx = fy).
    pub focal: f64,
    /// Principal point column of the left image, pixels.
    pub cx_left: f64,
    /// Principal point column of the right image, pixels.
    pub cx_right: f64,
    /// Principal point row of both images, pixels.
    pub cy: f64,
    /// Distance between the two optical centres, metres; the right camera sits at
    /// `(baseline, 0, 0)` in the left rectified camera frame.
    pub baseline: f64,
}

impl RectifiedStereo {
    /// Difference of the principal columns, `cx_right - cx_left`, pixels (Middlebury's `doffs`).
    pub fn doffs(&self) -> f64 {
        self.cx_right - self.cx_left
    }

    /// The camera matrix of the left rectified image (pixels).
    pub fn left_camera_matrix(&self) -> Matrix3<f64> {
        Matrix3::new(
            self.focal,
            0.0,
            self.cx_left,
            0.0,
            self.focal,
            self.cy,
            0.0,
            0.0,
            1.0,
        )
    }

    /// The camera matrix of the right rectified image (pixels).
    pub fn right_camera_matrix(&self) -> Matrix3<f64> {
        Matrix3::new(
            self.focal,
            0.0,
            self.cx_right,
            0.0,
            self.focal,
            self.cy,
            0.0,
            0.0,
            1.0,
        )
    }

    /// The 3D point seen at left pixel `(x, y)` with disparity `disparity` (`x_left - x_right`,
    /// pixels), as `[X, Y, Z]` in metres in the left rectified camera frame (x right, y down,
    /// z forward): `Z = baseline * focal / (d + doffs)`, `X = (x - cx_left) Z / focal`,
    /// `Y = (y - cy) Z / focal`.
    ///
    /// `None` when `d + doffs <= 0` (the point would be at or behind infinity) or is NaN.
    pub fn triangulate(&self, x: f64, y: f64, disparity: f64) -> Option<[f64; 3]> {
        let denom = disparity + self.doffs();
        if denom.is_nan() || denom <= 0.0 {
            return None;
        }
        let z = self.baseline * self.focal / denom;
        Some([
            (x - self.cx_left) * z / self.focal,
            (y - self.cy) * z / self.focal,
            z,
        ])
    }
}

/// Reads a Middlebury 2014 `calib.txt`: `key=value` lines with `cam0=[f 0 cx0; 0 f cy; 0 0 1]`,
/// `cam1=[f 0 cx1; 0 f cy; 0 0 1]`, `doffs=` (pixels, must equal `cx1 - cx0`), `baseline=`
/// (millimetres), `width=` and `height=` (pixels). Other keys (`ndisp`, `vmin`, ...) are
/// ignored. cam0 is the left camera.
///
/// Errors name the file and the 1-based line (0 for a missing key) and say what is wrong.
pub fn read_middlebury(path: &Path) -> Result<RectifiedStereo> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    parse_middlebury(path, &text)
}

/// Tolerance for values that a rectified calibration requires to be equal.
fn nearly_equal(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-9 * a.abs().max(b.abs()).max(1.0)
}

fn parse_f64(path: &Path, line: usize, what: &str, text: &str) -> Result<f64> {
    match text.trim().parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        Ok(_) => Err(Error::calib(
            path,
            line,
            format!("{what}: {text:?} is not a finite number"),
        )),
        Err(_) => Err(Error::calib(
            path,
            line,
            format!("{what}: {text:?} is not a number"),
        )),
    }
}

fn parse_u32_positive(path: &Path, line: usize, what: &str, text: &str) -> Result<u32> {
    match text.trim().parse::<u32>() {
        Ok(v) if v > 0 => Ok(v),
        _ => Err(Error::calib(
            path,
            line,
            format!("{what}: {text:?} is not a positive integer"),
        )),
    }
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

// ---------------------------------------------------------------------------------------------
// A small YAML subset for EuRoC / Kalibr sensor.yaml files
// ---------------------------------------------------------------------------------------------

#[derive(Debug, Clone, PartialEq)]
enum YamlValue {
    /// A plain or quoted scalar; empty for a key that opens a nested mapping.
    Scalar(String),
    /// A flow list `[a, b, ...]`, each element with its 1-based line.
    List(Vec<(String, usize)>),
}

#[derive(Debug, Clone, PartialEq)]
struct YamlEntry {
    value: YamlValue,
    line: usize,
}

/// Cuts a `#` comment: a `#` at the start of the line or after whitespace. (Quoted strings that
/// contain ` #` are not supported; the files this reads have none.)
fn strip_comment(line: &str) -> &str {
    let mut prev_ws = true;
    for (i, c) in line.char_indices() {
        if c == '#' && prev_ws {
            return &line[..i];
        }
        prev_ws = c.is_whitespace();
    }
    line
}

fn unquote(s: &str) -> &str {
    let s = s.trim();
    for q in ['"', '\''] {
        if s.len() >= 2 && s.starts_with(q) && s.ends_with(q) {
            return &s[1..s.len() - 1];
        }
    }
    s
}

/// Parses the subset of YAML that EuRoC / Kalibr `sensor.yaml` files use: `key: value` lines,
/// nested mappings by indentation (a key with no value opens one), flow lists `[a, b, ...]`
/// possibly spanning lines, `#` comments, `%` directives and `---`. Keys of nested mappings are
/// joined with `.` (`T_BS.data`).
fn parse_yaml(path: &Path, text: &str) -> Result<HashMap<String, YamlEntry>> {
    let mut out: HashMap<String, YamlEntry> = HashMap::new();
    let mut parents: Vec<(usize, String)> = Vec::new();
    let mut lines = text.lines().enumerate().map(|(i, l)| (i + 1, l));
    while let Some((line_no, raw)) = lines.next() {
        let content = strip_comment(raw);
        let body = content.trim();
        if body.is_empty() {
            continue;
        }
        let indent_str = &content[..content.len() - content.trim_start().len()];
        if indent_str.contains('\t') {
            return Err(Error::calib(
                path,
                line_no,
                "tabs are not allowed in YAML indentation",
            ));
        }
        let indent = indent_str.len();
        if body.starts_with('%') || body == "---" || body == "..." {
            continue;
        }
        if body == "-" || body.starts_with("- ") {
            return Err(Error::calib(
                path,
                line_no,
                "block sequences ('- item') are not supported; write a flow list [a, b, ...]",
            ));
        }
        let (key, value) = if let Some(k) = body.strip_suffix(':') {
            (k, "")
        } else if let Some((k, v)) = body.split_once(": ") {
            (k, v.trim())
        } else {
            return Err(Error::calib(
                path,
                line_no,
                format!("expected 'key: value', got {body:?}"),
            ));
        };
        let key = unquote(key);
        if key.is_empty() {
            return Err(Error::calib(path, line_no, "empty key"));
        }
        while parents.last().is_some_and(|(i, _)| *i >= indent) {
            parents.pop();
        }
        let full = match parents.last() {
            Some((_, parent)) => format!("{parent}.{key}"),
            None => key.to_string(),
        };
        let value = if value.is_empty() {
            parents.push((indent, full.clone()));
            YamlValue::Scalar(String::new())
        } else if let Some(rest) = value.strip_prefix('[') {
            YamlValue::List(parse_flow_list(path, line_no, rest, &mut lines)?)
        } else if value.starts_with('{') {
            return Err(Error::calib(
                path,
                line_no,
                format!("{full}: flow mappings {{...}} are not supported"),
            ));
        } else {
            YamlValue::Scalar(unquote(value).to_string())
        };
        if let Some(first) = out.get(&full) {
            return Err(Error::calib(
                path,
                line_no,
                format!("duplicate key {full} (first on line {})", first.line),
            ));
        }
        out.insert(
            full,
            YamlEntry {
                value,
                line: line_no,
            },
        );
    }
    Ok(out)
}

/// The elements of a flow list whose text after `[` is `rest`, reading more lines until `]`.
fn parse_flow_list<'a>(
    path: &Path,
    start_line: usize,
    rest: &'a str,
    lines: &mut impl Iterator<Item = (usize, &'a str)>,
) -> Result<Vec<(String, usize)>> {
    let mut items: Vec<(String, usize)> = Vec::new();
    let mut token = String::new();
    let mut token_line = start_line;
    let mut after_comma = false;
    let mut text = rest;
    let mut line = start_line;
    loop {
        for (i, c) in text.char_indices() {
            match c {
                ',' => {
                    let t = token.trim();
                    if t.is_empty() {
                        return Err(Error::calib(path, line, "empty element in list"));
                    }
                    items.push((unquote(t).to_string(), token_line));
                    token.clear();
                    after_comma = true;
                }
                ']' => {
                    let t = token.trim();
                    if !t.is_empty() {
                        items.push((unquote(t).to_string(), token_line));
                    } else if after_comma && items.is_empty() {
                        return Err(Error::calib(path, line, "empty element in list"));
                    }
                    let tail = text[i + 1..].trim();
                    if !tail.is_empty() {
                        return Err(Error::calib(
                            path,
                            line,
                            format!("unexpected {tail:?} after the end of the list"),
                        ));
                    }
                    return Ok(items);
                }
                '[' | '{' => {
                    let mut message = String::from("nested lists or mappings are not supported");
                    if line != start_line {
                        message +=
                            &format!(" (is the list opened on line {start_line} missing its ']'?)");
                    }
                    return Err(Error::calib(path, line, message));
                }
                _ => {
                    if token.trim().is_empty() && !c.is_whitespace() {
                        token_line = line;
                    }
                    token.push(c);
                }
            }
        }
        token.push(' ');
        match lines.next() {
            Some((n, l)) => {
                line = n;
                text = strip_comment(l);
            }
            None => {
                return Err(Error::calib(
                    path,
                    start_line,
                    "list opened here is never closed with ']'",
                ));
            }
        }
    }
}

/// Typed access to a parsed YAML file, with errors naming file and line.
struct YamlDoc<'a> {
    path: &'a Path,
    entries: HashMap<String, YamlEntry>,
}

impl YamlDoc<'_> {
    fn get(&self, key: &str) -> Result<&YamlEntry> {
        self.entries
            .get(key)
            .ok_or_else(|| Error::calib(self.path, 0, format!("missing key {key}")))
    }

    fn scalar(&self, key: &str) -> Result<(&str, usize)> {
        let entry = self.get(key)?;
        match &entry.value {
            YamlValue::Scalar(s) if !s.is_empty() => Ok((s.as_str(), entry.line)),
            YamlValue::Scalar(_) => Err(Error::calib(
                self.path,
                entry.line,
                format!("{key}: empty value"),
            )),
            YamlValue::List(_) => Err(Error::calib(
                self.path,
                entry.line,
                format!("{key}: expected a single value, got a list"),
            )),
        }
    }

    fn optional_scalar(&self, key: &str) -> Result<Option<(&str, usize)>> {
        if self.entries.contains_key(key) {
            self.scalar(key).map(Some)
        } else {
            Ok(None)
        }
    }

    fn list(&self, key: &str, len: usize) -> Result<(&[(String, usize)], usize)> {
        let entry = self.get(key)?;
        match &entry.value {
            YamlValue::List(items) if items.len() == len => Ok((items.as_slice(), entry.line)),
            YamlValue::List(items) => Err(Error::calib(
                self.path,
                entry.line,
                format!("{key}: expected {len} values, got {}", items.len()),
            )),
            YamlValue::Scalar(_) => Err(Error::calib(
                self.path,
                entry.line,
                format!("{key}: expected a list of {len} values [a, b, ...]"),
            )),
        }
    }

    fn numbers<const N: usize>(&self, key: &str) -> Result<([f64; N], usize)> {
        let (items, line) = self.list(key, N)?;
        let mut out = [0.0; N];
        for (o, (text, item_line)) in out.iter_mut().zip(items) {
            *o = parse_f64(self.path, *item_line, key, text)?;
        }
        Ok((out, line))
    }
}

// ---------------------------------------------------------------------------------------------
// Raw pinhole cameras
// ---------------------------------------------------------------------------------------------

/// A raw (unrectified) pinhole camera with radial-tangential (Brown-Conrady, OpenCV's 4
/// coefficient) distortion, and its pose in a body frame, as an EuRoC `sensor.yaml` gives them.
///
/// A point `(X, Y, Z)` in the camera (sensor) frame (x right, y down, z forward, metres) is seen
/// at pixel `(fx xd + cx, fy yd + cy)`, where `x = X/Z`, `y = Y/Z`, `r² = x² + y²` and
/// `xd = x (1 + k1 r² + k2 r⁴) + 2 p1 x y + p2 (r² + 2x²)`,
/// `yd = y (1 + k1 r² + k2 r⁴) + p1 (r² + 2y²) + 2 p2 x y`.
#[derive(Clone, Debug, PartialEq)]
pub struct PinholeCamera {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Horizontal focal length, pixels.
    pub fx: f64,
    /// Vertical focal length, pixels.
    pub fy: f64,
    /// Principal point column, pixels.
    pub cx: f64,
    /// Principal point row, pixels.
    pub cy: f64,
    /// Distortion coefficients `[k1, k2, p1, p2]` (radial-tangential, OpenCV order), unitless.
    pub distortion: [f64; 4],
    /// Pose of the sensor in the body frame: maps sensor coordinates to body coordinates,
    /// `p_body = T_BS * p_sensor` (EuRoC's `T_BS`), translation in metres.
    pub t_bs: Matrix4<f64>,
}

impl PinholeCamera {
    /// The camera matrix `[fx 0 cx; 0 fy cy; 0 0 1]` (pixels).
    pub fn camera_matrix(&self) -> Matrix3<f64> {
        Matrix3::new(self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0)
    }

    /// Applies the distortion model to normalised image coordinates `(x, y) = (X/Z, Y/Z)` and
    /// returns the distorted normalised coordinates.
    pub fn distort(&self, x: f64, y: f64) -> [f64; 2] {
        let [k1, k2, p1, p2] = self.distortion;
        let r2 = x * x + y * y;
        let radial = 1.0 + (k1 + k2 * r2) * r2;
        [
            x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
            y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
        ]
    }

    /// The raw (distorted) pixel at which the point `p` (camera frame, metres) is seen, or `None`
    /// when it is not in front of the camera (`Z <= 0`).
    pub fn project(&self, p: &Vector3<f64>) -> Option<[f64; 2]> {
        if p.z.is_nan() || p.z <= 0.0 {
            return None;
        }
        let [xd, yd] = self.distort(p.x / p.z, p.y / p.z);
        Some([self.fx * xd + self.cx, self.fy * yd + self.cy])
    }

    /// Normalised undistorted coordinates of raw pixel `(u, v)`, by OpenCV's fixed-point
    /// iteration (`undistortPoints` with its default 5 iterations).
    fn undistort_pixel(&self, u: f64, v: f64) -> [f64; 2] {
        let [k1, k2, p1, p2] = self.distortion;
        let x0 = (u - self.cx) / self.fx;
        let y0 = (v - self.cy) / self.fy;
        let (mut x, mut y) = (x0, y0);
        for _ in 0..5 {
            let r2 = x * x + y * y;
            let icdist = 1.0 / (1.0 + (k2 * r2 + k1) * r2);
            if icdist < 0.0 {
                return [x0, y0];
            }
            let dx = 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
            let dy = p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
            x = (x0 - dx) * icdist;
            y = (y0 - dy) * icdist;
        }
        [x, y]
    }

    /// The rotation and translation of `t_bs` (sensor to body).
    fn pose(&self) -> (Matrix3<f64>, Vector3<f64>) {
        let r = self.t_bs.fixed_view::<3, 3>(0, 0).into_owned();
        let t = self.t_bs.fixed_view::<3, 1>(0, 3).into_owned();
        (r, t)
    }
}

/// Reads an EuRoC / Kalibr-style camera `sensor.yaml`: `T_BS` (`rows: 4`, `cols: 4`,
/// `data: [16 values, row-major]`, sensor to body, metres), `resolution: [width, height]`,
/// `camera_model: pinhole`, `intrinsics: [fu, fv, cu, cv]` (pixels),
/// `distortion_model: radial-tangential` (or `radtan`) and
/// `distortion_coefficients: [k1, k2, p1, p2]`. `sensor_type`, if present, must be `camera`;
/// other keys (`comment`, `rate_hz`, ...) are ignored.
///
/// The parser handles the YAML subset these files use (`key: value`, nested mappings by
/// indentation, flow lists spanning lines, `#` comments). Errors name the file and the 1-based
/// line (0 for a missing key) and say what is wrong.
pub fn read_kalibr(path: &Path) -> Result<PinholeCamera> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    parse_kalibr(path, &text)
}

fn parse_kalibr(path: &Path, text: &str) -> Result<PinholeCamera> {
    let doc = YamlDoc {
        path,
        entries: parse_yaml(path, text)?,
    };

    if let Some((sensor_type, line)) = doc.optional_scalar("sensor_type")? {
        if sensor_type != "camera" {
            return Err(Error::calib(
                path,
                line,
                format!("sensor_type is {sensor_type:?}, expected \"camera\""),
            ));
        }
    }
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
    let (distortion, _) = doc.numbers::<4>("distortion_coefficients")?;

    for key in ["T_BS.rows", "T_BS.cols"] {
        if let Some((v, line)) = doc.optional_scalar(key)? {
            if v != "4" {
                return Err(Error::calib(
                    path,
                    line,
                    format!("{key} is {v}, expected 4"),
                ));
            }
        }
    }
    let (data, line) = doc.numbers::<16>("T_BS.data")?;
    let t_bs = Matrix4::from_row_slice(&data);
    let last_row = [t_bs[(3, 0)], t_bs[(3, 1)], t_bs[(3, 2)], t_bs[(3, 3)]];
    if last_row != [0.0, 0.0, 0.0, 1.0] {
        return Err(Error::calib(
            path,
            line,
            format!("T_BS.data: last row is {last_row:?}, expected [0, 0, 0, 1]"),
        ));
    }
    let r = t_bs.fixed_view::<3, 3>(0, 0).into_owned();
    let orthogonality = (r * r.transpose() - Matrix3::identity()).abs().max();
    if orthogonality > 1e-6 || r.determinant() <= 0.0 {
        return Err(Error::calib(
            path,
            line,
            format!(
                "T_BS.data: the upper-left 3x3 block is not a rotation (|R Rᵀ - I| = \
                 {orthogonality:.3e}, det = {:.6})",
                r.determinant()
            ),
        ));
    }

    Ok(PinholeCamera {
        width,
        height,
        fx,
        fy,
        cx,
        cy,
        distortion,
        t_bs,
    })
}

// ---------------------------------------------------------------------------------------------
// Stereo pairs and rectification
// ---------------------------------------------------------------------------------------------

/// Two raw cameras whose poses are known in a common body frame.
#[derive(Clone, Debug, PartialEq)]
pub struct StereoCalibration {
    /// The left camera (the reference of the rectified pair).
    pub left: PinholeCamera,
    /// The right camera.
    pub right: PinholeCamera,
}

/// The result of [`StereoCalibration::rectify`]: the rectified pair and the tables that produce
/// it from the raw images.
#[derive(Clone, Debug, PartialEq)]
pub struct Rectification {
    /// The rectified pair: same size as the raw images, one camera matrix for both
    /// (`cx_left == cx_right`, so `doffs() == 0`), `baseline` in metres.
    pub rectified: RectifiedStereo,
    /// Remap table of the left camera for [`aerograsp_fallback::rectify::rectify`]: for each
    /// rectified pixel, row-major, the raw source position x then y in pixels with
    /// [`REMAP_FRAC_BITS`] fractional bits (rounded to nearest). Positions more than one pixel
    /// outside the raw image (or behind the camera) are stored as [`REMAP_OUTSIDE`] in both
    /// components; they sample 0 exactly like the true position would.
    pub left_map: Vec<i32>,
    /// Remap table of the right camera, laid out as `left_map`.
    pub right_map: Vec<i32>,
    /// Rotation from the raw left camera frame to the left rectified frame:
    /// `p_rect = r_left * p_raw` (OpenCV's `R1`).
    pub r_left: Matrix3<f64>,
    /// Rotation from the raw right camera frame to the right rectified frame (OpenCV's `R2`).
    pub r_right: Matrix3<f64>,
}

impl Rectification {
    /// The [`RemapParams`] for remapping a raw image of this pair with either table.
    pub fn remap_params(&self) -> RemapParams {
        let (w, h) = (self.rectified.width, self.rectified.height);
        RemapParams {
            src_width: w,
            src_height: h,
            dst_width: w,
            dst_height: h,
        }
    }
}

/// The rotation nearest to `m` (Frobenius norm), as OpenCV's `Rodrigues` takes it.
fn nearest_rotation(m: &Matrix3<f64>) -> Matrix3<f64> {
    let svd = m.svd(true, true);
    match (svd.u, svd.v_t) {
        (Some(u), Some(v_t)) => {
            let r = u * v_t;
            if r.determinant() < 0.0 {
                let mut d = Matrix3::identity();
                d[(2, 2)] = -1.0;
                u * d * v_t
            } else {
                r
            }
        }
        _ => *m,
    }
}

/// Axis-angle vector of a rotation matrix.
fn rotation_vector(r: &Matrix3<f64>) -> Vector3<f64> {
    Rotation3::from_matrix_unchecked(nearest_rotation(r)).scaled_axis()
}

/// Rotation matrix of an axis-angle vector.
fn rotation_matrix(v: &Vector3<f64>) -> Matrix3<f64> {
    Rotation3::new(*v).into_inner()
}

/// Fixed-point source coordinate, or `None` when the position samples nothing.
fn to_fixed(v: f64, size: u32) -> Option<i32> {
    // At or beyond one pixel outside, every bilinear neighbour is outside: the result is 0
    // whatever the exact position, so a margin of two pixels loses nothing.
    if v.is_finite() && v >= -2.0 && v <= size as f64 + 1.0 {
        Some((v * (1u32 << REMAP_FRAC_BITS) as f64).round_ties_even() as i32)
    } else {
        None
    }
}

/// The remap table of `camera` for the rectified camera `k_new` rotated by `r` from the raw one.
fn remap_table(
    camera: &PinholeCamera,
    r: &Matrix3<f64>,
    k_new: &Matrix3<f64>,
    w: u32,
    h: u32,
) -> Vec<i32> {
    // Ray of rectified pixel (u, v) in the raw camera frame: R^T K_new^-1 (u, v, 1).
    let (f, cx, cy) = (k_new[(0, 0)], k_new[(0, 2)], k_new[(1, 2)]);
    let r_t = r.transpose();
    let mut map = Vec::with_capacity(2 * w as usize * h as usize);
    for v in 0..h {
        for u in 0..w {
            let ray = Vector3::new((u as f64 - cx) / f, (v as f64 - cy) / f, 1.0);
            let p = r_t * ray;
            let fixed = camera
                .project(&p)
                .and_then(|[x, y]| Some((to_fixed(x, camera.width)?, to_fixed(y, camera.height)?)));
            match fixed {
                Some((x, y)) => {
                    map.push(x);
                    map.push(y);
                }
                None => {
                    map.push(REMAP_OUTSIDE);
                    map.push(REMAP_OUTSIDE);
                }
            }
        }
    }
    map
}

/// OpenCV's `getUndistortRectangles`: the largest rectangle inside and the smallest rectangle
/// around the rectified image of the raw image, from a 9 x 9 grid of raw pixels. `(x0, y0, x1, y1)`.
fn undistort_rectangles(
    camera: &PinholeCamera,
    r: &Matrix3<f64>,
    k_new: &Matrix3<f64>,
) -> ([f64; 4], [f64; 4]) {
    const N: u32 = 9;
    let (w, h) = (camera.width as f64, camera.height as f64);
    let mut inner = [f64::MIN, f64::MIN, f64::MAX, f64::MAX];
    let mut outer = [f64::MAX, f64::MAX, f64::MIN, f64::MIN];
    let m = k_new * r;
    for gy in 0..N {
        for gx in 0..N {
            let u = gx as f64 * (w - 1.0) / (N - 1) as f64;
            let v = gy as f64 * (h - 1.0) / (N - 1) as f64;
            let [x, y] = camera.undistort_pixel(u, v);
            let q = m * Vector3::new(x, y, 1.0);
            let (px, py) = (q.x / q.z, q.y / q.z);
            outer = [
                outer[0].min(px),
                outer[1].min(py),
                outer[2].max(px),
                outer[3].max(py),
            ];
            if gx == 0 {
                inner[0] = inner[0].max(px);
            }
            if gx == N - 1 {
                inner[2] = inner[2].min(px);
            }
            if gy == 0 {
                inner[1] = inner[1].max(py);
            }
            if gy == N - 1 {
                inner[3] = inner[3].min(py);
            }
        }
    }
    (inner, outer)
}

impl StereoCalibration {
    /// Reads the left and right camera from EuRoC / Kalibr `sensor.yaml` files
    /// ([`read_kalibr`]) and checks that they form a horizontal stereo pair: equal image sizes,
    /// distinct optical centres, the right camera to the right of the left one (positive x of
    /// the rectified left frame).
    pub fn from_kalibr_pair(left: &Path, right: &Path) -> Result<Self> {
        let pair = Self {
            left: read_kalibr(left)?,
            right: read_kalibr(right)?,
        };
        pair.check_geometry(right)?;
        Ok(pair)
    }

    fn check_geometry(&self, right: &Path) -> Result<()> {
        let (l, r) = (&self.left, &self.right);
        if (l.width, l.height) != (r.width, r.height) {
            return Err(Error::size_mismatch(
                (l.width, l.height),
                (r.width, r.height),
            ));
        }
        let (rot, t) = self.right_from_left();
        if t.norm() <= 0.0 {
            return Err(Error::calib(
                right,
                0,
                "the two cameras have the same optical centre",
            ));
        }
        // The baseline in the half-rotated frame, as rectification will see it.
        let t_avg = rotation_matrix(&(rotation_vector(&rot) * -0.5)) * t;
        if t_avg.x.abs() <= t_avg.y.abs() {
            return Err(Error::calib(
                right,
                0,
                format!(
                    "the cameras are stacked vertically (baseline {:.4?} m in the left camera \
                     frame); only horizontal pairs are supported",
                    t.as_slice()
                ),
            ));
        }
        if t_avg.x >= 0.0 {
            return Err(Error::calib(
                right,
                0,
                format!(
                    "the right camera is to the left of the left camera (baseline {:.4?} m in \
                     the left camera frame); swap the two files",
                    (-(rot.transpose() * t)).as_slice()
                ),
            ));
        }
        Ok(())
    }

    /// The transform from the left camera frame to the right one, `p_right = R p_left + t`
    /// (`t` in metres): `T_right_left = inverse(T_BS_right) * T_BS_left`. This is the `(R, T)`
    /// that OpenCV's `stereoRectify` takes.
    pub fn right_from_left(&self) -> (Matrix3<f64>, Vector3<f64>) {
        let (rl, tl) = self.left.pose();
        let (rr, tr) = self.right.pose();
        // The rigid inverse of T_BS_right in closed form: [Rrᵀ, -Rrᵀ tr].
        (rr.transpose() * rl, rr.transpose() * (tl - tr))
    }

    /// Rectifies the pair with [`Self::rectify_with_alpha`] and `alpha = 0`: the new focal length
    /// is chosen like OpenCV's `stereoRectify(..., CALIB_ZERO_DISPARITY, alpha = 0)`, zoomed so
    /// that every rectified pixel sees the inside of both raw images (no black border).
    pub fn rectify(&self) -> Result<Rectification> {
        self.rectify_with_alpha(0.0)
    }

    /// Bouguet's rectification as OpenCV's `stereoRectify` computes it with
    /// `CALIB_ZERO_DISPARITY` (OpenCV 4.x / 5.x; checked against `cv2.stereoRectify` 5.1):
    ///
    /// 1. the rotation between the cameras is split in half, each camera turned half way;
    /// 2. a common rotation then aligns the baseline with the x axis;
    /// 3. one camera matrix serves both rectified images, with equal `cx` and `cy` (so
    ///    `doffs = 0`): the focal length starts as the mean of the two `fy`; the principal point
    ///    centres the rectified image of the raw image corners (mean over both cameras);
    /// 4. `alpha` scales the focal length as OpenCV's free scaling parameter: `0` zooms in until
    ///    only valid pixels remain, `1` zooms out until every raw pixel is kept, values in
    ///    between interpolate, and a negative value (OpenCV's `-1`) keeps the mean `fy`.
    ///
    /// The rectified images have the size of the raw ones. The remap tables are then built as
    /// `initUndistortRectifyMap` does, in [`REMAP_FRAC_BITS`] fixed point (see
    /// [`Rectification::left_map`]).
    pub fn rectify_with_alpha(&self, alpha: f64) -> Result<Rectification> {
        if alpha.is_nan() || alpha > 1.0 {
            return Err(Error::param(
                "alpha",
                format!("{alpha} is not in [0, 1] or negative"),
            ));
        }
        let (l, rc) = (&self.left, &self.right);
        if (l.width, l.height) != (rc.width, rc.height) {
            return Err(Error::size_mismatch(
                (l.width, l.height),
                (rc.width, rc.height),
            ));
        }
        let (w, h) = (l.width, l.height);
        let (nx, ny) = (w as f64, h as f64);
        let (rot, t) = self.right_from_left();

        // 1. Half rotations.
        let r_half = rotation_matrix(&(rotation_vector(&rot) * -0.5));
        let t_avg = r_half * t;
        let nt = t_avg.norm();
        if nt.is_nan() || nt <= 0.0 {
            return Err(Error::param(
                "calib",
                "the two cameras have the same optical centre",
            ));
        }
        if t_avg.x.abs() <= t_avg.y.abs() {
            return Err(Error::param(
                "calib",
                "vertical stereo pairs are not supported",
            ));
        }
        // 2. Rotate the baseline onto the x axis.
        let c = t_avg.x;
        let uu = Vector3::new(c.signum(), 0.0, 0.0);
        let mut ww = t_avg.cross(&uu);
        let nw = ww.norm();
        if nw > 0.0 {
            ww *= (c.abs() / nt).min(1.0).acos() / nw;
        }
        let w_r = rotation_matrix(&ww);
        let r1 = w_r * r_half.transpose();
        let r2 = w_r * r_half;
        let t_new = r2 * t;
        if t_new.x >= 0.0 {
            return Err(Error::param(
                "calib",
                "the right camera is to the left of the left camera; swap them",
            ));
        }

        // 3. Common camera matrix. OpenCV computes the principal point from f32 points; the
        //    same roundings are applied here so that it agrees with cv2 to ~1e-12 px.
        let mut f_new = (l.fy + rc.fy) * 0.5;
        let mut cc = [[0.0f64; 2]; 2];
        for (k, (cam, r)) in [(l, &r1), (rc, &r2)].into_iter().enumerate() {
            let mut sum = [0.0f64; 2];
            for i in 0..4 {
                let u = ((i % 2) as f64 * (nx - 1.0)) as f32 as f64;
                let v = ((i / 2) as f64 * (ny - 1.0)) as f32 as f64;
                let [x, y] = cam.undistort_pixel(u, v);
                let p = r * Vector3::new(x as f32 as f64, y as f32 as f64, 1.0);
                sum[0] += (f_new * p.x / p.z) as f32 as f64;
                sum[1] += (f_new * p.y / p.z) as f32 as f64;
            }
            cc[k] = [
                (nx - 1.0) / 2.0 - sum[0] / 4.0,
                (ny - 1.0) / 2.0 - sum[1] / 4.0,
            ];
        }
        let cx = (cc[0][0] + cc[1][0]) * 0.5;
        let cy = (cc[0][1] + cc[1][1]) * 0.5;

        // 4. Free scaling.
        if alpha >= 0.0 {
            let k0 = Matrix3::new(f_new, 0.0, cx, 0.0, f_new, cy, 0.0, 0.0, 1.0);
            let mut s0 = f64::MIN;
            let mut s1 = f64::MAX;
            for (cam, r) in [(l, &r1), (rc, &r2)] {
                let (inner, outer) = undistort_rectangles(cam, r, &k0);
                let scale = |rect: [f64; 4]| {
                    [
                        cx / (cx - rect[0]),
                        cy / (cy - rect[1]),
                        (nx - 1.0 - cx) / (rect[2] - cx),
                        (ny - 1.0 - cy) / (rect[3] - cy),
                    ]
                };
                s0 = scale(inner).into_iter().fold(s0, f64::max);
                s1 = scale(outer).into_iter().fold(s1, f64::min);
            }
            let s = s0 * (1.0 - alpha) + s1 * alpha;
            if !s.is_finite() || s <= 0.0 {
                return Err(Error::param(
                    "calib",
                    format!("rectification scaling failed (s = {s}); the distortion is too strong"),
                ));
            }
            f_new *= s;
        }

        let k_new = Matrix3::new(f_new, 0.0, cx, 0.0, f_new, cy, 0.0, 0.0, 1.0);
        let left_map = remap_table(l, &r1, &k_new, w, h);
        let right_map = remap_table(rc, &r2, &k_new, w, h);
        Ok(Rectification {
            rectified: RectifiedStereo {
                width: w,
                height: h,
                focal: f_new,
                cx_left: cx,
                cx_right: cx,
                cy,
                baseline: -t_new.x,
            },
            left_map,
            right_map,
            r_left: r1,
            r_right: r2,
        })
    }
}

// ---------------------------------------------------------------------------------------------
// Loading either kind
// ---------------------------------------------------------------------------------------------

/// A stereo calibration as the pipeline receives it.
// Loaded once per run; boxing the large variant would only complicate matching on it.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug, PartialEq)]
pub enum Calibration {
    /// The images are already rectified (Middlebury `calib.txt`).
    Rectified(RectifiedStereo),
    /// Raw cameras that still need rectification (two EuRoC / Kalibr `sensor.yaml` files).
    Stereo(StereoCalibration),
}

impl Calibration {
    /// Loads a calibration: with `right_calib`, `calib` and `right_calib` are the left and right
    /// cameras' Kalibr `sensor.yaml` files ([`StereoCalibration::from_kalibr_pair`]); without it,
    /// `calib` is a Middlebury `calib.txt` ([`read_middlebury`]).
    pub fn load(calib: &Path, right_calib: Option<&Path>) -> Result<Calibration> {
        match right_calib {
            Some(right) => Ok(Calibration::Stereo(StereoCalibration::from_kalibr_pair(
                calib, right,
            )?)),
            None => Ok(Calibration::Rectified(read_middlebury(calib)?)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p() -> &'static Path {
        Path::new("test.yaml")
    }

    #[test]
    fn yaml_subset_parses_nested_lists_and_comments() {
        let text = "%YAML:1.0\n---\n# header\na: 1 # one\nm:\n  b: x\n  l: [1, 2,\n      3] # c\nc: 'q' \nd: [a,\n  b,\n]\n";
        let doc = parse_yaml(p(), text).unwrap();
        assert_eq!(doc["a"].value, YamlValue::Scalar("1".into()));
        assert_eq!(doc["m.b"].value, YamlValue::Scalar("x".into()));
        assert_eq!(
            doc["m.l"].value,
            YamlValue::List(vec![("1".into(), 7), ("2".into(), 7), ("3".into(), 8)])
        );
        assert_eq!(doc["m.l"].line, 7);
        assert_eq!(doc["c"].value, YamlValue::Scalar("q".into()));
        assert_eq!(
            doc["d"].value,
            YamlValue::List(vec![("a".into(), 10), ("b".into(), 11)])
        );
    }

    #[test]
    fn yaml_subset_errors_name_the_line() {
        let cases = [
            ("a: 1\na: 2\n", 2, "duplicate"),
            ("a: [1, 2\nb: 3\n", 1, "never closed"),
            ("a: 1\n  - x\n", 2, "block sequences"),
            ("a: [1, , 2]\n", 1, "empty element"),
            ("a: [1, [2]]\n", 1, "nested"),
            ("just text\n", 1, "key: value"),
            ("a: [1] x\n", 1, "after the end"),
        ];
        for (text, line, what) in cases {
            let err = parse_yaml(p(), text).unwrap_err().to_string();
            assert!(
                err.starts_with(&format!("test.yaml:{line}: ")),
                "{text:?}: {err}"
            );
            assert!(err.contains(what), "{text:?}: {err}");
        }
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

    #[test]
    fn triangulate_matches_definition() {
        let r = RectifiedStereo {
            width: 10,
            height: 10,
            focal: 100.0,
            cx_left: 5.0,
            cx_right: 7.0,
            cy: 4.0,
            baseline: 0.5,
        };
        let [x, y, z] = r.triangulate(15.0, 14.0, 8.0).unwrap();
        assert!((z - 5.0).abs() < 1e-12 && (x - 0.5).abs() < 1e-12 && (y - 0.5).abs() < 1e-12);
        assert_eq!(r.triangulate(1.0, 1.0, -2.0), None);
        assert_eq!(r.triangulate(1.0, 1.0, f64::NAN), None);
    }
}
