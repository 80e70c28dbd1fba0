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
//! This module is `no_std`; reading calibration files is in [`file`] (`std`); [`fast`] is
//! the f32 projection for callers that project every vertex of a frame.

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

// ----------------------------------------------------------------------------------------
// Equidistant

/// The ideal equidistant fisheye: `r = f * theta` pixels from the centre.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Equidistant {
    pub f_px: f64,
    pub cx_px: f64,
    pub cy_px: f64,
    max_theta_rad: f64,
}

impl Equidistant {
    /// `fov_deg` is the full field of view (twice the largest angle from the axis).
    pub fn new(f_px: f64, cx_px: f64, cy_px: f64, fov_deg: f64) -> Result<Self, LensError> {
        Ok(Self {
            f_px: positive("lens.f_px", f_px)?,
            cx_px: finite("lens.cx_px", cx_px)?,
            cy_px: finite("lens.cy_px", cy_px)?,
            max_theta_rad: half_fov_rad("lens.fov_deg", fov_deg)?,
        })
    }

    /// The lens ffmpeg's `v360=input=fisheye:ih_fov=F:iv_fov=F` assumes for a square
    /// `size_px` image: the outermost pixel centres lie at `F/2` from the axis.
    pub fn ffmpeg(size_px: u32, fov_deg: f64) -> Result<Self, LensError> {
        let half = half_fov_rad("lens.fov_deg", fov_deg)?;
        let c = f64::from(size_px) * 0.5;
        Self::new((c - 0.5) / half, c, c, fov_deg)
    }

    fn project(&self, ray: DVec3) -> Option<DVec2> {
        let (theta, dir) = theta_and_dir(ray)?;
        if theta > self.max_theta_rad * EDGE {
            return None;
        }
        let r = self.f_px * theta;
        Some(DVec2::new(self.cx_px + r * dir.x, self.cy_px + r * dir.y))
    }

    fn unproject(&self, px: DVec2) -> Option<DVec3> {
        let d = DVec2::new(px.x - self.cx_px, px.y - self.cy_px);
        let r = libm::hypot(d.x, d.y);
        let theta = r / self.f_px;
        if !theta.is_finite() || theta > self.max_theta_rad * EDGE {
            return None;
        }
        let dir = if r > 0.0 { d / r } else { DVec2::new(1.0, 0.0) };
        Some(ray_from_theta(theta, dir))
    }
}

// ----------------------------------------------------------------------------------------
// Kannala-Brandt (OpenCV fisheye)

/// The Kannala-Brandt polynomial `theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 +
/// k4 theta^8)` in Horner form, for f64 ([`KannalaBrandt`]) and f32 ([`FastLens`]) alike
/// (`one` is that type's 1).
#[inline]
pub(crate) fn kb_theta_d<T>(theta: T, k: [T; 4], one: T) -> T
where
    T: Copy + core::ops::Add<Output = T> + core::ops::Mul<Output = T>,
{
    let t2 = theta * theta;
    let [k1, k2, k3, k4] = k;
    theta * (one + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))
}

/// The Kannala-Brandt model exactly as OpenCV's `cv::fisheye` (skew `alpha = 0`):
/// `theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8)`,
/// `u = fx theta_d cos(azimuth) + cx`, `v = fy theta_d sin(azimuth) + cy`.
///
/// Unlike OpenCV (which goes through `x/z` and so stops at 90 degrees) rays past 90 degrees
/// from the axis are handled. `cx_px`, `cy_px` are in this crate's pixel convention:
/// OpenCV's principal point plus 0.5 (see [`KannalaBrandt::from_opencv`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KannalaBrandt {
    pub fx_px: f64,
    pub fy_px: f64,
    pub cx_px: f64,
    pub cy_px: f64,
    pub k: [f64; 4],
    max_theta_rad: f64,
}

/// Relative slack at the edge of a lens's valid range (rounding of rays computed at the edge).
const EDGE: f64 = 1.0 + 1e-12;

/// Angle scan step for the monotonicity checks.
const SCAN_STEPS: usize = 4096;

impl KannalaBrandt {
    /// `fov_deg` is the full field of view over which the lens is used; the polynomial must
    /// increase monotonically over it.
    pub fn new(
        fx_px: f64,
        fy_px: f64,
        cx_px: f64,
        cy_px: f64,
        k: [f64; 4],
        fov_deg: f64,
    ) -> Result<Self, LensError> {
        let lens = Self::unchecked(fx_px, fy_px, cx_px, cy_px, k)?;
        let needed = half_fov_rad("lens.fov_deg", fov_deg)?;
        let limit = lens.monotonic_limit_rad(core::f64::consts::PI);
        if needed > limit {
            return Err(LensError::NonMonotonic {
                field: "lens.k",
                at_deg: limit.to_degrees(),
                needed_deg: needed.to_degrees(),
            });
        }
        Ok(Self {
            max_theta_rad: needed,
            ..lens
        })
    }

    /// A lens whose valid range reaches the farthest corner of a `width_px` x `height_px`
    /// image (or the end of the polynomial's monotonic range, or 180 degrees from the axis,
    /// whichever is less): what a calibration file without a field of view gets.
    pub fn covering_image(
        fx_px: f64,
        fy_px: f64,
        cx_px: f64,
        cy_px: f64,
        k: [f64; 4],
        width_px: u32,
        height_px: u32,
    ) -> Result<Self, LensError> {
        let lens = Self::unchecked(fx_px, fy_px, cx_px, cy_px, k)?;
        let limit = lens.monotonic_limit_rad(core::f64::consts::PI);
        let (w, h) = (f64::from(width_px), f64::from(height_px));
        let mut td_corner: f64 = 0.0;
        for (u, v) in [(0.0, 0.0), (w, 0.0), (0.0, h), (w, h)] {
            let td = libm::hypot((u - cx_px) / fx_px, (v - cy_px) / fy_px);
            td_corner = td_corner.max(td);
        }
        let max_theta = if td_corner >= lens.theta_d(limit) {
            limit
        } else {
            lens.invert_bisect(td_corner, limit)
        };
        if max_theta <= 0.0 {
            return Err(LensError::NonMonotonic {
                field: "lens.k",
                at_deg: 0.0,
                needed_deg: 0.0,
            });
        }
        Ok(Self {
            max_theta_rad: max_theta,
            ..lens
        })
    }

    /// From OpenCV's `K = [fx 0 cx; 0 fy cy; 0 0 1]` and `D = [k1 k2 k3 k4]`, whose pixel
    /// origin is the centre of the top-left pixel.
    pub fn from_opencv(
        fx: f64,
        fy: f64,
        cx: f64,
        cy: f64,
        k: [f64; 4],
        fov_deg: f64,
    ) -> Result<Self, LensError> {
        Self::new(fx, fy, cx + 0.5, cy + 0.5, k, fov_deg)
    }

    fn unchecked(fx: f64, fy: f64, cx: f64, cy: f64, k: [f64; 4]) -> Result<Self, LensError> {
        for kk in k {
            finite("lens.k", kk)?;
        }
        Ok(Self {
            fx_px: positive("lens.fx_px", fx)?,
            fy_px: positive("lens.fy_px", fy)?,
            cx_px: finite("lens.cx_px", cx)?,
            cy_px: finite("lens.cy_px", cy)?,
            k,
            max_theta_rad: 0.0,
        })
    }

    /// `theta_d(theta)`, OpenCV's distorted angle.
    pub fn theta_d(&self, theta: f64) -> f64 {
        kb_theta_d(theta, self.k, 1.0)
    }

    fn dtheta_d(&self, theta: f64) -> f64 {
        let t2 = theta * theta;
        let [k1, k2, k3, k4] = self.k;
        1.0 + t2 * (3.0 * k1 + t2 * (5.0 * k2 + t2 * (7.0 * k3 + t2 * 9.0 * k4)))
    }

    /// The largest angle in `[0, up_to]` below which `theta_d` strictly increases.
    fn monotonic_limit_rad(&self, up_to: f64) -> f64 {
        let step = up_to / SCAN_STEPS as f64;
        for i in 1..=SCAN_STEPS {
            let t = step * i as f64;
            if self.dtheta_d(t) <= 0.0 {
                return step * (i - 1) as f64;
            }
        }
        up_to
    }

    /// `theta` in `[0, hi]` with `theta_d(theta) = td` by bisection (monotonic there).
    fn invert_bisect(&self, td: f64, hi: f64) -> f64 {
        let (mut lo, mut hi) = (0.0, hi);
        for _ in 0..200 {
            let mid = 0.5 * (lo + hi);
            if self.theta_d(mid) < td {
                lo = mid;
            } else {
                hi = mid;
            }
            if hi - lo <= 1e-15 {
                break;
            }
        }
        0.5 * (lo + hi)
    }

    fn project(&self, ray: DVec3) -> Option<DVec2> {
        let (theta, dir) = theta_and_dir(ray)?;
        if theta > self.max_theta_rad * EDGE {
            return None;
        }
        let td = self.theta_d(theta);
        Some(DVec2::new(
            self.fx_px * td * dir.x + self.cx_px,
            self.fy_px * td * dir.y + self.cy_px,
        ))
    }

    fn unproject(&self, px: DVec2) -> Option<DVec3> {
        let pw = DVec2::new(
            (px.x - self.cx_px) / self.fx_px,
            (px.y - self.cy_px) / self.fy_px,
        );
        let td = libm::hypot(pw.x, pw.y);
        if !td.is_finite() || td > self.theta_d(self.max_theta_rad) * EDGE {
            return None;
        }
        if td < 1e-12 {
            return Some(DVec3::new(pw.x, pw.y, 1.0).normalize());
        }
        // Newton on f(theta) = theta_d(theta) - td from theta = td, as OpenCV's
        // undistortPoints; bisection if it leaves the monotonic range.
        let mut theta = td;
        let mut converged = false;
        for _ in 0..20 {
            let fix = (self.theta_d(theta) - td) / self.dtheta_d(theta);
            theta -= fix;
            if !theta.is_finite() || theta < 0.0 || theta > self.max_theta_rad * (1.0 + 1e-9) {
                break;
            }
            if libm::fabs(fix) < 1e-14 {
                converged = true;
                break;
            }
        }
        if !converged {
            theta = self.invert_bisect(td, self.max_theta_rad);
        }
        let theta = theta.min(self.max_theta_rad);
        Some(ray_from_theta(theta, pw / td))
    }
}

// ----------------------------------------------------------------------------------------
// Scaramuzza / OCamCalib

/// Scaramuzza's omnidirectional model as OCamCalib writes it to `calib_results.txt`.
///
/// OCamCalib works in `(row, column)` sensor coordinates with the centre of the top-left
/// pixel at `(0, 0)` and a camera frame whose x axis points along rows (down), y along
/// columns (right) and z out of the back of the lens. A pixel at offset
/// `p = (row - xc, col - yc) = A (xp, yp)` with `A = [c d; e 1]` sees the ray
/// `(xp, yp, ss(|(xp, yp)|))`. In this crate's camera frame that ray is
/// `(yp, xp, -ss(rho))` and the pixel is `(u, v) = (col + 0.5, row + 0.5)`.
#[derive(Debug, Clone, PartialEq)]
pub struct Ocam {
    /// Direct polynomial (`cam2world`), lowest order first; `ss[0] < 0`.
    pub ss: Poly,
    /// Inverse polynomial (`world2cam`), lowest order first, in OCamCalib's elevation angle.
    pub invpol: Poly,
    /// Centre row (OCamCalib's `xc`), pixel-centre origin.
    pub xc_row_px: f64,
    /// Centre column (OCamCalib's `yc`), pixel-centre origin.
    pub yc_col_px: f64,
    pub c: f64,
    pub d: f64,
    pub e: f64,
    inv_det: f64,
    rho_max: f64,
    max_theta_rad: f64,
}

fn poly_eval(p: &[f64], x: f64) -> f64 {
    p.iter().rev().fold(0.0, |acc, &c| acc * x + c)
}

fn poly_deriv(p: &[f64], x: f64) -> f64 {
    let mut acc = 0.0;
    for (i, &c) in p.iter().enumerate().skip(1).rev() {
        acc = acc * x + c * i as f64;
    }
    acc
}

impl Ocam {
    /// `fov_deg` (optional) limits the valid range; without it the range reaches the
    /// farthest corner of the `width_px` x `height_px` image, over which `ss` must give a
    /// monotonically increasing angle.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        ss: &[f64],
        invpol: &[f64],
        xc_row_px: f64,
        yc_col_px: f64,
        (c, d, e): (f64, f64, f64),
        width_px: u32,
        height_px: u32,
        fov_deg: Option<f64>,
    ) -> Result<Self, LensError> {
        let poly = |field: &'static str, p: &[f64]| -> Result<Poly, LensError> {
            if p.is_empty() || p.len() > MAX_POLY_COEFFS {
                return Err(LensError::Coefficients {
                    field,
                    max: MAX_POLY_COEFFS,
                    found: p.len(),
                });
            }
            let mut out = Poly::new();
            for &x in p {
                finite(field, x)?;
                let _ = out.push(x);
            }
            Ok(out)
        };
        let ss = poly("lens.ss", ss)?;
        let invpol = poly("lens.invpol", invpol)?;
        if ss[0] >= 0.0 {
            return Err(LensError::OutOfRange {
                field: "lens.ss",
                expected: "ss[0] < 0 (OCamCalib's z axis points out of the back of the lens)",
                found: ss[0],
            });
        }
        let xc = finite("lens.xc", xc_row_px)?;
        let yc = finite("lens.yc", yc_col_px)?;
        let c = finite("lens.c", c)?;
        let d = finite("lens.d", d)?;
        let e = finite("lens.e", e)?;
        let det = c - d * e;
        if libm::fabs(det) <= 1e-9 {
            return Err(LensError::OutOfRange {
                field: "lens.c",
                expected: "an invertible affine matrix [c d; e 1] (c - d e != 0)",
                found: det,
            });
        }
        let mut lens = Self {
            ss,
            invpol,
            xc_row_px: xc,
            yc_col_px: yc,
            c,
            d,
            e,
            inv_det: 1.0 / det,
            rho_max: 0.0,
            max_theta_rad: 0.0,
        };
        // Farthest image corner (pixel edges) in the sensor plane.
        let (w, h) = (f64::from(width_px), f64::from(height_px));
        for (row, col) in [
            (-0.5, -0.5),
            (-0.5, w - 0.5),
            (h - 0.5, -0.5),
            (h - 0.5, w - 0.5),
        ] {
            let (xp, yp) = lens.sensor_from_pixel(row, col);
            lens.rho_max = lens.rho_max.max(libm::hypot(xp, yp));
        }
        // ss must give a strictly increasing angle over [0, rho_max].
        let needed = lens.angle_of_rho(lens.rho_max);
        let step = lens.rho_max / SCAN_STEPS as f64;
        let mut prev = lens.angle_of_rho(0.0);
        for i in 1..=SCAN_STEPS {
            let a = lens.angle_of_rho(step * i as f64);
            // Not "a <= prev": a NaN angle (overflowing polynomial) must fail too.
            if a.partial_cmp(&prev) != Some(core::cmp::Ordering::Greater) {
                return Err(LensError::NonMonotonic {
                    field: "lens.ss",
                    at_deg: prev.to_degrees(),
                    needed_deg: needed.to_degrees(),
                });
            }
            prev = a;
        }
        lens.max_theta_rad = match fov_deg {
            None => needed,
            Some(fov) => {
                let half = half_fov_rad("lens.fov_deg", fov)?;
                if half > needed {
                    return Err(LensError::FovPastRange {
                        field: "lens.fov_deg",
                        fov_deg: fov,
                        max_deg: 2.0 * needed.to_degrees(),
                    });
                }
                half
            }
        };
        Ok(lens)
    }

    /// `(xp, yp)` in OCamCalib's sensor plane for a `(row, col)` position.
    fn sensor_from_pixel(&self, row: f64, col: f64) -> (f64, f64) {
        let (p0, p1) = (row - self.xc_row_px, col - self.yc_col_px);
        (
            self.inv_det * (p0 - self.d * p1),
            self.inv_det * (-self.e * p0 + self.c * p1),
        )
    }

    /// Angle from the optical axis of the ray seen at sensor radius `rho`.
    fn angle_of_rho(&self, rho: f64) -> f64 {
        libm::atan2(rho, -poly_eval(&self.ss, rho))
    }

    /// OCamCalib's `world2cam` verbatim (inverse polynomial only, no refinement): the
    /// `(u, v)` pixel in this crate's convention. For comparison with OCamCalib.
    pub fn project_invpol(&self, ray_in_cam: DVec3) -> Option<DVec2> {
        let (xo, yo, zo) = (ray_in_cam.y, ray_in_cam.x, -ray_in_cam.z);
        let norm = libm::hypot(xo, yo);
        let (row, col) = if norm != 0.0 {
            let theta = libm::atan(zo / norm);
            let rho = poly_eval(&self.invpol, theta);
            let (x, y) = (xo / norm * rho, yo / norm * rho);
            (
                x * self.c + y * self.d + self.xc_row_px,
                x * self.e + y + self.yc_col_px,
            )
        } else {
            (self.xc_row_px, self.yc_col_px)
        };
        Some(DVec2::new(col + 0.5, row + 0.5))
    }

    fn project(&self, ray: DVec3) -> Option<DVec2> {
        let (alpha, dir) = theta_and_dir(ray)?;
        if alpha > self.max_theta_rad * EDGE {
            return None;
        }
        let alpha = alpha.min(self.max_theta_rad);
        // Solve angle_of_rho(rho) = alpha on [0, rho_max] (increasing there): Newton from
        // invpol's answer, kept inside a shrinking bisection bracket.
        let theta_elev = alpha - core::f64::consts::FRAC_PI_2;
        let (mut lo, mut hi) = (0.0, self.rho_max);
        let mut rho = poly_eval(&self.invpol, theta_elev);
        if !(rho > lo && rho < hi) {
            rho = 0.5 * (lo + hi);
        }
        for _ in 0..100 {
            let p = poly_eval(&self.ss, rho);
            let f = libm::atan2(rho, -p) - alpha;
            if f < 0.0 {
                lo = rho;
            } else {
                hi = rho;
            }
            let df = (-p + rho * poly_deriv(&self.ss, rho)) / (rho * rho + p * p);
            let mut next = rho - f / df;
            if !(next > lo && next < hi) {
                next = 0.5 * (lo + hi);
            }
            let done = libm::fabs(next - rho) < 1e-12 || hi - lo < 1e-12;
            rho = next;
            if done {
                break;
            }
        }
        // In OCamCalib's frame the in-plane direction is (xo, yo) = (dir.y, dir.x).
        let (x, y) = (dir.y * rho, dir.x * rho);
        let row = x * self.c + y * self.d + self.xc_row_px;
        let col = x * self.e + y + self.yc_col_px;
        Some(DVec2::new(col + 0.5, row + 0.5))
    }

    fn unproject(&self, px: DVec2) -> Option<DVec3> {
        let (xp, yp) = self.sensor_from_pixel(px.y - 0.5, px.x - 0.5);
        let rho = libm::hypot(xp, yp);
        if !rho.is_finite() || rho > self.rho_max * EDGE {
            return None;
        }
        if self.angle_of_rho(rho) > self.max_theta_rad * EDGE {
            return None;
        }
        let zp = poly_eval(&self.ss, rho);
        Some(DVec3::new(yp, xp, -zp).normalize())
    }
}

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

// ----------------------------------------------------------------------------------------
// Mount and calibration

/// The camera's mount on the head: `p_in_cam = rotation * p_in_head + translation_m`
/// (`cam_from_head`). `rotation` is a proper rotation (orthonormal, determinant +1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mount {
    pub rotation: DMat3,
    pub translation_m: DVec3,
}

/// Tolerance on `R^T R = I` for rotations read from files (6 printed digits pass).
pub const ROTATION_TOLERANCE: f64 = 1e-5;

impl Mount {
    /// Camera frame = head frame.
    pub const IDENTITY: Mount = Mount {
        rotation: DMat3::IDENTITY,
        translation_m: DVec3::ZERO,
    };

    /// From the rows of `R` (`cam_from_head`) and the translation in metres.
    pub fn from_rows(rows: [[f64; 3]; 3], translation_m: [f64; 3]) -> Result<Self, LensError> {
        for r in rows {
            for x in r {
                finite("mount.rotation", x)?;
            }
        }
        for x in translation_m {
            finite("mount.translation_m", x)?;
        }
        let rotation = DMat3::from_cols_array_2d(&rows).transpose();
        let err = (rotation.transpose() * rotation - DMat3::IDENTITY)
            .abs()
            .to_cols_array();
        let worst = err.iter().fold(0.0f64, |a, &b| a.max(b));
        if worst > ROTATION_TOLERANCE {
            return Err(LensError::OutOfRange {
                field: "mount.rotation",
                expected: "an orthonormal matrix (|R^T R - I| <= 1e-5)",
                found: worst,
            });
        }
        let det = rotation.determinant();
        if det < 0.0 {
            return Err(LensError::OutOfRange {
                field: "mount.rotation",
                expected: "a proper rotation (determinant +1, not a reflection)",
                found: det,
            });
        }
        Ok(Self {
            rotation,
            translation_m: DVec3::from_array(translation_m),
        })
    }

    /// From a unit quaternion `[x, y, z, w]` (`cam_from_head`).
    pub fn from_quat_xyzw(q: [f64; 4], translation_m: [f64; 3]) -> Result<Self, LensError> {
        for x in q {
            finite("mount.rotation_xyzw", x)?;
        }
        let q = DQuat::from_array(q);
        let n = q.length();
        if libm::fabs(n - 1.0) > 1e-3 {
            return Err(LensError::OutOfRange {
                field: "mount.rotation_xyzw",
                expected: "a unit quaternion (|q| within 1e-3 of 1)",
                found: n,
            });
        }
        let m = DMat3::from_quat(q / n);
        let c = m.transpose().to_cols_array_2d();
        Self::from_rows(c, translation_m)
    }

    /// `cam_from_head` in f32.
    pub fn cam_from_head(&self) -> glam::Affine3A {
        glam::Affine3A::from_mat3_translation(self.rotation.as_mat3(), self.translation_m.as_vec3())
    }

    /// `head_from_cam` in f32.
    pub fn head_from_cam(&self) -> glam::Affine3A {
        self.cam_from_head().inverse()
    }
}

/// A calibrated camera: sensor size, lens and mount.
#[derive(Debug, Clone, PartialEq)]
pub struct Calibration {
    pub width_px: u32,
    pub height_px: u32,
    pub lens: Lens,
    pub cam_from_head: Mount,
}

impl Calibration {
    pub fn new(
        width_px: u32,
        height_px: u32,
        lens: Lens,
        cam_from_head: Mount,
    ) -> Result<Self, LensError> {
        for (field, v) in [("width_px", width_px), ("height_px", height_px)] {
            if !(2..=MAX_SENSOR_PX).contains(&v) {
                return Err(LensError::OutOfRange {
                    field,
                    expected: "2 to 65534 pixels",
                    found: f64::from(v),
                });
            }
        }
        Ok(Self {
            width_px,
            height_px,
            lens,
            cam_from_head,
        })
    }

    /// A stable 64-bit fingerprint over the canonicalised parameters (FNV-1a 64 over the
    /// little-endian bytes listed in `docs/tables.md`). Tables built for this calibration
    /// carry it; loading a table checks it.
    pub fn fingerprint(&self) -> u64 {
        let mut h = Fnv1a64::new();
        h.bytes(b"f2m.calibration.v1");
        h.u64(u64::from(self.width_px));
        h.u64(u64::from(self.height_px));
        self.lens.hash_into(&mut h);
        let rows = self.cam_from_head.rotation.transpose().to_cols_array();
        h.f64s(&rows);
        h.f64s(&self.cam_from_head.translation_m.to_array());
        h.finish()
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
