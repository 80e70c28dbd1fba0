//! Camera frames as captured: pixel formats and their conversion to packed RGB8.
//!
//! Contract:
//! - A frame is `width_px` x `height_px` pixels in one [`PixelFormat`]. Raw formats
//!   (YUYV, GREY, RGB24) are stored row by row, `stride_bytes` apart (V4L2's
//!   `bytesperline`, at least `width_px * bytes_per_pixel`); the last row needs only its
//!   pixel bytes. MJPEG is one JPEG image (with or without Huffman tables, as UVC
//!   cameras send it); `stride_bytes` is 0.
//! - [`to_rgb8`] writes packed RGB8 (`width_px * height_px * 3` bytes, no padding, top row
//!   first) into a caller buffer. YUYV uses BT.601 limited range ("studio swing", V4L2's
//!   default for YUYV) in the same 20-bit fixed point as OpenCV's
//!   `cv2.COLOR_YUV2RGB_YUYV`, so the two agree bit for bit.
//! - [`from_rgb8`] is the inverse for the raw formats (GREY full-range, YUYV
//!   limited-range BT.601), as the synthetic renderer writes its frames.
//! - Raw conversions allocate nothing and build `no_std`; MJPEG decoding needs the
//!   `std` feature (zune-jpeg, which keeps its own scratch buffers).

use core::fmt;

/// V4L2's `v4l2_fourcc(a, b, c, d)`: `a | b << 8 | c << 16 | d << 24`.
pub const fn fourcc(code: &[u8; 4]) -> u32 {
    (code[0] as u32) | (code[1] as u32) << 8 | (code[2] as u32) << 16 | (code[3] as u32) << 24
}

/// The pixel formats the capture path and the recordings know.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum PixelFormat {
    /// `V4L2_PIX_FMT_YUYV`: packed 4:2:2, bytes `Y0 U Y1 V` per pixel pair.
    Yuyv,
    /// `V4L2_PIX_FMT_GREY`: 8-bit luma.
    Grey,
    /// `V4L2_PIX_FMT_RGB24` (fourcc `RGB3`): bytes `R G B` per pixel.
    Rgb24,
    /// `V4L2_PIX_FMT_MJPEG`: one JPEG image per frame.
    Mjpeg,
}

impl PixelFormat {
    /// Every format, in fourcc order of this list.
    pub const ALL: [PixelFormat; 4] = [Self::Yuyv, Self::Grey, Self::Rgb24, Self::Mjpeg];

    /// The V4L2 fourcc code (as stored, little-endian, in recordings).
    pub const fn fourcc(self) -> u32 {
        match self {
            Self::Yuyv => fourcc(b"YUYV"),
            Self::Grey => fourcc(b"GREY"),
            Self::Rgb24 => fourcc(b"RGB3"),
            Self::Mjpeg => fourcc(b"MJPG"),
        }
    }

    /// The format with this V4L2 fourcc, if it is one of ours.
    pub fn from_fourcc(code: u32) -> Option<Self> {
        Self::ALL.into_iter().find(|f| f.fourcc() == code)
    }

    /// A short name: `YUYV`, `GREY`, `RGB24`, `MJPEG`.
    pub const fn name(self) -> &'static str {
        match self {
            Self::Yuyv => "YUYV",
            Self::Grey => "GREY",
            Self::Rgb24 => "RGB24",
            Self::Mjpeg => "MJPEG",
        }
    }

    /// The format named `name` (case-insensitive; `RGB3` and `MJPG` also accepted).
    pub fn from_name(name: &str) -> Option<Self> {
        let n = name.as_bytes();
        Self::ALL.into_iter().find(|f| {
            f.name().as_bytes().eq_ignore_ascii_case(n)
                || f.fourcc().to_le_bytes().eq_ignore_ascii_case(n)
        })
    }

    /// Bytes per pixel of a raw format; `None` for MJPEG.
    pub const fn bytes_per_pixel(self) -> Option<u32> {
        match self {
            Self::Yuyv => Some(2),
            Self::Grey => Some(1),
            Self::Rgb24 => Some(3),
            Self::Mjpeg => None,
        }
    }
}

impl fmt::Display for PixelFormat {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Geometry of one frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FrameLayout {
    pub pixel_format: PixelFormat,
    pub width_px: u32,
    pub height_px: u32,
    /// Bytes from one row to the next for raw formats; 0 for MJPEG.
    pub stride_bytes: u32,
}

/// Why a frame's layout or payload does not hold a frame.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum LayoutError {
    #[error("frame width_px/height_px: expected both > 0, found {width_px} x {height_px}")]
    Empty { width_px: u32, height_px: u32 },
    #[error("YUYV frame width_px: expected an even number, found {width_px}")]
    OddYuyvWidth { width_px: u32 },
    #[error("{pixel_format} frame stride_bytes: expected at least {min} (width_px x bytes per pixel), found {found}")]
    Stride {
        pixel_format: PixelFormat,
        min: u64,
        found: u32,
    },
    #[error("MJPEG frame stride_bytes: expected 0, found {found}")]
    MjpegStride { found: u32 },
    #[error("{pixel_format} frame payload: expected at least {min} bytes for {width_px} x {height_px} at stride {stride_bytes}, found {found}")]
    Payload {
        pixel_format: PixelFormat,
        width_px: u32,
        height_px: u32,
        stride_bytes: u32,
        min: u64,
        found: usize,
    },
    #[error("MJPEG frame payload: expected a JPEG image, found an empty payload")]
    EmptyJpeg,
}

impl FrameLayout {
    /// Bytes of packed RGB8 for this frame (`width_px * height_px * 3`).
    pub fn rgb8_len(&self) -> usize {
        (self.width_px as usize)
            .saturating_mul(self.height_px as usize)
            .saturating_mul(3)
    }

    /// The least payload length this layout needs (1 for MJPEG).
    pub fn min_payload_len(&self) -> u64 {
        match self.pixel_format.bytes_per_pixel() {
            Some(bpp) => {
                let row = u64::from(self.width_px) * u64::from(bpp);
                u64::from(self.stride_bytes) * u64::from(self.height_px.saturating_sub(1)) + row
            }
            None => 1,
        }
    }

    /// Checks that the layout is self-consistent and that `payload_len` bytes hold it.
    pub fn check(&self, payload_len: usize) -> Result<(), LayoutError> {
        let (w, h) = (self.width_px, self.height_px);
        if w == 0 || h == 0 {
            return Err(LayoutError::Empty {
                width_px: w,
                height_px: h,
            });
        }
        match self.pixel_format.bytes_per_pixel() {
            Some(bpp) => {
                if self.pixel_format == PixelFormat::Yuyv && w % 2 != 0 {
                    return Err(LayoutError::OddYuyvWidth { width_px: w });
                }
                let row = u64::from(w) * u64::from(bpp);
                if u64::from(self.stride_bytes) < row {
                    return Err(LayoutError::Stride {
                        pixel_format: self.pixel_format,
                        min: row,
                        found: self.stride_bytes,
                    });
                }
                let min = self.min_payload_len();
                if (payload_len as u64) < min {
                    return Err(LayoutError::Payload {
                        pixel_format: self.pixel_format,
                        width_px: w,
                        height_px: h,
                        stride_bytes: self.stride_bytes,
                        min,
                        found: payload_len,
                    });
                }
            }
            None => {
                if self.stride_bytes != 0 {
                    return Err(LayoutError::MjpegStride {
                        found: self.stride_bytes,
                    });
                }
                if payload_len == 0 {
                    return Err(LayoutError::EmptyJpeg);
                }
            }
        }
        Ok(())
    }
}

/// Why [`to_rgb8`] failed.
#[derive(Debug, thiserror::Error)]
pub enum ConvertError {
    #[error(transparent)]
    Layout(#[from] LayoutError),
    #[error("RGB8 output buffer: expected {expected} bytes ({width_px} x {height_px} x 3), found {found}")]
    OutputLen {
        width_px: u32,
        height_px: u32,
        expected: usize,
        found: usize,
    },
    #[cfg(feature = "std")]
    #[error("MJPEG payload: JPEG decoding failed: {0}")]
    Jpeg(String),
    #[error("MJPEG payload: expected a {expected_w} x {expected_h} image, the JPEG is {found_w} x {found_h}")]
    JpegSize {
        expected_w: u32,
        expected_h: u32,
        found_w: u32,
        found_h: u32,
    },
    #[error("MJPEG payload: decoding needs the `std` feature")]
    NoJpegDecoder,
}

// OpenCV's BT.601 limited-range YUV -> RGB constants (`color_yuv.simd.hpp`), 20-bit.
const CY: i32 = 1_220_542;
const CUB: i32 = 2_116_026;
const CUG: i32 = -409_993;
const CVG: i32 = -852_492;
const CVR: i32 = 1_673_527;
const SHIFT: u32 = 20;
const HALF: i32 = 1 << (SHIFT - 1);

#[inline]
fn sat_u8(x: i32) -> u8 {
    x.clamp(0, 255) as u8
}

/// One pixel pair `Y0 U Y1 V` -> two RGB pixels (`q` 4 bytes, `o` 6 bytes).
#[inline]
fn yuyv_pair(q: &[u8], o: &mut [u8]) {
    if let (&[y0, u, y1, v], [r0, g0, b0, r1, g1, b1]) = (q, o) {
        let (uu, vv) = (i32::from(u) - 128, i32::from(v) - 128);
        let ruv = HALF + CVR * vv;
        let guv = HALF + CVG * vv + CUG * uu;
        let buv = HALF + CUB * uu;
        let ya = (i32::from(y0) - 16).max(0) * CY;
        let yb = (i32::from(y1) - 16).max(0) * CY;
        *r0 = sat_u8((ya + ruv) >> SHIFT);
        *g0 = sat_u8((ya + guv) >> SHIFT);
        *b0 = sat_u8((ya + buv) >> SHIFT);
        *r1 = sat_u8((yb + ruv) >> SHIFT);
        *g1 = sat_u8((yb + guv) >> SHIFT);
        *b1 = sat_u8((yb + buv) >> SHIFT);
    }
}

/// The encoder [`from_rgb8`] has no form for this format (MJPEG needs a JPEG encoder).
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("encoding RGB8 as {0}: only rgb24, grey and yuyv can be written")]
pub struct EncodeError(pub PixelFormat);

/// Packed RGB8 -> a raw format in `out` (`out.len() / bytes_per_pixel` pixels; YUYV
/// takes pixel pairs, so an even count), the inverse of [`to_rgb8`] as a camera would
/// write it: GREY is full-range BT.601 luma; YUYV is limited-range BT.601 ("studio
/// swing", V4L2's default), each pair's chroma from the pair's mean colour. f32
/// arithmetic, rounded to nearest. Allocates nothing, `no_std`. The synthetic renderer
/// writes its frames with it.
pub fn from_rgb8(rgb: &[u8], format: PixelFormat, out: &mut [u8]) -> Result<(), EncodeError> {
    match format {
        PixelFormat::Rgb24 => {
            let n = out.len().min(rgb.len());
            out[..n].copy_from_slice(&rgb[..n]);
        }
        PixelFormat::Grey => {
            for (o, p) in out.iter_mut().zip(rgb.chunks_exact(3)) {
                let y = 0.299 * f32::from(p[0]) + 0.587 * f32::from(p[1]) + 0.114 * f32::from(p[2]);
                *o = (y + 0.5).clamp(0.0, 255.0) as u8;
            }
        }
        PixelFormat::Yuyv => {
            for (o, p) in out.chunks_exact_mut(4).zip(rgb.chunks_exact(6)) {
                let (r0, g0, b0) = (f32::from(p[0]), f32::from(p[1]), f32::from(p[2]));
                let (r1, g1, b1) = (f32::from(p[3]), f32::from(p[4]), f32::from(p[5]));
                let y = |r: f32, g: f32, b: f32| 16.0 + (65.481 * r + 128.553 * g + 24.966 * b) / 255.0;
                let (r, g, b) = ((r0 + r1) * 0.5, (g0 + g1) * 0.5, (b0 + b1) * 0.5);
                let u = 128.0 + (-37.797 * r - 74.203 * g + 112.0 * b) / 255.0;
                let v = 128.0 + (112.0 * r - 93.786 * g - 18.214 * b) / 255.0;
                let q = |x: f32| (x + 0.5).clamp(0.0, 255.0) as u8;
                o[0] = q(y(r0, g0, b0));
                o[1] = q(u);
                o[2] = q(y(r1, g1, b1));
                o[3] = q(v);
            }
        }
        PixelFormat::Mjpeg => return Err(EncodeError(format)),
    }
    Ok(())
}

/// Converts one frame to packed RGB8 in `out` (exactly `layout.rgb8_len()` bytes).
///
/// Raw formats allocate nothing. MJPEG is decoded with zune-jpeg (std only); a JPEG
/// whose size differs from the layout's is an error.
pub fn to_rgb8(layout: &FrameLayout, payload: &[u8], out: &mut [u8]) -> Result<(), ConvertError> {
    layout.check(payload.len())?;
    let expected = layout.rgb8_len();
    if out.len() != expected {
        return Err(ConvertError::OutputLen {
            width_px: layout.width_px,
            height_px: layout.height_px,
            expected,
            found: out.len(),
        });
    }
    let w = layout.width_px as usize;
    let stride = layout.stride_bytes as usize;
    let out_rows = out.chunks_exact_mut(w * 3);
    match layout.pixel_format {
        PixelFormat::Yuyv => {
            for (r, o) in out_rows.enumerate() {
                let row = payload.get(r * stride..r * stride + w * 2).unwrap_or(&[]);
                for (q, px) in row.chunks_exact(4).zip(o.chunks_exact_mut(6)) {
                    yuyv_pair(q, px);
                }
            }
        }
        PixelFormat::Grey => {
            for (r, o) in out_rows.enumerate() {
                let row = payload.get(r * stride..r * stride + w).unwrap_or(&[]);
                for (&g, px) in row.iter().zip(o.chunks_exact_mut(3)) {
                    px.fill(g);
                }
            }
        }
        PixelFormat::Rgb24 => {
            for (r, o) in out_rows.enumerate() {
                if let Some(row) = payload.get(r * stride..r * stride + w * 3) {
                    o.copy_from_slice(row);
                }
            }
        }
        PixelFormat::Mjpeg => return decode_jpeg(layout, payload, out),
    }
    Ok(())
}

#[cfg(feature = "std")]
fn decode_jpeg(layout: &FrameLayout, payload: &[u8], out: &mut [u8]) -> Result<(), ConvertError> {
    use zune_jpeg::zune_core::{colorspace::ColorSpace, options::DecoderOptions};
    let (found_w, found_h) = jpeg_size(payload)?;
    if (found_w, found_h) != (layout.width_px, layout.height_px) {
        return Err(ConvertError::JpegSize {
            expected_w: layout.width_px,
            expected_h: layout.height_px,
            found_w,
            found_h,
        });
    }
    let options = DecoderOptions::default().jpeg_set_out_colorspace(ColorSpace::RGB);
    let mut dec = zune_jpeg::JpegDecoder::new_with_options(payload, options);
    dec.decode_into(out)
        .map_err(|e| ConvertError::Jpeg(format!("{e:?}")))
}

#[cfg(not(feature = "std"))]
fn decode_jpeg(_: &FrameLayout, _: &[u8], _: &mut [u8]) -> Result<(), ConvertError> {
    Err(ConvertError::NoJpegDecoder)
}

/// Width and height of a JPEG image, from its headers (std only).
#[cfg(feature = "std")]
pub fn jpeg_size(jpeg: &[u8]) -> Result<(u32, u32), ConvertError> {
    let mut dec = zune_jpeg::JpegDecoder::new(jpeg);
    dec.decode_headers()
        .map_err(|e| ConvertError::Jpeg(format!("{e:?}")))?;
    let (w, h) = dec
        .dimensions()
        .ok_or_else(|| ConvertError::Jpeg("no frame header".into()))?;
    let to_u32 = |x: usize| {
        u32::try_from(x).map_err(|_| ConvertError::Jpeg(format!("size {x} out of range")))
    };
    Ok((to_u32(w)?, to_u32(h)?))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fourcc_bytes_spell_the_code() {
        assert_eq!(PixelFormat::Rgb24.fourcc().to_le_bytes(), *b"RGB3");
        assert_eq!(
            PixelFormat::from_fourcc(fourcc(b"MJPG")),
            Some(PixelFormat::Mjpeg)
        );
        assert_eq!(PixelFormat::from_fourcc(fourcc(b"NV12")), None);
        assert_eq!(PixelFormat::from_name("rgb3"), Some(PixelFormat::Rgb24));
        assert_eq!(PixelFormat::from_name("yuyv"), Some(PixelFormat::Yuyv));
    }

    #[test]
    fn yuyv_extremes() {
        // Y=16 is black, Y=235 white; neutral chroma.
        let layout = FrameLayout {
            pixel_format: PixelFormat::Yuyv,
            width_px: 2,
            height_px: 1,
            stride_bytes: 4,
        };
        let mut out = [0u8; 6];
        to_rgb8(&layout, &[16, 128, 235, 128], &mut out).unwrap();
        assert_eq!(out, [0, 0, 0, 255, 255, 255]);
    }

    #[test]
    fn strided_grey_and_rgb() {
        let layout = FrameLayout {
            pixel_format: PixelFormat::Grey,
            width_px: 2,
            height_px: 2,
            stride_bytes: 3,
        };
        let mut out = [0u8; 12];
        to_rgb8(&layout, &[1, 2, 99, 3, 4], &mut out).unwrap();
        assert_eq!(out, [1, 1, 1, 2, 2, 2, 3, 3, 3, 4, 4, 4]);
        let layout = FrameLayout {
            pixel_format: PixelFormat::Rgb24,
            width_px: 1,
            height_px: 2,
            stride_bytes: 4,
        };
        to_rgb8(&layout, &[1, 2, 3, 0, 4, 5, 6], &mut out[..6]).unwrap();
        assert_eq!(out[..6], [1, 2, 3, 4, 5, 6]);
    }

    #[test]
    fn bad_layouts_are_errors() {
        let l = FrameLayout {
            pixel_format: PixelFormat::Yuyv,
            width_px: 3,
            height_px: 1,
            stride_bytes: 6,
        };
        assert_eq!(l.check(6), Err(LayoutError::OddYuyvWidth { width_px: 3 }));
        let l = FrameLayout {
            pixel_format: PixelFormat::Grey,
            width_px: 4,
            height_px: 2,
            stride_bytes: 4,
        };
        assert!(matches!(
            l.check(7),
            Err(LayoutError::Payload { min: 8, .. })
        ));
        let l = FrameLayout {
            pixel_format: PixelFormat::Rgb24,
            width_px: 4,
            height_px: 2,
            stride_bytes: 11,
        };
        assert!(matches!(
            l.check(100),
            Err(LayoutError::Stride { min: 12, .. })
        ));
        let mut out = [0u8; 5];
        let l = FrameLayout {
            pixel_format: PixelFormat::Grey,
            width_px: 2,
            height_px: 1,
            stride_bytes: 2,
        };
        assert!(matches!(
            to_rgb8(&l, &[0, 0], &mut out),
            Err(ConvertError::OutputLen { expected: 6, .. })
        ));
    }
}
