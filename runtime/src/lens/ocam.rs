//! Scaramuzza's omnidirectional model as OCamCalib writes it.

use super::*;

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
    pub(super) max_theta_rad: f64,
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

    pub(super) fn project(&self, ray: DVec3) -> Option<DVec2> {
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

    pub(super) fn unproject(&self, px: DVec2) -> Option<DVec3> {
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
