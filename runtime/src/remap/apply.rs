//! Per-frame remap: a bound [`RemapTable`] turns one camera frame into the model's input
//! tensor or into an RGB8 equirect image.
//!
//! Contract:
//! - [`Remapper::new`] binds a table to one frame layout ([`FrameLayout`]: format, size,
//!   stride) and checks once that they agree; per frame only the payload length (and for
//!   MJPEG the decoded size) is checked. Disagreements are [`RemapFrameError`]s naming the
//!   expected and found values.
//! - [`Remapper::remap_tensor`] writes f32 `[3, H, W]` (planes R, G, B, row-major), each
//!   value `(x / 255 - mean) / std` with ImageNet's mean and std (`ARCHITECTURE.md`,
//!   "Model graph"); invalid pixels get the fill colour (black unless set), normalised
//!   the same way. [`Remapper::remap_rgb8`] writes packed RGB8 `[H, W, 3]`.
//! - YUYV is interpolated in Y, U, V (chroma of each neighbour taken from its own pixel
//!   pair), then converted with BT.601 limited range, the constants of
//!   [`crate::frame::to_rgb8`] (OpenCV's `COLOR_YUV2RGB_YUYV`). GREY gives R = G = B.
//!   MJPEG is decoded (std, zune-jpeg) into a buffer the remapper allocated at bind time,
//!   then sampled as RGB24.
//! - No allocation per frame by this code; the caller owns the output. The one exception
//!   is inside zune-jpeg, which keeps per-decode scratch state of its own.

use crate::frame::{ConvertError, FrameLayout, LayoutError, PixelFormat};

use super::{RemapEntry, RemapTable, INVALID_COORD, WEIGHT_ONE};

/// ImageNet mean of R, G, B (on values scaled to [0, 1]).
pub const IMAGENET_MEAN: [f32; 3] = [0.485, 0.456, 0.406];
/// ImageNet standard deviation of R, G, B.
pub const IMAGENET_STD: [f32; 3] = [0.229, 0.224, 0.225];

/// Why a frame could not be remapped.
#[derive(Debug, thiserror::Error)]
pub enum RemapFrameError {
    #[error("frame size: the remap table (calibration) expects {expected_w} x {expected_h}, found {found_w} x {found_h}")]
    Size {
        expected_w: u32,
        expected_h: u32,
        found_w: u32,
        found_h: u32,
    },
    #[error("frame format: the remapper was bound to {expected}, found {found}")]
    Format {
        expected: PixelFormat,
        found: PixelFormat,
    },
    #[error("frame stride_bytes: the remapper was bound to {expected}, found {found}")]
    Stride { expected: u32, found: u32 },
    #[error(transparent)]
    Layout(#[from] LayoutError),
    #[error(transparent)]
    Convert(#[from] ConvertError),
    #[error("{what} output: expected {expected} values, found {found}")]
    OutputLen {
        what: &'static str,
        expected: usize,
        found: usize,
    },
}

/// A remap table bound to one frame layout, with its decode buffer.
#[derive(Clone)]
pub struct Remapper<E> {
    table: RemapTable<E>,
    layout: FrameLayout,
    fill_rgb: [u8; 3],
    /// Decoded MJPEG frame, packed RGB8 (allocated once at bind time).
    #[cfg(feature = "std")]
    jpeg_rgb: Vec<u8>,
}

impl<E: AsRef<[RemapEntry]>> Remapper<E> {
    /// Bind `table` to frames of `layout`.
    pub fn new(table: RemapTable<E>, layout: FrameLayout) -> Result<Self, RemapFrameError> {
        let (sw, sh) = table.src_size();
        if (layout.width_px, layout.height_px) != (sw, sh) {
            return Err(RemapFrameError::Size {
                expected_w: sw,
                expected_h: sh,
                found_w: layout.width_px,
                found_h: layout.height_px,
            });
        }
        let min = usize::try_from(layout.min_payload_len()).unwrap_or(usize::MAX);
        layout.check(min)?;
        #[cfg(feature = "std")]
        let jpeg_rgb = if layout.pixel_format == PixelFormat::Mjpeg {
            vec![0u8; layout.rgb8_len()]
        } else {
            Vec::new()
        };
        Ok(Remapper {
            table,
            layout,
            fill_rgb: [0; 3],
            #[cfg(feature = "std")]
            jpeg_rgb,
        })
    }

    /// Colour of pixels outside the lens image (default black).
    pub fn with_fill_rgb(mut self, fill_rgb: [u8; 3]) -> Self {
        self.fill_rgb = fill_rgb;
        self
    }

    pub fn table(&self) -> &RemapTable<E> {
        &self.table
    }

    pub fn layout(&self) -> &FrameLayout {
        &self.layout
    }

    /// f32 values in the `[3, H, W]` tensor.
    pub fn tensor_len(&self) -> usize {
        3 * self.table.entries().len()
    }

    /// Bytes in the RGB8 equirect image.
    pub fn rgb8_len(&self) -> usize {
        3 * self.table.entries().len()
    }

    /// Check a frame's layout against the bound one (format, size, stride).
    pub fn check_layout(&self, layout: &FrameLayout) -> Result<(), RemapFrameError> {
        let b = &self.layout;
        if layout.pixel_format != b.pixel_format {
            return Err(RemapFrameError::Format {
                expected: b.pixel_format,
                found: layout.pixel_format,
            });
        }
        if (layout.width_px, layout.height_px) != (b.width_px, b.height_px) {
            return Err(RemapFrameError::Size {
                expected_w: b.width_px,
                expected_h: b.height_px,
                found_w: layout.width_px,
                found_h: layout.height_px,
            });
        }
        if layout.stride_bytes != b.stride_bytes {
            return Err(RemapFrameError::Stride {
                expected: b.stride_bytes,
                found: layout.stride_bytes,
            });
        }
        Ok(())
    }

    /// Remap + normalise one frame of the bound layout into `out` (`[3, H, W]` f32).
    pub fn remap_tensor(&mut self, payload: &[u8], out: &mut [f32]) -> Result<(), RemapFrameError> {
        let expected = self.tensor_len();
        if out.len() != expected {
            return Err(RemapFrameError::OutputLen {
                what: "tensor",
                expected,
                found: out.len(),
            });
        }
        let fill = self.fill_rgb.map(f32::from);
        let mut sink = TensorSink::new(out);
        self.run(payload, fill, &mut sink)
    }

    /// Remap one frame of the bound layout into `out` (packed RGB8 `[H, W, 3]`).
    pub fn remap_rgb8(&mut self, payload: &[u8], out: &mut [u8]) -> Result<(), RemapFrameError> {
        let expected = self.rgb8_len();
        if out.len() != expected {
            return Err(RemapFrameError::OutputLen {
                what: "rgb8",
                expected,
                found: out.len(),
            });
        }
        let fill = self.fill_rgb.map(f32::from);
        let mut sink = Rgb8Sink { out };
        self.run(payload, fill, &mut sink)
    }

    fn run<S: Sink>(
        &mut self,
        payload: &[u8],
        fill: [f32; 3],
        sink: &mut S,
    ) -> Result<(), RemapFrameError> {
        self.layout.check(payload.len())?;
        let stride = self.layout.stride_bytes as usize;
        let entries = self.table.entries.as_ref();
        match self.layout.pixel_format {
            PixelFormat::Grey => sink.write(
                entries,
                &Grey {
                    data: payload,
                    stride,
                },
                fill,
            ),
            PixelFormat::Rgb24 => sink.write(
                entries,
                &Rgb24 {
                    data: payload,
                    stride,
                },
                fill,
            ),
            PixelFormat::Yuyv => sink.write(
                entries,
                &Yuyv {
                    data: payload,
                    stride,
                },
                fill,
            ),
            PixelFormat::Mjpeg => {
                #[cfg(feature = "std")]
                {
                    crate::frame::to_rgb8(&self.layout, payload, &mut self.jpeg_rgb)?;
                    let stride = self.layout.width_px as usize * 3;
                    sink.write(
                        entries,
                        &Rgb24 {
                            data: &self.jpeg_rgb,
                            stride,
                        },
                        fill,
                    );
                }
                #[cfg(not(feature = "std"))]
                return Err(RemapFrameError::Convert(ConvertError::NoJpegDecoder));
            }
        }
        Ok(())
    }
}

// ----------------------------------------------------------------------------------------
// Sources: bilinear samples in 0..=255 per channel, `None` for invalid entries.

const INV_ONE: f32 = 1.0 / WEIGHT_ONE as f32;

trait Source {
    fn sample(&self, e: &RemapEntry) -> Option<[f32; 3]>;
}

#[inline(always)]
fn dot4(w: &[u16; 4], a: u8, b: u8, c: u8, d: u8) -> u32 {
    u32::from(w[0]) * u32::from(a)
        + u32::from(w[1]) * u32::from(b)
        + u32::from(w[2]) * u32::from(c)
        + u32::from(w[3]) * u32::from(d)
}

#[inline(always)]
fn load<const N: usize>(d: &[u8], at: usize) -> Option<[u8; N]> {
    d.get(at..at.wrapping_add(N))?.try_into().ok()
}

struct Grey<'a> {
    data: &'a [u8],
    stride: usize,
}

impl Source for Grey<'_> {
    #[inline(always)]
    fn sample(&self, e: &RemapEntry) -> Option<[f32; 3]> {
        if e.x == INVALID_COORD {
            return None;
        }
        let at = e.y as usize * self.stride + e.x as usize;
        let [a, b] = load::<2>(self.data, at)?;
        let [c, d] = load::<2>(self.data, at + self.stride)?;
        let v = dot4(&e.w, a, b, c, d) as f32 * INV_ONE;
        Some([v, v, v])
    }
}

struct Rgb24<'a> {
    data: &'a [u8],
    stride: usize,
}

impl Source for Rgb24<'_> {
    #[inline(always)]
    fn sample(&self, e: &RemapEntry) -> Option<[f32; 3]> {
        if e.x == INVALID_COORD {
            return None;
        }
        let at = e.y as usize * self.stride + e.x as usize * 3;
        let t = load::<6>(self.data, at)?;
        let b = load::<6>(self.data, at + self.stride)?;
        let w = &e.w;
        Some([
            dot4(w, t[0], t[3], b[0], b[3]) as f32 * INV_ONE,
            dot4(w, t[1], t[4], b[1], b[4]) as f32 * INV_ONE,
            dot4(w, t[2], t[5], b[2], b[5]) as f32 * INV_ONE,
        ])
    }
}

struct Yuyv<'a> {
    data: &'a [u8],
    stride: usize,
}

/// 8 bytes from `at`, or the 4 that exist at the very end of the buffer (the last pixel
/// pair of the last row, when `x` is even and only that pair is read).
#[inline(always)]
fn load_pairs(d: &[u8], at: usize) -> Option<[u8; 8]> {
    match load::<8>(d, at) {
        Some(a) => Some(a),
        None => {
            let [y0, u, y1, v] = load::<4>(d, at)?;
            Some([y0, u, y1, v, y1, u, y1, v])
        }
    }
}

// BT.601 limited range, the constants of `frame::to_rgb8` (OpenCV's, 20-bit) as floats.
const CY: f32 = 1_220_542.0 / 1_048_576.0;
const CUB: f32 = 2_116_026.0 / 1_048_576.0;
const CUG: f32 = -409_993.0 / 1_048_576.0;
const CVG: f32 = -852_492.0 / 1_048_576.0;
const CVR: f32 = 1_673_527.0 / 1_048_576.0;

impl Source for Yuyv<'_> {
    #[inline(always)]
    fn sample(&self, e: &RemapEntry) -> Option<[f32; 3]> {
        if e.x == INVALID_COORD {
            return None;
        }
        let x = e.x as usize;
        let odd = x & 1;
        // Bytes of the pixel pair holding x, and of the next pair.
        let at = e.y as usize * self.stride + (x - odd) * 2;
        let t = load_pairs(self.data, at)?;
        let b = load_pairs(self.data, at + self.stride)?;
        // Pixel x: Y at 2*odd, U at 1, V at 3. Pixel x+1: Y at 2+2*odd, U/V at 1/3 + 4*odd.
        let (y0, y1) = (2 * odd, 2 + 2 * odd);
        let (u1, v1) = (1 + 4 * odd, 3 + 4 * odd);
        let w = &e.w;
        let yy = dot4(w, t[y0], t[y1], b[y0], b[y1]) as f32 * INV_ONE;
        let uu = dot4(w, t[1], t[u1], b[1], b[u1]) as f32 * INV_ONE - 128.0;
        let vv = dot4(w, t[3], t[v1], b[3], b[v1]) as f32 * INV_ONE - 128.0;
        let yl = (yy - 16.0).max(0.0) * CY;
        Some([
            (yl + CVR * vv).clamp(0.0, 255.0),
            (yl + CUG * uu + CVG * vv).clamp(0.0, 255.0),
            (yl + CUB * uu).clamp(0.0, 255.0),
        ])
    }
}

// ----------------------------------------------------------------------------------------
// Sinks

trait Sink {
    fn write<S: Source>(&mut self, entries: &[RemapEntry], src: &S, fill: [f32; 3]);
}

struct TensorSink<'a> {
    out: &'a mut [f32],
}

impl<'a> TensorSink<'a> {
    fn new(out: &'a mut [f32]) -> Self {
        TensorSink { out }
    }
}

impl Sink for TensorSink<'_> {
    #[inline(never)]
    fn write<S: Source>(&mut self, entries: &[RemapEntry], src: &S, fill: [f32; 3]) {
        let n = entries.len();
        let (r, rest) = self.out.split_at_mut(n.min(self.out.len()));
        let (g, b) = rest.split_at_mut(n.min(rest.len()));
        let scale = [0, 1, 2].map(|c| 1.0 / (255.0 * IMAGENET_STD[c]));
        let bias = [0, 1, 2].map(|c| -IMAGENET_MEAN[c] / IMAGENET_STD[c]);
        for (((e, r), g), b) in entries.iter().zip(r).zip(g).zip(b) {
            let c = src.sample(e).unwrap_or(fill);
            *r = c[0] * scale[0] + bias[0];
            *g = c[1] * scale[1] + bias[1];
            *b = c[2] * scale[2] + bias[2];
        }
    }
}

struct Rgb8Sink<'a> {
    out: &'a mut [u8],
}

impl Sink for Rgb8Sink<'_> {
    #[inline(never)]
    fn write<S: Source>(&mut self, entries: &[RemapEntry], src: &S, fill: [f32; 3]) {
        for (e, px) in entries.iter().zip(self.out.chunks_exact_mut(3)) {
            let c = src.sample(e).unwrap_or(fill);
            for (o, v) in px.iter_mut().zip(c) {
                *o = (v + 0.5) as u8;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::remap::RemapTable;

    fn table(entries: Vec<RemapEntry>, sw: u32, sh: u32) -> RemapTable<Vec<RemapEntry>> {
        let n = entries.len() as u32;
        RemapTable::new(sw, sh, n, 1, entries).unwrap()
    }

    fn half(x: u16, y: u16) -> RemapEntry {
        // Halfway between x and x+1 on row y.
        RemapEntry {
            x,
            y,
            w: [8192, 8192, 0, 0],
        }
    }

    #[test]
    fn grey_and_rgb_interpolate_and_fill() {
        let t = table(
            vec![
                half(0, 0),
                RemapEntry::INVALID,
                RemapEntry {
                    x: 1,
                    y: 0,
                    w: [0, 0, 0, 16384],
                },
            ],
            3,
            2,
        );
        let layout = FrameLayout {
            pixel_format: PixelFormat::Grey,
            width_px: 3,
            height_px: 2,
            stride_bytes: 3,
        };
        let mut r = Remapper::new(t, layout).unwrap().with_fill_rgb([1, 2, 3]);
        let mut out = [0u8; 9];
        r.remap_rgb8(&[10, 20, 30, 40, 50, 60], &mut out).unwrap();
        assert_eq!(out, [15, 15, 15, 1, 2, 3, 60, 60, 60]);
        let mut tensor = [0f32; 9];
        r.remap_tensor(&[10, 20, 30, 40, 50, 60], &mut tensor)
            .unwrap();
        let want = (15.0 / 255.0 - 0.485) / 0.229;
        assert!((tensor[0] - want).abs() < 1e-6);
        let want_b = (60.0 / 255.0 - 0.406) / 0.225;
        assert!((tensor[8] - want_b).abs() < 1e-6, "{tensor:?}");
        // Short payload and wrong output size are errors.
        assert!(matches!(
            r.remap_rgb8(&[0; 5], &mut out),
            Err(RemapFrameError::Layout(_))
        ));
        assert!(matches!(
            r.remap_rgb8(&[0; 6], &mut out[..8]),
            Err(RemapFrameError::OutputLen { .. })
        ));

        let t = table(vec![half(0, 0)], 2, 2);
        let layout = FrameLayout {
            pixel_format: PixelFormat::Rgb24,
            width_px: 2,
            height_px: 2,
            stride_bytes: 6,
        };
        let mut r = Remapper::new(t, layout).unwrap();
        r.remap_rgb8(
            &[0, 100, 200, 10, 110, 210, 0, 0, 0, 0, 0, 0],
            &mut out[..3],
        )
        .unwrap();
        assert_eq!(out[..3], [5, 105, 205]);
    }

    #[test]
    fn yuyv_matches_frame_conversion_at_pixel_centres() {
        // 4x2 YUYV; sample every pixel exactly and compare with frame::to_rgb8 (+-1 for
        // the float vs 20-bit rounding).
        let data: Vec<u8> = vec![
            16, 90, 235, 200, 120, 60, 80, 140, 50, 128, 180, 128, 200, 30, 100, 220,
        ];
        let layout = FrameLayout {
            pixel_format: PixelFormat::Yuyv,
            width_px: 4,
            height_px: 2,
            stride_bytes: 8,
        };
        let mut entries = Vec::new();
        for y in 0..2u16 {
            for x in 0..4u16 {
                let (ex, wx) = if x == 3 { (2, 1) } else { (x, 0) };
                let (ey, wy) = if y == 1 { (0, 1) } else { (y, 0) };
                let mut w = [0u16; 4];
                w[wy * 2 + wx] = 16384;
                entries.push(RemapEntry { x: ex, y: ey, w });
            }
        }
        let t = RemapTable::new(4, 2, 4, 2, entries).unwrap();
        let mut r = Remapper::new(t, layout).unwrap();
        let mut out = [0u8; 24];
        r.remap_rgb8(&data, &mut out).unwrap();
        let mut want = [0u8; 24];
        crate::frame::to_rgb8(&layout, &data, &mut want).unwrap();
        for (a, b) in out.iter().zip(want) {
            assert!(
                (i32::from(*a) - i32::from(b)).abs() <= 1,
                "{out:?} vs {want:?}"
            );
        }
    }

    #[test]
    fn binding_checks_the_layout() {
        let t = table(vec![half(0, 0)], 4, 2);
        let layout = FrameLayout {
            pixel_format: PixelFormat::Grey,
            width_px: 5,
            height_px: 2,
            stride_bytes: 5,
        };
        assert!(matches!(
            Remapper::new(t.clone(), layout),
            Err(RemapFrameError::Size {
                expected_w: 4,
                found_w: 5,
                ..
            })
        ));
        let layout = FrameLayout {
            pixel_format: PixelFormat::Grey,
            width_px: 4,
            height_px: 2,
            stride_bytes: 3,
        };
        assert!(matches!(
            Remapper::new(t.clone(), layout),
            Err(RemapFrameError::Layout(_))
        ));
        let layout = FrameLayout {
            pixel_format: PixelFormat::Grey,
            width_px: 4,
            height_px: 2,
            stride_bytes: 4,
        };
        let r = Remapper::new(t, layout).unwrap();
        let other = FrameLayout {
            pixel_format: PixelFormat::Yuyv,
            ..layout
        };
        assert!(matches!(
            r.check_layout(&other),
            Err(RemapFrameError::Format { .. })
        ));
    }
}
