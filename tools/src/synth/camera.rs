//! The synthetic camera: the lens as the renderer uses it, and the sensor.
//!
//! - [`FastLens`] projects in f32 with the closed forms of the equidistant and
//!   Kannala-Brandt models (the renderer projects every vertex of every frame) and falls
//!   back to the lens module's f64 path for other models. It agrees with
//!   [`f2m_runtime::lens::Lens::project`] to well under a pixel (tested); ground truth is
//!   always projected with the lens module itself.
//! - [`Sensor`]: white balance, gain, vignetting (falling with the square of the angle
//!   from the axis), additive uniform noise (one byte per channel, scaled), the black
//!   outside the lens's image circle, and the output formats (RGB24, GREY as full-range
//!   BT.601 luma, YUYV as limited-range BT.601, the inverse of the runtime's decoder).

use f2m_runtime::lens::Lens;
use glam::{Vec2, Vec3};

use super::mount::MOUNT_RANGES;
use super::raster::Projector;
use super::rng::Pcg32;
use super::scene::{Rays, Unprojector};

/// The lens, as used per vertex and per pixel by the renderer.
#[derive(Clone, Debug)]
pub enum FastLens {
    Equidistant {
        f_px: f32,
        cx_px: f32,
        cy_px: f32,
        max_theta_rad: f32,
    },
    KannalaBrandt {
        fx_px: f32,
        fy_px: f32,
        cx_px: f32,
        cy_px: f32,
        k: [f32; 4],
        max_theta_rad: f32,
    },
    Generic(Lens),
}

impl FastLens {
    pub fn new(lens: &Lens) -> Self {
        let max_theta_rad = lens.max_theta_rad() as f32;
        match lens {
            Lens::Equidistant(l) => FastLens::Equidistant {
                f_px: l.f_px as f32,
                cx_px: l.cx_px as f32,
                cy_px: l.cy_px as f32,
                max_theta_rad,
            },
            Lens::KannalaBrandt(l) => FastLens::KannalaBrandt {
                fx_px: l.fx_px as f32,
                fy_px: l.fy_px as f32,
                cx_px: l.cx_px as f32,
                cy_px: l.cy_px as f32,
                k: [l.k[0] as f32, l.k[1] as f32, l.k[2] as f32, l.k[3] as f32],
                max_theta_rad,
            },
            other => FastLens::Generic(other.clone()),
        }
    }
}

impl Projector for FastLens {
    #[inline]
    fn project(&self, p: Vec3) -> Option<Vec2> {
        match self {
            FastLens::Equidistant {
                f_px,
                cx_px,
                cy_px,
                max_theta_rad,
            } => {
                let r = (p.x * p.x + p.y * p.y).sqrt();
                if r == 0.0 {
                    return (p.z > 0.0).then_some(Vec2::new(*cx_px, *cy_px));
                }
                let theta = r.atan2(p.z);
                if !(theta <= *max_theta_rad) {
                    return None;
                }
                let k = f_px * theta / r;
                Some(Vec2::new(cx_px + k * p.x, cy_px + k * p.y))
            }
            FastLens::KannalaBrandt {
                fx_px,
                fy_px,
                cx_px,
                cy_px,
                k,
                max_theta_rad,
            } => {
                let r = (p.x * p.x + p.y * p.y).sqrt();
                if r == 0.0 {
                    return (p.z > 0.0).then_some(Vec2::new(*cx_px, *cy_px));
                }
                let theta = r.atan2(p.z);
                if !(theta <= *max_theta_rad) {
                    return None;
                }
                let t2 = theta * theta;
                let td = theta * (1.0 + t2 * (k[0] + t2 * (k[1] + t2 * (k[2] + t2 * k[3]))));
                let s = td / r;
                Some(Vec2::new(cx_px + fx_px * s * p.x, cy_px + fy_px * s * p.y))
            }
            FastLens::Generic(l) => l.project(p),
        }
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
    pub fn name(self) -> &'static str {
        match self {
            OutFormat::Rgb24 => "rgb24",
            OutFormat::Yuyv => "yuyv",
            OutFormat::Grey => "grey",
        }
    }
}

/// One clip's sensor settings.
#[derive(Clone, Copy, Debug)]
pub struct Sensor {
    pub gain: f32,
    pub white_balance: [f32; 3],
    /// Brightness lost at the edge of the lens's range (`theta = max_theta`).
    pub vignette: f32,
    /// Standard deviation of the additive noise, 0-255 units.
    pub noise_sigma: f32,
}

impl Sensor {
    pub fn draw(rng: &mut Pcg32) -> Self {
        Self {
            gain: rng.range(0.8, 1.2),
            white_balance: [rng.range(0.92, 1.08), 1.0, rng.range(0.92, 1.08)],
            vignette: rng.range(0.0, 0.45),
            noise_sigma: rng.range(1.0, 6.0),
        }
    }

    /// Expose the canvas colours into packed RGB8 `out` (`width * height * 3`), pixels
    /// without a ray black. `theta2` is each pixel's `(theta / max_theta)^2`.
    pub fn expose(
        &self,
        rgb: &[[f32; 3]],
        rays: &Rays,
        theta2: &[f32],
        rng: &mut Pcg32,
        out: &mut [u8],
    ) {
        // Uniform noise from one byte per channel (standard deviation 256 / sqrt(12) =
        // 73.9 before scaling), looked up already scaled.
        let k_noise = self.noise_sigma / 73.9;
        let mut lut = [0.0f32; 256];
        for (b, l) in lut.iter_mut().enumerate() {
            *l = (b as f32 - 127.5) * k_noise + 0.5; // + 0.5: round to nearest below
        }
        let g = [
            self.gain * self.white_balance[0],
            self.gain * self.white_balance[1],
            self.gain * self.white_balance[2],
        ];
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
            let bits = rng.next_u32();
            let v = 1.0 - self.vignette * t2;
            for (c, oc) in o.iter_mut().enumerate() {
                let n = lut[((bits >> (8 * c)) & 0xff) as usize];
                // Truncation after the clamp to [0, 255.99]: the saturating cast is exact.
                *oc = (px[c] * g[c] * v + n).clamp(0.0, 255.99) as u8;
            }
        }
    }
}

/// Convert packed RGB8 to `format` in `out` (`width * height * bytes_per_pixel`; YUYV
/// needs an even width).
pub fn convert(rgb: &[u8], width: usize, format: OutFormat, out: &mut [u8]) {
    match format {
        OutFormat::Rgb24 => {
            let n = out.len().min(rgb.len());
            out[..n].copy_from_slice(&rgb[..n]);
        }
        OutFormat::Grey => {
            for (o, p) in out.iter_mut().zip(rgb.chunks_exact(3)) {
                let y = 0.299 * f32::from(p[0]) + 0.587 * f32::from(p[1]) + 0.114 * f32::from(p[2]);
                *o = (y + 0.5).clamp(0.0, 255.0) as u8;
            }
        }
        OutFormat::Yuyv => {
            let _ = width;
            for (o, p) in out.chunks_exact_mut(4).zip(rgb.chunks_exact(6)) {
                let (r0, g0, b0) = (f32::from(p[0]), f32::from(p[1]), f32::from(p[2]));
                let (r1, g1, b1) = (f32::from(p[3]), f32::from(p[4]), f32::from(p[5]));
                let y =
                    |r: f32, g: f32, b: f32| 16.0 + (65.481 * r + 128.553 * g + 24.966 * b) / 255.0;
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
    }
}

/// The mean of the documented mount ranges, as the header calibration's nominal mount.
fn nominal_mount_toml() -> String {
    let m = super::mount::Mount {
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
    use f2m_runtime::lens::{Equidistant, KannalaBrandt};
    use f2m_runtime::recording::{to_rgb8, FrameLayout, PixelFormat};

    #[test]
    fn fast_lens_agrees_with_the_lens_module() {
        let lenses = [
            Lens::Equidistant(Equidistant::new(76.0, 128.0, 128.0, 190.0).unwrap()),
            Lens::KannalaBrandt(
                KannalaBrandt::new(
                    300.0,
                    302.0,
                    640.2,
                    512.7,
                    [0.02, -0.01, 0.003, -0.0004],
                    190.0,
                )
                .unwrap(),
            ),
        ];
        for lens in &lenses {
            let fast = FastLens::new(lens);
            for i in 0..200 {
                let a = i as f32 * 0.37;
                let p = Vec3::new(
                    a.cos() * (i as f32 * 0.01),
                    a.sin() * 0.8,
                    (i as f32 * 0.13).cos(),
                );
                match (lens.project(p), fast.project(p)) {
                    (Some(e), Some(f)) => assert!((e - f).length() < 5e-3, "{p:?}: {e:?} vs {f:?}"),
                    (None, None) => {}
                    (e, f) => {
                        // Only right at the edge of the range may the two disagree.
                        let theta = (p.x.hypot(p.y)).atan2(p.z) as f64;
                        assert!(
                            (theta - lens.max_theta_rad()).abs() < 1e-5,
                            "{p:?}: {e:?} vs {f:?}"
                        );
                    }
                }
            }
        }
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
