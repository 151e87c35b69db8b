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
    if width == 0 || height == 0 {
        return Err(bad(&format!("empty image ({width}x{height})")));
    }
    // The sizes come from the file: checked, and the body must be there before anything is
    // allocated for it.
    let n = (width as usize)
        .checked_mul(height as usize)
        .ok_or_else(|| bad("image too large"))?;
    let body = n
        .checked_mul(4)
        .and_then(|len| pos.checked_add(len))
        .and_then(|end| bytes.get(pos..end))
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

#[cfg(test)]
mod tests {
    use super::*;

    fn message(bytes: &[u8]) -> String {
        match parse_pfm(bytes, Path::new("d.pfm")) {
            Err(Error::Image { path, message }) => {
                assert_eq!(path, Path::new("d.pfm"));
                message
            }
            other => panic!("{other:?}"),
        }
    }

    /// Found by `cargo fuzz run pfm` (the crash input as found): a width of 0 reached
    /// `chunks_exact(0)`, which panics.
    #[test]
    fn fuzz_zero_width_is_a_typed_error() {
        assert_eq!(message(b"Pf\n0\n 0\n-0\np"), "bad PFM: empty image (0x0)");
        assert_eq!(message(b"Pf\n0 3\n-1\n"), "bad PFM: empty image (0x3)");
        assert_eq!(message(b"Pf\n3 0\n-1\n"), "bad PFM: empty image (3x0)");
    }

    /// The largest sizes: `4 * width * height` must not overflow, and nothing is allocated
    /// before the data is known to be there.
    #[test]
    fn huge_sizes_are_truncated_data() {
        let max = u32::MAX;
        assert_eq!(
            message(format!("Pf\n{max} {max}\n-1\n").as_bytes()),
            "bad PFM: truncated data"
        );
    }

    #[test]
    fn small_image_reads_bottom_row_first() {
        let mut bytes = b"Pf\n2 2\n-1.0\n".to_vec();
        for v in [1.0f32, 2.0, 3.0, 4.0] {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
        let img = parse_pfm(&bytes, Path::new("d.pfm")).unwrap();
        assert_eq!((img.width, img.height), (2, 2));
        assert_eq!(img.data, vec![3.0, 4.0, 1.0, 2.0]);
    }
}
