//! Fisheye lens models and the calibration that binds one to a sensor and a mount.
//!
//! Contract (see `ARCHITECTURE.md`, "Frames and units", and `docs/calibration.md`):
//! - Rays are in the camera frame, OpenCV convention: x right, y down, z along the optical
//!   axis. They need not be unit length; [`Lens::unproject`] returns unit rays.
//! - Pixels are `(u, v)` with the origin at the top-left corner of the top-left pixel, so
//!   pixel `(i, j)` has its centre at `(i + 0.5, j + 0.5)`. Importers convert from the
//!   conventions of OpenCV (centre of the top-left pixel at `(0, 0)`) and OCamCalib
//!   (`(row, column)`, centre of the top-left pixel at `(0, 0)`).
//! - `theta` is the angle between a ray and the optical axis. Every lens has a valid range
//!   `[0, max_theta_rad()]` over which its mapping is checked to be monotonic; rays or
//!   pixels outside it give `None`, never a wrong answer.
//! - [`Lens::project`] and [`Lens::unproject`] are exact inverses over the valid range
//!   (to ~1e-9 rad in f64): Kannala-Brandt inverts its polynomial by Newton iteration as
//!   OpenCV's `cv::fisheye::undistortPoints` does; OCamCalib starts from the file's
//!   inverse polynomial `invpol` (as OCamCalib's `world2cam`) and refines it on the direct
//!   polynomial `ss` (the one `cam2world` uses), so the two directions agree.
//! - All maths is f64 with `libm`, so results are the same on every target; the f32 glam
//!   entry points round only at the boundary.
//!
//! Files: one per model (`equidistant`, `kannala_brandt`, `ocam`), `calibration` (the
//! mount and the calibration with its fingerprint), [`fast`] (the f32 projection for
//! callers that project every vertex of a frame); this file holds the shared checks and
//! the [`Lens`] that dispatches to the models. This module is `no_std`; reading
//! calibration files is in [`file`] (`std`: one file per format).

use glam::{DMat3, DQuat, DVec2, DVec3, Vec2, Vec3};

use crate::hash::Fnv1a64;

pub mod fast;
#[cfg(feature = "std")]
pub mod file;
#[cfg(feature = "std")]
mod yaml;

#[cfg(feature = "std")]
pub use file::CalibError;
pub use fast::FastLens;

mod calibration;
mod equidistant;
mod kannala_brandt;
mod ocam;

pub use calibration::{Calibration, Mount, ROTATION_TOLERANCE};
pub use equidistant::Equidistant;
pub(crate) use kannala_brandt::kb_theta_d;
pub use kannala_brandt::KannalaBrandt;
pub use ocam::Ocam;

/// Most polynomial coefficients an OCamCalib lens may have (`ss` and `invpol` each).
pub const MAX_POLY_COEFFS: usize = 32;

/// Largest sensor side (pixel coordinates are stored as `u16`, `0xFFFF` marks "invalid").
pub const MAX_SENSOR_PX: u32 = 0xFFFE;

/// Polynomial coefficients, lowest order first.
pub type Poly = heapless::Vec<f64, MAX_POLY_COEFFS>;

/// Why lens or calibration parameters are not usable. `field` is the calibration-file key
/// (`docs/calibration.md`); importers of other formats rename it to their own key.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum LensError {
    #[error("{field}: expected a finite number, found {found}")]
    NonFinite { field: &'static str, found: f64 },
    #[error("{field}: expected {expected}, found {found}")]
    OutOfRange {
        field: &'static str,
        expected: &'static str,
        found: f64,
    },
    #[error(
        "{field}: the lens mapping must increase monotonically with the angle from the axis \
         up to {needed_deg:.3} deg, but it stops increasing at {at_deg:.3} deg"
    )]
    NonMonotonic {
        field: &'static str,
        at_deg: f64,
        needed_deg: f64,
    },
    #[error("{field}: expected a field of view of at most {max_deg:.3} deg (the lens's valid range), found {fov_deg:.3} deg")]
    FovPastRange {
        field: &'static str,
        fov_deg: f64,
        max_deg: f64,
    },
    #[error("{field}: expected 1 to {max} coefficients, found {found}")]
    Coefficients {
        field: &'static str,
        max: usize,
        found: usize,
    },
}

fn finite(field: &'static str, x: f64) -> Result<f64, LensError> {
    if x.is_finite() {
        Ok(x)
    } else {
        Err(LensError::NonFinite { field, found: x })
    }
}

fn positive(field: &'static str, x: f64) -> Result<f64, LensError> {
    finite(field, x)?;
    if x > 0.0 {
        Ok(x)
    } else {
        Err(LensError::OutOfRange {
            field,
            expected: "a value > 0",
            found: x,
        })
    }
}

/// Half of a field of view in degrees, checked against `(0, 360]`.
fn half_fov_rad(field: &'static str, fov_deg: f64) -> Result<f64, LensError> {
    positive(field, fov_deg)?;
    if fov_deg > 360.0 {
        return Err(LensError::FovPastRange {
            field,
            fov_deg,
            max_deg: 360.0,
        });
    }
    Ok(fov_deg.to_radians() * 0.5)
}

/// Direction of the ray with angle `theta` from the axis and azimuth `(cos, sin)` in the
/// image plane.
fn ray_from_theta(theta: f64, dir: DVec2) -> DVec3 {
    let s = libm::sin(theta);
    DVec3::new(s * dir.x, s * dir.y, libm::cos(theta))
}

/// Angle from the optical axis and the unit in-plane direction of a ray (`None` for a zero
/// or non-finite ray, or a ray straight backwards whose direction is undefined).
fn theta_and_dir(ray: DVec3) -> Option<(f64, DVec2)> {
    if !ray.is_finite() {
        return None;
    }
    let r = libm::hypot(ray.x, ray.y);
    if r == 0.0 {
        return if ray.z > 0.0 {
            Some((0.0, DVec2::new(1.0, 0.0)))
        } else {
            None
        };
    }
    Some((libm::atan2(r, ray.z), DVec2::new(ray.x / r, ray.y / r)))
}

/// Relative slack at the edge of a lens's valid range (rounding of rays computed at the edge).
const EDGE: f64 = 1.0 + 1e-12;

/// Angle scan step for the monotonicity checks.
const SCAN_STEPS: usize = 4096;

// ----------------------------------------------------------------------------------------
// Lens

/// One of the supported lens models.
// The OCamCalib variant carries its polynomials inline (no heap in `no_std`); a lens is
// built once per calibration, so its size does not matter.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq)]
pub enum Lens {
    Equidistant(Equidistant),
    KannalaBrandt(KannalaBrandt),
    Ocam(Ocam),
}

impl Lens {
    /// The model's name as written in calibration files.
    pub fn model_name(&self) -> &'static str {
        match self {
            Lens::Equidistant(_) => "equidistant",
            Lens::KannalaBrandt(_) => "kannala_brandt",
            Lens::Ocam(_) => "ocam",
        }
    }

    /// Largest angle between a ray and the optical axis that the lens maps.
    pub fn max_theta_rad(&self) -> f64 {
        match self {
            Lens::Equidistant(l) => l.max_theta_rad,
            Lens::KannalaBrandt(l) => l.max_theta_rad,
            Lens::Ocam(l) => l.max_theta_rad,
        }
    }

    /// The pixel that sees `ray_in_cam` (any length > 0); `None` past `max_theta_rad()`.
    pub fn project_f64(&self, ray_in_cam: DVec3) -> Option<DVec2> {
        let px = match self {
            Lens::Equidistant(l) => l.project(ray_in_cam),
            Lens::KannalaBrandt(l) => l.project(ray_in_cam),
            Lens::Ocam(l) => l.project(ray_in_cam),
        }?;
        px.is_finite().then_some(px)
    }

    /// The unit ray seen by pixel position `px`; `None` past `max_theta_rad()`.
    pub fn unproject_f64(&self, px: DVec2) -> Option<DVec3> {
        if !px.is_finite() {
            return None;
        }
        let ray = match self {
            Lens::Equidistant(l) => l.unproject(px),
            Lens::KannalaBrandt(l) => l.unproject(px),
            Lens::Ocam(l) => l.unproject(px),
        }?;
        ray.is_finite().then_some(ray)
    }

    /// f32 form of [`Lens::project_f64`].
    pub fn project(&self, ray_in_cam: Vec3) -> Option<Vec2> {
        self.project_f64(ray_in_cam.as_dvec3()).map(|p| p.as_vec2())
    }

    /// f32 form of [`Lens::unproject_f64`].
    pub fn unproject(&self, px: Vec2) -> Option<Vec3> {
        self.unproject_f64(px.as_dvec2()).map(|r| r.as_vec3())
    }

    fn hash_into(&self, h: &mut Fnv1a64) {
        match self {
            Lens::Equidistant(l) => {
                h.u64(1);
                h.f64s(&[l.f_px, l.cx_px, l.cy_px, l.max_theta_rad]);
            }
            Lens::KannalaBrandt(l) => {
                h.u64(2);
                h.f64s(&[l.fx_px, l.fy_px, l.cx_px, l.cy_px]);
                h.f64s(&l.k);
                h.f64(l.max_theta_rad);
            }
            Lens::Ocam(l) => {
                h.u64(3);
                h.u64(l.ss.len() as u64);
                h.f64s(&l.ss);
                h.u64(l.invpol.len() as u64);
                h.f64s(&l.invpol);
                h.f64s(&[l.xc_row_px, l.yc_col_px, l.c, l.d, l.e, l.max_theta_rad]);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::f64::consts::PI;

    fn angle(a: DVec3, b: DVec3) -> f64 {
        libm::atan2(a.cross(b).length(), a.dot(b))
    }

    fn rays(max_theta: f64) -> impl Iterator<Item = DVec3> {
        (0..=40).flat_map(move |i| {
            let theta = max_theta * i as f64 / 40.0;
            (0..12).map(move |j| {
                let az = 2.0 * PI * j as f64 / 12.0 + 0.1;
                ray_from_theta(theta, DVec2::new(libm::cos(az), libm::sin(az)))
            })
        })
    }

    fn ocam_example() -> Lens {
        // A 1280x1024 OCamCalib-style lens: nearly equidistant, ~200 deg diagonal.
        let ss = [-3.2e2, 0.0, 1.1e-3, -4.0e-7, 6.0e-10];
        let invpol = [4.0e2, 2.0e2];
        Lens::Ocam(
            Ocam::new(
                &ss,
                &invpol,
                511.5,
                639.5,
                (1.0, 0.0, 0.0),
                1280,
                1024,
                None,
            )
            .unwrap(),
        )
    }

    fn all_lenses() -> [Lens; 3] {
        [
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
            ocam_example(),
        ]
    }

    #[test]
    fn round_trip_all_models() {
        for lens in all_lenses() {
            let max = lens.max_theta_rad();
            assert!(max > 1.5, "{}: {max}", lens.model_name());
            for ray in rays(max) {
                let px = lens.project_f64(ray).unwrap();
                let back = lens.unproject_f64(px).unwrap();
                let err = angle(ray, back);
                assert!(
                    err < 1e-9,
                    "{} ray {ray:?} px {px:?} err {err}",
                    lens.model_name()
                );
            }
            // Past the range: None both ways.
            let beyond = ray_from_theta(max + 0.01, DVec2::new(0.6, 0.8));
            assert!(lens.project_f64(beyond).is_none(), "{}", lens.model_name());
        }
    }

    #[test]
    fn axis_conventions() {
        // Right (+x) lands right of the centre, down (+y) lands below it, for every model.
        for lens in all_lenses() {
            let c = lens.project_f64(DVec3::Z).unwrap();
            let r = lens.project_f64(DVec3::new(0.3, 0.0, 1.0)).unwrap();
            let d = lens.project_f64(DVec3::new(0.0, 0.3, 1.0)).unwrap();
            assert!(
                r.x > c.x + 1.0 && libm::fabs(r.y - c.y) < 1e-9,
                "{}",
                lens.model_name()
            );
            assert!(
                d.y > c.y + 1.0 && libm::fabs(d.x - c.x) < 1e-9,
                "{}",
                lens.model_name()
            );
        }
    }

    #[test]
    fn ocam_matches_hand_computed_world2cam() {
        // cam2world of pixel (row 600.5, col 700.25) by the published C formulas
        // (ocam_functions.cpp), c=1.01 d=0.02 e=-0.03, then world2cam back.
        let ss = [-3.2e2, 0.0, 1.1e-3, -4.0e-7, 6.0e-10];
        let l = Ocam::new(
            &ss,
            &[4.0e2, 2.0e2],
            511.5,
            639.5,
            (1.01, 0.02, -0.03),
            1280,
            1024,
            None,
        )
        .unwrap();
        let (row, col) = (600.5, 700.25);
        let invdet = 1.0 / (1.01 - 0.02 * -0.03);
        let xp = invdet * ((row - 511.5) - 0.02 * (col - 639.5));
        let yp = invdet * (0.03 * (row - 511.5) + 1.01 * (col - 639.5));
        let r = libm::hypot(xp, yp);
        let zp = -3.2e2 + 1.1e-3 * r * r - 4.0e-7 * r * r * r + 6.0e-10 * r * r * r * r;
        let ocam_ray = DVec3::new(xp, yp, zp).normalize();
        let ours = l.unproject(DVec2::new(col + 0.5, row + 0.5)).unwrap();
        let expected = DVec3::new(ocam_ray.y, ocam_ray.x, -ocam_ray.z);
        assert!(angle(ours, expected) < 1e-12);
        let px = l.project(ours).unwrap();
        assert!(
            (px - DVec2::new(col + 0.5, row + 0.5)).length() < 1e-7,
            "{px:?}"
        );
    }

    #[test]
    fn kb_agrees_with_opencv_formula_below_90_deg() {
        // OpenCV: x = X/Z, r = |x|, theta = atan(r), xd = x theta_d / r, u = fx xd + cx.
        let l = KannalaBrandt::from_opencv(
            300.0,
            310.0,
            320.0,
            240.0,
            [0.1, -0.02, 0.004, -0.0005],
            180.0,
        )
        .unwrap();
        let ray = DVec3::new(0.4, -0.7, 0.9);
        let (x, y) = (ray.x / ray.z, ray.y / ray.z);
        let r = libm::hypot(x, y);
        let th = libm::atan(r);
        let td = l.theta_d(th);
        let (u, v) = (300.0 * x * td / r + 320.0, 310.0 * y * td / r + 240.0);
        let p = Lens::KannalaBrandt(l).project_f64(ray).unwrap();
        assert!((p - DVec2::new(u + 0.5, v + 0.5)).length() < 1e-9);
    }

    #[test]
    fn bad_parameters_are_errors() {
        assert!(matches!(
            KannalaBrandt::new(300.0, 300.0, 0.0, 0.0, [-0.3, 0.0, 0.0, 0.0], 190.0),
            Err(LensError::NonMonotonic {
                field: "lens.k",
                ..
            })
        ));
        assert!(matches!(
            Equidistant::new(f64::NAN, 0.0, 0.0, 190.0),
            Err(LensError::NonFinite {
                field: "lens.f_px",
                ..
            })
        ));
        assert!(matches!(
            Equidistant::new(70.0, 0.0, 0.0, 400.0),
            Err(LensError::FovPastRange {
                field: "lens.fov_deg",
                ..
            })
        ));
        let ss = [-3.2e2, 0.0, 1.1e-3, -4.0e-7, 6.0e-10];
        assert!(matches!(
            Ocam::new(
                &ss,
                &[1.0],
                511.5,
                639.5,
                (1.0, 0.0, 0.0),
                1280,
                1024,
                Some(260.0)
            ),
            Err(LensError::FovPastRange {
                field: "lens.fov_deg",
                ..
            })
        ));
        // ss whose angle turns back before the image corner.
        let bad = [-3.2e2, 0.0, -3.0e-3];
        assert!(matches!(
            Ocam::new(
                &bad,
                &[1.0],
                511.5,
                639.5,
                (1.0, 0.0, 0.0),
                1280,
                1024,
                None
            ),
            Err(LensError::NonMonotonic {
                field: "lens.ss",
                ..
            })
        ));
        assert!(Mount::from_rows(
            [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]],
            [0.0; 3]
        )
        .is_err());
    }

    #[test]
    fn fingerprint_is_stable_and_sensitive() {
        let lens = Lens::Equidistant(Equidistant::new(76.0, 128.0, 128.0, 190.0).unwrap());
        let a = Calibration::new(256, 256, lens.clone(), Mount::IDENTITY).unwrap();
        let q = Mount::from_quat_xyzw([0.0, 0.0, 0.0, 1.0], [0.0; 3]).unwrap();
        let b = Calibration::new(256, 256, lens.clone(), q).unwrap();
        assert_eq!(a.fingerprint(), b.fingerprint());
        let c = Calibration::new(256, 255, lens, Mount::IDENTITY).unwrap();
        assert_ne!(a.fingerprint(), c.fingerprint());
    }
}
