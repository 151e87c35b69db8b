//! Point-cloud files: PLY ([`ply`]: ASCII, binary little- and big-endian) and PCD ([`pcd`]:
//! PCL 1.x, headers v0.5 to v0.7, `DATA ascii`, `binary` and `binary_compressed`, the last
//! decompressed by the `lzf` module).
//!
//! Only positions are read: the `x`, `y` and `z` properties of a PLY `vertex` element or the
//! `x`, `y` and `z` fields of a PCD file, in any numeric type, converted to `f32`. Everything
//! else (normals, colour, confidence, faces, padding, fields with `COUNT` > 1) is parsed and
//! skipped. Every point is kept as stored, NaN and infinite coordinates (the holes of organised
//! PCD clouds) included, as PCL's readers do; [`PointCloud::retain_finite`] drops them, and
//! every command does so once, saying how many on stderr.
//!
//! Errors name the file and where the problem is: `line N` for headers and text data, `byte N`
//! for binary data (see [`Error::Cloud`]). No input makes the readers panic, and declared counts
//! are never trusted for allocation beyond what the file's size can hold.
//!
//! Writers build the whole file in memory, write it to a temporary file in the target's
//! directory and rename it into place, so a failed write leaves any existing file untouched and
//! never leaves a truncated output behind.

mod lzf;
pub mod pcd;
pub mod ply;

use std::fmt::Write as _;
use std::path::Path;

use super::write_atomic;
use crate::geometry::PointCloud;
use crate::{Error, Result};

pub use pcd::{parse_pcd, read_pcd, write_pcd, write_pcd_ascii};
pub use ply::{parse_ply, read_ply, write_ply, write_ply_ascii};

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

/// Refuses text data after the last element the header declares (blank lines are fine): a
/// count written too low would otherwise drop the rest without a word.
fn check_text_end(lines: &mut Lines<'_>, path: &Path, declared: &str) -> Result<()> {
    match lines.next_data(path)? {
        Some((n, _)) => Err(line_err(
            path,
            n,
            format!("data after the {declared} that the header declares (is a count too low?)"),
        )),
        None => Ok(()),
    }
}

/// Refuses bytes after the binary data the header declares, other than ASCII white space (a
/// final newline): see [`check_text_end`].
fn check_binary_end(bytes: &[u8], end: usize, path: &Path, declared: &str) -> Result<()> {
    let rest = bytes.get(end..).unwrap_or_default();
    if rest.iter().all(u8::is_ascii_whitespace) {
        return Ok(());
    }
    Err(byte_err(
        path,
        end,
        format!(
            "{} bytes after the {declared} that the header declares (is a count too low?)",
            rest.len()
        ),
    ))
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
