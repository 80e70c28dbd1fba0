//! The ideal equidistant fisheye (`r = f theta`).

use super::*;

/// The ideal equidistant fisheye: `r = f * theta` pixels from the centre.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Equidistant {
    pub f_px: f64,
    pub cx_px: f64,
    pub cy_px: f64,
    pub(super) max_theta_rad: f64,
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

    pub(super) fn project(&self, ray: DVec3) -> Option<DVec2> {
        let (theta, dir) = theta_and_dir(ray)?;
        if theta > self.max_theta_rad * EDGE {
            return None;
        }
        let r = self.f_px * theta;
        Some(DVec2::new(self.cx_px + r * dir.x, self.cy_px + r * dir.y))
    }

    pub(super) fn unproject(&self, px: DVec2) -> Option<DVec3> {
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
