//! The f32 fast path of the lens maths, for callers that project many points per frame
//! (the synthetic renderer, `f2m-synth`, projects every vertex of every frame).
//!
//! [`FastLens`] projects in f32 with the same closed forms as the f64 models: the
//! equidistant `r = f theta` and the Kannala-Brandt polynomial (one implementation,
//! [`super::kb_theta_d`], serves both precisions); other models fall back to the f64
//! [`Lens::project`]. It agrees with [`Lens::project`] to well under a pixel (tested);
//! anything that must be exact (ground truth, tables) goes through [`Lens`] itself.
//! Trigonometry is `libm`'s, so results are the same on every target. `no_std`.

use glam::{Vec2, Vec3};

use super::{kb_theta_d, Lens};

/// A lens in f32, for projecting many points.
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
    /// Models without an f32 closed form (OCamCalib): the f64 path.
    Generic(Lens),
}

/// Angle from the axis and in-plane radius of a ray, `None` when the ray is on the axis
/// (then it sees the principal point when it looks forward, nothing otherwise).
#[inline]
fn theta_r(p: Vec3) -> Result<(f32, f32), bool> {
    let r = libm::sqrtf(p.x * p.x + p.y * p.y);
    if r == 0.0 {
        return Err(p.z > 0.0);
    }
    Ok((libm::atan2f(r, p.z), r))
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
                k: l.k.map(|k| k as f32),
                max_theta_rad,
            },
            other => FastLens::Generic(other.clone()),
        }
    }

    /// The pixel that sees `p` (camera frame, any length > 0); `None` past the lens's
    /// range.
    #[inline]
    pub fn project(&self, p: Vec3) -> Option<Vec2> {
        match self {
            FastLens::Equidistant { f_px, cx_px, cy_px, max_theta_rad } => {
                let (theta, r) = match theta_r(p) {
                    Ok(tr) => tr,
                    Err(forward) => return forward.then_some(Vec2::new(*cx_px, *cy_px)),
                };
                if !(theta <= *max_theta_rad) {
                    return None;
                }
                let k = f_px * theta / r;
                Some(Vec2::new(cx_px + k * p.x, cy_px + k * p.y))
            }
            FastLens::KannalaBrandt { fx_px, fy_px, cx_px, cy_px, k, max_theta_rad } => {
                let (theta, r) = match theta_r(p) {
                    Ok(tr) => tr,
                    Err(forward) => return forward.then_some(Vec2::new(*cx_px, *cy_px)),
                };
                if !(theta <= *max_theta_rad) {
                    return None;
                }
                let s = kb_theta_d(theta, *k, 1.0) / r;
                Some(Vec2::new(cx_px + fx_px * s * p.x, cy_px + fy_px * s * p.y))
            }
            FastLens::Generic(l) => l.project(p),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lens::{Equidistant, KannalaBrandt};

    #[test]
    fn fast_lens_agrees_with_the_lens_module() {
        let lenses = [
            Lens::Equidistant(Equidistant::new(76.0, 128.0, 128.0, 190.0).unwrap()),
            Lens::KannalaBrandt(
                KannalaBrandt::new(300.0, 302.0, 640.2, 512.7, [0.02, -0.01, 0.003, -0.0004], 190.0).unwrap(),
            ),
        ];
        for lens in &lenses {
            let fast = FastLens::new(lens);
            for i in 0..200 {
                let a = i as f32 * 0.37;
                let p = Vec3::new(a.cos() * (i as f32 * 0.01), a.sin() * 0.8, (i as f32 * 0.13).cos());
                match (lens.project(p), fast.project(p)) {
                    (Some(e), Some(f)) => assert!((e - f).length() < 5e-3, "{p:?}: {e:?} vs {f:?}"),
                    (None, None) => {}
                    (e, f) => {
                        // Only right at the edge of the range may the two disagree.
                        let theta = (p.x.hypot(p.y)).atan2(p.z) as f64;
                        assert!((theta - lens.max_theta_rad()).abs() < 1e-5, "{p:?}: {e:?} vs {f:?}");
                    }
                }
            }
            assert_eq!(fast.project(Vec3::Z), lens.project(Vec3::Z));
            assert_eq!(fast.project(-Vec3::Z), None);
        }
    }
}
