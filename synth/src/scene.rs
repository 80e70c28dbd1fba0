//! The world around the wearer, ray cast per pixel: a room (textured floor, walls,
//! ceiling), an open space (ground plane, haze, sky) or a plain backdrop ([`Backdrop`]),
//! boxes standing on the floor (clutter, a table with legs), an object held in one hand,
//! and things right at the lens ([`NearThing`]).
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
//!   first and lets a table or a held object occlude the body; [`render_near`] does the
//!   same for the near spheres, in the camera frame.
//! - Textures ([`Texture`]) come in a training and a held-out family
//!   ([`super::style::Style`]) and fade to their mean where a pixel covers more than
//!   their detail.
//! - Shading: the body's [`Light`] in the world frame; the key light's share is removed
//!   on the floor inside the body's shadow ([`Capsule`]s projected along the key), and
//!   soft contact shadows (blobs under the pelvis and feet) darken all light there.

use glam::{Affine3A, Mat3, Vec2, Vec3, Vec3A};

use super::appearance::{cloth_colour, floor_i, hash32, hsv, lattice};
use super::raster::{Canvas, Light};
use super::style::Style;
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

/// Floor and wall textures. Tiles, planks, carpet, concrete, noise, stripes, checkers
/// and panels are the training family; cells, dots and chevrons are held out
/// ([`super::style::Style`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Texture {
    /// Square tiles with grout lines.
    Tiles { size_m: f32, grout_m: f32 },
    /// Wooden planks along x.
    Planks { width_m: f32, length_m: f32 },
    /// Carpet: value noise.
    Carpet { scale_m: f32 },
    /// Concrete: large blotches.
    Concrete,
    /// Two-octave value noise of a random scale and contrast.
    Noise { scale_m: f32, contrast: f32 },
    /// Stripes at an angle (radians, in the surface's `(u, v)`), period in metres.
    Stripes {
        period_m: f32,
        duty: f32,
        angle_rad: f32,
    },
    /// A checkerboard.
    Checker { cell_m: f32 },
    /// Walls: 1.2 m panels of slightly varying brightness.
    Panels,
    // Held out.
    /// Cobblestones: Worley cells with mortar lines.
    Cells { scale_m: f32 },
    /// Dots on a square lattice.
    Dots { spacing_m: f32, radius_m: f32 },
    /// Chevrons (zigzag stripes).
    Chevron { period_m: f32, width_m: f32 },
}

impl Texture {
    #[allow(dead_code)] // tests
    pub fn is_heldout(&self) -> bool {
        matches!(
            self,
            Texture::Cells { .. } | Texture::Dots { .. } | Texture::Chevron { .. }
        )
    }
}

/// What surrounds the wearer.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Backdrop {
    /// A closed room: floor, four walls, ceiling.
    Room,
    /// Outdoors: an endless ground plane fading into haze, and a sky gradient.
    Open,
    /// A studio backdrop: one colour everywhere, the floor lit, the rest flat.
    Plain,
}

/// A surface: two colours mixed by its texture.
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

/// A contact-shadow blob on the floor (darkens all light: occlusion).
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

/// The key light's shadow of one body segment on the floor: a 2D capsule (the segment
/// projected along the light onto `y = 0`) with a soft edge.
#[derive(Clone, Copy, Debug, Default)]
pub struct Capsule {
    a: Vec2,
    ab: Vec2,
    inv_ab2: f32,
    /// Full darkness inside `r - soft/2`, none beyond `r + soft/2`.
    r_m: f32,
    inv_soft: f32,
    lo: Vec2,
    hi: Vec2,
}

impl Capsule {
    pub fn new(a: Vec2, b: Vec2, r_m: f32, soft_m: f32) -> Self {
        let ab = b - a;
        let pad = r_m + 0.5 * soft_m;
        Self {
            a,
            ab,
            inv_ab2: if ab.length_squared() > 1e-12 {
                1.0 / ab.length_squared()
            } else {
                0.0
            },
            r_m,
            inv_soft: 1.0 / soft_m.max(1e-3),
            lo: a.min(b) - Vec2::splat(pad),
            hi: a.max(b) + Vec2::splat(pad),
        }
    }

    /// Shadow coverage at floor point `q`, 0-1.
    #[inline]
    pub fn coverage(&self, q: Vec2) -> f32 {
        if q.x < self.lo.x || q.y < self.lo.y || q.x > self.hi.x || q.y > self.hi.y {
            return 0.0;
        }
        let t = ((q - self.a).dot(self.ab) * self.inv_ab2).clamp(0.0, 1.0);
        let d = (q - self.a - self.ab * t).length();
        ((self.r_m - d) * self.inv_soft + 0.5).clamp(0.0, 1.0)
    }
}

/// The surroundings and their contents for one clip.
#[derive(Clone, Debug)]
pub struct Scene {
    pub backdrop: Backdrop,
    /// The walls of a room; for the other backdrops the area clutter stands in.
    pub room_min_m: Vec3,
    pub room_max_m: Vec3,
    pub floor_texture: Texture,
    pub floor: Surface,
    pub wall_texture: Texture,
    pub wall: Surface,
    pub ceiling: [f32; 3],
    /// Open: sky at the horizon and the zenith, haze distance of the ground.
    pub sky_horizon: [f32; 3],
    pub sky_zenith: [f32; 3],
    pub haze_m: f32,
    /// Plain: the backdrop colour.
    pub backdrop_rgb: [f32; 3],
    pub boxes: [Option<SceneBox>; MAX_BOXES],
    pub salt: u32,
    /// Colour and size of the held object, if any (its pose comes per frame).
    pub held: Option<(Vec3, [f32; 3])>,
}

/// What the scene draw needs per frame.
pub struct FrameView<'a> {
    pub cam_from_world: Affine3A,
    /// The lights in the world frame.
    pub light: Light,
    pub blobs: &'a [Blob],
    /// The body's shadow from the key light, and the fraction of the key it removes.
    pub shadows: &'a [Capsule],
    pub shadow_strength: f32,
    /// Box-local from world for the held object this frame.
    pub held_from_world: Option<Affine3A>,
}

/// Sky and backdrop "face" index (after the room's six).
const SKY: usize = 6;
const FLOOR: usize = 2;

fn shade_mul(c: [f32; 3], s: [f32; 3]) -> [f32; 3] {
    [c[0] * s[0], c[1] * s[1], c[2] * s[2]]
}

fn mix(a: [f32; 3], b: [f32; 3], w: f32) -> [f32; 3] {
    [
        a[0] + (b[0] - a[0]) * w,
        a[1] + (b[1] - a[1]) * w,
        a[2] + (b[2] - a[2]) * w,
    ]
}

fn draw_floor_texture(rng: &mut Pcg32, style: Style, backdrop: Backdrop) -> Texture {
    match style {
        Style::Heldout => heldout_texture(rng),
        Style::Train => {
            let w: [f32; 7] = match backdrop {
                Backdrop::Open => [0.15, 0.0, 0.0, 0.2, 0.45, 0.1, 0.1],
                _ => [0.2, 0.2, 0.15, 0.1, 0.12, 0.1, 0.13],
            };
            match rng.weighted(&w) {
                0 => Texture::Tiles {
                    size_m: rng.range(0.2, 0.7),
                    grout_m: rng.range(0.004, 0.012),
                },
                1 => Texture::Planks {
                    width_m: rng.range(0.08, 0.22),
                    length_m: rng.range(0.6, 1.8),
                },
                2 => Texture::Carpet {
                    scale_m: rng.range(0.01, 0.05),
                },
                3 => Texture::Concrete,
                4 => noise_texture(rng),
                5 => stripes_texture(rng),
                _ => Texture::Checker {
                    cell_m: rng.range(0.1, 0.8),
                },
            }
        }
    }
}

fn noise_texture(rng: &mut Pcg32) -> Texture {
    Texture::Noise {
        scale_m: rng.range(0.02, 0.8),
        contrast: rng.range(0.3, 1.0),
    }
}

fn stripes_texture(rng: &mut Pcg32) -> Texture {
    Texture::Stripes {
        period_m: rng.range(0.05, 0.6),
        duty: rng.range(0.2, 0.8),
        angle_rad: rng.range(0.0, core::f32::consts::PI),
    }
}

fn heldout_texture(rng: &mut Pcg32) -> Texture {
    match rng.weighted(&[0.4, 0.3, 0.3]) {
        0 => Texture::Cells {
            scale_m: rng.range(0.08, 0.4),
        },
        1 => {
            let spacing_m = rng.range(0.06, 0.4);
            Texture::Dots {
                spacing_m,
                radius_m: spacing_m * rng.range(0.15, 0.4),
            }
        }
        _ => Texture::Chevron {
            period_m: rng.range(0.08, 0.5),
            width_m: rng.range(0.1, 0.6),
        },
    }
}

fn draw_wall_texture(rng: &mut Pcg32, style: Style) -> Texture {
    match style {
        Style::Heldout => heldout_texture(rng),
        Style::Train => match rng.weighted(&[0.5, 0.15, 0.2, 0.15]) {
            0 => Texture::Panels,
            1 => noise_texture(rng),
            2 => {
                // Wallpaper stripes: vertical or horizontal.
                let vertical = rng.chance(0.6);
                Texture::Stripes {
                    period_m: rng.range(0.05, 0.5),
                    duty: rng.range(0.2, 0.8),
                    angle_rad: if vertical {
                        0.0
                    } else {
                        core::f32::consts::FRAC_PI_2
                    },
                }
            }
            _ => Texture::Checker {
                cell_m: rng.range(0.1, 0.6),
            },
        },
    }
}


/// One frame's shading of the room, the floor and the plain backdrop.
struct FrameLighting {
    /// Room faces: -x, +x, floor, ceiling, -z, +z (inward normals).
    room_shade: [[f32; 3]; 6],
    /// The floor without the key light, and the key light's term on it.
    floor_base: [f32; 3],
    floor_key: f32,
    backdrop_flat: [f32; 3],
}

/// A frame's boxes with the shading of each face.
type BoxList = [Option<(SceneBox, [[f32; 3]; 6])>; MAX_BOXES + 1];

impl Scene {
    /// Random surroundings around `path_xz_m` (the clip's pelvis positions) from
    /// `style`'s families; a table in front of the wearer when they stay in place
    /// (`heading_rad`: facing direction at start).
    pub fn draw(rng: &mut Pcg32, path_xz_m: &[[f32; 2]], heading_rad: f32, style: Style) -> Self {
        let (mut lo, mut hi) = (Vec2::splat(f32::INFINITY), Vec2::splat(f32::NEG_INFINITY));
        for p in path_xz_m {
            lo = lo.min(Vec2::from(*p));
            hi = hi.max(Vec2::from(*p));
        }
        if !lo.is_finite() {
            lo = Vec2::ZERO;
            hi = Vec2::ZERO;
        }
        let backdrop = match style {
            Style::Train => match rng.weighted(&[0.55, 0.3, 0.15]) {
                0 => Backdrop::Room,
                1 => Backdrop::Open,
                _ => Backdrop::Plain,
            },
            Style::Heldout => {
                if rng.chance(0.55) {
                    Backdrop::Room
                } else {
                    Backdrop::Open
                }
            }
        };
        let m = |rng: &mut Pcg32| rng.range(0.9, 3.5);
        let room_min_m = Vec3::new(lo.x - m(rng), 0.0, lo.y - m(rng));
        let room_max_m = Vec3::new(hi.x + m(rng), rng.range(2.4, 3.2), hi.y + m(rng));
        let floor_texture = draw_floor_texture(rng, style, backdrop);
        let floor_a = match (backdrop, floor_texture) {
            (_, Texture::Planks { .. }) => hsv(
                rng.range(0.2, 0.6),
                rng.range(0.35, 0.7),
                rng.range(0.3, 0.8),
            ),
            (_, Texture::Concrete) => {
                let g = rng.range(60.0, 180.0);
                [g, g * 0.98, g * 0.95]
            }
            (Backdrop::Open, _) => match rng.below(5) {
                0 => hsv(rng.range(1.1, 1.9), rng.range(0.35, 0.7), rng.range(0.2, 0.5)), // grass
                1 => hsv(rng.range(0.3, 0.6), rng.range(0.3, 0.6), rng.range(0.2, 0.45)), // earth
                2 => hsv(rng.range(0.5, 0.8), rng.range(0.2, 0.45), rng.range(0.55, 0.85)), // sand
                3 => {
                    let g = rng.range(45.0, 110.0); // asphalt
                    [g, g, g * 1.02]
                }
                _ => cloth_colour(rng),
            },
            _ => cloth_colour(rng),
        };
        let k = rng.range(0.6, 0.9);
        let floor_b = if rng.chance(0.3) {
            cloth_colour(rng)
        } else {
            [floor_a[0] * k, floor_a[1] * k, floor_a[2] * k]
        };
        let wall_texture = draw_wall_texture(rng, style);
        let wall_a = hsv(rng.f32() * 6.0, rng.range(0.0, 0.3), rng.range(0.55, 0.95));
        let wall_b = if wall_texture != Texture::Panels && rng.chance(0.5) {
            cloth_colour(rng)
        } else {
            [wall_a[0] * 0.8, wall_a[1] * 0.8, wall_a[2] * 0.8]
        };
        let c = rng.range(180.0, 245.0);
        let overcast = rng.chance(0.25);
        let sky_horizon = if overcast {
            let g = rng.range(170.0, 235.0);
            [g, g, g * 1.02]
        } else {
            hsv(rng.range(3.2, 3.8), rng.range(0.0, 0.25), rng.range(0.75, 1.0))
        };
        let sky_zenith = if overcast {
            let g = rng.range(130.0, 210.0);
            [g, g, g * 1.03]
        } else {
            hsv(rng.range(3.4, 4.0), rng.range(0.25, 0.65), rng.range(0.5, 0.9))
        };
        let haze_m = rng.range(8.0, 40.0);
        let backdrop_rgb = cloth_colour(rng);
        let (floor_texture, floor) = if backdrop == Backdrop::Plain {
            (
                Texture::Noise {
                    scale_m: 0.5,
                    contrast: 0.25,
                },
                Surface {
                    a: backdrop_rgb,
                    b: [backdrop_rgb[0] * 0.9, backdrop_rgb[1] * 0.9, backdrop_rgb[2] * 0.9],
                },
            )
        } else {
            (
                floor_texture,
                Surface {
                    a: floor_a,
                    b: floor_b,
                },
            )
        };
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
        // Clutter (fewer outdoors and in a studio).
        let want = match backdrop {
            Backdrop::Room => rng.below(7),
            Backdrop::Open => rng.below(4),
            Backdrop::Plain => rng.below(3),
        } as usize;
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
            backdrop,
            room_min_m,
            room_max_m,
            floor_texture,
            floor,
            wall_texture,
            wall: Surface {
                a: wall_a,
                b: wall_b,
            },
            ceiling: [c, c, c * 0.97],
            sky_horizon,
            sky_zenith,
            haze_m,
            backdrop_rgb,
            boxes,
            salt: rng.next_u32(),
            held,
        }
    }

    /// Ray cast every valid pixel and write where the scene is nearer than the canvas.
    /// `box_masks` is scratch of one `u32` per tile.
    /// The frame's shading of the room faces, the floor and the plain backdrop.
    fn frame_lighting(&self, light: &Light) -> FrameLighting {
        // Room faces: -x, +x, floor, ceiling, -z, +z (inward normals).
        let room_shade = [
            light.shade(Vec3::X),
            light.shade(Vec3::NEG_X),
            light.shade(Vec3::Y),
            light.shade(Vec3::NEG_Y),
            light.shade(Vec3::Z),
            light.shade(Vec3::NEG_Z),
        ];
        // The floor without and with the key light's shadow.
        let floor_base = light.base_rgb(Vec3::Y);
        let floor_key = light.key_term(Vec3::Y);
        let backdrop_flat = {
            let s = light.shade(Vec3::Z);
            let k = (s[0] + s[1] + s[2]) / 3.0;
            let f = light.shade(Vec3::Y);
            let kf = (f[0] + f[1] + f[2]) / 3.0;
            let k = 0.5 * (k + kf);
            [self.backdrop_rgb[0] * k, self.backdrop_rgb[1] * k, self.backdrop_rgb[2] * k]
        };
        FrameLighting { room_shade, floor_base, floor_key, backdrop_flat }
    }

    /// The frame's boxes (the static ones and the held object) with each face's shading.
    fn frame_boxes(&self, view: &FrameView<'_>, light: &Light) -> (BoxList, usize) {
        let mut list: BoxList = [None; MAX_BOXES + 1];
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
            let mut s = [[0.0f32; 3]; 6];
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
                s[k] = light.shade(world_from_box * *axis);
            }
            if nb < list.len() {
                list[nb] = Some((*b, s));
                nb += 1;
            }
        }
        (list, nb)
    }

    /// Distance and face of the background along `rw` (world frame) from `cam_w`: the
    /// room's wall, floor or ceiling, or the open floor or sky.
    #[inline]
    fn background_hit(&self, rw: Vec3, cam_w: Vec3, (rmin_a, rmax_a, cam_a): (Vec3A, Vec3A, Vec3A)) -> (f32, usize) {
        match self.backdrop {
            Backdrop::Room => {
                // The camera is inside the room: exit distance of the slab.
                let d = Vec3A::from(rw);
                let pos = d.cmpgt(Vec3A::ZERO);
                let bound = Vec3A::select(pos, rmax_a, rmin_a);
                let t3 = (bound - cam_a) / d;
                let t3 = Vec3A::select(t3.cmpgt(Vec3A::ZERO), t3, Vec3A::INFINITY);
                let base_face =
                    |axis: usize, positive: bool| 2 * axis + positive as usize;
                if t3.x <= t3.y && t3.x <= t3.z {
                    (t3.x, base_face(0, rw.x > 0.0))
                } else if t3.y <= t3.z {
                    (t3.y, base_face(1, rw.y > 0.0))
                } else {
                    (t3.z, base_face(2, rw.z > 0.0))
                }
            }
            Backdrop::Open | Backdrop::Plain => {
                if rw.y < -1e-6 {
                    (-cam_w.y / rw.y, FLOOR)
                } else {
                    (1e6, SKY)
                }
            }
        }
    }

    /// The background's colour at distance `t_bg` along `rw` on `face`: the sky, the
    /// floor (texture, contact shadows, the key light's shadow, haze) or a wall.
    #[inline]
    fn background_colour(&self, face: usize, rw: Vec3, t_bg: f32, cam_w: Vec3, view: &FrameView<'_>, lit: &FrameLighting) -> [f32; 3] {
        let light = &view.light;
        if face == SKY {
            match self.backdrop {
                Backdrop::Plain => lit.backdrop_flat,
                _ => mix(self.sky_horizon, self.sky_zenith, rw.y.max(0.0).sqrt()),
            }
        } else {
            let p = cam_w + rw * t_bg;
            let footprint = t_bg * 0.015 / rw.y.abs().max(0.15);
            if face == FLOOR {
                let base = self.floor_colour(p.x, p.z, footprint, view.blobs);
                let q = Vec2::new(p.x, p.z);
                let mut cover = 0.0f32;
                for c in view.shadows {
                    cover = cover.max(c.coverage(q));
                }
                let k = lit.floor_key * (1.0 - cover * view.shadow_strength);
                let lit_rgb = [
                    base[0] * (lit.floor_base[0] + light.key_rgb[0] * k),
                    base[1] * (lit.floor_base[1] + light.key_rgb[1] * k),
                    base[2] * (lit.floor_base[2] + light.key_rgb[2] * k),
                ];
                match self.backdrop {
                    Backdrop::Room => lit_rgb,
                    Backdrop::Open => {
                        mix(lit_rgb, self.sky_horizon, 1.0 - (-t_bg / self.haze_m).exp())
                    }
                    Backdrop::Plain => {
                        mix(lit_rgb, lit.backdrop_flat, 1.0 - (-t_bg / 6.0).exp())
                    }
                }
            } else {
                let base = match face {
                    3 => self.ceiling,
                    0 | 1 => self.wall_colour(p.z, p.y, t_bg * 0.015),
                    _ => self.wall_colour(p.x, p.y, t_bg * 0.015),
                };
                shade_mul(base, lit.room_shade.get(face).copied().unwrap_or([1.0; 3]))
            }
        }
    }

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
        let light = &view.light;
        let lit = self.frame_lighting(light);

        // Boxes of this frame: the static ones and the held object.
        let (list, nb) = self.frame_boxes(view, light);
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
                    // The background is always behind the body (the body stands clear
                    // of the walls): a body pixel only changes if a box is in front of it.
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
                    let rw = rot_wc * r;
                    let (t_bg, face) = self.background_hit(rw, cam_w, (rmin_a, rmax_a, cam_a));
                    let t_hit = best_t.min(t_bg);
                    if !(t_hit < depth) {
                        continue;
                    }
                    let colour = if best_t < t_bg {
                        match best {
                            Some((bi, face, p)) => match list[bi] {
                                Some((b, s)) => shade_mul(box_colour(&b, face, p, self.salt), s[face]),
                                None => [0.0; 3],
                            },
                            None => [0.0; 3],
                        }
                    } else {
                        self.background_colour(face, rw, t_bg, cam_w, view, &lit)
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

    fn wall_colour(&self, u: f32, h: f32, footprint_m: f32) -> [f32; 3] {
        let a = self.wall.a;
        if h < 0.1 {
            // Skirting board.
            return [a[0] * 0.55, a[1] * 0.55, a[2] * 0.55];
        }
        if self.wall_texture == Texture::Panels {
            // Panels 1.2 m wide, each a little lighter or darker.
            let (_, panel) = floor_i(u * (1.0 / 1.2));
            let k = 0.93
                + 0.07 * (hash32(panel, 0, 0, self.salt ^ 0x55) >> 8) as f32 * (1.0 / 16_777_216.0);
            return [a[0] * k, a[1] * k, a[2] * k];
        }
        let wt = texture_weight(self.wall_texture, u, h, footprint_m, self.salt ^ 0x3C);
        mix(a, self.wall.b, wt)
    }

    fn floor_colour(&self, u: f32, v: f32, footprint_m: f32, blobs: &[Blob]) -> [f32; 3] {
        let (a, b) = (self.floor.a, self.floor.b);
        let wt = texture_weight(self.floor_texture, u, v, footprint_m, self.salt);
        let mut shadow = 1.0f32;
        for bl in blobs {
            // (1 - d^2 / (2 r)^2)^2 inside twice the radius: soft, no division.
            let d2 = (Vec2::new(u, v) - bl.xz_m).length_squared() * bl.inv_4r2;
            let f = (1.0 - d2).max(0.0);
            shadow -= bl.strength * f * f;
        }
        let k = shadow.max(0.25);
        [
            (a[0] + (b[0] - a[0]) * wt) * k,
            (a[1] + (b[1] - a[1]) * wt) * k,
            (a[2] + (b[2] - a[2]) * wt) * k,
        ]
    }
}

/// The mix weight (0: colour a, 1: colour b) of a texture at surface point `(u, v)`,
/// fading to its mean where a pixel covers more than its detail (`footprint_m`).
fn texture_weight(tex: Texture, u: f32, v: f32, footprint_m: f32, salt: u32) -> f32 {
    let fp = footprint_m.max(1e-4);
    let wt = match tex {
        Texture::Tiles { size_m, grout_m } => {
            let ((cu, iu), (cv, iv)) = (floor_i(u / size_m), floor_i(v / size_m));
            let (fu, fv) = (u - cu * size_m, v - cv * size_m);
            let grout = fu < grout_m || fv < grout_m;
            let aa = (grout_m * 2.0 / fp).min(1.0);
            let jitter = lattice(iu, iv, 0, salt);
            let tile = 0.35 * jitter + if ((iu + iv) & 1) == 0 { 0.0 } else { 0.5 };
            let g = if grout { 1.0 } else { 0.0 };
            tile * (1.0 - g * aa) + g * aa * 1.6
        }
        Texture::Planks { width_m, length_m } => {
            let (row, irow) = floor_i(v / width_m);
            let off = lattice(irow, 7, 0, salt) * length_m;
            let (_, icol) = floor_i((u + off) / length_m);
            let plank = lattice(irow, icol, 1, salt);
            let fv = v - row * width_m;
            let seam = (fv < 0.004) as i32 as f32 * (0.008 / fp).min(1.0);
            let grain =
                tri((u + off) * 9.0 + plank * 5.0 + 2.0 * value_noise2(u * 2.0, v * 20.0, salt));
            let aa = (0.05 / fp).min(1.0);
            0.6 * plank + 0.25 * grain * aa + 0.1 + 0.8 * seam
        }
        Texture::Carpet { scale_m } => {
            let aa = (scale_m * 1.5 / fp).min(1.0);
            let n = value_noise2(u / scale_m, v / scale_m, salt);
            // Large, soft waves of the pile on top (no second noise: cheap per pixel).
            let big = tri(u * 0.37 + 0.3 * tri(v * 0.23)) * tri(v * 0.29 + 0.2);
            0.5 + (n - 0.5) * aa * 0.8 + (big - 0.25) * 0.5
        }
        Texture::Concrete => {
            let big = value_noise2(u * 1.3, v * 1.3, salt);
            let fine = tri(u * 11.0 + 3.0 * tri(v * 7.0)) * tri(v * 13.0 + 2.0 * tri(u * 5.0));
            let aa = (0.02 / fp).min(1.0);
            0.6 * big + 0.25 * (fine - 0.25) * aa + 0.2
        }
        Texture::Noise { scale_m, contrast } => {
            let a1 = (scale_m * 1.5 / fp).min(1.0);
            let a2 = (scale_m * 0.6 / fp).min(1.0);
            let n1 = value_noise2(u / scale_m, v / scale_m, salt) - 0.5;
            let n2 = value_noise2(u / (0.4 * scale_m), v / (0.4 * scale_m), salt ^ 9) - 0.5;
            0.5 + contrast * 1.6 * (0.65 * n1 * a1 + 0.35 * n2 * a2)
        }
        Texture::Stripes {
            period_m,
            duty,
            angle_rad,
        } => {
            let (s, c) = angle_rad.sin_cos();
            let q = (u * c + v * s) / period_m;
            let on = if q - floor_i(q).0 < duty { 1.0 } else { 0.0 };
            let aa = (period_m * 0.5 / fp).min(1.0);
            duty + (on - duty) * aa
        }
        Texture::Checker { cell_m } => {
            let on = ((floor_i(u / cell_m).1 + floor_i(v / cell_m).1) & 1) as f32;
            let aa = (cell_m * 0.5 / fp).min(1.0);
            0.5 + (on - 0.5) * aa
        }
        Texture::Panels => 0.0,
        Texture::Cells { scale_m } => {
            // Worley: distances to the nearest two jittered cell points.
            let (pu, pv) = (u / scale_m, v / scale_m);
            let ((fu, iu), (fv, iv)) = (floor_i(pu), floor_i(pv));
            let (mut d1, mut d2, mut id) = (f32::INFINITY, f32::INFINITY, 0u32);
            for dy in -1..=1 {
                for dx in -1..=1 {
                    let h = hash32(iu + dx, iv + dy, 5, salt);
                    let jx = (h & 0xffff) as f32 * (1.0 / 65536.0);
                    let jy = (h >> 16) as f32 * (1.0 / 65536.0);
                    let ddx = fu + dx as f32 + jx - pu;
                    let ddy = fv + dy as f32 + jy - pv;
                    let d = ddx * ddx + ddy * ddy;
                    if d < d1 {
                        d2 = d1;
                        d1 = d;
                        id = h;
                    } else if d < d2 {
                        d2 = d;
                    }
                }
            }
            let edge = (d2.sqrt() - d1.sqrt()) * scale_m;
            let aa = (scale_m * 0.3 / fp).min(1.0);
            let stone = 0.15 + 0.5 * ((id >> 8) & 0xff) as f32 / 255.0;
            let mortar = if edge < 0.012 { 1.0 } else { 0.0 };
            let v = stone * (1.0 - mortar) + 0.95 * mortar;
            0.45 + (v - 0.45) * aa
        }
        Texture::Dots {
            spacing_m,
            radius_m,
        } => {
            let (cu, cv) = (u / spacing_m, v / spacing_m);
            let du = (cu - floor_i(cu).0 - 0.5) * spacing_m;
            let dv = (cv - floor_i(cv).0 - 0.5) * spacing_m;
            let on = if du * du + dv * dv < radius_m * radius_m {
                1.0
            } else {
                0.0
            };
            let mean = core::f32::consts::PI * radius_m * radius_m / (spacing_m * spacing_m);
            let aa = (radius_m / fp).min(1.0);
            mean + (on - mean) * aa
        }
        Texture::Chevron { period_m, width_m } => {
            let zig = tri(u / width_m) * width_m * 0.5;
            let q = (v + zig) / period_m;
            let on = if q - floor_i(q).0 < 0.5 { 1.0 } else { 0.0 };
            let aa = (period_m * 0.5 / fp).min(1.0);
            0.5 + (on - 0.5) * aa
        }
    };
    wt.clamp(0.0, 1.0)
}

/// Something close to the lens for part of a clip (a strap, a cap's brim, a finger, a
/// cable): a chain of up to four spheres in the camera frame that slides in from the
/// edge of the view and out again. It occludes whatever is behind it; the ground truth
/// is unaffected (`visible` is not occlusion-tested).
#[derive(Clone, Copy, Debug)]
pub struct NearThing {
    /// Direction (azimuth about the optical axis) it comes in from, radians.
    pub azimuth_rad: f32,
    /// Distance of the chain from the lens, metres.
    pub dist_m: f32,
    pub radius_m: [f32; 4],
    pub count: usize,
    /// Angle from the axis at its deepest, radians (it starts beyond the lens's range).
    pub deepest_theta_rad: f32,
    pub start_s: f32,
    pub duration_s: f32,
    pub colour: [f32; 3],
}

impl NearThing {
    /// A near occluder for a clip of `clip_s` seconds in 30% of the clips.
    pub fn draw(rng: &mut Pcg32, clip_s: f32, max_theta_rad: f32) -> Option<Self> {
        if !rng.chance(0.3) {
            let _ = rng.next_u32();
            return None;
        }
        let count = 1 + rng.below(4) as usize;
        let dist_m = rng.range(0.05, 0.15);
        // Each sphere subtends at most about 40 degrees (radius up to 0.35 of its distance).
        let mut radius_m = [0.0; 4];
        let base = dist_m * rng.range(0.1, 0.3);
        for r in radius_m.iter_mut().take(count) {
            *r = base * rng.range(0.85, 1.15);
        }
        let duration_s = rng.range(0.8, 3.0).min(clip_s.max(0.1));
        let colour = match rng.below(4) {
            0 => SKIN_NEAR[rng.below(SKIN_NEAR.len() as u32) as usize], // a finger
            1 => [25.0, 25.0, 28.0],                                     // a black strap
            _ => cloth_colour(rng),
        };
        Some(Self {
            azimuth_rad: rng.range(0.0, core::f32::consts::TAU),
            dist_m,
            radius_m,
            count,
            deepest_theta_rad: max_theta_rad - rng.range(0.2, 0.6),
            start_s: rng.range(0.0, (clip_s - duration_s).max(0.0)),
            duration_s,
            colour,
        })
    }

    /// Sphere centres (camera frame) and radii at `t_s`; `None` while out of view.
    pub fn at(&self, t_s: f32, max_theta_rad: f32) -> Option<[(Vec3, f32); 4]> {
        let u = (t_s - self.start_s) / self.duration_s;
        if !(0.0..=1.0).contains(&u) {
            return None;
        }
        // In, stay, out: sin^2 over the window.
        let k = (core::f32::consts::PI * u).sin();
        let depth = k * k;
        let theta0 = max_theta_rad + 0.3;
        let mut out = [(Vec3::ZERO, 0.0f32); 4];
        let (sa, ca) = self.azimuth_rad.sin_cos();
        let mut theta = theta0 + (self.deepest_theta_rad - theta0) * depth;
        for (i, o) in out.iter_mut().enumerate().take(self.count) {
            let r = self.radius_m[i];
            let (st, ct) = theta.sin_cos();
            *o = (Vec3::new(st * ca, st * sa, ct) * self.dist_m, r);
            // The next sphere sits further out towards the edge (the chain comes from
            // outside the view).
            theta += 1.6 * r / self.dist_m;
        }
        Some(out)
    }
}

const SKIN_NEAR: [[f32; 3]; 4] = [
    [230.0, 190.0, 165.0],
    [200.0, 145.0, 110.0],
    [150.0, 100.0, 72.0],
    [90.0, 60.0, 45.0],
];

/// Draw a near thing's spheres where they are nearer than the canvas, shaded by
/// `light_in_cam`.
pub fn render_near(
    rays: &Rays,
    spheres: &[(Vec3, f32)],
    colour: [f32; 3],
    light_in_cam: &Light,
    canvas: &mut Canvas,
) {
    for ((r, &valid), (px, zb)) in rays
        .dirs
        .iter()
        .zip(rays.valid.iter())
        .zip(canvas.rgb.iter_mut().zip(canvas.depth_m.iter_mut()))
    {
        if !valid {
            continue;
        }
        let mut best = f32::INFINITY;
        let mut best_n = Vec3::ZERO;
        for &(c, rad) in spheres {
            if rad <= 0.0 {
                continue;
            }
            let b = r.dot(c);
            let disc = b * b - (c.length_squared() - rad * rad);
            if b <= 0.0 || disc <= 0.0 {
                continue;
            }
            let t = b - disc.sqrt();
            if t > 0.0 && t < best {
                best = t;
                best_n = (*r * t - c) / rad;
            }
        }
        if best < *zb {
            *zb = best;
            let s = light_in_cam.shade(best_n);
            let sp = light_in_cam.specular(best_n, -*r);
            *px = [
                colour[0] * s[0] + sp[0],
                colour[1] * s[1] + sp[1],
                colour[2] * s[2] + sp[2],
            ];
        }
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
    fn background_families_of_the_two_styles_are_disjoint() {
        let path: Vec<[f32; 2]> = vec![[0.0, 0.0]; 10];
        let mut kinds = [0usize; 3];
        for seed in 0..500 {
            let t = Scene::draw(&mut Pcg32::new(seed), &path, 0.0, Style::Train);
            let h = Scene::draw(&mut Pcg32::new(seed), &path, 0.0, Style::Heldout);
            assert!(!t.floor_texture.is_heldout() && !t.wall_texture.is_heldout(), "{t:?}");
            assert!(h.floor_texture.is_heldout() && h.wall_texture.is_heldout(), "{h:?}");
            assert_ne!(h.backdrop, Backdrop::Plain);
            kinds[t.backdrop as usize] += 1;
        }
        assert!(kinds.iter().all(|&k| k > 30), "rooms, open spaces, plain: {kinds:?}");
    }

    #[test]
    fn clutter_keeps_clear_of_the_path() {
        let path: Vec<[f32; 2]> = (0..100).map(|i| [0.02 * i as f32, 0.0]).collect();
        for seed in 0..50 {
            let s = Scene::draw(&mut Pcg32::new(seed), &path, 1.57, if seed % 2 == 0 { Style::Train } else { Style::Heldout });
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
