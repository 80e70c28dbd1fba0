//! The Kannala-Brandt model, exactly as OpenCV's `cv::fisheye`.

use super::*;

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
    pub(super) max_theta_rad: f64,
}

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

    pub(super) fn project(&self, ray: DVec3) -> Option<DVec2> {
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

    pub(super) fn unproject(&self, px: DVec2) -> Option<DVec3> {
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
