//! The synthetic camera: the lens as the renderer uses it, and the sensor.
//!
//! - [`FastLens`] (the runtime's `lens::fast`) projects in f32 (the renderer projects
//!   every vertex of every frame); ground truth is always projected with the lens module's
//!   f64 path.
//! - [`Sensor`]: blur (Gaussian, box or motion), exposure, white balance, vignetting
//!   (falling with the square of the angle from the axis), a gamma tone curve, Gaussian
//!   read noise plus shot noise, the black outside the lens's image circle, JPEG
//!   artefacts ([`Jpeg`]), and the output formats (RGB24, GREY as full-range BT.601
//!   luma, YUYV as limited-range BT.601, the inverse of the runtime's decoder).

use f2m_runtime::lens::Lens;
use glam::{Vec2, Vec3};

use super::mount::MOUNT_RANGES;
use super::raster::Projector;
use super::rng::Pcg32;
use super::scene::{Rays, Unprojector};

/// The lens, as used per vertex and per pixel by the renderer: the runtime's f32 path.
pub use f2m_runtime::lens::FastLens;

impl Projector for FastLens {
    #[inline]
    fn project(&self, p: Vec3) -> Option<Vec2> {
        FastLens::project(self, p)
    }
}

/// Unprojection always goes through the lens module (once per lens, so precision wins).
pub struct ExactLens<'a>(pub &'a Lens);

impl Unprojector for ExactLens<'_> {
    fn unproject(&self, px: Vec2) -> Option<Vec3> {
        self.0.unproject(px)
    }
}

/// Output pixel formats.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum OutFormat {
    Rgb24,
    Yuyv,
    Grey,
}

impl OutFormat {
    pub fn bytes_per_pixel(self) -> usize {
        match self {
            OutFormat::Rgb24 => 3,
            OutFormat::Yuyv => 2,
            OutFormat::Grey => 1,
        }
    }
    /// The runtime's pixel format of this output format.
    pub fn pixel_format(self) -> f2m_runtime::frame::PixelFormat {
        use f2m_runtime::frame::PixelFormat;
        match self {
            OutFormat::Rgb24 => PixelFormat::Rgb24,
            OutFormat::Yuyv => PixelFormat::Yuyv,
            OutFormat::Grey => PixelFormat::Grey,
        }
    }
    pub fn name(self) -> &'static str {
        match self {
            OutFormat::Rgb24 => "rgb24",
            OutFormat::Yuyv => "yuyv",
            OutFormat::Grey => "grey",
        }
    }
}

/// Optical and motion blur of one clip.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Blur {
    None,
    /// Separable Gaussian, sigma in pixels (kernel radius `ceil(2.5 sigma)`, at most 3).
    Gaussian { sigma_px: f32 },
    /// 3 x 3 box.
    Box,
    /// A line of `taps` samples `length_px` long at `angle_rad` (camera shake).
    Motion {
        length_px: f32,
        angle_rad: f32,
        taps: u32,
    },
}

/// Mean linear level (0-255) the auto-exposure aims the frame at.
pub const AUTO_EXPOSURE_TARGET: f32 = 105.0;
/// The auto-exposure's gain stays within `[1 / AE_RANGE, AE_RANGE]`.
pub const AE_RANGE: f32 = 4.0;

/// One clip's sensor settings.
#[derive(Clone, Copy, Debug)]
pub struct Sensor {
    /// Metered exposure: each frame's gain brings its mean level to
    /// [`AUTO_EXPOSURE_TARGET`] (within [`AE_RANGE`]) before `gain` applies.
    pub auto_exposure: bool,
    /// Exposure error on top of the metering (`2^EV`): under or over exposure.
    pub gain: f32,
    pub white_balance: [f32; 3],
    /// Brightness lost at the edge of the lens's range (`theta = max_theta`).
    pub vignette: f32,
    /// Display gamma of the tone curve: `out = 255 (in / 255)^(1 / gamma)`.
    pub gamma: f32,
    /// Read noise (Gaussian, 0-255 units) and shot noise (variance `shot_k * value`).
    pub read_sigma: f32,
    pub shot_k: f32,
    pub blur: Blur,
    /// MJPEG compression artefacts at this quality (IJG scale, 1-100), if any.
    pub jpeg_quality: Option<u8>,
    /// Chroma subsampling of the JPEG: 4:4:4, 4:2:2 (webcams' usual) or 4:2:0.
    pub jpeg_chroma: Chroma,
}

/// JPEG chroma subsampling.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Chroma {
    C444,
    C422,
    C420,
}

impl Chroma {
    /// Horizontal and vertical subsampling factors.
    pub fn factors(self) -> (usize, usize) {
        match self {
            Chroma::C444 => (1, 1),
            Chroma::C422 => (2, 1),
            Chroma::C420 => (2, 2),
        }
    }
}

/// Buffers and tables of the sensor, made once per generator.
pub struct SensorScratch {
    tmp: Vec<[f32; 3]>,
    /// 4096 standard-normal samples, indexed by 12 random bits.
    gauss: Vec<f32>,
    /// Per clip: tone curve and noise sigma at `value * 4` (0-255.75).
    tone: Vec<f32>,
    sigma: Vec<f32>,
    tone_key: (u32, u32, u32),
    jpeg: Jpeg,
}

impl SensorScratch {
    pub fn new(width: usize, height: usize) -> Self {
        let mut rng = Pcg32::new(0x6A55_1A4E);
        let gauss = (0..4096).map(|_| rng.normal()).collect();
        Self {
            tmp: vec![[0.0; 3]; width * height],
            gauss,
            tone: vec![0.0; TONE_STEPS],
            sigma: vec![0.0; TONE_STEPS],
            tone_key: (u32::MAX, 0, 0),
            jpeg: Jpeg::new(width, height),
        }
    }
}

const TONE_STEPS: usize = 1024;

impl Sensor {
    pub fn draw(rng: &mut Pcg32) -> Self {
        let ev = if rng.chance(0.8) {
            rng.range(-0.6, 0.6)
        } else if rng.chance(0.5) {
            rng.range(-1.5, -0.6)
        } else {
            rng.range(0.6, 1.2)
        };
        let wb_r = rng.range(0.8, 1.25);
        let wb_b = rng.range(0.8, 1.25);
        let vignette = rng.range(0.0, 0.6);
        let gamma = rng.range(0.8, 1.25);
        let read_sigma = rng.range(0.5, 6.0);
        let shot_k = rng.range(0.0, 0.5);
        let blur = match rng.weighted(&[0.4, 0.25, 0.1, 0.25]) {
            0 => Blur::None,
            1 => Blur::Gaussian {
                sigma_px: rng.range(0.4, 1.2),
            },
            2 => Blur::Box,
            _ => Blur::Motion {
                length_px: rng.range(1.5, 4.0),
                angle_rad: rng.range(0.0, core::f32::consts::PI),
                taps: 2 + rng.below(4),
            },
        };
        let jpeg_quality = rng.chance(0.45).then(|| rng.range(30.0, 95.99) as u8);
        let jpeg_chroma = [Chroma::C422, Chroma::C420, Chroma::C444][rng.weighted(&[0.6, 0.25, 0.15])];
        Self {
            auto_exposure: true,
            gain: ev.exp2(),
            white_balance: [wb_r, 1.0, wb_b],
            vignette,
            gamma,
            read_sigma,
            shot_k,
            blur,
            jpeg_quality,
            jpeg_chroma,
        }
    }

    /// Expose the canvas colours into packed RGB8 `out` (`width * height * 3`), pixels
    /// without a ray black. `theta2` is each pixel's `(theta / max_theta)^2`. Order:
    /// blur (on the canvas, in place), exposure, white balance and vignetting, tone
    /// curve, noise, quantisation, JPEG artefacts.
    pub fn expose(
        &self,
        rgb: &mut [[f32; 3]],
        rays: &Rays,
        theta2: &[f32],
        rng: &mut Pcg32,
        scratch: &mut SensorScratch,
        out: &mut [u8],
    ) {
        let (w, h) = (rays.width, rgb.len() / rays.width.max(1));
        // Blank the outside of the image circle first, so blur darkens its rim as a
        // real lens does.
        for (px, &valid) in rgb.iter_mut().zip(rays.valid.iter()) {
            if !valid {
                *px = [0.0; 3];
            }
        }
        match self.blur {
            Blur::None => {}
            Blur::Box => {
                let k = [1.0 / 3.0; 3];
                separable(rgb, &mut scratch.tmp, w, h, &k);
            }
            Blur::Gaussian { sigma_px } => {
                let r = ((2.5 * sigma_px).ceil() as usize).clamp(1, 3);
                let mut k = [0.0f32; 7];
                let mut sum = 0.0;
                for (i, v) in k.iter_mut().enumerate().take(2 * r + 1) {
                    let x = i as f32 - r as f32;
                    *v = (-0.5 * x * x / (sigma_px * sigma_px)).exp();
                    sum += *v;
                }
                for v in k.iter_mut() {
                    *v /= sum;
                }
                separable(rgb, &mut scratch.tmp, w, h, &k[..2 * r + 1]);
            }
            Blur::Motion {
                length_px,
                angle_rad,
                taps,
            } => {
                let taps = taps.clamp(2, 5) as usize;
                let (s, c) = angle_rad.sin_cos();
                let mut offs = [(0i32, 0i32); 5];
                for (i, o) in offs.iter_mut().enumerate().take(taps) {
                    let t = (i as f32 / (taps - 1) as f32 - 0.5) * length_px;
                    *o = ((t * c).round() as i32, (t * s).round() as i32);
                }
                line_blur(rgb, &mut scratch.tmp, w, h, &offs[..taps]);
            }
        }
        // Tone curve and noise sigma per quarter level, cached per clip.
        let key = (self.gamma.to_bits(), self.read_sigma.to_bits(), self.shot_k.to_bits());
        if scratch.tone_key != key {
            scratch.tone_key = key;
            for i in 0..TONE_STEPS {
                let v = i as f32 * 0.25;
                scratch.tone[i] = 255.0 * (v / 255.0).powf(1.0 / self.gamma);
                scratch.sigma[i] = (self.read_sigma * self.read_sigma + self.shot_k * v).sqrt();
            }
        }
        let metered = if self.auto_exposure {
            // Mean level of every 7th valid pixel (vignetting included), as a
            // centre-weighted meter would see it.
            let (mut sum, mut n) = (0.0f32, 0u32);
            for ((px, &valid), &t2) in rgb.iter().zip(rays.valid.iter()).zip(theta2.iter()).step_by(7) {
                if valid {
                    sum += (px[0] + px[1] + px[2]) * (1.0 - self.vignette * t2);
                    n += 1;
                }
            }
            let mean = sum / (3.0 * n.max(1) as f32);
            (AUTO_EXPOSURE_TARGET / mean.max(1e-3)).clamp(1.0 / AE_RANGE, AE_RANGE)
        } else {
            1.0
        };
        let gain = self.gain * metered;
        let g = [
            gain * self.white_balance[0],
            gain * self.white_balance[1],
            gain * self.white_balance[2],
        ];
        let (tone, sigma, gauss) = (&scratch.tone, &scratch.sigma, &scratch.gauss);
        for (((px, o), &valid), &t2) in rgb
            .iter()
            .zip(out.chunks_exact_mut(3))
            .zip(rays.valid.iter())
            .zip(theta2.iter())
        {
            if !valid {
                o.fill(0);
                continue;
            }
            let b0 = rng.next_u32();
            let b1 = rng.next_u32();
            let bits = [b0 & 0xfff, (b0 >> 12) & 0xfff, b1 & 0xfff];
            let v = 1.0 - self.vignette * t2;
            for (c, oc) in o.iter_mut().enumerate() {
                let lin = (px[c] * g[c] * v * 4.0).clamp(0.0, (TONE_STEPS - 1) as f32) as usize;
                let n = gauss[bits[c] as usize] * sigma[lin];
                // Truncation after the clamp to [0, 255.99]; + 0.5 rounds to nearest.
                *oc = (tone[lin] + n + 0.5).clamp(0.0, 255.99) as u8;
            }
        }
        if let Some(q) = self.jpeg_quality {
            scratch.jpeg.round_trip(out, w, h, q, self.jpeg_chroma);
        }
    }
}

/// Separable blur with an odd kernel, clamped at the borders; result in `rgb`.
fn separable(rgb: &mut [[f32; 3]], tmp: &mut [[f32; 3]], w: usize, h: usize, k: &[f32]) {
    let r = (k.len() / 2) as isize;
    for y in 0..h {
        let row = &rgb[y * w..(y + 1) * w];
        for x in 0..w {
            let mut acc = [0.0f32; 3];
            for (i, &kv) in k.iter().enumerate() {
                let xx = (x as isize + i as isize - r).clamp(0, w as isize - 1) as usize;
                let p = row[xx];
                acc[0] += kv * p[0];
                acc[1] += kv * p[1];
                acc[2] += kv * p[2];
            }
            tmp[y * w + x] = acc;
        }
    }
    for y in 0..h {
        for x in 0..w {
            let mut acc = [0.0f32; 3];
            for (i, &kv) in k.iter().enumerate() {
                let yy = (y as isize + i as isize - r).clamp(0, h as isize - 1) as usize;
                let p = tmp[yy * w + x];
                acc[0] += kv * p[0];
                acc[1] += kv * p[1];
                acc[2] += kv * p[2];
            }
            rgb[y * w + x] = acc;
        }
    }
}

/// The mean of the pixels at `offsets`, clamped at the borders; result in `rgb`.
fn line_blur(rgb: &mut [[f32; 3]], tmp: &mut [[f32; 3]], w: usize, h: usize, offs: &[(i32, i32)]) {
    let inv = 1.0 / offs.len() as f32;
    for y in 0..h {
        for x in 0..w {
            let mut acc = [0.0f32; 3];
            for &(dx, dy) in offs {
                let xx = (x as i32 + dx).clamp(0, w as i32 - 1) as usize;
                let yy = (y as i32 + dy).clamp(0, h as i32 - 1) as usize;
                let p = rgb[yy * w + xx];
                acc[0] += p[0];
                acc[1] += p[1];
                acc[2] += p[2];
            }
            tmp[y * w + x] = [acc[0] * inv, acc[1] * inv, acc[2] * inv];
        }
    }
    rgb.copy_from_slice(tmp);
}

/// Baseline JPEG's lossy steps without the (lossless) entropy coding: full-range
/// BT.601 YCbCr (JFIF), chroma subsampled by means ([`Chroma`]), 8 x 8 DCT,
/// quantisation with the standard tables at an IJG quality, dequantisation, inverse
/// DCT, chroma upsampled by replication, back to RGB. The artefacts (blocking, ringing, chroma bleeding) are a
/// JPEG codec's; checked against the `image` crate's encoder and decoder in the tests.
pub struct Jpeg {
    y: Vec<f32>,
    cb: Vec<f32>,
    cr: Vec<f32>,
    /// Plane sizes, padded to whole blocks (luma to 16, chroma to 8 after subsampling).
    yw: usize,
    yh: usize,
    quality: u8,
    qy: [f32; 64],
    qc: [f32; 64],
    cos: [[f32; 8]; 8],
}

const JPEG_LUMA_Q: [u16; 64] = [
    16, 11, 10, 16, 24, 40, 51, 61, 12, 12, 14, 19, 26, 58, 60, 55, 14, 13, 16, 24, 40, 57, 69, 56,
    14, 17, 22, 29, 51, 87, 80, 62, 18, 22, 37, 56, 68, 109, 103, 77, 24, 35, 55, 64, 81, 104, 113,
    92, 49, 64, 78, 87, 103, 121, 120, 101, 72, 92, 95, 98, 112, 100, 103, 99,
];
const JPEG_CHROMA_Q: [u16; 64] = [
    17, 18, 24, 47, 99, 99, 99, 99, 18, 21, 26, 66, 99, 99, 99, 99, 24, 26, 56, 99, 99, 99, 99, 99,
    47, 66, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99,
    99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99,
];

impl Jpeg {
    pub fn new(width: usize, height: usize) -> Self {
        let yw = width.div_ceil(16) * 16;
        let yh = height.div_ceil(16) * 16;
        let mut cos = [[0.0f32; 8]; 8];
        for (u, row) in cos.iter_mut().enumerate() {
            let cu = if u == 0 { core::f32::consts::FRAC_1_SQRT_2 } else { 1.0 };
            for (x, v) in row.iter_mut().enumerate() {
                *v = 0.5
                    * cu
                    * ((2 * x + 1) as f32 * u as f32 * core::f32::consts::PI / 16.0).cos();
            }
        }
        Self {
            y: vec![0.0; yw * yh],
            cb: vec![0.0; yw * yh],
            cr: vec![0.0; yw * yh],
            yw,
            yh,
            quality: 0,
            qy: [1.0; 64],
            qc: [1.0; 64],
            cos,
        }
    }

    fn set_quality(&mut self, q: u8) {
        if q == self.quality {
            return;
        }
        self.quality = q;
        let q = u32::from(q.clamp(1, 100));
        let scale = if q < 50 { 5000 / q } else { 200 - 2 * q };
        for i in 0..64 {
            let f = |b: u16| ((u32::from(b) * scale + 50) / 100).clamp(1, 255) as f32;
            self.qy[i] = f(JPEG_LUMA_Q[i]);
            self.qc[i] = f(JPEG_CHROMA_Q[i]);
        }
    }

    /// Compress and decompress packed RGB8 `rgb` (`w x h`) in place at `quality`.
    pub fn round_trip(&mut self, rgb: &mut [u8], w: usize, h: usize, quality: u8, chroma: Chroma) {
        self.set_quality(quality);
        let (sx, sy) = chroma.factors();
        let yw = self.yw;
        let (cw, ch) = (yw / sx, self.yh / sy);
        // Colour conversion with edge replication into the padded planes.
        for y in 0..self.yh {
            let sy = y.min(h - 1);
            for x in 0..yw {
                let sx = x.min(w - 1);
                let p = &rgb[(sy * w + sx) * 3..(sy * w + sx) * 3 + 3];
                let (r, g, b) = (f32::from(p[0]), f32::from(p[1]), f32::from(p[2]));
                self.y[y * yw + x] = 0.299 * r + 0.587 * g + 0.114 * b - 128.0;
            }
        }
        let inv = 1.0 / (sx * sy) as f32;
        for cy in 0..ch {
            for cx in 0..cw {
                let (mut cb, mut cr) = (0.0f32, 0.0f32);
                for dy in 0..sy {
                    for dx in 0..sx {
                        let py = (sy * cy + dy).min(h - 1);
                        let px = (sx * cx + dx).min(w - 1);
                        let p = &rgb[(py * w + px) * 3..(py * w + px) * 3 + 3];
                        let (r, g, b) = (f32::from(p[0]), f32::from(p[1]), f32::from(p[2]));
                        cb += -0.168_736 * r - 0.331_264 * g + 0.5 * b;
                        cr += 0.5 * r - 0.418_688 * g - 0.081_312 * b;
                    }
                }
                self.cb[cy * cw + cx] = inv * cb;
                self.cr[cy * cw + cx] = inv * cr;
            }
        }
        let (cos, qy, qc) = (self.cos, self.qy, self.qc);
        blocks(&mut self.y, yw, self.yh, &cos, &qy);
        blocks(&mut self.cb[..cw * ch], cw, ch, &cos, &qc);
        blocks(&mut self.cr[..cw * ch], cw, ch, &cos, &qc);
        for y in 0..h {
            for x in 0..w {
                let yy = self.y[y * yw + x] + 128.0;
                let ci = (y / sy) * cw + x / sx;
                let (cb, cr) = (self.cb[ci], self.cr[ci]);
                let o = &mut rgb[(y * w + x) * 3..(y * w + x) * 3 + 3];
                let q = |v: f32| (v + 0.5).clamp(0.0, 255.99) as u8;
                o[0] = q(yy + 1.402 * cr);
                o[1] = q(yy - 0.344_136 * cb - 0.714_136 * cr);
                o[2] = q(yy + 1.772 * cb);
            }
        }
    }
}

/// DCT, quantise, dequantise and inverse DCT every 8 x 8 block of a plane in place.
fn blocks(plane: &mut [f32], w: usize, h: usize, cos: &[[f32; 8]; 8], q: &[f32; 64]) {
    let mut blk = [[0.0f32; 8]; 8];
    let mut tmp = [[0.0f32; 8]; 8];
    for by in (0..h).step_by(8) {
        for bx in (0..w).step_by(8) {
            for (y, row) in blk.iter_mut().enumerate() {
                row.copy_from_slice(&plane[(by + y) * w + bx..(by + y) * w + bx + 8]);
            }
            // Forward: F = C B C^T.
            for (y, row) in blk.iter().enumerate() {
                for u in 0..8 {
                    let mut acc = 0.0;
                    for x in 0..8 {
                        acc += cos[u][x] * row[x];
                    }
                    tmp[y][u] = acc;
                }
            }
            for u in 0..8 {
                for v in 0..8 {
                    let mut acc = 0.0;
                    for y in 0..8 {
                        acc += cos[v][y] * tmp[y][u];
                    }
                    // Quantise (round half away from zero) and dequantise.
                    let qv = q[v * 8 + u];
                    blk[v][u] = (acc / qv).round() * qv;
                }
            }
            // Inverse: B = C^T F C.
            for v in 0..8 {
                for x in 0..8 {
                    let mut acc = 0.0;
                    for u in 0..8 {
                        acc += cos[u][x] * blk[v][u];
                    }
                    tmp[v][x] = acc;
                }
            }
            for y in 0..8 {
                for x in 0..8 {
                    let mut acc = 0.0;
                    for v in 0..8 {
                        acc += cos[v][y] * tmp[v][x];
                    }
                    plane[(by + y) * w + bx + x] = acc;
                }
            }
        }
    }
}

/// Convert packed RGB8 to `format` in `out` (`width * height * bytes_per_pixel`; YUYV
/// needs an even width): the runtime's encoder, [`f2m_runtime::frame::from_rgb8`].
pub fn convert(rgb: &[u8], width: usize, format: OutFormat, out: &mut [u8]) {
    let _ = width;
    // Every `OutFormat` is a raw format, which the encoder always writes.
    let _ = f2m_runtime::frame::from_rgb8(rgb, format.pixel_format(), out);
}

/// The mean of the documented mount ranges, as the header calibration's nominal mount.
fn nominal_mount_toml() -> String {
    let m = super::mount::MountParams {
        forward_m: 0.5 * (MOUNT_RANGES.forward_m.0 + MOUNT_RANGES.forward_m.1),
        up_m: 0.5 * (MOUNT_RANGES.up_m.0 + MOUNT_RANGES.up_m.1),
        lateral_m: 0.0,
        pitch_down_rad: (0.5 * (MOUNT_RANGES.pitch_down_deg.0 + MOUNT_RANGES.pitch_down_deg.1))
            .to_radians(),
        yaw_rad: 0.0,
        roll_rad: 0.0,
    };
    let c = m.cam_from_head();
    let r = glam::Mat3::from(c.matrix3);
    let row = |i: usize| {
        let v = r.row(i);
        format!("[{:.9}, {:.9}, {:.9}]", v.x, v.y, v.z)
    };
    format!(
        "[mount]\n# Nominal synth mount (the per-subject mount is in each frame's ground truth).\nrotation = [{}, {}, {}]\ntranslation_m = [{:.9}, {:.9}, {:.9}]\n",
        row(0),
        row(1),
        row(2),
        c.translation.x,
        c.translation.y,
        c.translation.z
    )
}

/// The built-in default: a 190-degree equidistant lens filling a `w x h` image the way
/// ffmpeg's `v360` fisheye input assumes (image circle inscribed in the shorter side).
pub fn default_calibration_toml(w: u32, h: u32) -> String {
    let half = 95f64.to_radians();
    let f = (0.5 * f64::from(w.min(h)) - 0.5) / half;
    format!(
        "# f2m synth built-in lens: 190-degree equidistant.\nformat = 1\nwidth_px = {w}\nheight_px = {h}\n\n[lens]\nmodel = \"equidistant\"\nf_px = {f:.9}\ncx_px = {:.1}\ncy_px = {:.1}\nfov_deg = 190.0\n\n{}",
        f64::from(w) * 0.5,
        f64::from(h) * 0.5,
        nominal_mount_toml()
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use f2m_runtime::recording::{to_rgb8, FrameLayout, PixelFormat};

    fn psnr(a: &[u8], b: &[u8]) -> f64 {
        let mse = a
            .iter()
            .zip(b)
            .map(|(x, y)| (f64::from(*x) - f64::from(*y)).powi(2))
            .sum::<f64>()
            / a.len() as f64;
        10.0 * (255.0f64 * 255.0 / mse.max(1e-12)).log10()
    }

    /// A test picture with flat areas, gradients, hard edges and fine noise.
    fn picture(w: usize, h: usize) -> Vec<u8> {
        let mut rng = Pcg32::new(5);
        let mut v = vec![0u8; w * h * 3];
        for y in 0..h {
            for x in 0..w {
                let i = (y * w + x) * 3;
                let edge = ((x / 13 + y / 17) % 2) as f32 * 90.0;
                let r = (x as f32 * 2.0 + edge) % 256.0;
                let g = (y as f32 * 1.5 + 40.0 + rng.f32() * 20.0) % 256.0;
                let b = if (x as i32 - 40).pow(2) + (y as i32 - 30).pow(2) < 400 { 230.0 } else { 50.0 };
                v[i] = r as u8;
                v[i + 1] = g as u8;
                v[i + 2] = b as u8;
            }
        }
        v
    }

    #[test]
    fn jpeg_artefacts_match_a_real_codec() {
        let (w, h) = (96usize, 72usize);
        let src = picture(w, h);
        for q in [30u8, 60, 90] {
            // The image crate's baseline encoder and decoder.
            let mut enc = Vec::new();
            image::codecs::jpeg::JpegEncoder::new_with_quality(&mut enc, q)
                .encode(&src, w as u32, h as u32, image::ExtendedColorType::Rgb8)
                .unwrap();
            let real = image::load_from_memory_with_format(&enc, image::ImageFormat::Jpeg)
                .unwrap()
                .to_rgb8()
                .into_raw();
            // The image crate encodes 4:4:4.
            let mut ours = src.clone();
            Jpeg::new(w, h).round_trip(&mut ours, w, h, q, Chroma::C444);
            let (p_real, p_ours, p_same) = (psnr(&src, &real), psnr(&src, &ours), psnr(&real, &ours));
            // The same loss as a real codec at that quality, and mostly the same pixels.
            assert!((p_real - p_ours).abs() < 1.0, "q {q}: codec {p_real:.1} dB, ours {p_ours:.1} dB");
            assert!(p_same > p_real.min(p_ours) + 3.0, "q {q}: ours vs codec {p_same:.1} dB ({p_real:.1})");
            assert!(p_ours < 45.0, "q {q}: no artefacts at all ({p_ours:.1} dB)");
            // Subsampled chroma loses more (this picture has hard colour edges).
            for c in [Chroma::C422, Chroma::C420] {
                let mut sub = src.clone();
                Jpeg::new(w, h).round_trip(&mut sub, w, h, q, c);
                let p = psnr(&src, &sub);
                assert!(p < p_ours + 0.01 && p > 20.0, "q {q} {c:?}: {p:.1} vs {p_ours:.1} dB");
            }
        }
        // Lower quality loses more.
        let mut a = src.clone();
        let mut b = src.clone();
        let mut j = Jpeg::new(w, h);
        j.round_trip(&mut a, w, h, 30, Chroma::C444);
        j.round_trip(&mut b, w, h, 95, Chroma::C444);
        assert!(psnr(&src, &a) + 4.0 < psnr(&src, &b));
    }

    #[test]
    fn sensor_exposure_and_noise_follow_their_settings() {
        use super::super::scene::Rays;
        struct Flat;
        impl Unprojector for Flat {
            fn unproject(&self, _: Vec2) -> Option<Vec3> {
                Some(Vec3::Z)
            }
        }
        let (w, h) = (64usize, 64usize);
        let rays = Rays::new(&Flat, w, h);
        let theta2 = vec![0.0; w * h];
        let mut scratch = SensorScratch::new(w, h);
        let base = Sensor {
            auto_exposure: false,
            gain: 1.0,
            white_balance: [1.0; 3],
            vignette: 0.0,
            gamma: 1.0,
            read_sigma: 0.0,
            shot_k: 0.0,
            blur: Blur::None,
            jpeg_quality: None,
            jpeg_chroma: Chroma::C422,
        };
        let stats = |s: &Sensor, scratch: &mut SensorScratch| {
            let mut rgb = vec![[100.0f32; 3]; w * h];
            let mut out = vec![0u8; w * h * 3];
            s.expose(&mut rgb, &rays, &theta2, &mut Pcg32::new(1), scratch, &mut out);
            let n = out.len() as f64;
            let mean = out.iter().map(|&v| f64::from(v)).sum::<f64>() / n;
            let var = out.iter().map(|&v| (f64::from(v) - mean).powi(2)).sum::<f64>() / n;
            (mean, var.sqrt())
        };
        assert_eq!(stats(&base, &mut scratch), (100.0, 0.0));
        let (m, _) = stats(&Sensor { gain: 2.0, ..base }, &mut scratch);
        assert!((m - 200.0).abs() < 0.6, "{m}");
        let (m, _) = stats(&Sensor { gain: 4.0, ..base }, &mut scratch);
        assert!((m - 255.0).abs() < 0.6, "over-exposure saturates: {m}");
        let (m, _) = stats(&Sensor { gamma: 2.0, ..base }, &mut scratch);
        let expect = 255.0 * (100.0f64 / 255.0).powf(0.5);
        assert!((m - expect).abs() < 1.0, "{m} vs {expect}");
        let (m, sd) = stats(&Sensor { read_sigma: 4.0, ..base }, &mut scratch);
        assert!((m - 100.0).abs() < 0.3 && (sd - 4.0).abs() < 0.3, "{m} {sd}");
        // Shot noise: variance k * value on top.
        let (_, sd) = stats(&Sensor { read_sigma: 2.0, shot_k: 0.25, ..base }, &mut scratch);
        let expect = (4.0f64 + 25.0).sqrt();
        assert!((sd - expect).abs() < 0.4, "{sd} vs {expect}");
        // Auto-exposure meters a dark frame up to the target level.
        let (m, _) = stats(&Sensor { auto_exposure: true, ..base }, &mut scratch);
        assert!((m - f64::from(AUTO_EXPOSURE_TARGET)).abs() < 1.0, "{m}");
    }

    #[test]
    fn yuyv_and_grey_round_trip_through_the_runtime_decoder() {
        let rgb: Vec<u8> = (0..8 * 2 * 3).map(|i| ((i * 37) % 256) as u8).collect();
        let mut yuyv = vec![0u8; 8 * 2 * 2];
        convert(&rgb, 8, OutFormat::Yuyv, &mut yuyv);
        let layout = FrameLayout {
            pixel_format: PixelFormat::Yuyv,
            width_px: 8,
            height_px: 2,
            stride_bytes: 16,
        };
        let mut back = vec![0u8; rgb.len()];
        to_rgb8(&layout, &yuyv, &mut back).unwrap();
        // Grey pixels survive 4:2:2 exactly up to rounding.
        let grey_rgb: Vec<u8> = (0..16)
            .flat_map(|i| {
                let g = (i * 15) as u8;
                [g, g, g]
            })
            .collect();
        convert(&grey_rgb, 8, OutFormat::Yuyv, &mut yuyv);
        to_rgb8(&layout, &yuyv, &mut back).unwrap();
        for (a, b) in grey_rgb.iter().zip(back.iter()) {
            assert!((i32::from(*a) - i32::from(*b)).abs() <= 2, "{a} vs {b}");
        }
        let mut grey = vec![0u8; 16];
        convert(&grey_rgb, 8, OutFormat::Grey, &mut grey);
        for (g, p) in grey.iter().zip(grey_rgb.chunks(3)) {
            assert!((i32::from(*g) - i32::from(p[0])).abs() <= 1);
        }
    }
}
