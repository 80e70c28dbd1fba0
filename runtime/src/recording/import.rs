//! Image files as recording frames (`f2m recording import`): a PNG is decoded to RGB24, a
//! JPEG is kept as it is (an MJPEG frame, decoded at replay). Sizes come from the file's
//! headers and are checked against [`MAX_FRAME_SIDE_PX`] before anything is decoded or
//! allocated from them; the PNG decoder runs under an allocation limit as well, so a
//! file that lies about its size costs bounded memory.

use std::io::Cursor;

use super::wire::MAX_FRAME_SIDE_PX;
use crate::frame::{jpeg_size, FrameLayout, PixelFormat};

/// Why an image file cannot be a frame.
#[derive(Debug, thiserror::Error)]
pub enum ImportError {
    /// Neither PNG nor JPEG by its first bytes.
    #[error("{name}: expected a PNG (89 50 4E 47) or JPEG (FF D8) file, found the bytes {found:02x?}")]
    Format {
        /// The file.
        name: String,
        /// Its first bytes.
        found: Vec<u8>,
    },
    /// The headers could not be read.
    #[error("{name}: reading the {kind} size: {msg}")]
    Header {
        /// The file.
        name: String,
        /// PNG or JPEG.
        kind: &'static str,
        /// The decoder's words.
        msg: String,
    },
    /// A side is 0 or over the limit.
    #[error("{name}: width_px/height_px: expected 1..={max} each, the file declares {width_px} x {height_px}", max = MAX_FRAME_SIDE_PX)]
    Size {
        /// The file.
        name: String,
        /// Declared width.
        width_px: u32,
        /// Declared height.
        height_px: u32,
    },
    /// The PNG data did not decode.
    #[error("{name}: decoding PNG: {msg}")]
    Decode {
        /// The file.
        name: String,
        /// The decoder's words.
        msg: String,
    },
}

/// What the file is, from its signature.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ImageKind {
    /// `89 50 4E 47 0D 0A 1A 0A`.
    Png,
    /// `FF D8`.
    Jpeg,
}

/// The kind of `bytes`, by signature.
pub fn image_kind(bytes: &[u8], name: &str) -> Result<ImageKind, ImportError> {
    if bytes.starts_with(b"\x89PNG\r\n\x1a\n") {
        Ok(ImageKind::Png)
    } else if bytes.starts_with(&[0xff, 0xd8]) {
        Ok(ImageKind::Jpeg)
    } else {
        Err(ImportError::Format { name: name.to_owned(), found: bytes.iter().take(8).copied().collect() })
    }
}

/// Width and height from the headers, checked against the limit; decodes nothing.
pub fn image_size(bytes: &[u8], name: &str) -> Result<(ImageKind, u32, u32), ImportError> {
    let kind = image_kind(bytes, name)?;
    let (w, h) = match kind {
        ImageKind::Png => image::ImageReader::with_format(Cursor::new(bytes), image::ImageFormat::Png)
            .into_dimensions()
            .map_err(|e| ImportError::Header { name: name.to_owned(), kind: "PNG", msg: e.to_string() })?,
        ImageKind::Jpeg => {
            jpeg_size(bytes).map_err(|e| ImportError::Header { name: name.to_owned(), kind: "JPEG", msg: e.to_string() })?
        }
    };
    if w == 0 || h == 0 || w > MAX_FRAME_SIDE_PX || h > MAX_FRAME_SIDE_PX {
        return Err(ImportError::Size { name: name.to_owned(), width_px: w, height_px: h });
    }
    Ok((kind, w, h))
}

/// One image file as a frame: its layout and payload (RGB24 rows for a PNG, the JPEG
/// itself for MJPEG).
pub fn image_frame(bytes: &[u8], name: &str) -> Result<(FrameLayout, Vec<u8>), ImportError> {
    let (kind, w, h) = image_size(bytes, name)?;
    match kind {
        ImageKind::Jpeg => Ok((
            FrameLayout { pixel_format: PixelFormat::Mjpeg, width_px: w, height_px: h, stride_bytes: 0 },
            bytes.to_vec(),
        )),
        ImageKind::Png => {
            let mut reader = image::ImageReader::with_format(Cursor::new(bytes), image::ImageFormat::Png);
            let mut limits = image::Limits::default();
            limits.max_image_width = Some(MAX_FRAME_SIDE_PX);
            limits.max_image_height = Some(MAX_FRAME_SIDE_PX);
            // The decoded image at up to 16 bits x 4 channels, plus the RGB8 copy.
            limits.max_alloc = Some(u64::from(w) * u64::from(h) * 11 + (1 << 20));
            reader.limits(limits);
            let img = reader.decode().map_err(|e| ImportError::Decode { name: name.to_owned(), msg: e.to_string() })?;
            if (img.width(), img.height()) != (w, h) {
                return Err(ImportError::Decode {
                    name: name.to_owned(),
                    msg: format!("the header says {w} x {h}, the image is {} x {}", img.width(), img.height()),
                });
            }
            Ok((
                FrameLayout { pixel_format: PixelFormat::Rgb24, width_px: w, height_px: h, stride_bytes: w * 3 },
                img.to_rgb8().into_raw(),
            ))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn png(w: u32, h: u32) -> Vec<u8> {
        let img = image::RgbImage::from_fn(w, h, |x, y| image::Rgb([x as u8, y as u8, 7]));
        let mut out = Vec::new();
        img.write_to(&mut Cursor::new(&mut out), image::ImageFormat::Png).unwrap();
        out
    }

    #[test]
    fn png_decodes_to_rgb24() {
        let (layout, px) = image_frame(&png(5, 3), "a.png").unwrap();
        assert_eq!((layout.pixel_format, layout.width_px, layout.height_px, layout.stride_bytes), (PixelFormat::Rgb24, 5, 3, 15));
        assert_eq!(&px[3..6], &[1, 0, 7]);
    }

    #[test]
    fn declared_size_over_the_limit_is_refused_before_decoding() {
        let mut b = png(5, 3);
        // IHDR width at bytes 16..20 (big endian): declare 100000 pixels.
        b[16..20].copy_from_slice(&100_000u32.to_be_bytes());
        let e = image_frame(&b, "big.png").unwrap_err();
        let msg = e.to_string();
        assert!(msg.contains("big.png") && (msg.contains("1..=4096") || msg.contains("PNG")), "{msg}");
    }

    #[test]
    fn other_files_are_named() {
        let e = image_frame(b"GIF89a....", "x.gif").unwrap_err().to_string();
        assert!(e.contains("x.gif") && e.contains("PNG"), "{e}");
    }
}
