//! The world around the wearer, ray cast per pixel: a room (textured floor, walls,
//! ceiling), boxes standing on the floor (clutter, a table with legs) and an object held
//! in one hand.
//!
//! Contract:
//! - World frame: y up, metres, the floor is `y = 0`. The room is an axis-aligned box
//!   around the clip's whole path; clutter never comes within [`BODY_CLEARANCE_M`] of the
//!   path, so the wearer never walks through it.
//! - Each pixel's ray is computed once per lens ([`Rays::new`], through the lens's
//!   unprojection); per frame only the ray-surface tests run. Boxes are culled per
//!   16 x 16 tile with a cone test against their bounding spheres.
//! - [`Scene::render`] writes a pixel only where the scene is nearer than what the
//!   canvas holds (depth = distance along the ray), so it composes with the body drawn
//!   first and lets a table or a held object occlude the body.
//! - Shading: Lambert for the same directional light as the body, plus ambient; soft
//!   contact shadows (blobs under the pelvis and feet) darken the floor.

use glam::{Affine3A, Mat3, Vec2, Vec3, Vec3A};

use super::appearance::{cloth_colour, floor_i, hash32, hsv, lattice};
use super::raster::Canvas;
use super::rng::Pcg32;

/// The most boxes a scene holds (clutter, table top and legs, the held object).
pub const MAX_BOXES: usize = 16;
/// Clutter keeps this far (plus its own radius) from every point of the walked path.
pub const BODY_CLEARANCE_M: f32 = 0.55;
/// Tile size of the box culling.
pub const TILE_PX: usize = 16;

/// Unprojects pixels to rays in the camera frame.
pub trait Unprojector {
    /// The ray through the continuous pixel position `px`, `None` outside the lens.
    fn unproject(&self, px: Vec2) -> Option<Vec3>;
}

#[derive(Clone, Copy, Debug)]
struct Tile {
    x0: usize,
    y0: usize,
    x1: usize,
    y1: usize,
    centre: Vec3,
    cos_half: f32,
    sin_half: f32,
    any_valid: bool,
}

/// Every pixel's unit ray for one lens and image size, and the box-culling tiles.
pub struct Rays {
    pub width: usize,
    #[allow(dead_code)] // API
    pub height: usize,
    /// Unit rays in the camera frame; zero where the lens has none.
    pub dirs: Vec<Vec3>,
    pub valid: Vec<bool>,
    tiles: Vec<Tile>,
}

impl Rays {
    pub fn new<U: Unprojector + ?Sized>(lens: &U, width: usize, height: usize) -> Self {
        let mut dirs = vec![Vec3::ZERO; width * height];
        let mut valid = vec![false; width * height];
        for y in 0..height {
            for x in 0..width {
                let px = Vec2::new(x as f32 + 0.5, y as f32 + 0.5);
                if let Some(r) = lens.unproject(px) {
                    let r = r.normalize_or_zero();
                    if r != Vec3::ZERO && r.is_finite() {
                        dirs[y * width + x] = r;
                        valid[y * width + x] = true;
                    }
                }
            }
        }
        let mut tiles = Vec::new();
        for ty in (0..height).step_by(TILE_PX) {
            for tx in (0..width).step_by(TILE_PX) {
                let (x1, y1) = ((tx + TILE_PX).min(width), (ty + TILE_PX).min(height));
                let mut sum = Vec3::ZERO;
                let mut any = false;
                for y in ty..y1 {
                    for x in tx..x1 {
                        if valid[y * width + x] {
                            sum += dirs[y * width + x];
                            any = true;
                        }
                    }
                }
                let centre = sum.normalize_or_zero();
                let mut cos_min = 1.0f32;
                for y in ty..y1 {
                    for x in tx..x1 {
                        if valid[y * width + x] {
                            cos_min = cos_min.min(centre.dot(dirs[y * width + x]));
                        }
                    }
                }
                // One pixel's worth of margin (a ray covers a pixel's footprint).
                let half = cos_min.clamp(-1.0, 1.0).acos() + 0.03;
                tiles.push(Tile {
                    x0: tx,
                    y0: ty,
                    x1,
                    y1,
                    centre,
                    cos_half: half.cos(),
                    sin_half: half.sin(),
                    any_valid: any && centre != Vec3::ZERO,
                });
            }
        }
        Self {
            width,
            height,
            dirs,
            valid,
            tiles,
        }
    }
}

/// Floor patterns.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum FloorPattern {
    /// Square tiles with grout lines.
    Tiles { size_m: f32, grout_m: f32 },
    /// Wooden planks along x.
    Planks { width_m: f32, length_m: f32 },
    /// Carpet: value noise.
    Carpet { scale_m: f32 },
    /// Concrete: large blotches.
    Concrete,
}

/// A surface: two colours and a pattern (floor) or plain with a faint noise.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Surface {
    pub a: [f32; 3],
    pub b: [f32; 3],
}

/// An oriented box.
#[derive(Clone, Copy, Debug)]
pub struct SceneBox {
    /// World to box-local (centred, axis-aligned) coordinates.
    pub box_from_world: Affine3A,
    pub half_m: Vec3,
    pub colour: [f32; 3],
    /// Stripes along the box's local x (books, crates) when set.
    pub striped: bool,
}

impl SceneBox {
    /// A box standing on the floor at `(x, z)`, turned by `yaw_rad` about y.
    pub fn on_floor(
        x: f32,
        z: f32,
        yaw_rad: f32,
        size_m: Vec3,
        bottom_m: f32,
        colour: [f32; 3],
    ) -> Self {
        let half = size_m * 0.5;
        let world_from_box = Affine3A::from_rotation_translation(
            glam::Quat::from_rotation_y(yaw_rad),
            Vec3::new(x, bottom_m + half.y, z),
        );
        Self {
            box_from_world: world_from_box.inverse(),
            half_m: half,
            colour,
            striped: false,
        }
    }
    fn centre_in_world(&self) -> Vec3 {
        self.box_from_world.inverse().transform_point3(Vec3::ZERO)
    }
}

/// A contact-shadow blob on the floor.
#[derive(Clone, Copy, Debug)]
pub struct Blob {
    pub xz_m: Vec2,
    /// `1 / (2 radius)^2`, per square metre.
    pub inv_4r2: f32,
    pub strength: f32,
}

impl Blob {
    pub fn new(xz_m: Vec2, radius_m: f32, strength: f32) -> Self {
        Self {
            xz_m,
            inv_4r2: 0.25 / (radius_m * radius_m),
            strength,
        }
    }
}

/// The room and its contents for one clip.
#[derive(Clone, Debug)]
pub struct Scene {
    pub room_min_m: Vec3,
    pub room_max_m: Vec3,
    pub floor_pattern: FloorPattern,
    pub floor: Surface,
    pub wall: Surface,
    pub ceiling: [f32; 3],
    pub boxes: [Option<SceneBox>; MAX_BOXES],
    pub salt: u32,
    /// Colour and size of the held object, if any (its pose comes per frame).
    pub held: Option<(Vec3, [f32; 3])>,
}

/// What the scene draw needs per frame.
pub struct FrameView<'a> {
    pub cam_from_world: Affine3A,
    /// Unit vector towards the light, world frame.
    pub to_light_in_world: Vec3,
    pub diffuse: f32,
    pub ambient: f32,
    pub blobs: &'a [Blob],
    /// Box-local from world for the held object this frame.
    pub held_from_world: Option<Affine3A>,
}

impl Scene {
    /// A random room around `path_xz_m` (the clip's pelvis positions); a table in front
    /// of the wearer when they stay in place (`heading_rad`: facing direction at start).
    pub fn draw(rng: &mut Pcg32, path_xz_m: &[[f32; 2]], heading_rad: f32) -> Self {
        let (mut lo, mut hi) = (Vec2::splat(f32::INFINITY), Vec2::splat(f32::NEG_INFINITY));
        for p in path_xz_m {
            lo = lo.min(Vec2::from(*p));
            hi = hi.max(Vec2::from(*p));
        }
        if !lo.is_finite() {
            lo = Vec2::ZERO;
            hi = Vec2::ZERO;
        }
        let m = |rng: &mut Pcg32| rng.range(0.9, 3.5);
        let room_min_m = Vec3::new(lo.x - m(rng), 0.0, lo.y - m(rng));
        let room_max_m = Vec3::new(hi.x + m(rng), rng.range(2.4, 3.2), hi.y + m(rng));
        let floor_pattern = match rng.weighted(&[0.3, 0.3, 0.25, 0.15]) {
            0 => FloorPattern::Tiles {
                size_m: rng.range(0.2, 0.7),
                grout_m: rng.range(0.004, 0.012),
            },
            1 => FloorPattern::Planks {
                width_m: rng.range(0.08, 0.22),
                length_m: rng.range(0.6, 1.8),
            },
            2 => FloorPattern::Carpet {
                scale_m: rng.range(0.01, 0.05),
            },
            _ => FloorPattern::Concrete,
        };
        let floor_a = match floor_pattern {
            FloorPattern::Planks { .. } => hsv(
                rng.range(0.2, 0.6),
                rng.range(0.35, 0.7),
                rng.range(0.3, 0.8),
            ),
            FloorPattern::Concrete => {
                let g = rng.range(90.0, 180.0);
                [g, g * 0.98, g * 0.95]
            }
            _ => cloth_colour(rng),
        };
        let k = rng.range(0.6, 0.9);
        let floor_b = if rng.chance(0.3) {
            cloth_colour(rng)
        } else {
            [floor_a[0] * k, floor_a[1] * k, floor_a[2] * k]
        };
        let wall_a = hsv(rng.f32() * 6.0, rng.range(0.0, 0.3), rng.range(0.55, 0.95));
        let wall = Surface {
            a: wall_a,
            b: [wall_a[0] * 0.9, wall_a[1] * 0.9, wall_a[2] * 0.9],
        };
        let c = rng.range(180.0, 245.0);
        let mut boxes: [Option<SceneBox>; MAX_BOXES] = [None; MAX_BOXES];
        let mut n = 0usize;

        let path_clear = |x: f32, z: f32, r: f32| {
            path_xz_m
                .iter()
                .all(|p| (Vec2::new(p[0] - x, p[1] - z)).length() > BODY_CLEARANCE_M + r)
        };
        // A table in front of a wearer who stays in place.
        let extent = (hi - lo).length();
        if extent < 0.3 && rng.chance(0.4) {
            let start = path_xz_m.first().copied().unwrap_or([0.0, 0.0]);
            let fwd = Vec2::new(heading_rad.sin(), heading_rad.cos());
            let side = Vec2::new(fwd.y, -fwd.x);
            let near_m = rng.range(0.22, 0.45);
            let depth_m = rng.range(0.6, 0.9);
            let width_m = rng.range(0.8, 1.6);
            let height_m = rng.range(0.68, 0.78);
            let top_m = rng.range(0.03, 0.05);
            let centre =
                Vec2::from(start) + fwd * (near_m + depth_m * 0.5) + side * rng.range(-0.2, 0.2);
            let colour = if rng.chance(0.5) {
                hsv(
                    rng.range(0.3, 0.6),
                    rng.range(0.3, 0.6),
                    rng.range(0.3, 0.7),
                )
            } else {
                cloth_colour(rng)
            };
            boxes[n] = Some(SceneBox::on_floor(
                centre.x,
                centre.y,
                heading_rad,
                Vec3::new(width_m, top_m, depth_m),
                height_m - top_m,
                colour,
            ));
            n += 1;
            let leg = rng.range(0.035, 0.06);
            for (sx, sz) in [(-1.0f32, -1.0f32), (1.0, -1.0), (-1.0, 1.0), (1.0, 1.0)] {
                let p = centre
                    + side * (sx * (width_m * 0.5 - leg))
                    + fwd * (sz * (depth_m * 0.5 - leg));
                boxes[n] = Some(SceneBox::on_floor(
                    p.x,
                    p.y,
                    heading_rad,
                    Vec3::new(leg, height_m - top_m, leg),
                    0.0,
                    colour,
                ));
                n += 1;
            }
        }
        // Clutter.
        let want = rng.below(7) as usize;
        let mut placed = 0;
        for _ in 0..40 {
            if placed >= want || n >= MAX_BOXES - 1 {
                break;
            }
            let size = Vec3::new(
                rng.range(0.2, 1.0),
                rng.range(0.15, 1.3),
                rng.range(0.2, 1.0),
            );
            let r = 0.5 * Vec2::new(size.x, size.z).length();
            let x = rng.range(
                room_min_m.x + r,
                (room_max_m.x - r).max(room_min_m.x + r + 1e-3),
            );
            let z = rng.range(
                room_min_m.z + r,
                (room_max_m.z - r).max(room_min_m.z + r + 1e-3),
            );
            let yaw = rng.range(0.0, core::f32::consts::PI);
            let clash = boxes.iter().flatten().any(|b| {
                let c = b.centre_in_world();
                Vec2::new(c.x - x, c.z - z).length()
                    < r + Vec2::new(b.half_m.x, b.half_m.z).length()
            });
            if !path_clear(x, z, r) || clash {
                continue;
            }
            let mut bx = SceneBox::on_floor(x, z, yaw, size, 0.0, cloth_colour(rng));
            bx.striped = rng.chance(0.3);
            boxes[n] = Some(bx);
            n += 1;
            placed += 1;
        }
        let held = rng.chance(0.3).then(|| {
            let size = match rng.below(3) {
                0 => Vec3::new(0.075, 0.01, 0.15), // phone
                1 => Vec3::new(0.08, 0.10, 0.08),  // cup
                _ => Vec3::new(0.16, 0.03, 0.23),  // book
            };
            (size, cloth_colour(rng))
        });
        Self {
            room_min_m,
            room_max_m,
            floor_pattern,
            floor: Surface {
                a: floor_a,
                b: floor_b,
            },
            wall,
            ceiling: [c, c, c * 0.97],
            boxes,
            salt: rng.next_u32(),
            held,
        }
    }

    /// Ray cast every valid pixel and write where the scene is nearer than the canvas.
    /// `box_masks` is scratch of one `u32` per tile.
    pub fn render(
        &self,
        rays: &Rays,
        view: &FrameView<'_>,
        canvas: &mut Canvas,
        box_masks: &mut Vec<u32>,
    ) {
        let world_from_cam = view.cam_from_world.inverse();
        let rot_wc = Mat3::from(world_from_cam.matrix3);
        let cam_w = Vec3::from(world_from_cam.translation);
        let shade = |n: Vec3| view.ambient + view.diffuse * n.dot(view.to_light_in_world).max(0.0);
        // Room faces: -x, +x, floor, ceiling, -z, +z (inward normals).
        let room_shade = [
            shade(Vec3::X),
            shade(Vec3::NEG_X),
            shade(Vec3::Y),
            shade(Vec3::NEG_Y),
            shade(Vec3::Z),
            shade(Vec3::NEG_Z),
        ];

        // Boxes of this frame: the static ones and the held object.
        let mut list: [Option<(SceneBox, [f32; 6])>; MAX_BOXES + 1] = [None; MAX_BOXES + 1];
        let mut nb = 0;
        let held_box = match (self.held, view.held_from_world) {
            (Some((size, colour)), Some(hfw)) => Some(SceneBox {
                box_from_world: hfw,
                half_m: size * 0.5,
                colour,
                striped: false,
            }),
            _ => None,
        };
        for b in self.boxes.iter().flatten().chain(held_box.iter()) {
            let world_from_box = Mat3::from(b.box_from_world.matrix3).transpose();
            let mut s = [0.0f32; 6];
            for (k, axis) in [
                Vec3::NEG_X,
                Vec3::X,
                Vec3::NEG_Y,
                Vec3::Y,
                Vec3::NEG_Z,
                Vec3::Z,
            ]
            .iter()
            .enumerate()
            {
                s[k] = shade(world_from_box * *axis);
            }
            if nb < list.len() {
                list[nb] = Some((*b, s));
                nb += 1;
            }
        }
        // Per-tile candidate masks from the bounding spheres.
        box_masks.clear();
        box_masks.resize(rays.tiles.len(), 0);
        for (bi, entry) in list.iter().enumerate().take(nb) {
            let Some((b, _)) = entry else { continue };
            let centre_c = view.cam_from_world.transform_point3(b.centre_in_world());
            let radius = b.half_m.length();
            let d = centre_c.length();
            for (ti, t) in rays.tiles.iter().enumerate() {
                if !t.any_valid {
                    continue;
                }
                let hit = if d <= radius {
                    true
                } else {
                    let sin_b = radius / d;
                    let cos_b = (1.0 - sin_b * sin_b).max(0.0).sqrt();
                    // cos(half + beta), with half + beta >= pi meaning always.
                    let cos_sum = t.cos_half * cos_b - t.sin_half * sin_b;
                    let sin_sum = t.sin_half * cos_b + t.cos_half * sin_b;
                    sin_sum < 0.0 || t.centre.dot(centre_c / d) >= cos_sum
                };
                if hit {
                    if let Some(m) = box_masks.get_mut(ti) {
                        *m |= 1 << bi;
                    }
                }
            }
        }
        // Box-local camera centres and rotations.
        let mut local: [(Vec3, Mat3); MAX_BOXES + 1] =
            [(Vec3::ZERO, Mat3::IDENTITY); MAX_BOXES + 1];
        for (bi, entry) in list.iter().enumerate().take(nb) {
            if let Some((b, _)) = entry {
                local[bi] = (
                    b.box_from_world.transform_point3(cam_w),
                    Mat3::from(b.box_from_world.matrix3) * rot_wc,
                );
            }
        }

        let w = rays.width;
        let (rmin_a, rmax_a, cam_a) = (
            Vec3A::from(self.room_min_m),
            Vec3A::from(self.room_max_m),
            Vec3A::from(cam_w),
        );
        for (ti, t) in rays.tiles.iter().enumerate() {
            if !t.any_valid {
                continue;
            }
            let mask = box_masks.get(ti).copied().unwrap_or(0);
            for y in t.y0..t.y1 {
                for x in t.x0..t.x1 {
                    let idx = y * w + x;
                    let (Some(&valid), Some(&r), Some(&depth)) = (
                        rays.valid.get(idx),
                        rays.dirs.get(idx),
                        canvas.depth_m.get(idx),
                    ) else {
                        continue;
                    };
                    if !valid {
                        continue;
                    }
                    // The room is always behind the body (the body is inside it, clear of
                    // the walls): a body pixel only changes if a box is in front of it.
                    if mask == 0 && depth.is_finite() {
                        continue;
                    }
                    // Nearest box.
                    let mut best_t = f32::INFINITY;
                    let mut best: Option<(usize, usize, Vec3)> = None;
                    let mut m = mask;
                    while m != 0 {
                        let bi = m.trailing_zeros() as usize;
                        m &= m - 1;
                        let (o, rot) = local[bi];
                        let Some((b, _)) = list[bi] else { continue };
                        let d = rot * r;
                        if let Some((tb, face)) = ray_box(o, d, b.half_m) {
                            if tb < best_t {
                                best_t = tb;
                                best = Some((bi, face, o + d * tb));
                            }
                        }
                    }
                    // The room (the camera is inside it): exit distance of the slab.
                    let rw = rot_wc * r;
                    let d = Vec3A::from(rw);
                    let pos = d.cmpgt(Vec3A::ZERO);
                    let bound = Vec3A::select(pos, rmax_a, rmin_a);
                    // Inside the room every exit distance is positive; the rest (a zero
                    // component) become infinite.
                    let t3 = (bound - cam_a) / d;
                    let t3 = Vec3A::select(t3.cmpgt(Vec3A::ZERO), t3, Vec3A::INFINITY);
                    let base_face = |axis: usize, positive: bool| 2 * axis + positive as usize;
                    let (t_room, face) = if t3.x <= t3.y && t3.x <= t3.z {
                        (t3.x, base_face(0, rw.x > 0.0))
                    } else if t3.y <= t3.z {
                        (t3.y, base_face(1, rw.y > 0.0))
                    } else {
                        (t3.z, base_face(2, rw.z > 0.0))
                    };
                    let t_hit = best_t.min(t_room);
                    if !(t_hit < depth) {
                        continue;
                    }
                    let colour = if best_t < t_room {
                        match best {
                            Some((bi, face, p)) => match list[bi] {
                                Some((b, s)) => {
                                    box_colour(&b, face, p, self.salt).map(|c| c * s[face])
                                }
                                None => [0.0; 3],
                            },
                            None => [0.0; 3],
                        }
                    } else {
                        let p = cam_w + rw * t_room;
                        let footprint = t_room * 0.015 / rw.y.abs().max(0.15);
                        let base = match face {
                            2 => self.floor_colour(p.x, p.z, footprint, view.blobs),
                            3 => self.ceiling,
                            0 | 1 => self.wall_colour(p.z, p.y),
                            _ => self.wall_colour(p.x, p.y),
                        };
                        let s = room_shade.get(face).copied().unwrap_or(1.0);
                        [base[0] * s, base[1] * s, base[2] * s]
                    };
                    if let (Some(zb), Some(px)) =
                        (canvas.depth_m.get_mut(idx), canvas.rgb.get_mut(idx))
                    {
                        *zb = t_hit;
                        *px = colour;
                    }
                }
            }
        }
    }

    fn wall_colour(&self, u: f32, h: f32) -> [f32; 3] {
        if h < 0.1 {
            // Skirting board.
            return [
                self.wall.a[0] * 0.55,
                self.wall.a[1] * 0.55,
                self.wall.a[2] * 0.55,
            ];
        }
        // Panels 1.2 m wide, each a little lighter or darker.
        let (_, panel) = floor_i(u * (1.0 / 1.2));
        let k = 0.93
            + 0.07 * (hash32(panel, 0, 0, self.salt ^ 0x55) >> 8) as f32 * (1.0 / 16_777_216.0);
        [self.wall.a[0] * k, self.wall.a[1] * k, self.wall.a[2] * k]
    }

    fn floor_colour(&self, u: f32, v: f32, footprint_m: f32, blobs: &[Blob]) -> [f32; 3] {
        let (a, b) = (self.floor.a, self.floor.b);
        let (wt, detail) = match self.floor_pattern {
            FloorPattern::Tiles { size_m, grout_m } => {
                let ((cu, iu), (cv, iv)) = (floor_i(u / size_m), floor_i(v / size_m));
                let (fu, fv) = (u - cu * size_m, v - cv * size_m);
                let grout = fu < grout_m || fv < grout_m;
                let aa = (grout_m * 2.0 / footprint_m.max(1e-4)).min(1.0);
                let jitter = lattice(iu, iv, 0, self.salt);
                let tile = 0.35 * jitter + if ((iu + iv) & 1) == 0 { 0.0 } else { 0.5 };
                let g = if grout { 1.0 } else { 0.0 };
                (tile * (1.0 - g * aa) + g * aa * 1.6, 1.0)
            }
            FloorPattern::Planks { width_m, length_m } => {
                let (row, irow) = floor_i(v / width_m);
                let off = lattice(irow, 7, 0, self.salt) * length_m;
                let (_, icol) = floor_i((u + off) / length_m);
                let plank = lattice(irow, icol, 1, self.salt);
                let fv = v - row * width_m;
                let seam = (fv < 0.004) as i32 as f32 * (0.008 / footprint_m.max(1e-4)).min(1.0);
                let grain = tri((u + off) * 9.0
                    + plank * 5.0
                    + 2.0 * value_noise2(u * 2.0, v * 20.0, self.salt));
                let aa = (0.05 / footprint_m.max(1e-4)).min(1.0);
                (0.6 * plank + 0.25 * grain * aa + 0.1 + 0.8 * seam, 1.0)
            }
            FloorPattern::Carpet { scale_m } => {
                let aa = (scale_m * 1.5 / footprint_m.max(1e-4)).min(1.0);
                let n = value_noise2(u / scale_m, v / scale_m, self.salt);
                // Large, soft waves of the pile on top (no second noise: cheap per pixel).
                let big = tri(u * 0.37 + 0.3 * tri(v * 0.23)) * tri(v * 0.29 + 0.2);
                (0.5 + (n - 0.5) * aa * 0.8 + (big - 0.25) * 0.5, 1.0)
            }
            FloorPattern::Concrete => {
                let big = value_noise2(u * 1.3, v * 1.3, self.salt);
                let fine = tri(u * 11.0 + 3.0 * tri(v * 7.0)) * tri(v * 13.0 + 2.0 * tri(u * 5.0));
                let aa = (0.02 / footprint_m.max(1e-4)).min(1.0);
                (0.6 * big + 0.25 * (fine - 0.25) * aa + 0.2, 1.0)
            }
        };
        let wt = wt.clamp(0.0, 1.0);
        let mut shadow = 1.0f32;
        for bl in blobs {
            // (1 - d^2 / (2 r)^2)^2 inside twice the radius: soft, no division.
            let d2 = (Vec2::new(u, v) - bl.xz_m).length_squared() * bl.inv_4r2;
            let f = (1.0 - d2).max(0.0);
            shadow -= bl.strength * f * f;
        }
        let k = shadow.max(0.25) * detail;
        [
            (a[0] + (b[0] - a[0]) * wt) * k,
            (a[1] + (b[1] - a[1]) * wt) * k,
            (a[2] + (b[2] - a[2]) * wt) * k,
        ]
    }
}

fn box_colour(b: &SceneBox, face: usize, p: Vec3, salt: u32) -> [f32; 3] {
    let n = value_noise2(p.x * 8.0 + p.y * 5.0, p.z * 8.0 + p.y * 3.0, salt ^ 0x77);
    let mut k = 0.9 + 0.1 * n;
    if b.striped && face >= 2 {
        let s = ((p.x / 0.05).floor() as i32 & 1) as f32;
        k *= 0.8 + 0.2 * s;
    }
    [b.colour[0] * k, b.colour[1] * k, b.colour[2] * k]
}

/// A triangle wave in `[0, 1]` with period 1.
#[inline]
fn tri(x: f32) -> f32 {
    let f = x - floor_i(x).0;
    1.0 - (2.0 * f - 1.0).abs()
}

/// Entry distance and face (`0..6`: -x, +x, -y, +y, -z, +z) of a ray from outside an
/// axis-aligned box `[-half, half]`.
#[inline]
fn ray_box(o: Vec3, d: Vec3, half: Vec3) -> Option<(f32, usize)> {
    let inv = Vec3A::ONE / Vec3A::from(d);
    let o = Vec3A::from(o);
    let h = Vec3A::from(half);
    let t1 = (-h - o) * inv;
    let t2 = (h - o) * inv;
    let tmin = t1.min(t2);
    let tmax = t1.max(t2);
    let t_near = tmin.max_element();
    let t_far = tmax.min_element();
    if !(t_near <= t_far) || t_near <= 0.0 {
        return None;
    }
    let face = if t_near == tmin.x {
        if d.x > 0.0 {
            0
        } else {
            1
        }
    } else if t_near == tmin.y {
        if d.y > 0.0 {
            2
        } else {
            3
        }
    } else if d.z > 0.0 {
        4
    } else {
        5
    };
    Some((t_near, face))
}

/// Bilinear value noise in `[0, 1)`.
#[inline]
pub fn value_noise2(u: f32, v: f32, salt: u32) -> f32 {
    let ((fu, x), (fv, y)) = (floor_i(u), floor_i(v));
    let (tu, tv) = (u - fu, v - fv);
    let (su, sv) = (tu * tu * (3.0 - 2.0 * tu), tv * tv * (3.0 - 2.0 * tv));
    let a = lattice(x, y, 0, salt);
    let b = lattice(x + 1, y, 0, salt);
    let c = lattice(x, y + 1, 0, salt);
    let d = lattice(x + 1, y + 1, 0, salt);
    let top = a + (b - a) * su;
    let bot = c + (d - c) * su;
    top + (bot - top) * sv
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ray_box_hits_the_near_face() {
        let (t, face) = ray_box(Vec3::new(0.0, 0.0, -5.0), Vec3::Z, Vec3::ONE).unwrap();
        assert!((t - 4.0).abs() < 1e-6);
        assert_eq!(face, 4);
        assert!(ray_box(Vec3::new(3.0, 0.0, -5.0), Vec3::Z, Vec3::ONE).is_none());
        assert!(ray_box(Vec3::new(0.0, 0.0, 5.0), Vec3::Z, Vec3::ONE).is_none());
    }

    #[test]
    fn clutter_keeps_clear_of_the_path() {
        let path: Vec<[f32; 2]> = (0..100).map(|i| [0.02 * i as f32, 0.0]).collect();
        for seed in 0..50 {
            let s = Scene::draw(&mut Pcg32::new(seed), &path, 1.57);
            for b in s.boxes.iter().flatten() {
                let c = b.centre_in_world();
                let r = Vec2::new(b.half_m.x, b.half_m.z).length();
                for p in &path {
                    assert!(
                        Vec2::new(c.x - p[0], c.z - p[1]).length() > BODY_CLEARANCE_M + r - 1e-4
                    );
                }
                assert!(c.x > s.room_min_m.x && c.x < s.room_max_m.x);
            }
        }
    }
}
