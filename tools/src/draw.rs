//! Drawing overlays on packed RGB8 images: lines, dots and the SMPL skeleton.
//!
//! Pixel convention as everywhere (`ARCHITECTURE.md`): `(u, v)` from the top-left corner
//! of the top-left pixel, so pixel `(i, j)` is the unit square `[i, i+1) x [j, j+1)` and
//! its centre is `(i + 0.5, j + 0.5)`. A dot or line covers the pixels whose centres lie
//! within `radius_px` of it. Everything is clipped to the image; nothing allocates.

/// SMPL's kinematic tree (the runtime's).
pub use f2m_runtime::smpl::SMPL_PARENTS;

/// A packed RGB8 image borrowed for drawing (`data.len() >= width * height * 3`).
pub struct Canvas<'a> {
    pub width: usize,
    pub height: usize,
    pub data: &'a mut [u8],
}

impl Canvas<'_> {
    #[inline]
    fn put(&mut self, x: i64, y: i64, colour: [u8; 3]) {
        if x < 0 || y < 0 || x as usize >= self.width || y as usize >= self.height {
            return;
        }
        let i = (y as usize * self.width + x as usize) * 3;
        if let Some(px) = self.data.get_mut(i..i + 3) {
            px.copy_from_slice(&colour);
        }
    }

    /// A filled disc of `radius_px` around `centre_px`.
    pub fn dot(&mut self, centre_px: [f32; 2], radius_px: f32, colour: [u8; 3]) {
        let [cx, cy] = centre_px;
        if !(cx.is_finite() && cy.is_finite() && radius_px.is_finite()) {
            return;
        }
        let r2 = radius_px * radius_px;
        let (x0, x1) = (
            (cx - radius_px - 0.5).floor() as i64,
            (cx + radius_px - 0.5).ceil() as i64,
        );
        let (y0, y1) = (
            (cy - radius_px - 0.5).floor() as i64,
            (cy + radius_px - 0.5).ceil() as i64,
        );
        for y in y0.max(0)..=y1.min(self.height as i64 - 1) {
            for x in x0.max(0)..=x1.min(self.width as i64 - 1) {
                let (dx, dy) = (x as f32 + 0.5 - cx, y as f32 + 0.5 - cy);
                if dx * dx + dy * dy <= r2 {
                    self.put(x, y, colour);
                }
            }
        }
    }

    /// A line from `a_px` to `b_px`, `radius_px` thick on each side.
    pub fn line(&mut self, a_px: [f32; 2], b_px: [f32; 2], radius_px: f32, colour: [u8; 3]) {
        if !(a_px.iter().chain(b_px.iter()).all(|v| v.is_finite()) && radius_px.is_finite()) {
            return;
        }
        let (ax, ay, bx, by) = (a_px[0], a_px[1], b_px[0], b_px[1]);
        let (dx, dy) = (bx - ax, by - ay);
        let len2 = dx * dx + dy * dy;
        let x0 = ((ax.min(bx) - radius_px - 0.5).floor() as i64).max(0);
        let x1 = ((ax.max(bx) + radius_px - 0.5).ceil() as i64).min(self.width as i64 - 1);
        let y0 = ((ay.min(by) - radius_px - 0.5).floor() as i64).max(0);
        let y1 = ((ay.max(by) + radius_px - 0.5).ceil() as i64).min(self.height as i64 - 1);
        let r2 = radius_px * radius_px;
        for y in y0..=y1 {
            for x in x0..=x1 {
                let (px, py) = (x as f32 + 0.5 - ax, y as f32 + 0.5 - ay);
                let t = if len2 > 0.0 {
                    ((px * dx + py * dy) / len2).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                let (ex, ey) = (px - t * dx, py - t * dy);
                if ex * ex + ey * ey <= r2 {
                    self.put(x, y, colour);
                }
            }
        }
    }

    /// The skeleton: a line from each joint to its parent where both are in `mask`
    /// (bit `j` = joint `j` drawable), then a dot on each joint in `mask`. Bones get
    /// `colour`, dots `dot_colour` (left joints a little lighter than right ones is up to
    /// the caller: pass two calls with masks).
    pub fn skeleton(
        &mut self,
        joints_px: &[[f32; 2]; 24],
        mask: u32,
        parents: &[u8; 24],
        colour: [u8; 3],
        dot_colour: [u8; 3],
        radius_px: f32,
    ) {
        for (j, &p) in parents.iter().enumerate() {
            let p = p as usize;
            if p < 24 && mask & (1 << j) != 0 && mask & (1 << p) != 0 {
                self.line(joints_px[p], joints_px[j], radius_px, colour);
            }
        }
        for (j, &jp) in joints_px.iter().enumerate() {
            if mask & (1 << j) != 0 {
                self.dot(jp, radius_px * 1.8, dot_colour);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dot_and_line_cover_the_expected_pixels() {
        let mut buf = vec![0u8; 10 * 10 * 3];
        let mut c = Canvas {
            width: 10,
            height: 10,
            data: &mut buf,
        };
        // A dot of radius 0.6 at a pixel centre covers exactly that pixel.
        c.dot([3.5, 4.5], 0.6, [255, 0, 0]);
        let lit: Vec<usize> = buf
            .chunks(3)
            .enumerate()
            .filter(|(_, p)| p[0] == 255)
            .map(|(i, _)| i)
            .collect();
        assert_eq!(lit, vec![4 * 10 + 3]);
        // A horizontal line along row 2's centres, radius 0.4: pixels (1..=8, 2).
        let mut buf = vec![0u8; 10 * 10 * 3];
        let mut c = Canvas {
            width: 10,
            height: 10,
            data: &mut buf,
        };
        c.line([1.5, 2.5], [8.5, 2.5], 0.4, [0, 255, 0]);
        let lit: Vec<usize> = buf
            .chunks(3)
            .enumerate()
            .filter(|(_, p)| p[1] == 255)
            .map(|(i, _)| i)
            .collect();
        assert_eq!(lit, (21..=28).collect::<Vec<_>>());
        // Off-image and non-finite input draw nothing and do not panic.
        let mut c = Canvas {
            width: 10,
            height: 10,
            data: &mut buf,
        };
        c.line([-50.0, -50.0], [-40.0, -45.0], 2.0, [0, 0, 255]);
        c.dot([f32::NAN, 1.0], 3.0, [0, 0, 255]);
        assert!(buf.chunks(3).all(|p| p[2] == 0));
    }

    #[test]
    fn skeleton_draws_only_masked_bones() {
        let mut buf = vec![0u8; 40 * 40 * 3];
        let mut c = Canvas {
            width: 40,
            height: 40,
            data: &mut buf,
        };
        let mut j = [[0.0f32; 2]; 24];
        j[0] = [10.5, 10.5];
        j[1] = [30.5, 10.5];
        j[2] = [10.5, 30.5];
        c.skeleton(&j, 0b11, &SMPL_PARENTS, [255, 255, 0], [255, 0, 255], 0.5);
        let at = |x: usize, y: usize| &buf[(y * 40 + x) * 3..(y * 40 + x) * 3 + 3];
        assert_eq!(at(20, 10), &[255, 255, 0]); // bone 0-1
        assert_eq!(at(10, 20), &[0, 0, 0]); // joint 2 not in the mask
        assert_eq!(at(30, 10), &[255, 0, 255]); // dot on joint 1
    }
}
