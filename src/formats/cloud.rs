//! Point-cloud files: PLY (ASCII, binary little- and big-endian) and PCD (PCL 1.x, headers v0.5
//! to v0.7, `DATA ascii`, `binary` and `binary_compressed`).
//!
//! Only positions are read: the `x`, `y` and `z` properties of a PLY `vertex` element or the
//! `x`, `y` and `z` fields of a PCD file, in any numeric type, converted to `f32`. Everything
//! else (normals, colour, confidence, faces, padding, fields with `COUNT` > 1) is parsed and
//! skipped. PCD points with a NaN coordinate (the holes of organised clouds) are dropped; PLY
//! vertices are kept as stored.
//!
//! Errors name the file and where the problem is: `line N` for headers and text data, `byte N`
//! for binary data (see [`Error::Cloud`]). No input makes the readers panic, and declared counts
//! are never trusted for allocation beyond what the file's size can hold.
//!
//! Writers build the whole file in memory, write it to a temporary file in the target's
//! directory and rename it into place, so a failed write leaves any existing file untouched and
//! never leaves a truncated output behind.

use std::ffi::OsString;
use std::fmt::Write as _;
use std::io::Write as _;
use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};

use crate::geometry::PointCloud;
use crate::{Error, Result};

/// The point-cloud file formats, chosen by file extension.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CloudFormat {
    /// Stanford PLY (`.ply`).
    Ply,
    /// PCL's Point Cloud Data (`.pcd`).
    Pcd,
}

impl CloudFormat {
    /// The format named by `path`'s extension, `.ply` or `.pcd` in any case; any other extension
    /// (or none) is an [`Error::Cloud`] naming the file.
    pub fn from_path(path: &Path) -> Result<Self> {
        let ext = path
            .extension()
            .map(|e| e.to_string_lossy().to_ascii_lowercase());
        match ext.as_deref() {
            Some("ply") => Ok(CloudFormat::Ply),
            Some("pcd") => Ok(CloudFormat::Pcd),
            Some(other) => Err(cloud_err(
                path,
                "extension",
                format!("unsupported point-cloud extension \".{other}\" (expected .ply or .pcd)"),
            )),
            None => Err(cloud_err(
                path,
                "extension",
                "no file extension (expected .ply or .pcd)",
            )),
        }
    }
}

/// Reads a PLY or PCD file, the format chosen by the extension (see [`CloudFormat::from_path`]).
pub fn read_cloud(path: &Path) -> Result<PointCloud> {
    match CloudFormat::from_path(path)? {
        CloudFormat::Ply => read_ply(path),
        CloudFormat::Pcd => read_pcd(path),
    }
}

/// Writes `cloud` as binary PLY or PCD, the format chosen by the extension (see
/// [`CloudFormat::from_path`]): [`write_ply`] or [`write_pcd`].
pub fn write_cloud(cloud: &PointCloud, path: &Path) -> Result<()> {
    match CloudFormat::from_path(path)? {
        CloudFormat::Ply => write_ply(cloud, path),
        CloudFormat::Pcd => write_pcd(cloud, path),
    }
}

/// Reads a PLY file whatever its extension: the `x`, `y`, `z` of its `vertex` element.
pub fn read_ply(path: &Path) -> Result<PointCloud> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    parse_ply(&bytes, path)
}

/// Parses PLY bytes held in memory, like [`read_ply`]; `path` names them in errors.
pub fn parse_ply(bytes: &[u8], path: &Path) -> Result<PointCloud> {
    let mut lines = Lines::new(bytes);
    let header = parse_ply_header(&mut lines, path)?;
    let data_start = lines.pos;
    let points = match header.format {
        PlyFormat::Ascii => read_ply_ascii(&header, &mut lines, path)?,
        PlyFormat::BinaryLe => read_ply_binary(&header, bytes, data_start, false, path)?,
        PlyFormat::BinaryBe => read_ply_binary(&header, bytes, data_start, true, path)?,
    };
    Ok(PointCloud { points })
}

/// Reads a PCD file whatever its extension: its `x`, `y`, `z` fields, points with a NaN
/// coordinate dropped.
pub fn read_pcd(path: &Path) -> Result<PointCloud> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    parse_pcd(&bytes, path)
}

/// Parses PCD bytes held in memory, like [`read_pcd`]; `path` names them in errors.
pub fn parse_pcd(bytes: &[u8], path: &Path) -> Result<PointCloud> {
    let mut lines = Lines::new(bytes);
    let header = parse_pcd_header(&mut lines, path)?;
    let data_start = lines.pos;
    let points = match header.data {
        PcdData::Ascii => read_pcd_ascii(&header, &mut lines, path)?,
        PcdData::Binary => read_pcd_binary(&header, bytes, data_start, path)?,
        PcdData::BinaryCompressed => read_pcd_compressed(&header, bytes, data_start, path)?,
    };
    Ok(PointCloud { points })
}

/// Writes `cloud` as binary little-endian PLY: one `vertex` element with `float x, y, z`.
pub fn write_ply(cloud: &PointCloud, path: &Path) -> Result<()> {
    write_binary(cloud, ply_header(cloud.len(), "binary_little_endian"), path)
}

/// Writes `cloud` as ASCII PLY: one `vertex` element with `float x, y, z`, each value written
/// with the fewest digits that read back to the same `f32`.
pub fn write_ply_ascii(cloud: &PointCloud, path: &Path) -> Result<()> {
    let mut out = ply_header(cloud.len(), "ascii");
    push_text_points(&mut out, cloud);
    write_atomic(path, out.as_bytes())
}

/// Writes `cloud` as PCD v0.7 `DATA binary` with fields `x y z` (`F4`), `HEIGHT 1`.
pub fn write_pcd(cloud: &PointCloud, path: &Path) -> Result<()> {
    write_binary(cloud, pcd_header(cloud.len(), "binary"), path)
}

/// `header` followed by every point as three little-endian `f32`: the body of binary PLY and
/// binary PCD alike.
fn write_binary(cloud: &PointCloud, header: String, path: &Path) -> Result<()> {
    let mut out = header.into_bytes();
    out.reserve(cloud.len().saturating_mul(12));
    for p in &cloud.points {
        for v in p {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    write_atomic(path, &out)
}

/// Writes `cloud` as PCD v0.7 `DATA ascii` with fields `x y z` (`F4`), `HEIGHT 1`, each value
/// written with the fewest digits that read back to the same `f32` (NaN as `nan`).
pub fn write_pcd_ascii(cloud: &PointCloud, path: &Path) -> Result<()> {
    let mut out = pcd_header(cloud.len(), "ascii");
    push_text_points(&mut out, cloud);
    write_atomic(path, out.as_bytes())
}

// ---------------------------------------------------------------------------------------------
// Shared helpers

fn cloud_err(path: &Path, location: impl Into<String>, message: impl Into<String>) -> Error {
    Error::Cloud {
        path: path.into(),
        location: location.into(),
        message: message.into(),
    }
}

fn line_err(path: &Path, line: usize, message: impl Into<String>) -> Error {
    cloud_err(path, format!("line {line}"), message)
}

fn byte_err(path: &Path, byte: usize, message: impl Into<String>) -> Error {
    cloud_err(path, format!("byte {byte}"), message)
}

/// Numeric types of PLY properties and PCD fields.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Num {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    I64,
    U64,
    F32,
    F64,
}

fn arr<const N: usize>(b: &[u8]) -> Option<[u8; N]> {
    b.get(..N)?.try_into().ok()
}

macro_rules! read_as {
    ($t:ty, $b:expr, $big:expr) => {{
        let a = arr($b)?;
        if $big {
            <$t>::from_be_bytes(a)
        } else {
            <$t>::from_le_bytes(a)
        }
    }};
}

impl Num {
    fn size(self) -> usize {
        match self {
            Num::I8 | Num::U8 => 1,
            Num::I16 | Num::U16 => 2,
            Num::I32 | Num::U32 | Num::F32 => 4,
            Num::I64 | Num::U64 | Num::F64 => 8,
        }
    }

    fn is_int(self) -> bool {
        !matches!(self, Num::F32 | Num::F64)
    }

    fn ply_name(self) -> &'static str {
        match self {
            Num::I8 => "char",
            Num::U8 => "uchar",
            Num::I16 => "short",
            Num::U16 => "ushort",
            Num::I32 => "int",
            Num::U32 => "uint",
            Num::I64 => "int64",
            Num::U64 => "uint64",
            Num::F32 => "float",
            Num::F64 => "double",
        }
    }

    fn from_ply_name(name: &str) -> Option<Self> {
        Some(match name {
            "char" | "int8" => Num::I8,
            "uchar" | "uint8" => Num::U8,
            "short" | "int16" => Num::I16,
            "ushort" | "uint16" => Num::U16,
            "int" | "int32" => Num::I32,
            "uint" | "uint32" => Num::U32,
            "float" | "float32" => Num::F32,
            "double" | "float64" => Num::F64,
            _ => return None,
        })
    }

    /// The value at the start of `b` as `f32`; `None` when `b` is too short.
    fn read_f32(self, b: &[u8], big: bool) -> Option<f32> {
        Some(match self {
            Num::I8 => read_as!(i8, b, big) as f32,
            Num::U8 => read_as!(u8, b, big) as f32,
            Num::I16 => read_as!(i16, b, big) as f32,
            Num::U16 => read_as!(u16, b, big) as f32,
            Num::I32 => read_as!(i32, b, big) as f32,
            Num::U32 => read_as!(u32, b, big) as f32,
            Num::I64 => read_as!(i64, b, big) as f32,
            Num::U64 => read_as!(u64, b, big) as f32,
            Num::F32 => read_as!(f32, b, big),
            Num::F64 => read_as!(f64, b, big) as f32,
        })
    }

    /// The integer at the start of `b` (a list count); `None` when `b` is too short.
    fn read_int(self, b: &[u8], big: bool) -> Option<i128> {
        Some(match self {
            Num::I8 => read_as!(i8, b, big).into(),
            Num::U8 => read_as!(u8, b, big).into(),
            Num::I16 => read_as!(i16, b, big).into(),
            Num::U16 => read_as!(u16, b, big).into(),
            Num::I32 => read_as!(i32, b, big).into(),
            Num::U32 => read_as!(u32, b, big).into(),
            Num::I64 => read_as!(i64, b, big).into(),
            Num::U64 => read_as!(u64, b, big).into(),
            Num::F32 | Num::F64 => return None,
        })
    }

    fn int_range(self) -> (i128, i128) {
        match self {
            Num::I8 => (i8::MIN.into(), i8::MAX.into()),
            Num::U8 => (0, u8::MAX.into()),
            Num::I16 => (i16::MIN.into(), i16::MAX.into()),
            Num::U16 => (0, u16::MAX.into()),
            Num::I32 => (i32::MIN.into(), i32::MAX.into()),
            Num::U32 => (0, u32::MAX.into()),
            Num::I64 => (i64::MIN.into(), i64::MAX.into()),
            Num::U64 | Num::F32 | Num::F64 => (0, u64::MAX.into()),
        }
    }

    /// An integer written as text, checked against this type's range.
    fn parse_int(self, s: &str) -> Option<i128> {
        let v: i128 = s.parse().ok()?;
        let (lo, hi) = self.int_range();
        (lo..=hi).contains(&v).then_some(v)
    }

    /// A value written as text, as `f32`.
    fn parse_f32(self, s: &str) -> Option<f32> {
        match self {
            Num::F32 => s.parse().ok(),
            Num::F64 => s.parse::<f64>().ok().map(|v| v as f32),
            _ => self.parse_int(s).map(|v| v as f32),
        }
    }
}

/// Lines of a byte buffer, with 1-based numbers; `\n` or `\r\n` ends a line.
struct Lines<'a> {
    bytes: &'a [u8],
    /// Offset of the next unread byte.
    pos: usize,
    /// Number of the last line returned (0 before the first).
    line: usize,
}

impl<'a> Lines<'a> {
    fn new(bytes: &'a [u8]) -> Self {
        Self {
            bytes,
            pos: 0,
            line: 0,
        }
    }

    /// The next line, without its terminator.
    fn next_raw(&mut self) -> Option<(usize, &'a [u8])> {
        let rest = self.bytes.get(self.pos..)?;
        if rest.is_empty() {
            return None;
        }
        let (mut line, advance) = match rest.iter().position(|&b| b == b'\n') {
            Some(i) => (&rest[..i], i + 1),
            None => (rest, rest.len()),
        };
        if let Some(stripped) = line.strip_suffix(b"\r") {
            line = stripped;
        }
        self.pos += advance;
        self.line += 1;
        Some((self.line, line))
    }

    /// The next header line as text.
    fn next_header(&mut self, path: &Path, end: &str) -> Result<Option<(usize, &'a str)>> {
        let Some((n, raw)) = self.next_raw() else {
            return Ok(None);
        };
        match std::str::from_utf8(raw) {
            Ok(text) => Ok(Some((n, text))),
            Err(_) => Err(line_err(
                path,
                n,
                format!("header line is not text (is the {end} line missing?)"),
            )),
        }
    }

    /// The next line of text data that is not blank.
    fn next_data(&mut self, path: &Path) -> Result<Option<(usize, &'a str)>> {
        while let Some((n, raw)) = self.next_raw() {
            let text =
                std::str::from_utf8(raw).map_err(|_| line_err(path, n, "data line is not text"))?;
            if !text.trim().is_empty() {
                return Ok(Some((n, text)));
            }
        }
        Ok(None)
    }

    /// The line number to report when the data ends early.
    fn eof_line(&self) -> usize {
        self.line.max(1)
    }
}

/// A capacity for `count` items of at least `min_size` bytes each in `avail` bytes.
fn bounded_capacity(count: u64, min_size: usize, avail: usize) -> usize {
    let fit = avail / min_size.max(1);
    usize::try_from(count).map_or(fit, |c| c.min(fit))
}

/// Appends `v` with the fewest digits that parse back to the same `f32` (`nan`, `inf`, `-inf`
/// for the non-finite values).
fn push_f32(out: &mut String, v: f32) {
    if v.is_nan() {
        out.push_str("nan");
    } else if v.is_infinite() {
        out.push_str(if v > 0.0 { "inf" } else { "-inf" });
    } else {
        let a = v.abs();
        // Rust's float formatting is shortest-round-trip in both notations.
        let _ = if a == 0.0 || (1e-5..1e7).contains(&a) {
            write!(out, "{v}")
        } else {
            write!(out, "{v:e}")
        };
    }
}

fn push_text_points(out: &mut String, cloud: &PointCloud) {
    out.reserve(cloud.len().saturating_mul(30));
    for p in &cloud.points {
        push_f32(out, p[0]);
        out.push(' ');
        push_f32(out, p[1]);
        out.push(' ');
        push_f32(out, p[2]);
        out.push('\n');
    }
}

/// Writes `data` to a fresh temporary file next to `path`, then renames it onto `path`.
fn write_atomic(path: &Path, data: &[u8]) -> Result<()> {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let Some(name) = path.file_name() else {
        return Err(Error::io(
            path,
            std::io::Error::new(std::io::ErrorKind::InvalidInput, "not a file name"),
        ));
    };
    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    let mut tmp_name = OsString::from(".");
    tmp_name.push(name);
    tmp_name.push(format!(
        ".{}-{}.tmp",
        std::process::id(),
        COUNTER.fetch_add(1, Ordering::Relaxed)
    ));
    let tmp = dir.join(tmp_name);
    let mut file = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&tmp)
        .map_err(|e| Error::io(path, e))?;
    let written = file
        .write_all(data)
        .and_then(|()| file.sync_all())
        .and_then(|()| {
            drop(file);
            std::fs::rename(&tmp, path)
        });
    if let Err(e) = written {
        // Best effort: the temporary file is ours and holds nothing of value.
        let _ = std::fs::remove_file(&tmp);
        return Err(Error::io(path, e));
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// PLY

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum PlyFormat {
    Ascii,
    BinaryLe,
    BinaryBe,
}

#[derive(Clone, Copy, Debug)]
enum PropKind {
    Scalar(Num),
    /// Count type, item type.
    List(Num, Num),
}

#[derive(Debug)]
struct PlyProp {
    name: String,
    kind: PropKind,
}

#[derive(Debug)]
struct PlyElement {
    name: String,
    count: u64,
    props: Vec<PlyProp>,
}

#[derive(Debug)]
struct PlyHeader {
    format: PlyFormat,
    elements: Vec<PlyElement>,
    /// Index of the `vertex` element.
    vertex: usize,
    /// Indices of the `x`, `y`, `z` properties among the vertex element's.
    xyz: [usize; 3],
}

fn ply_header(n: usize, format: &str) -> String {
    format!(
        "ply\nformat {format} 1.0\ncomment written by aerograsp\nelement vertex {n}\n\
         property float x\nproperty float y\nproperty float z\nend_header\n"
    )
}

fn parse_ply_header(lines: &mut Lines<'_>, path: &Path) -> Result<PlyHeader> {
    match lines.next_raw() {
        Some((_, first)) if first.trim_ascii() == b"ply" => {}
        _ => {
            return Err(line_err(
                path,
                1,
                "not a PLY file: the first line must be \"ply\"",
            ))
        }
    }
    let mut format = None;
    let mut elements: Vec<PlyElement> = Vec::new();
    let mut element_lines = Vec::new();
    let end_line = loop {
        let Some((n, text)) = lines.next_header(path, "end_header")? else {
            return Err(line_err(
                path,
                lines.eof_line(),
                "file ends in the header (no end_header line)",
            ));
        };
        let mut tok = text.split_ascii_whitespace();
        match tok.next() {
            None | Some("comment") | Some("obj_info") => {}
            Some("format") => {
                if format.is_some() {
                    return Err(line_err(path, n, "second format line"));
                }
                format = Some(match tok.next() {
                    Some("ascii") => PlyFormat::Ascii,
                    Some("binary_little_endian") => PlyFormat::BinaryLe,
                    Some("binary_big_endian") => PlyFormat::BinaryBe,
                    Some(other) => {
                        return Err(line_err(path, n, format!("unknown format \"{other}\"")))
                    }
                    None => return Err(line_err(path, n, "format line names no format")),
                });
            }
            Some("element") => {
                let (Some(name), Some(count)) = (tok.next(), tok.next()) else {
                    return Err(line_err(path, n, "element line needs a name and a count"));
                };
                let count = count
                    .parse::<u64>()
                    .map_err(|_| line_err(path, n, format!("bad element count \"{count}\"")))?;
                elements.push(PlyElement {
                    name: name.to_string(),
                    count,
                    props: Vec::new(),
                });
                element_lines.push(n);
            }
            Some("property") => {
                let Some(element) = elements.last_mut() else {
                    return Err(line_err(path, n, "property before any element"));
                };
                let ty = |t: Option<&str>| -> Result<Num> {
                    match t {
                        Some(t) => Num::from_ply_name(t).ok_or_else(|| {
                            line_err(path, n, format!("unknown property type \"{t}\""))
                        }),
                        None => Err(line_err(path, n, "property line is incomplete")),
                    }
                };
                let first = tok.next();
                let kind = if first == Some("list") {
                    let count_ty = ty(tok.next())?;
                    if !count_ty.is_int() {
                        return Err(line_err(
                            path,
                            n,
                            format!("list count type {} is not an integer", count_ty.ply_name()),
                        ));
                    }
                    PropKind::List(count_ty, ty(tok.next())?)
                } else {
                    PropKind::Scalar(ty(first)?)
                };
                let Some(name) = tok.next() else {
                    return Err(line_err(path, n, "property has no name"));
                };
                element.props.push(PlyProp {
                    name: name.to_string(),
                    kind,
                });
            }
            Some("end_header") => break n,
            Some(other) => {
                return Err(line_err(
                    path,
                    n,
                    format!("unknown header keyword \"{other}\""),
                ))
            }
        }
    };
    let Some(format) = format else {
        return Err(line_err(path, end_line, "header has no format line"));
    };
    let Some(vertex) = elements.iter().position(|e| e.name == "vertex") else {
        return Err(line_err(
            path,
            end_line,
            "header declares no vertex element",
        ));
    };
    let vline = element_lines.get(vertex).copied().unwrap_or(end_line);
    let mut xyz = [0; 3];
    if let Some(element) = elements.get(vertex) {
        for (slot, axis) in xyz.iter_mut().zip(["x", "y", "z"]) {
            let Some(i) = element.props.iter().position(|p| p.name == axis) else {
                return Err(line_err(
                    path,
                    vline,
                    format!("element vertex has no property {axis}"),
                ));
            };
            if let Some(PlyProp {
                kind: PropKind::List(..),
                ..
            }) = element.props.get(i)
            {
                return Err(line_err(
                    path,
                    vline,
                    format!("property {axis} of element vertex is a list"),
                ));
            }
            *slot = i;
        }
    }
    Ok(PlyHeader {
        format,
        elements,
        vertex,
        xyz,
    })
}

/// For each property of `element`, the coordinate it holds (0, 1, 2) if it is the vertex's.
fn coordinate_slots(header: &PlyHeader, index: usize, element: &PlyElement) -> Vec<Option<usize>> {
    (0..element.props.len())
        .map(|p| {
            if index == header.vertex {
                header.xyz.iter().position(|&i| i == p)
            } else {
                None
            }
        })
        .collect()
}

fn read_ply_ascii(header: &PlyHeader, lines: &mut Lines<'_>, path: &Path) -> Result<Vec<[f32; 3]>> {
    let mut points = Vec::new();
    for (index, element) in header.elements.iter().enumerate() {
        if element.props.is_empty() {
            continue;
        }
        let is_vertex = index == header.vertex;
        let slots = coordinate_slots(header, index, element);
        if is_vertex {
            let avail = lines.bytes.len().saturating_sub(lines.pos);
            points.reserve(bounded_capacity(
                element.count,
                2 * element.props.len(),
                avail,
            ));
        }
        let name = &element.name;
        for i in 0..element.count {
            let Some((n, text)) = lines.next_data(path)? else {
                return Err(line_err(
                    path,
                    lines.eof_line(),
                    format!("file ends after {i} of {} {name} elements", element.count),
                ));
            };
            let mut tok = text.split_ascii_whitespace();
            let mut p = [0f32; 3];
            for (prop, slot) in element.props.iter().zip(&slots) {
                let pname = &prop.name;
                let Some(t) = tok.next() else {
                    return Err(line_err(
                        path,
                        n,
                        format!("{name} {i}: line ends before property {pname}"),
                    ));
                };
                match prop.kind {
                    PropKind::Scalar(ty) => {
                        if let Some(&s) = slot.as_ref() {
                            let v = ty.parse_f32(t).ok_or_else(|| {
                                line_err(
                                    path,
                                    n,
                                    format!(
                                        "{name} {i}: bad number \"{t}\" for {} property {pname}",
                                        ty.ply_name()
                                    ),
                                )
                            })?;
                            if let Some(c) = p.get_mut(s) {
                                *c = v;
                            }
                        }
                    }
                    PropKind::List(count_ty, _) => {
                        let len = count_ty
                            .parse_int(t)
                            .and_then(|v| u64::try_from(v).ok())
                            .ok_or_else(|| {
                                line_err(
                                    path,
                                    n,
                                    format!("{name} {i}: bad list count \"{t}\" for {pname}"),
                                )
                            })?;
                        for k in 0..len {
                            if tok.next().is_none() {
                                return Err(line_err(
                                    path,
                                    n,
                                    format!(
                                        "{name} {i}: line ends after {k} of {len} items of list {pname}"
                                    ),
                                ));
                            }
                        }
                    }
                }
            }
            if let Some(extra) = tok.next() {
                return Err(line_err(
                    path,
                    n,
                    format!("{name} {i}: unexpected value \"{extra}\" after the last property"),
                ));
            }
            if is_vertex {
                points.push(p);
            }
        }
    }
    Ok(points)
}

fn read_ply_binary(
    header: &PlyHeader,
    bytes: &[u8],
    data_start: usize,
    big: bool,
    path: &Path,
) -> Result<Vec<[f32; 3]>> {
    let mut points = Vec::new();
    let mut pos = data_start;
    for (index, element) in header.elements.iter().enumerate() {
        if element.props.is_empty() {
            continue;
        }
        let is_vertex = index == header.vertex;
        let name = &element.name;
        let count = element.count;
        let avail = bytes.len().saturating_sub(pos);
        let fixed: Option<usize> = element
            .props
            .iter()
            .map(|p| match p.kind {
                PropKind::Scalar(ty) => Some(ty.size()),
                PropKind::List(..) => None,
            })
            .sum();
        if let Some(stride) = fixed {
            // Every element has the same size: check the whole block at once.
            let need = u128::from(count) * stride as u128;
            if need > avail as u128 {
                return Err(byte_err(
                    path,
                    pos,
                    format!(
                        "truncated data: element {name} needs {need} bytes ({count} × {stride}), \
                         the file has {avail} left"
                    ),
                ));
            }
            let need = need as usize; // <= avail, so it fits
            let block = bytes.get(pos..pos + need).unwrap_or_default();
            if is_vertex {
                let mut offsets = [0usize; 3];
                let mut types = [Num::F32; 3];
                let mut off = 0;
                for (p, prop) in element.props.iter().enumerate() {
                    if let PropKind::Scalar(ty) = prop.kind {
                        if let Some(s) = header.xyz.iter().position(|&i| i == p) {
                            offsets[s] = off;
                            types[s] = ty;
                        }
                        off += ty.size();
                    }
                }
                points.reserve(need / stride.max(1));
                for (i, chunk) in block.chunks_exact(stride.max(1)).enumerate() {
                    let mut pt = [0f32; 3];
                    for s in 0..3 {
                        pt[s] = chunk
                            .get(offsets[s]..)
                            .and_then(|b| types[s].read_f32(b, big))
                            .ok_or_else(|| {
                                byte_err(path, pos + i * stride, "internal: vertex out of range")
                            })?;
                    }
                    points.push(pt);
                }
            }
            pos += need;
            continue;
        }
        // Elements with lists: walk them one by one.
        let slots = coordinate_slots(header, index, element);
        let min_size: usize = element
            .props
            .iter()
            .map(|p| match p.kind {
                PropKind::Scalar(ty) | PropKind::List(ty, _) => ty.size(),
            })
            .sum();
        if is_vertex {
            points.reserve(bounded_capacity(count, min_size, avail));
        }
        for i in 0..count {
            let mut pt = [0f32; 3];
            for (prop, slot) in element.props.iter().zip(&slots) {
                let pname = &prop.name;
                let truncated = |need: u128, at: usize| {
                    byte_err(
                        path,
                        at,
                        format!(
                            "truncated data: {name} {i} of {count}, property {pname} needs \
                             {need} bytes, the file has {} left",
                            bytes.len().saturating_sub(at)
                        ),
                    )
                };
                match prop.kind {
                    PropKind::Scalar(ty) => {
                        let b = bytes
                            .get(pos..pos + ty.size())
                            .ok_or_else(|| truncated(ty.size() as u128, pos))?;
                        if let Some(&s) = slot.as_ref() {
                            if let (Some(c), Some(v)) = (pt.get_mut(s), ty.read_f32(b, big)) {
                                *c = v;
                            }
                        }
                        pos += ty.size();
                    }
                    PropKind::List(count_ty, item_ty) => {
                        let b = bytes
                            .get(pos..pos + count_ty.size())
                            .ok_or_else(|| truncated(count_ty.size() as u128, pos))?;
                        let len = count_ty.read_int(b, big).unwrap_or(0);
                        if len < 0 {
                            return Err(byte_err(
                                path,
                                pos,
                                format!("{name} {i}: negative list count {len} for {pname}"),
                            ));
                        }
                        pos += count_ty.size();
                        let need = len as u128 * item_ty.size() as u128;
                        if need > bytes.len().saturating_sub(pos) as u128 {
                            return Err(truncated(need, pos));
                        }
                        pos += need as usize;
                    }
                }
            }
            if is_vertex {
                points.push(pt);
            }
        }
    }
    Ok(points)
}

// ---------------------------------------------------------------------------------------------
// PCD

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum PcdData {
    Ascii,
    Binary,
    BinaryCompressed,
}

#[derive(Debug)]
struct PcdHeader {
    data: PcdData,
    points: u64,
    /// Per field: type and count.
    fields: Vec<(Num, u64)>,
    /// Indices of the x, y, z fields.
    xyz: [usize; 3],
}

impl PcdHeader {
    /// Bytes of one field of one point.
    fn field_size(&self, f: usize) -> u128 {
        self.fields
            .get(f)
            .map_or(0, |&(ty, count)| ty.size() as u128 * u128::from(count))
    }

    /// Bytes of one point, all fields.
    fn point_size(&self) -> u128 {
        (0..self.fields.len()).map(|f| self.field_size(f)).sum()
    }

    /// Bytes of the fields before field `f`, in one point.
    fn offset(&self, f: usize) -> u128 {
        (0..f).map(|g| self.field_size(g)).sum()
    }

    /// Types of x, y, z.
    fn xyz_types(&self) -> [Num; 3] {
        self.xyz
            .map(|f| self.fields.get(f).map_or(Num::F32, |&(ty, _)| ty))
    }
}

fn pcd_header(n: usize, data: &str) -> String {
    format!(
        "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\n\
         TYPE F F F\nCOUNT 1 1 1\nWIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\n\
         DATA {data}\n"
    )
}

fn parse_pcd_header(lines: &mut Lines<'_>, path: &Path) -> Result<PcdHeader> {
    let mut names: Option<(usize, Vec<String>)> = None;
    let mut sizes: Option<(usize, Vec<usize>)> = None;
    let mut types: Option<(usize, Vec<char>)> = None;
    let mut counts: Option<(usize, Vec<u64>)> = None;
    let mut width: Option<(usize, u64)> = None;
    let mut height: Option<(usize, u64)> = None;
    let mut npoints: Option<(usize, u64)> = None;
    let mut seen_version = false;
    let mut seen_viewpoint = false;
    let (data_line, data) = loop {
        let Some((n, text)) = lines.next_header(path, "DATA")? else {
            return Err(line_err(
                path,
                lines.eof_line(),
                "file ends in the header (no DATA line)",
            ));
        };
        let text = text.trim();
        if text.is_empty() || text.starts_with('#') {
            continue;
        }
        let mut tok = text.split_ascii_whitespace();
        let key = tok.next().unwrap_or_default();
        let values: Vec<&str> = tok.collect();
        let dup = |seen: bool| {
            if seen {
                Err(line_err(path, n, format!("second {key} line")))
            } else {
                Ok(())
            }
        };
        let one_int = || -> Result<u64> {
            match values.as_slice() {
                [v] => v
                    .parse::<u64>()
                    .map_err(|_| line_err(path, n, format!("bad {key} \"{v}\""))),
                _ => Err(line_err(path, n, format!("{key} needs exactly one value"))),
            }
        };
        match key {
            "VERSION" => {
                dup(seen_version)?;
                seen_version = true;
            }
            "FIELDS" | "COLUMNS" => {
                dup(names.is_some())?;
                if values.is_empty() {
                    return Err(line_err(path, n, format!("{key} names no fields")));
                }
                names = Some((n, values.iter().map(|v| v.to_string()).collect()));
            }
            "SIZE" => {
                dup(sizes.is_some())?;
                let mut parsed = Vec::with_capacity(values.len());
                for v in &values {
                    match v.parse::<usize>() {
                        Ok(s @ (1 | 2 | 4 | 8)) => parsed.push(s),
                        Ok(s) => {
                            return Err(line_err(path, n, format!("SIZE {s} is not 1, 2, 4 or 8")))
                        }
                        Err(_) => return Err(line_err(path, n, format!("bad SIZE \"{v}\""))),
                    }
                }
                sizes = Some((n, parsed));
            }
            "TYPE" => {
                dup(types.is_some())?;
                let mut parsed = Vec::with_capacity(values.len());
                for v in &values {
                    match *v {
                        "F" | "f" => parsed.push('F'),
                        "I" | "i" => parsed.push('I'),
                        "U" | "u" => parsed.push('U'),
                        _ => {
                            return Err(line_err(
                                path,
                                n,
                                format!("unknown TYPE \"{v}\" (expected F, I or U)"),
                            ))
                        }
                    }
                }
                types = Some((n, parsed));
            }
            "COUNT" => {
                dup(counts.is_some())?;
                let mut parsed = Vec::with_capacity(values.len());
                for v in &values {
                    parsed.push(
                        v.parse::<u64>()
                            .map_err(|_| line_err(path, n, format!("bad COUNT \"{v}\"")))?,
                    );
                }
                counts = Some((n, parsed));
            }
            "WIDTH" => {
                dup(width.is_some())?;
                width = Some((n, one_int()?));
            }
            "HEIGHT" => {
                dup(height.is_some())?;
                height = Some((n, one_int()?));
            }
            "POINTS" => {
                dup(npoints.is_some())?;
                npoints = Some((n, one_int()?));
            }
            "VIEWPOINT" => {
                dup(seen_viewpoint)?;
                seen_viewpoint = true;
                if values.len() != 7 {
                    return Err(line_err(
                        path,
                        n,
                        format!("VIEWPOINT needs 7 values, found {}", values.len()),
                    ));
                }
                if let Some(v) = values.iter().find(|v| v.parse::<f64>().is_err()) {
                    return Err(line_err(path, n, format!("bad VIEWPOINT value \"{v}\"")));
                }
            }
            "DATA" => {
                let data = match values.as_slice() {
                    ["ascii"] => PcdData::Ascii,
                    ["binary"] => PcdData::Binary,
                    ["binary_compressed"] => PcdData::BinaryCompressed,
                    _ => {
                        return Err(line_err(
                            path,
                            n,
                            format!(
                                "unknown DATA \"{}\" (expected ascii, binary or binary_compressed)",
                                values.join(" ")
                            ),
                        ))
                    }
                };
                break (n, data);
            }
            other => {
                return Err(line_err(
                    path,
                    n,
                    format!("unknown header keyword \"{other}\""),
                ))
            }
        }
    };

    let Some((names_line, names)) = names else {
        return Err(line_err(path, data_line, "header has no FIELDS line"));
    };
    let nf = names.len();
    let check_len = |what: &str, line: usize, len: usize| {
        if len == nf {
            Ok(())
        } else {
            Err(line_err(
                path,
                line,
                format!("{what} has {len} values but FIELDS names {nf} fields"),
            ))
        }
    };
    // Files before v0.7 may lack SIZE, TYPE and COUNT: PCL then assumes F 4 1.
    let (size_line, sizes) = sizes.unwrap_or((data_line, vec![4; nf]));
    check_len("SIZE", size_line, sizes.len())?;
    let (type_line, types) = types.unwrap_or((data_line, vec!['F'; nf]));
    check_len("TYPE", type_line, types.len())?;
    let (count_line, counts) = counts.unwrap_or((data_line, vec![1; nf]));
    check_len("COUNT", count_line, counts.len())?;

    let mut fields = Vec::with_capacity(nf);
    for ((name, &size), (&ty, &count)) in names.iter().zip(&sizes).zip(types.iter().zip(&counts)) {
        let num = match (ty, size) {
            ('F', 4) => Num::F32,
            ('F', 8) => Num::F64,
            ('I', 1) => Num::I8,
            ('I', 2) => Num::I16,
            ('I', 4) => Num::I32,
            ('I', 8) => Num::I64,
            ('U', 1) => Num::U8,
            ('U', 2) => Num::U16,
            ('U', 4) => Num::U32,
            ('U', 8) => Num::U64,
            _ => {
                return Err(line_err(
                    path,
                    type_line,
                    format!("field {name}: TYPE {ty} with SIZE {size} is not supported"),
                ))
            }
        };
        fields.push((num, count));
    }
    let mut xyz = [0; 3];
    for (slot, axis) in xyz.iter_mut().zip(["x", "y", "z"]) {
        let Some(i) = names.iter().position(|f| f == axis) else {
            return Err(line_err(path, names_line, format!("no field {axis}")));
        };
        let count = counts.get(i).copied().unwrap_or(1);
        if count != 1 {
            return Err(line_err(
                path,
                count_line,
                format!("field {axis} has COUNT {count}, expected 1"),
            ));
        }
        *slot = i;
    }

    let points = match (npoints, width, height) {
        (Some((pline, p)), w, h) => {
            if let Some((_, w)) = w {
                let h = h.map_or(1, |(_, h)| h);
                if u128::from(w) * u128::from(h) != u128::from(p) {
                    return Err(line_err(
                        path,
                        pline,
                        format!("POINTS {p} is not WIDTH {w} × HEIGHT {h}"),
                    ));
                }
            }
            p
        }
        (None, Some((wline, w)), h) => {
            let h = h.map_or(1, |(_, h)| h);
            w.checked_mul(h)
                .ok_or_else(|| line_err(path, wline, format!("WIDTH {w} × HEIGHT {h} overflows")))?
        }
        (None, None, _) => {
            return Err(line_err(
                path,
                data_line,
                "header has neither POINTS nor WIDTH",
            ))
        }
    };
    Ok(PcdHeader {
        data,
        points,
        fields,
        xyz,
    })
}

fn keep(p: &[f32; 3]) -> bool {
    !p.iter().any(|v| v.is_nan())
}

fn read_pcd_ascii(header: &PcdHeader, lines: &mut Lines<'_>, path: &Path) -> Result<Vec<[f32; 3]>> {
    let per_point: u128 = header.fields.iter().map(|&(_, c)| u128::from(c)).sum();
    // Index of each coordinate's value among a line's values.
    let positions: [u128; 3] = header.xyz.map(|f| {
        header
            .fields
            .iter()
            .take(f)
            .map(|&(_, c)| u128::from(c))
            .sum()
    });
    let types = header.xyz_types();
    let avail = lines.bytes.len().saturating_sub(lines.pos);
    let min_line = usize::try_from(per_point.saturating_mul(2)).unwrap_or(usize::MAX);
    let mut points = Vec::with_capacity(bounded_capacity(header.points, min_line, avail));
    let total = header.points;
    for i in 0..total {
        let Some((n, text)) = lines.next_data(path)? else {
            return Err(line_err(
                path,
                lines.eof_line(),
                format!("file ends after {i} of {total} points"),
            ));
        };
        let mut found: u128 = 0;
        let mut tokens = [""; 3];
        for (k, t) in text.split_ascii_whitespace().enumerate() {
            for (slot, &pos) in tokens.iter_mut().zip(&positions) {
                if k as u128 == pos {
                    *slot = t;
                }
            }
            found += 1;
        }
        if found != per_point {
            return Err(line_err(
                path,
                n,
                format!("point {i} has {found} values, the fields need {per_point}"),
            ));
        }
        let mut p = [0f32; 3];
        for ((c, t), (ty, axis)) in p
            .iter_mut()
            .zip(tokens)
            .zip(types.iter().zip(["x", "y", "z"]))
        {
            *c = ty.parse_f32(t).ok_or_else(|| {
                line_err(path, n, format!("point {i}: bad number \"{t}\" for {axis}"))
            })?;
        }
        if keep(&p) {
            points.push(p);
        }
    }
    Ok(points)
}

/// Checks that `avail` bytes hold `points` records of `size` bytes; returns the total.
fn check_block(
    path: &Path,
    at: usize,
    what: &str,
    points: u64,
    size: u128,
    avail: usize,
) -> Result<usize> {
    let need = u128::from(points) * size;
    if need > avail as u128 {
        return Err(byte_err(
            path,
            at,
            format!(
                "truncated {what}: expected {need} bytes ({points} points × {size} bytes), \
                 found {avail}"
            ),
        ));
    }
    Ok(need as usize) // <= avail
}

fn read_pcd_binary(
    header: &PcdHeader,
    bytes: &[u8],
    data_start: usize,
    path: &Path,
) -> Result<Vec<[f32; 3]>> {
    let avail = bytes.len().saturating_sub(data_start);
    let size = header.point_size();
    let need = check_block(path, data_start, "binary data", header.points, size, avail)?;
    let block = bytes.get(data_start..data_start + need).unwrap_or_default();
    let size = size as usize; // <= need or points == 0, both fit
    let offsets = header.xyz.map(|f| header.offset(f) as usize);
    let types = header.xyz_types();
    let mut points = Vec::with_capacity(need / size.max(1));
    for (i, chunk) in block.chunks_exact(size.max(1)).enumerate() {
        let mut p = [0f32; 3];
        for s in 0..3 {
            p[s] = chunk
                .get(offsets[s]..)
                .and_then(|b| types[s].read_f32(b, false))
                .ok_or_else(|| {
                    byte_err(path, data_start + i * size, "internal: field out of range")
                })?;
        }
        if keep(&p) {
            points.push(p);
        }
    }
    Ok(points)
}

fn read_pcd_compressed(
    header: &PcdHeader,
    bytes: &[u8],
    data_start: usize,
    path: &Path,
) -> Result<Vec<[f32; 3]>> {
    let avail = bytes.len().saturating_sub(data_start);
    let sizes = bytes
        .get(data_start..data_start + 8)
        .and_then(|b| Some((arr::<4>(b)?, arr::<4>(b.get(4..)?)?)));
    let Some((compressed, uncompressed)) = sizes else {
        return Err(byte_err(
            path,
            data_start,
            format!("truncated binary_compressed data: expected an 8-byte size header, found {avail} bytes"),
        ));
    };
    let compressed = u32::from_le_bytes(compressed) as usize;
    let uncompressed = u32::from_le_bytes(uncompressed) as usize;
    let start = data_start + 8;
    let left = bytes.len().saturating_sub(start);
    if compressed > left {
        return Err(byte_err(
            path,
            start,
            format!(
                "truncated binary_compressed data: expected {compressed} compressed bytes, found \
                 {left}"
            ),
        ));
    }
    let size = header.point_size();
    let expected = u128::from(header.points) * size;
    if expected != uncompressed as u128 {
        return Err(byte_err(
            path,
            data_start + 4,
            format!(
                "uncompressed size {uncompressed} is not {} points × {size} bytes = {expected}",
                header.points
            ),
        ));
    }
    let input = bytes.get(start..start + compressed).unwrap_or_default();
    let data = lzf_decompress(input, uncompressed).map_err(|(at, message)| {
        byte_err(
            path,
            start + at,
            format!("bad binary_compressed data: {message}"),
        )
    })?;
    // Field-major: all points' first field, then all points' second field, …
    let n = usize::try_from(header.points).unwrap_or(0); // n × size = uncompressed fits
    let bases = header.xyz.map(|f| header.offset(f) as usize * n);
    let types = header.xyz_types();
    let mut points = Vec::with_capacity(n);
    for i in 0..n {
        let mut p = [0f32; 3];
        for s in 0..3 {
            let at = bases[s] + i * types[s].size();
            p[s] = data
                .get(at..)
                .and_then(|b| types[s].read_f32(b, false))
                .ok_or_else(|| byte_err(path, start, "internal: field out of range"))?;
        }
        if keep(&p) {
            points.push(p);
        }
    }
    Ok(points)
}

/// LZF decompression (liblzf's format, as PCL writes it) of `input` into exactly `expected`
/// bytes. Errors carry the offset in `input` and what is wrong.
fn lzf_decompress(input: &[u8], expected: usize) -> std::result::Result<Vec<u8>, (usize, String)> {
    // A back-reference turns 3 input bytes into at most 264 output bytes.
    let mut out = Vec::with_capacity(expected.min(input.len().saturating_mul(88)));
    let mut ip = 0;
    while ip < input.len() {
        let at = ip;
        let ctrl = usize::from(input[ip]);
        ip += 1;
        if ctrl < 32 {
            let len = ctrl + 1;
            let lit = input
                .get(ip..ip + len)
                .ok_or_else(|| (at, format!("literal run of {len} bytes passes the end")))?;
            if out.len() + len > expected {
                return Err((at, format!("output exceeds the declared {expected} bytes")));
            }
            out.extend_from_slice(lit);
            ip += len;
        } else {
            let mut len = ctrl >> 5;
            if len == 7 {
                len += usize::from(
                    *input
                        .get(ip)
                        .ok_or_else(|| (at, "back-reference passes the end".to_string()))?,
                );
                ip += 1;
            }
            len += 2;
            let low = usize::from(
                *input
                    .get(ip)
                    .ok_or_else(|| (at, "back-reference passes the end".to_string()))?,
            );
            ip += 1;
            let back = ((ctrl & 0x1f) << 8) + low + 1;
            let Some(from) = out.len().checked_sub(back) else {
                return Err((
                    at,
                    format!("back-reference {back} bytes before the start of the output"),
                ));
            };
            if out.len() + len > expected {
                return Err((at, format!("output exceeds the declared {expected} bytes")));
            }
            for k in from..from + len {
                let b = out.get(k).copied().unwrap_or_default();
                out.push(b);
            }
        }
    }
    if out.len() != expected {
        return Err((
            input.len(),
            format!("decompressed to {} bytes, expected {expected}", out.len()),
        ));
    }
    Ok(out)
}
