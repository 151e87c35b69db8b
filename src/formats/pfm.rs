//! PFM float images (Middlebury's ground-truth disparities).

use std::path::Path;

use crate::{Error, Result};

/// A float image, row-major from the top row: e.g. a ground-truth disparity map.
#[derive(Clone, Debug, PartialEq)]
pub struct FloatImage {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Values, row-major, top row first; `inf` marks unknown values in Middlebury maps.
    pub data: Vec<f32>,
}

/// Reads a single-channel PFM file (`Pf`; scale < 0 little endian, > 0 big endian; rows stored
/// bottom first, returned top first), as Middlebury's ground-truth disparities.
pub fn read_pfm(path: &Path) -> Result<FloatImage> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    parse_pfm(&bytes, path)
}

/// Parses PFM bytes, like [`read_pfm`]; `path` names the data in errors.
pub fn parse_pfm(bytes: &[u8], path: &Path) -> Result<FloatImage> {
    let bad = |m: &str| Error::Image {
        path: path.into(),
        message: format!("bad PFM: {m}"),
    };
    // Header: three whitespace-separated tokens lines: "Pf", "W H", "scale", then one byte.
    let mut pos = 0;
    let mut tokens = Vec::new();
    while tokens.len() < 4 {
        while pos < bytes.len() && bytes[pos].is_ascii_whitespace() {
            pos += 1;
        }
        let start = pos;
        while pos < bytes.len() && !bytes[pos].is_ascii_whitespace() {
            pos += 1;
        }
        if start == pos {
            return Err(bad("truncated header"));
        }
        tokens.push(String::from_utf8_lossy(&bytes[start..pos]).into_owned());
    }
    pos += 1; // the single whitespace byte after the scale
    if tokens[0] != "Pf" {
        return Err(bad(&format!(
            "expected 'Pf' (one channel), found '{}'",
            tokens[0]
        )));
    }
    let width: u32 = tokens[1].parse().map_err(|_| bad("width"))?;
    let height: u32 = tokens[2].parse().map_err(|_| bad("height"))?;
    let scale: f32 = tokens[3].parse().map_err(|_| bad("scale"))?;
    let n = width as usize * height as usize;
    let body = bytes
        .get(pos..pos + 4 * n)
        .ok_or_else(|| bad("truncated data"))?;
    let mut data = vec![0f32; n];
    for (row, chunk) in body.chunks_exact(4 * width as usize).enumerate() {
        let dst = (height as usize - 1 - row) * width as usize;
        for (i, b) in chunk.chunks_exact(4).enumerate() {
            let raw = [b[0], b[1], b[2], b[3]];
            data[dst + i] = if scale < 0.0 {
                f32::from_le_bytes(raw)
            } else {
                f32::from_be_bytes(raw)
            };
        }
    }
    Ok(FloatImage {
        width,
        height,
        data,
    })
}
