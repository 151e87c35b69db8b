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
///
/// A JPEG or PNG whose data ends before its end marker (`EOI`, `IEND`) is an [`Error::Image`],
/// whatever the decoder would make of the part that is there; so is an empty (0-pixel) image.
/// An image larger than the kernels accept ([`crate::fallback::image::check_size`]) is refused
/// from its header, before any pixel is decoded.
pub fn decode_gray(bytes: &[u8], path: &Path) -> Result<GrayImage> {
    let img = decode(bytes, path)?;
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

/// Loads a mask file: 255 where any of the pixel's channels is non-zero at the file's own bit
/// depth (a 16-bit label of 1, a colour pixel with only blue = 1, an alpha-only pixel), 0
/// elsewhere. The same checks and errors as [`load_gray`]; converting to grey first would turn
/// small values into 0 and silently drop what they allow.
pub fn load_mask(path: &Path) -> Result<GrayImage> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let img = decode(&bytes, path)?;
    let (w, h) = (img.width(), img.height());
    let on = |any: bool| if any { 255u8 } else { 0 };
    let data: Vec<u8> = match img.color().channel_count() {
        1 => img.to_luma16().pixels().map(|p| on(p.0[0] != 0)).collect(),
        2 => img
            .to_luma_alpha16()
            .pixels()
            .map(|p| on(p.0.iter().any(|&v| v != 0)))
            .collect(),
        3 => img
            .to_rgb16()
            .pixels()
            .map(|p| on(p.0.iter().any(|&v| v != 0)))
            .collect(),
        _ => img
            .to_rgba16()
            .pixels()
            .map(|p| on(p.0.iter().any(|&v| v != 0)))
            .collect(),
    };
    Ok(GrayImage::new(w, h, data)?)
}

/// The decoded image, after the checks of [`decode_gray`].
fn decode(bytes: &[u8], path: &Path) -> Result<image::DynamicImage> {
    let bad = |message: String| Error::Image {
        path: path.into(),
        message,
    };
    if bytes.is_empty() {
        return Err(bad("the file is empty (0 bytes)".into()));
    }
    check_complete(bytes).map_err(bad)?;
    let header = image::ImageReader::new(std::io::Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| bad(e.to_string()))?;
    if let Ok((w, h)) = header.into_dimensions() {
        if w > 0 && h > 0 {
            crate::fallback::image::check_size(w, h).map_err(|e| bad(e.to_string()))?;
        }
    }
    let img = image::load_from_memory(bytes).map_err(|e| {
        // A decoder that runs out of bytes says only "failed to fill whole buffer".
        let short = matches!(&e, image::ImageError::IoError(io)
            if io.kind() == std::io::ErrorKind::UnexpectedEof);
        bad(if short {
            format!(
                "truncated: the file ({} bytes) ends before the pixel data its header declares",
                bytes.len()
            )
        } else {
            e.to_string()
        })
    })?;
    let (w, h) = (img.width(), img.height());
    if w == 0 || h == 0 {
        return Err(Error::Image {
            path: path.into(),
            message: format!("the image is empty ({w}x{h})"),
        });
    }
    Ok(img)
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

/// Checks that a JPEG or PNG stream reaches its end marker: decoders return the decoded part of
/// a truncated file (grey or black below the cut) without an error. Other formats pass.
fn check_complete(b: &[u8]) -> std::result::Result<(), String> {
    if b.starts_with(&[0xFF, 0xD8]) {
        check_jpeg(b)
    } else if b.starts_with(b"\x89PNG\r\n\x1a\n") {
        check_png(b)
    } else {
        Ok(())
    }
}

fn truncated(kind: &str, len: usize, what: &str) -> String {
    format!("truncated {kind}: the data ends at byte {len}, before {what}")
}

/// Walks the JPEG's segments and scans up to the end-of-image marker.
fn check_jpeg(b: &[u8]) -> std::result::Result<(), String> {
    let end = |what: &str| truncated("JPEG", b.len(), what);
    let mut i = 2;
    // The frame's size (a Huffman-coded SOF) and the bytes of entropy-coded data seen.
    let mut frame: Option<(u32, u32)> = None;
    let mut scan_bytes = 0usize;
    loop {
        match b.get(i) {
            None => return Err(end("the end-of-image marker")),
            Some(0xFF) => {}
            Some(_) => return Err(format!("corrupt JPEG: no marker at byte {i}")),
        }
        while b.get(i) == Some(&0xFF) {
            i += 1;
        }
        let Some(&m) = b.get(i) else {
            return Err(end("the end-of-image marker"));
        };
        i += 1;
        match m {
            0xD9 => return check_jpeg_data(frame, scan_bytes),
            0x01 | 0xD0..=0xD8 => continue,
            _ => {}
        }
        let (Some(&hi), Some(&lo)) = (b.get(i), b.get(i + 1)) else {
            return Err(end("the end of a segment"));
        };
        let len = usize::from(u16::from_be_bytes([hi, lo]));
        if len < 2 {
            return Err(format!("corrupt JPEG: segment length {len} at byte {i}"));
        }
        // SOF0 to SOF3 (baseline, extended, progressive, lossless; Huffman-coded): P, Y, X.
        if (0xC0..=0xC3).contains(&m) && frame.is_none() {
            if let Some(h) = b.get(i + 2..i + 7) {
                let rows = u32::from(u16::from_be_bytes([h[1], h[2]]));
                let cols = u32::from(u16::from_be_bytes([h[3], h[4]]));
                frame = Some((cols, rows));
            }
        }
        i += len;
        if i > b.len() {
            return Err(end("the end of a segment"));
        }
        if m == 0xDA {
            // Entropy-coded data: 0xFF is followed by a stuffed 0x00 or a restart marker until
            // the next marker.
            let start = i;
            loop {
                match (b.get(i), b.get(i + 1)) {
                    (Some(0xFF), Some(&n)) if n != 0x00 && !(0xD0..=0xD7).contains(&n) => break,
                    (Some(_), Some(_)) => i += 1,
                    _ => return Err(end("the end of the image data")),
                }
            }
            scan_bytes += i - start;
        }
    }
}

/// A Huffman-coded JPEG spends at least one bit on every 8x8 block of its first component
/// (the DC code of a block is at least one bit long, in baseline and progressive scans alike):
/// entropy-coded data shorter than a bit per block cannot hold the frame the header declares
/// (the decoder would fill the rest with grey and say nothing).
fn check_jpeg_data(
    frame: Option<(u32, u32)>,
    scan_bytes: usize,
) -> std::result::Result<(), String> {
    let Some((w, h)) = frame else {
        return Ok(());
    };
    let blocks = u64::from(w.div_ceil(8)) * u64::from(h.div_ceil(8));
    let need = blocks.div_ceil(8);
    if (scan_bytes as u64) < need {
        return Err(format!(
            "corrupt JPEG: {scan_bytes} bytes of image data cannot hold the {w}x{h} pixels its \
             header declares (at least {need})"
        ));
    }
    Ok(())
}

/// Walks the PNG's chunks up to `IEND`.
fn check_png(b: &[u8]) -> std::result::Result<(), String> {
    let mut i = 8usize;
    loop {
        let Some(head) = b.get(i..i + 8) else {
            return Err(truncated("PNG", b.len(), "the IEND chunk"));
        };
        let len = u32::from_be_bytes([head[0], head[1], head[2], head[3]]) as usize;
        let end = i.saturating_add(12).saturating_add(len);
        if end > b.len() {
            let kind = String::from_utf8_lossy(&head[4..8]).into_owned();
            return Err(truncated(
                "PNG",
                b.len(),
                &format!("the end of chunk {kind}"),
            ));
        }
        if &head[4..8] == b"IEND" {
            return Ok(());
        }
        i = end;
    }
}

#[cfg(test)]
mod mask_tests {
    use super::*;

    #[test]
    fn a_mask_counts_any_non_zero_channel_at_its_own_depth() {
        let dir = std::env::temp_dir().join(format!("aerograsp-mask-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("scratch");
        let want = [0u8, 255, 255, 0];
        // 16-bit grey labels 0, 1, 65535, 0: grey conversion would give 0, 0, 255, 0.
        let p16 = dir.join("labels16.png");
        image::ImageBuffer::<image::Luma<u16>, _>::from_raw(2, 2, vec![0u16, 1, 65535, 0])
            .expect("buffer")
            .save(&p16)
            .expect("write");
        // RGB with only blue = 1 in the second pixel, only red = 200 in the third.
        let prgb = dir.join("blue.png");
        image::RgbImage::from_raw(2, 2, vec![0, 0, 0, 0, 0, 1, 200, 0, 0, 0, 0, 0])
            .expect("buffer")
            .save(&prgb)
            .expect("write");
        // RGBA: alpha alone in the second pixel, green alone in the third.
        let prgba = dir.join("alpha.png");
        image::RgbaImage::from_raw(2, 2, vec![0, 0, 0, 0, 0, 0, 0, 3, 0, 9, 0, 0, 0, 0, 0, 0])
            .expect("buffer")
            .save(&prgba)
            .expect("write");
        // 8-bit grey 0, 1, 7, 0.
        let p8 = dir.join("grey8.png");
        image::GrayImage::from_raw(2, 2, vec![0, 1, 7, 0])
            .expect("buffer")
            .save(&p8)
            .expect("write");
        for p in [&p16, &prgb, &prgba, &p8] {
            let m = load_mask(p).expect("mask");
            assert_eq!((m.width(), m.height()), (2, 2));
            assert_eq!(m.data(), &want, "{}", p.display());
        }
        assert_eq!(load_gray(&p16).expect("grey").data(), &[0, 0, 255, 0]);
        // A cut file is the same error as for an image.
        let bytes = std::fs::read(&p8).expect("read");
        let cut = dir.join("cut.png");
        std::fs::write(&cut, &bytes[..bytes.len() / 2]).expect("write");
        let e = load_mask(&cut).expect_err("cut");
        assert!(e.to_string().contains("cut.png"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}

#[cfg(test)]
mod damaged_tests {
    use super::*;

    #[test]
    fn an_empty_or_cut_file_says_so() {
        let p = Path::new("x.pgm");
        let msg = |bytes: &[u8]| match decode_gray(bytes, p) {
            Err(e) => e.to_string(),
            Ok(_) => panic!("decoded"),
        };
        assert!(
            msg(b"").contains("x.pgm: the file is empty (0 bytes)"),
            "{}",
            msg(b"")
        );
        // A P5 header of 8x4 with 10 of its 32 pixels.
        let mut cut = b"P5 8 4 255\n".to_vec();
        cut.extend([7u8; 10]);
        let m = msg(&cut);
        assert!(
            m.contains(
                "truncated: the file (21 bytes) ends before the pixel data its header declares"
            ),
            "{m}"
        );
        // The whole image decodes.
        cut.extend([7u8; 22]);
        assert_eq!(decode_gray(&cut, p).map(|g| g.width()).ok(), Some(8));
    }
}
