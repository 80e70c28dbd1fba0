//! A z-buffered CPU rasteriser for triangle meshes seen through a nonlinear lens.
//!
//! Contract:
//! - Vertices are in the camera frame (OpenCV, metres). Each is projected once through
//!   the lens ([`Projector`]); the triangle is then rasterised in image space between
//!   its three projected corners (straight edges in the image: fine for the body's
//!   centimetre-sized triangles, which is what this is for).
//! - Depth is the distance along the ray (`|p|`, metres), interpolated in image space;
//!   the buffer keeps the nearest surface.
//! - Culled: back faces (outward counter-clockwise winding, tested in 3D against the
//!   camera centre, so any lens orientation works), triangles with a corner closer than
//!   `near_m`, triangles with a corner the lens cannot project (they straddle its valid
//!   range), degenerate ones and ones wider than `max_extent_px`.
//! - Pixels: pixel `(i, j)` is covered when its centre `(i + 0.5, j + 0.5)` is inside
//!   the triangle (edges inclusive; ties in depth keep the earlier triangle).
//! - Shading by [`Light`] (coloured ambient, a wrapped key light, a fill light, plus a
//!   Blinn-Phong highlight added on top): flat (the per-vertex albedo interpolated, lit
//!   per face with the face normal) or smooth (each vertex lit with its area-weighted
//!   normal, the lit colours interpolated: Gouraud).
//! - Deterministic: one thread, triangles in index order. No allocation per call: the
//!   caller owns the [`Canvas`] and the [`MeshScratch`].

use glam::{Vec2, Vec3};

/// Projects camera-frame points to pixels.
pub trait Projector {
    /// The pixel `(u, v)` of a point (not necessarily unit), `None` outside the lens's
    /// valid range.
    fn project(&self, p_in_cam: Vec3) -> Option<Vec2>;
}

/// Colour (sRGB 0-255, f32) and depth buffers of one frame.
pub struct Canvas {
    pub width: usize,
    pub height: usize,
    pub rgb: Vec<[f32; 3]>,
    pub depth_m: Vec<f32>,
}

impl Canvas {
    pub fn new(width: usize, height: usize) -> Self {
        Self {
            width,
            height,
            rgb: vec![[0.0; 3]; width * height],
            depth_m: vec![f32::INFINITY; width * height],
        }
    }

    /// Depth to infinity, colour to black.
    pub fn clear(&mut self) {
        self.rgb.fill([0.0; 3]);
        self.depth_m.fill(f32::INFINITY);
    }
}

/// Two directional lights (key and fill, coloured), coloured ambient, a wrapped
/// diffuse term and a Blinn-Phong highlight, all in one frame (the camera's for the
/// body). Colours are multipliers of the 0-255 albedo (diffuse) or 0-255 additions
/// (specular).
#[derive(Clone, Copy, Debug)]
pub struct Light {
    /// Unit vector from surfaces towards the key light.
    pub key_dir: Vec3,
    pub key_rgb: [f32; 3],
    pub fill_dir: Vec3,
    pub fill_rgb: [f32; 3],
    pub ambient_rgb: [f32; 3],
    /// `max(0, (n.l + wrap) / (1 + wrap))` for the key: 0 gives Lambert's hard
    /// terminator, larger values a softer one.
    pub wrap: f32,
    pub spec_rgb: [f32; 3],
    pub shininess: u32,
}

impl Light {
    /// One white light and grey ambient (tests).
    #[allow(dead_code)] // tests and benches
    pub fn simple(to_light: Vec3, diffuse: f32, ambient: f32) -> Self {
        Self {
            key_dir: to_light,
            key_rgb: [diffuse; 3],
            fill_dir: Vec3::Y,
            fill_rgb: [0.0; 3],
            ambient_rgb: [ambient; 3],
            wrap: 0.0,
            spec_rgb: [0.0; 3],
            shininess: 1,
        }
    }

    /// The rig of `super::style::LightRig` with its directions rotated by `rot`
    /// (world to the frame of the normals).
    pub fn from_rig(rig: &super::style::LightRig, rot: glam::Mat3) -> Self {
        Self {
            key_dir: rot * rig.key_dir,
            key_rgb: rig.key_rgb,
            fill_dir: rot * rig.fill_dir,
            fill_rgb: rig.fill_rgb,
            ambient_rgb: rig.ambient_rgb,
            wrap: rig.wrap,
            spec_rgb: rig.spec_rgb,
            shininess: rig.shininess,
        }
    }

    /// The key light's diffuse factor for a unit normal.
    #[inline]
    pub fn key_term(&self, unit_normal: Vec3) -> f32 {
        ((unit_normal.dot(self.key_dir) + self.wrap) / (1.0 + self.wrap)).max(0.0)
    }

    /// Ambient and fill (everything but the key) for a unit normal.
    #[inline]
    pub fn base_rgb(&self, unit_normal: Vec3) -> [f32; 3] {
        let f = unit_normal.dot(self.fill_dir).max(0.0);
        [
            self.ambient_rgb[0] + self.fill_rgb[0] * f,
            self.ambient_rgb[1] + self.fill_rgb[1] * f,
            self.ambient_rgb[2] + self.fill_rgb[2] * f,
        ]
    }

    /// The diffuse multiplier of the albedo for a unit normal.
    #[inline]
    pub fn shade(&self, unit_normal: Vec3) -> [f32; 3] {
        let k = self.key_term(unit_normal);
        let b = self.base_rgb(unit_normal);
        [
            b[0] + self.key_rgb[0] * k,
            b[1] + self.key_rgb[1] * k,
            b[2] + self.key_rgb[2] * k,
        ]
    }

    /// The highlight (0-255 units, added) for a unit normal seen along `to_eye` (unit).
    #[inline]
    pub fn specular(&self, unit_normal: Vec3, to_eye: Vec3) -> [f32; 3] {
        if self.spec_rgb == [0.0; 3] || unit_normal.dot(self.key_dir) <= 0.0 {
            return [0.0; 3];
        }
        let h = (self.key_dir + to_eye).normalize_or_zero();
        let mut x = unit_normal.dot(h).max(0.0);
        // x^shininess for a power of two by squaring.
        let mut p = self.shininess.max(1);
        while p > 1 {
            x *= x;
            p >>= 1;
        }
        [self.spec_rgb[0] * x, self.spec_rgb[1] * x, self.spec_rgb[2] * x]
    }
}

/// Per-vertex scratch reused across frames.
pub struct MeshScratch {
    screen_px: Vec<Vec2>,
    dist_m: Vec<f32>,
    ok: Vec<bool>,
    /// Smooth shading: area-weighted vertex normals and the lit vertex colours.
    normals: Vec<Vec3>,
    lit: Vec<[f32; 3]>,
}

impl MeshScratch {
    pub fn new(num_vertices: usize) -> Self {
        Self {
            screen_px: vec![Vec2::ZERO; num_vertices],
            dist_m: vec![0.0; num_vertices],
            ok: vec![false; num_vertices],
            normals: vec![Vec3::ZERO; num_vertices],
            lit: vec![[0.0; 3]; num_vertices],
        }
    }
}

/// What the last draw did, for tests and benches.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct DrawStats {
    pub drawn: u32,
    pub back: u32,
    pub near: u32,
    pub out_of_lens: u32,
    pub off_image: u32,
    pub too_large: u32,
    pub pixels: u32,
}

/// Culling and size limits.
#[derive(Clone, Copy, Debug)]
pub struct RasterParams {
    pub near_m: f32,
    pub max_extent_px: f32,
    /// Smooth shading: light each vertex with its normal (the area-weighted mean of its
    /// faces') and interpolate the lit colours; otherwise flat, per face.
    pub smooth: bool,
}

/// Draw a mesh into `canvas` (see the module contract).
#[allow(clippy::too_many_arguments)]
pub fn draw_mesh<P: Projector + ?Sized>(
    canvas: &mut Canvas,
    lens: &P,
    params: &RasterParams,
    vertices_in_cam_m: &[Vec3],
    albedo: &[[f32; 3]],
    faces: &[[u32; 3]],
    light: &Light,
    scratch: &mut MeshScratch,
) -> DrawStats {
    let mut st = DrawStats::default();
    let n = vertices_in_cam_m
        .len()
        .min(scratch.ok.len())
        .min(albedo.len());
    project_vertices(lens, params, &vertices_in_cam_m[..n], scratch);
    if params.smooth {
        smooth_shading(&vertices_in_cam_m[..n], &albedo[..n], faces, light, scratch);
    }
    let (w, h) = (canvas.width as i32, canvas.height as i32);
    for f in faces {
        let (i0, i1, i2) = (f[0] as usize, f[1] as usize, f[2] as usize);
        if i0 >= n || i1 >= n || i2 >= n {
            continue;
        }
        if !(scratch.ok[i0] && scratch.ok[i1] && scratch.ok[i2]) {
            let any_near = [i0, i1, i2]
                .iter()
                .any(|&i| scratch.dist_m[i] < params.near_m);
            if any_near {
                st.near += 1;
            } else {
                st.out_of_lens += 1;
            }
            continue;
        }
        let (p0, p1, p2) = (
            vertices_in_cam_m[i0],
            vertices_in_cam_m[i1],
            vertices_in_cam_m[i2],
        );
        let nrm = (p1 - p0).cross(p2 - p0);
        if nrm.dot(p0) >= 0.0 {
            st.back += 1;
            continue;
        }
        let (a, mut b, mut c) = (
            scratch.screen_px[i0],
            scratch.screen_px[i1],
            scratch.screen_px[i2],
        );
        let (da, mut db, mut dc) = (scratch.dist_m[i0], scratch.dist_m[i1], scratch.dist_m[i2]);
        let colours: &[[f32; 3]] = if params.smooth { &scratch.lit } else { albedo };
        let (ca, mut cb, mut cc) = (colours[i0], colours[i1], colours[i2]);
        let min = a.min(b).min(c);
        let max = a.max(b).max(c);
        if (max - min).max_element() > params.max_extent_px {
            st.too_large += 1;
            continue;
        }
        let x_lo = ((min.x - 0.5).ceil() as i32).max(0);
        let x_hi = ((max.x - 0.5).floor() as i32).min(w - 1);
        let y_lo = ((min.y - 0.5).ceil() as i32).max(0);
        let y_hi = ((max.y - 0.5).floor() as i32).min(h - 1);
        if x_lo > x_hi || y_lo > y_hi {
            st.off_image += 1;
            continue;
        }
        let mut area = edge(a, b, c);
        if area == 0.0 || !area.is_finite() {
            st.off_image += 1;
            continue;
        }
        if area < 0.0 {
            core::mem::swap(&mut b, &mut c);
            core::mem::swap(&mut db, &mut dc);
            core::mem::swap(&mut cb, &mut cc);
            area = -area;
        }
        st.drawn += 1;
        let (shade, spec) = if params.smooth {
            ([1.0; 3], [0.0; 3])
        } else {
            let unit_n = nrm.normalize_or_zero();
            (light.shade(unit_n), light.specular(unit_n, -p0.normalize_or_zero()))
        };
        let inv_area = 1.0 / area;
        // Edge functions at the first pixel centre and their steps.
        let p_start = Vec2::new(x_lo as f32 + 0.5, y_lo as f32 + 0.5);
        let (e0x, e0y) = (-(c.y - b.y), c.x - b.x);
        let (e1x, e1y) = (-(a.y - c.y), a.x - c.x);
        let (e2x, e2y) = (-(b.y - a.y), b.x - a.x);
        let mut r0 = edge(b, c, p_start);
        let mut r1 = edge(c, a, p_start);
        let mut r2 = edge(a, b, p_start);
        for y in y_lo..=y_hi {
            let (mut w0, mut w1, mut w2) = (r0, r1, r2);
            let row = y as usize * canvas.width;
            for x in x_lo..=x_hi {
                if w0 >= 0.0 && w1 >= 0.0 && w2 >= 0.0 {
                    let (b0, b1, b2) = (w0 * inv_area, w1 * inv_area, w2 * inv_area);
                    let depth = b0 * da + b1 * db + b2 * dc;
                    let idx = row + x as usize;
                    if let (Some(zb), Some(px)) =
                        (canvas.depth_m.get_mut(idx), canvas.rgb.get_mut(idx))
                    {
                        if depth < *zb {
                            *zb = depth;
                            for k in 0..3 {
                                px[k] =
                                    (b0 * ca[k] + b1 * cb[k] + b2 * cc[k]) * shade[k] + spec[k];
                            }
                            st.pixels += 1;
                        }
                    }
                }
                w0 += e0x;
                w1 += e1x;
                w2 += e2x;
            }
            r0 += e0y;
            r1 += e1y;
            r2 += e2y;
        }
    }
    st
}

/// Each vertex's distance and pixel; `ok` where it projects and is not nearer than
/// `params.near_m`.
fn project_vertices<P: Projector + ?Sized>(lens: &P, params: &RasterParams, vertices_in_cam_m: &[Vec3], scratch: &mut MeshScratch) {
    for (i, &p) in vertices_in_cam_m.iter().enumerate() {
        let d = p.length();
        scratch.dist_m[i] = d;
        match lens.project(p) {
            Some(px) if d >= params.near_m && px.is_finite() => {
                scratch.screen_px[i] = px;
                scratch.ok[i] = true;
            }
            _ => scratch.ok[i] = false,
        }
    }
}

/// Gouraud shading: per-vertex normals (area-weighted face normals) lit and stored in
/// `scratch.lit`.
fn smooth_shading(vertices_in_cam_m: &[Vec3], albedo: &[[f32; 3]], faces: &[[u32; 3]], light: &Light, scratch: &mut MeshScratch) {
    let n = vertices_in_cam_m.len();
    let nrm = &mut scratch.normals[..n];
    nrm.fill(Vec3::ZERO);
    for f in faces {
        let (i0, i1, i2) = (f[0] as usize, f[1] as usize, f[2] as usize);
        if i0 >= n || i1 >= n || i2 >= n {
            continue;
        }
        let (p0, p1, p2) = (
            vertices_in_cam_m[i0],
            vertices_in_cam_m[i1],
            vertices_in_cam_m[i2],
        );
        let fn_ = (p1 - p0).cross(p2 - p0);
        nrm[i0] += fn_;
        nrm[i1] += fn_;
        nrm[i2] += fn_;
    }
    for i in 0..n {
        let un = nrm[i].normalize_or_zero();
        let s = light.shade(un);
        let sp = light.specular(un, -vertices_in_cam_m[i].normalize_or_zero());
        let a = albedo[i];
        scratch.lit[i] = [
            a[0] * s[0] + sp[0],
            a[1] * s[1] + sp[1],
            a[2] * s[2] + sp[2],
        ];
    }
}

/// Twice the signed area of `(a, b, p)`; positive when `p` is to the left of `a -> b`
/// in a y-down image (clockwise on screen).
#[inline]
fn edge(a: Vec2, b: Vec2, p: Vec2) -> f32 {
    (b.x - a.x) * (p.y - a.y) - (b.y - a.y) * (p.x - a.x)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A pinhole with focal `f` and centre `c`, for tests.
    struct Pinhole {
        f: f32,
        c: f32,
    }
    impl Projector for Pinhole {
        fn project(&self, p: Vec3) -> Option<Vec2> {
            (p.z > 1e-6)
                .then(|| Vec2::new(self.c + self.f * p.x / p.z, self.c + self.f * p.y / p.z))
        }
    }

    fn quad(z: f32, half: f32, colour: [f32; 3]) -> (Vec<Vec3>, Vec<[f32; 3]>, Vec<[u32; 3]>) {
        // Facing the camera (-z normal): counter-clockwise seen from the camera.
        let v = vec![
            Vec3::new(-half, -half, z),
            Vec3::new(-half, half, z),
            Vec3::new(half, half, z),
            Vec3::new(half, -half, z),
        ];
        (v, vec![colour; 4], vec![[0, 1, 2], [0, 2, 3]])
    }

    const LIGHT: Light = Light {
        key_dir: Vec3::new(0.0, 0.0, -1.0),
        key_rgb: [0.5; 3],
        fill_dir: Vec3::Y,
        fill_rgb: [0.0; 3],
        ambient_rgb: [0.5; 3],
        wrap: 0.0,
        spec_rgb: [0.0; 3],
        shininess: 1,
    };
    const PARAMS: RasterParams = RasterParams {
        near_m: 0.01,
        max_extent_px: 1000.0,
        smooth: false,
    };

    /// `draw_mesh` with the tests' parameters and light.
    fn draw(canvas: &mut Canvas, lens: &Pinhole, (v, a, f): (&[Vec3], &[[f32; 3]], &[[u32; 3]]), scratch: &mut MeshScratch) -> DrawStats {
        draw_mesh(canvas, lens, &PARAMS, v, a, f, &LIGHT, scratch)
    }

    #[test]
    fn square_covers_exactly_its_pixels_and_culls_its_back() {
        let lens = Pinhole { f: 16.0, c: 16.0 };
        let (v, a, f) = quad(1.0, 0.25, [200.0, 100.0, 50.0]);
        let mut canvas = Canvas::new(32, 32);
        let mut scratch = MeshScratch::new(4);
        let st = draw(&mut canvas, &lens, (&v, &a, &f), &mut scratch);
        // The square spans u, v in [12, 20]: pixel centres 12.5..19.5, 8 x 8 pixels.
        assert_eq!(st.drawn, 2);
        assert_eq!(st.pixels, 64, "the shared diagonal is written once: {st:?}");
        let covered = canvas.depth_m.iter().filter(|d| d.is_finite()).count();
        assert_eq!(covered, 64);
        assert_eq!(canvas.rgb[16 * 32 + 16], [200.0, 100.0, 50.0]);
        // Reversed winding: both triangles are back faces.
        let back: Vec<[u32; 3]> = f.iter().map(|t| [t[0], t[2], t[1]]).collect();
        canvas.clear();
        let st = draw(&mut canvas, &lens, (&v, &a, &back), &mut scratch);
        assert_eq!((st.drawn, st.back), (0, 2));
    }

    #[test]
    fn smooth_shading_of_a_plane_equals_flat_and_varies_on_a_bend() {
        let lens = Pinhole { f: 16.0, c: 16.0 };
        let (v, a, f) = quad(1.0, 0.25, [200.0, 100.0, 50.0]);
        let light = Light::simple(Vec3::new(0.3, -0.2, -1.0).normalize(), 0.6, 0.3);
        let mut c1 = Canvas::new(32, 32);
        let mut c2 = Canvas::new(32, 32);
        let mut scratch = MeshScratch::new(4);
        draw_mesh(&mut c1, &lens, &PARAMS, &v, &a, &f, &light, &mut scratch);
        let smooth = RasterParams { smooth: true, ..PARAMS };
        draw_mesh(&mut c2, &lens, &smooth, &v, &a, &f, &light, &mut scratch);
        for (p, q) in c1.rgb.iter().zip(c2.rgb.iter()) {
            for k in 0..3 {
                assert!((p[k] - q[k]).abs() < 1e-3, "{p:?} vs {q:?}");
            }
        }
        // Fold the quad along its diagonal: flat shading gives two constant halves,
        // smooth shading a gradient between the corners.
        let mut bent = v.clone();
        bent[1].z -= 0.2;
        let (mut cf, mut cs) = (Canvas::new(32, 32), Canvas::new(32, 32));
        draw_mesh(&mut cf, &lens, &PARAMS, &bent, &a, &f, &light, &mut scratch);
        draw_mesh(&mut cs, &lens, &smooth, &bent, &a, &f, &light, &mut scratch);
        let distinct = |c: &Canvas| {
            let mut v: Vec<u32> = c
                .rgb
                .iter()
                .zip(c.depth_m.iter())
                .filter(|(_, d)| d.is_finite())
                .map(|(p, _)| (p[0] * 16.0) as u32)
                .collect();
            v.sort_unstable();
            v.dedup();
            v.len()
        };
        assert!(distinct(&cf) <= 2, "flat: {}", distinct(&cf));
        assert!(distinct(&cs) > 4, "smooth: {}", distinct(&cs));
    }

    #[test]
    fn z_buffer_keeps_the_nearest_surface() {
        let lens = Pinhole { f: 16.0, c: 16.0 };
        let (mut v, mut a, mut f) = quad(2.0, 0.5, [10.0, 10.0, 10.0]);
        let (v2, a2, f2) = quad(1.0, 0.1, [250.0, 0.0, 0.0]);
        f.extend(f2.iter().map(|t| [t[0] + 4, t[1] + 4, t[2] + 4]));
        v.extend(v2);
        a.extend(a2);
        for order in [false, true] {
            let faces: Vec<[u32; 3]> = if order {
                f.iter().rev().copied().collect()
            } else {
                f.clone()
            };
            let mut canvas = Canvas::new(32, 32);
            let mut scratch = MeshScratch::new(v.len());
            draw(&mut canvas, &lens, (&v, &a, &faces), &mut scratch);
            let close = |a: [f32; 3], b: [f32; 3]| {
                a.iter().zip(b.iter()).all(|(x, y)| (x - y).abs() < 1e-3)
            };
            assert!(
                close(canvas.rgb[16 * 32 + 16], [250.0, 0.0, 0.0]),
                "{:?}",
                canvas.rgb[16 * 32 + 16]
            );
            // Distance along the ray, interpolated between the corners (at 1.005 m).
            assert!((canvas.depth_m[16 * 32 + 16] - 1.0).abs() < 0.01);
            assert!(
                close(canvas.rgb[16 * 32 + 13], [10.0, 10.0, 10.0]),
                "{:?}",
                canvas.rgb[16 * 32 + 13]
            );
        }
    }

    #[test]
    fn near_and_unprojectable_triangles_are_skipped() {
        let lens = Pinhole { f: 16.0, c: 16.0 };
        let (v, a, f) = quad(0.005, 0.001, [1.0; 3]);
        let mut canvas = Canvas::new(32, 32);
        let mut scratch = MeshScratch::new(4);
        let st = draw(&mut canvas, &lens, (&v, &a, &f), &mut scratch);
        assert_eq!((st.drawn, st.near), (0, 2));
        let (v, a, f) = quad(-1.0, 0.1, [1.0; 3]);
        let st = draw(&mut canvas, &lens, (&v, &a, &f), &mut scratch);
        assert_eq!((st.drawn, st.out_of_lens), (0, 2));
    }
}
