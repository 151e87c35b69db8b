//! Reading and writing 8-bit grey images (PNG, JPEG, PNM, BMP, TIFF), with errors that name the
//! file.

use std::path::Path;

use crate::fallback::GrayImage;
use crate::{Error, Result};

/// Loads an image file as 8-bit grey. Colour images are converted with OpenCV's ITU-R 601
/// fixed-point weights (alpha is ignored); 16-bit images are scaled to 8 bits.
pub fn load_gray(path: &Path) -> Result<GrayImage> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    decode_gray(&bytes, path)
}

/// Decodes an image held in memory as 8-bit grey, like [`load_gray`]; `path` names it in errors.
pub fn decode_gray(bytes: &[u8], path: &Path) -> Result<GrayImage> {
    let img = image::load_from_memory(bytes).map_err(|e| Error::Image {
        path: path.into(),
        message: e.to_string(),
    })?;
    let (w, h) = (img.width(), img.height());
    let gray = match img {
        image::DynamicImage::ImageLuma8(g) => GrayImage::new(w, h, g.into_raw()),
        other if other.color().channel_count() <= 2 => {
            GrayImage::new(w, h, other.to_luma8().into_raw())
        }
        other => GrayImage::from_rgb8(w, h, &other.to_rgb8().into_raw()),
    }?;
    Ok(gray)
}

/// Writes an 8-bit grey image; the format follows the extension (PNG, PGM, …).
pub fn save_gray(img: &GrayImage, path: &Path) -> Result<()> {
    let buf = image::GrayImage::from_raw(img.width(), img.height(), img.data().to_vec())
        .ok_or_else(|| Error::Image {
            path: path.into(),
            message: "buffer size mismatch".into(),
        })?;
    buf.save(path).map_err(|e| Error::Image {
        path: path.into(),
        message: e.to_string(),
    })
}
