//! Fisheye -> equirectangular remap: the lookup table (paper eqs. 1-4) and its per-frame
//! application ([`apply`]).
//!
//! Contract (`ARCHITECTURE.md`, "Equirectangular input"; `docs/tables.md`):
//! - The equirect image is `W x H` pixels covering `fov_h x fov_v` (default 180 x 180
//!   degrees), optical axis at the centre, image up kept up (ffmpeg's
//!   `v360=input=fisheye:output=equirect` orientation). Paper eqs. 1-4,
//!   `x_2D = R (lambda - lambda0) cos(phi1)`, `y_2D = R (phi - phi0)`, are used with
//!   `lambda0 = 0` (longitude origin on the optical axis, so the axis is at the horizontal
//!   centre), `phi0 = 0` (latitude origin on the axis: the vertical centre), `phi1 = 0`
//!   (the standard-parallel scale `cos(phi1) = 1`: no horizontal stretch), and
//!   `R = W / fov_h` horizontally, `H / fov_v` vertically (pixels per radian), with
//!   `x_2D = u - W/2` (right positive) and `y_2D = H/2 - v` (up positive). So for a
//!   continuous position `(u, v)`:
//!   `lambda = (u / W - 0.5) fov_h`, `phi = (0.5 - v / H) fov_v`,
//!   `ray_in_cam = (cos(phi) sin(lambda), -sin(phi), cos(phi) cos(lambda))`.
//!   Output pixel `(i, j)` samples at its centre `(i + 0.5, j + 0.5)`.
//! - The input view ([`View`], `ARCHITECTURE.md` "Input view"): the image may be a
//!   window of that equirect turned counter-clockwise by 0, 90, 180 or 270 degrees, its
//!   centre at longitude / latitude `(lon_c, lat_c)`. `fov_h x fov_v` is then the extent of
//!   the window before the turn. A model pixel `(u, v)` of the `W x H` image maps to the
//!   window position `(u', v')` of the `W' x H'` window (`W' = H, H' = W` for 90 and 270):
//!   0: `(u, v)`; 90 (ffmpeg `transpose=2`): `(W' - v, u)`; 180: `(W - u, H - v)`;
//!   270 (`transpose=1`): `(v, H' - u)`; then `lambda = (u' / W' - 0.5) fov_h + lon_c`,
//!   `phi = (0.5 - v' / H') fov_v + lat_c`. The identity view is the plain equirect above.
//! - The lens projects the ray to a fisheye position `(u_s, v_s)`; rays the lens does not
//!   map, or that land outside `[0, src_w) x [0, src_h)`, are invalid and get the fill
//!   colour (black by default, as ffmpeg).
//! - Bilinear sampling between pixel centres with clamp-to-edge: one [`RemapEntry`] per
//!   output pixel, row-major, holding the top-left neighbour `(x, y)` (so `x + 1 < src_w`,
//!   `y + 1 < src_h`) and four weights (top-left, top-right, bottom-left, bottom-right)
//!   that sum to `1 << 14`. The fractional position is quantised to 1/128 pixel per axis
//!   and the weights are its separable products, so their sum is exact.
//!   Invalid entries are `x = y = 0xFFFF` with zero weights.
//! - Building is pure and `no_std` ([`build_into`] fills a caller slice); it runs at
//!   translate time. [`RemapTable::new`] validates every entry against the source size
//!   once, so applying it per frame needs no other checks.

use glam::{DVec2, DVec3};

use crate::lens::{Calibration, MAX_SENSOR_PX};
use crate::table::{DType, Element, Table, TableError, TableKind};

pub mod apply;

pub use apply::{RemapFrameError, Remapper, IMAGENET_MEAN, IMAGENET_STD};

/// Fixed-point weight of one whole sample.
pub const WEIGHT_ONE: u32 = 1 << WEIGHT_SHIFT;
pub const WEIGHT_SHIFT: u32 = 14;
/// Sub-pixel steps per axis (`WEIGHT_ONE = FRAC_STEPS^2`).
pub const FRAC_STEPS: u32 = 128;
const _: () = assert!(FRAC_STEPS * FRAC_STEPS == WEIGHT_ONE);
/// `x` and `y` of an invalid entry.
pub const INVALID_COORD: u16 = u16::MAX;
/// Largest equirect side.
pub const MAX_OUTPUT_PX: u32 = 8192;

/// One output pixel's bilinear sample.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct RemapEntry {
    /// Source column of the top-left neighbour.
    pub x: u16,
    /// Source row of the top-left neighbour.
    pub y: u16,
    /// Weights of `(x, y)`, `(x + 1, y)`, `(x, y + 1)`, `(x + 1, y + 1)`; sum `1 << 14`.
    pub w: [u16; 4],
}

const _: () = assert!(core::mem::size_of::<RemapEntry>() == 12);
const _: () = assert!(core::mem::size_of::<RemapEntry>() == DType::RemapEntry.size());
const _: () = assert!(core::mem::align_of::<RemapEntry>() == 2);
const _: () = assert!(core::mem::align_of::<RemapEntry>() <= DType::RemapEntry.align());

// SAFETY: `repr(C)` of six u16 without padding (asserted above: 12 bytes, align 2, the
// dtype's size and alignment); every bit pattern is valid (bounds are validated by
// `RemapTable::new`).
unsafe impl Element for RemapEntry {
    const DTYPE: DType = DType::RemapEntry;
}

/// The remap view of a table: the container is generic over its element types
/// ([`Table::view`]); this names the one this module defines.
impl<'a> Table<'a> {
    pub fn as_remap_entries(&self) -> Result<&'a [RemapEntry], TableError> {
        self.view()
    }
}

/// Little-endian payload bytes of remap entries (std).
#[cfg(feature = "std")]
pub fn remap_payload(v: &[RemapEntry]) -> Vec<u8> {
    let mut out = Vec::with_capacity(core::mem::size_of_val(v));
    for e in v {
        out.extend_from_slice(&e.x.to_le_bytes());
        out.extend_from_slice(&e.y.to_le_bytes());
        for w in e.w {
            out.extend_from_slice(&w.to_le_bytes());
        }
    }
    out
}

impl RemapEntry {
    pub const INVALID: RemapEntry = RemapEntry {
        x: INVALID_COORD,
        y: INVALID_COORD,
        w: [0; 4],
    };

    pub fn is_invalid(&self) -> bool {
        self.x == INVALID_COORD && self.y == INVALID_COORD
    }

    /// The entry sampling fisheye position `px` (this crate's pixel convention) in a
    /// `src_w x src_h` image (both >= 2).
    pub fn for_position(px: DVec2, src_w: u32, src_h: u32) -> RemapEntry {
        let (w, h) = (f64::from(src_w), f64::from(src_h));
        if !(px.x >= 0.0 && px.x < w && px.y >= 0.0 && px.y < h) || src_w < 2 || src_h < 2 {
            return RemapEntry::INVALID;
        }
        let axis = |s: f64, n: u32| -> (u16, u32) {
            // Sample positions are pixel centres: index space is s - 0.5.
            let s = s - 0.5;
            let i = libm::floor(s);
            let (i, f) = if i < 0.0 {
                (0.0, 0.0)
            } else if i >= f64::from(n - 1) {
                (f64::from(n - 2), 1.0)
            } else {
                (i, s - i)
            };
            let q = libm::round(f * f64::from(FRAC_STEPS)) as u32;
            (i as u16, q.min(FRAC_STEPS))
        };
        let (x, ax) = axis(px.x, src_w);
        let (y, ay) = axis(px.y, src_h);
        let (bx, by) = (FRAC_STEPS - ax, FRAC_STEPS - ay);
        RemapEntry {
            x,
            y,
            w: [
                (bx * by) as u16,
                (ax * by) as u16,
                (bx * ay) as u16,
                (ax * ay) as u16,
            ],
        }
    }
}

/// The window of the equirect the model sees: a counter-clockwise turn and a centre
/// (module doc). [`View::AXIS`] is the plain equirect centred on the optical axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct View {
    /// Counter-clockwise turn of the window: 0, 90, 180 or 270 degrees.
    pub rot_ccw_deg: u16,
    /// Longitude of the window's centre, degrees (positive to the right).
    pub center_lon_deg: f64,
    /// Latitude of the window's centre, degrees (positive up).
    pub center_lat_deg: f64,
}

impl View {
    pub const AXIS: View = View {
        rot_ccw_deg: 0,
        center_lon_deg: 0.0,
        center_lat_deg: 0.0,
    };

    /// `true` for a 90 or 270 degree turn (the window's sides are the image's swapped).
    pub fn swaps_sides(&self) -> bool {
        self.rot_ccw_deg % 180 == 90
    }

    /// Centre in millidegrees, as stored in table params (two's complement in a u32).
    pub fn center_mdeg(&self) -> (u32, u32) {
        let m = |d: f64| libm::round(d * 1000.0) as i32 as u32;
        (m(self.center_lon_deg), m(self.center_lat_deg))
    }
}

impl Default for View {
    fn default() -> Self {
        View::AXIS
    }
}

/// Geometry of the equirect image.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EquirectSpec {
    pub width_px: u32,
    pub height_px: u32,
    /// Extent of the window before its turn: longitude (horizontal) and latitude.
    pub fov_h_deg: f64,
    pub fov_v_deg: f64,
    /// Turn and centre of the window ([`View::AXIS`]: the plain equirect).
    pub view: View,
}

impl Default for EquirectSpec {
    /// 224 x 224 pixels over 180 x 180 degrees, centred on the optical axis.
    fn default() -> Self {
        EquirectSpec {
            width_px: 224,
            height_px: 224,
            fov_h_deg: 180.0,
            fov_v_deg: 180.0,
            view: View::AXIS,
        }
    }
}

/// Why a remap table cannot be built or used.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum RemapError {
    #[error("equirect {field}: expected {expected}, found {found}")]
    Spec {
        field: &'static str,
        expected: &'static str,
        found: f64,
    },
    #[error("remap table output: expected {expected} entries, found {found}")]
    OutputLen { expected: usize, found: usize },
    #[error("remap table source size: expected 2 to 65534 pixels per side, found {w} x {h}")]
    SourceSize { w: u32, h: u32 },
    #[error("remap entry {index}: top-left neighbour ({x}, {y}) must satisfy x + 1 < {src_w}, y + 1 < {src_h}")]
    EntryBounds {
        index: usize,
        x: u16,
        y: u16,
        src_w: u32,
        src_h: u32,
    },
    #[error("remap entry {index}: weights sum to {sum}, expected {}", WEIGHT_ONE)]
    EntryWeights { index: usize, sum: u32 },
    #[error("remap table: {0}")]
    Table(#[from] TableError),
    /// The calibration sends no ray of the view, or every ray, to one sensor pixel: the
    /// frame would be all fill colour (or one colour), and the model would see nothing.
    #[error("remap table: the calibration maps {distinct} distinct sensor pixel(s) into the {w} x {h} view, expected at least 2 (check cx_px, cy_px, f_px, the field of view and the mount)")]
    Degenerate { distinct: usize, w: u32, h: u32 },
}

impl EquirectSpec {
    pub fn validate(&self) -> Result<(), RemapError> {
        for (field, v) in [("width_px", self.width_px), ("height_px", self.height_px)] {
            if !(1..=MAX_OUTPUT_PX).contains(&v) {
                return Err(RemapError::Spec {
                    field,
                    expected: "1 to 8192 pixels",
                    found: f64::from(v),
                });
            }
        }
        if !(self.fov_h_deg > 0.0 && self.fov_h_deg <= 360.0) {
            return Err(RemapError::Spec {
                field: "fov_h_deg",
                expected: "a value in (0, 360]",
                found: self.fov_h_deg,
            });
        }
        if !(self.fov_v_deg > 0.0 && self.fov_v_deg <= 180.0) {
            return Err(RemapError::Spec {
                field: "fov_v_deg",
                expected: "a value in (0, 180]",
                found: self.fov_v_deg,
            });
        }
        let v = &self.view;
        if !matches!(v.rot_ccw_deg, 0 | 90 | 180 | 270) {
            return Err(RemapError::Spec {
                field: "view.rot_ccw_deg",
                expected: "0, 90, 180 or 270",
                found: f64::from(v.rot_ccw_deg),
            });
        }
        if !(v.center_lon_deg.abs() <= 180.0) {
            return Err(RemapError::Spec {
                field: "view.center_lon_deg",
                expected: "a value in [-180, 180]",
                found: v.center_lon_deg,
            });
        }
        if !(v.center_lat_deg.abs() <= 90.0) {
            return Err(RemapError::Spec {
                field: "view.center_lat_deg",
                expected: "a value in [-90, 90]",
                found: v.center_lat_deg,
            });
        }
        Ok(())
    }

    /// Number of output pixels.
    pub fn len(&self) -> usize {
        self.width_px as usize * self.height_px as usize
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// `(lambda, phi)` in radians of continuous position `(u, v)` of the model image
    /// (through the view's turn and centre).
    pub fn lon_lat_rad(&self, u: f64, v: f64) -> (f64, f64) {
        let (w, h) = (f64::from(self.width_px), f64::from(self.height_px));
        // (u', v') in the window before its turn, and the window's size.
        let (wu, wv, ww, wh) = match self.view.rot_ccw_deg {
            90 => (h - v, u, h, w),
            180 => (w - u, h - v, w, h),
            270 => (v, w - u, h, w),
            _ => (u, v, w, h),
        };
        let lambda = (wu / ww - 0.5) * self.fov_h_deg.to_radians() + self.view.center_lon_deg.to_radians();
        let phi = (0.5 - wv / wh) * self.fov_v_deg.to_radians() + self.view.center_lat_deg.to_radians();
        (lambda, phi)
    }

    /// The unit ray in the camera frame seen at continuous position `(u, v)`.
    pub fn ray_in_cam(&self, u: f64, v: f64) -> DVec3 {
        let (lambda, phi) = self.lon_lat_rad(u, v);
        let (sl, cl) = (libm::sin(lambda), libm::cos(lambda));
        let (sp, cp) = (libm::sin(phi), libm::cos(phi));
        DVec3::new(cp * sl, -sp, cp * cl)
    }

    /// Field of view in millidegrees (as stored in table params).
    pub fn fov_mdeg(&self) -> (u32, u32) {
        let m = |d: f64| libm::round(d * 1000.0) as u32;
        (m(self.fov_h_deg), m(self.fov_v_deg))
    }
}

/// Fill `out` (exactly `spec.len()` entries, row-major) with the remap from the
/// calibration's lens to the equirect image. Returns the number of valid entries.
pub fn build_into(
    calib: &Calibration,
    spec: &EquirectSpec,
    out: &mut [RemapEntry],
) -> Result<usize, RemapError> {
    spec.validate()?;
    if out.len() != spec.len() {
        return Err(RemapError::OutputLen {
            expected: spec.len(),
            found: out.len(),
        });
    }
    let (sw, sh) = (calib.width_px, calib.height_px);
    if !(2..=MAX_SENSOR_PX).contains(&sw) || !(2..=MAX_SENSOR_PX).contains(&sh) {
        return Err(RemapError::SourceSize { w: sw, h: sh });
    }
    let mut valid = 0;
    let w = spec.width_px as usize;
    for (idx, e) in out.iter_mut().enumerate() {
        let (i, j) = (idx % w, idx / w);
        let ray = spec.ray_in_cam(i as f64 + 0.5, j as f64 + 0.5);
        *e = match calib.lens.project_f64(ray) {
            Some(px) => RemapEntry::for_position(px, sw, sh),
            None => RemapEntry::INVALID,
        };
        valid += usize::from(!e.is_invalid());
    }
    Ok(valid)
}

/// A validated remap table: every valid entry's 2x2 neighbourhood lies inside the
/// `src_w x src_h` source and its weights sum to `1 << 14`.
#[derive(Debug, Clone, PartialEq)]
pub struct RemapTable<E> {
    src_w: u32,
    src_h: u32,
    out_w: u32,
    out_h: u32,
    entries: E,
}

impl<E: AsRef<[RemapEntry]>> RemapTable<E> {
    pub fn new(
        src_w: u32,
        src_h: u32,
        out_w: u32,
        out_h: u32,
        entries: E,
    ) -> Result<Self, RemapError> {
        if !(2..=MAX_SENSOR_PX).contains(&src_w) || !(2..=MAX_SENSOR_PX).contains(&src_h) {
            return Err(RemapError::SourceSize { w: src_w, h: src_h });
        }
        let n = out_w as usize * out_h as usize;
        let es = entries.as_ref();
        if es.len() != n {
            return Err(RemapError::OutputLen {
                expected: n,
                found: es.len(),
            });
        }
        for (index, e) in es.iter().enumerate() {
            if e.is_invalid() {
                continue;
            }
            if u32::from(e.x) + 1 >= src_w || u32::from(e.y) + 1 >= src_h {
                return Err(RemapError::EntryBounds {
                    index,
                    x: e.x,
                    y: e.y,
                    src_w,
                    src_h,
                });
            }
            let sum: u32 = e.w.iter().map(|&w| u32::from(w)).sum();
            if sum != WEIGHT_ONE {
                return Err(RemapError::EntryWeights { index, sum });
            }
        }
        Ok(RemapTable {
            src_w,
            src_h,
            out_w,
            out_h,
            entries,
        })
    }

    pub fn entries(&self) -> &[RemapEntry] {
        self.entries.as_ref()
    }

    /// `(width, height)` of the fisheye source.
    pub fn src_size(&self) -> (u32, u32) {
        (self.src_w, self.src_h)
    }

    /// `(width, height)` of the equirect output.
    pub fn out_size(&self) -> (u32, u32) {
        (self.out_w, self.out_h)
    }

    /// Number of entries that sample the lens image.
    pub fn valid_count(&self) -> usize {
        self.entries().iter().filter(|e| !e.is_invalid()).count()
    }
}

impl<'a> RemapTable<&'a [RemapEntry]> {
    /// View a remap table stored in the container (kind `remap`, dims `[out_h, out_w]`,
    /// params `[src_w, src_h, ..]`), zero-copy.
    pub fn from_table(t: &Table<'a>) -> Result<Self, RemapError> {
        t.expect_kind(TableKind::REMAP)?;
        t.expect_dims(&[None, None])?;
        let entries = t.as_remap_entries()?;
        let d = t.dims();
        let p = t.header().params;
        RemapTable::new(p[0], p[1], d[1], d[0], entries)
    }
}

#[cfg(feature = "std")]
impl RemapTable<Vec<RemapEntry>> {
    /// Build the table for a calibration (translate time).
    pub fn build(calib: &Calibration, spec: &EquirectSpec) -> Result<Self, RemapError> {
        spec.validate()?;
        let mut v = vec![RemapEntry::INVALID; spec.len()];
        build_into(calib, spec, &mut v)?;
        let mut first = None;
        let mut distinct = 0usize;
        for e in v.iter().filter(|e| !e.is_invalid()) {
            match first {
                None => {
                    first = Some((e.x, e.y));
                    distinct = 1;
                }
                Some(f) if f != (e.x, e.y) => {
                    distinct = 2;
                    break;
                }
                Some(_) => {}
            }
        }
        if distinct < 2 {
            return Err(RemapError::Degenerate { distinct, w: spec.width_px, h: spec.height_px });
        }
        RemapTable::new(
            calib.width_px,
            calib.height_px,
            spec.width_px,
            spec.height_px,
            v,
        )
    }
}

#[cfg(feature = "std")]
impl<E: AsRef<[RemapEntry]>> RemapTable<E> {
    /// The container bytes of this table, bound to a calibration and a model.
    pub fn to_table_bytes(
        &self,
        spec: &EquirectSpec,
        calibration: u64,
        model: u64,
    ) -> Result<Vec<u8>, RemapError> {
        use crate::table::{encode_vec, Dims, TableHeader};
        let (fh, fv) = spec.fov_mdeg();
        let (cl, ct) = spec.view.center_mdeg();
        let header = TableHeader {
            kind: TableKind::REMAP,
            dtype: DType::RemapEntry,
            dims: Dims {
                ndim: 2,
                dims: [self.out_h, self.out_w, 0, 0],
            },
            scale: 1.0,
            calibration,
            model,
            params: [self.src_w, self.src_h, fh, fv, u32::from(spec.view.rot_ccw_deg), cl, ct, 0],
        };
        Ok(encode_vec(&header, &remap_payload(self.entries()))?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[cfg(feature = "std")]
    #[test]
    fn a_calibration_that_maps_no_pixel_is_refused() {
        let text = include_str!("../../../calib/default.toml");
        let spec = EquirectSpec { width_px: 64, height_px: 64, ..EquirectSpec::default() };
        let ok = crate::lens::file::parse_toml(text, "default.toml", None).unwrap();
        assert!(RemapTable::build(&ok, &spec).is_ok());
        let far = text.replace("cx_px = 128.0", "cx_px = 1e30");
        if let Ok(c) = crate::lens::file::parse_toml(&far, "far.toml", None) {
            let e = RemapTable::build(&c, &spec).unwrap_err();
            assert!(matches!(e, RemapError::Degenerate { distinct: 0, .. }), "{e}");
            assert!(e.to_string().contains("cx_px"), "{e}");
        }
    }
    use crate::lens::{Equidistant, Lens, Mount};

    #[test]
    fn centre_ray_and_orientation() {
        let s = EquirectSpec::default();
        let c = s.ray_in_cam(112.0, 112.0);
        assert!((c - DVec3::Z).length() < 1e-12);
        // Right of centre looks right (+x), above centre looks up (-y).
        assert!(s.ray_in_cam(150.0, 112.0).x > 0.0);
        assert!(s.ray_in_cam(112.0, 50.0).y < 0.0);
        // Left edge is 90 degrees to the left.
        assert!((s.ray_in_cam(0.0, 112.0) - DVec3::new(-1.0, 0.0, 0.0)).length() < 1e-12);
    }

    #[test]
    fn turned_view_is_ffmpeg_transpose() {
        // The official view: 125 x 125 degrees, turned 90 degrees counter-clockwise.
        let turned = EquirectSpec {
            fov_h_deg: 125.0,
            fov_v_deg: 125.0,
            view: View { rot_ccw_deg: 90, ..View::AXIS },
            ..EquirectSpec::default()
        };
        let plain = EquirectSpec { view: View::AXIS, ..turned };
        let (w, h) = (224.0, 224.0);
        // transpose=2: output (x, y) shows input (W - 1 - y, x); pixel centres.
        for (i, j) in [(0.0, 0.0), (10.0, 200.0), (223.0, 5.0), (111.0, 111.0)] {
            let a = turned.ray_in_cam(i + 0.5, j + 0.5);
            let b = plain.ray_in_cam(w - 1.0 - j + 0.5, i + 0.5);
            assert!((a - b).length() < 1e-12, "{i},{j}");
        }
        // Image right (u up) looks down: latitude falls along u; image up looks right.
        assert!(turned.ray_in_cam(200.0, 112.0).y > 0.0);
        assert!(turned.ray_in_cam(112.0, 20.0).x > 0.0);
        let _ = h;
        // 180 and 270 are two and three such turns; a centre shifts the window.
        let r180 = EquirectSpec { view: View { rot_ccw_deg: 180, ..View::AXIS }, ..plain };
        assert!((r180.ray_in_cam(10.5, 20.5) - plain.ray_in_cam(224.0 - 10.5, 224.0 - 20.5)).length() < 1e-12);
        let r270 = EquirectSpec { view: View { rot_ccw_deg: 270, ..View::AXIS }, ..plain };
        assert!((r270.ray_in_cam(10.5, 20.5) - plain.ray_in_cam(20.5, 224.0 - 10.5)).length() < 1e-12);
        let shifted = EquirectSpec { view: View { center_lon_deg: 10.0, center_lat_deg: -5.0, ..View::AXIS }, ..plain };
        let (l, p) = shifted.lon_lat_rad(112.0, 112.0);
        assert!((l - 10f64.to_radians()).abs() < 1e-12 && (p + 5f64.to_radians()).abs() < 1e-12);
        let bad = EquirectSpec { view: View { rot_ccw_deg: 45, ..View::AXIS }, ..plain };
        assert!(matches!(bad.validate(), Err(RemapError::Spec { field: "view.rot_ccw_deg", .. })));
    }

    #[test]
    fn entry_weights_and_clamping() {
        let e = RemapEntry::for_position(DVec2::new(10.75, 20.5), 64, 64);
        assert_eq!((e.x, e.y), (10, 20));
        assert_eq!(e.w, [(96 * 128) as u16, (32 * 128) as u16, 0, 0]);
        // Within half a pixel of the left/top edge: pixel 0 exactly.
        let e = RemapEntry::for_position(DVec2::new(0.2, 0.1), 64, 64);
        assert_eq!((e.x, e.y, e.w), (0, 0, [16384, 0, 0, 0]));
        // Within half a pixel of the right/bottom edge: the last pixel exactly.
        let e = RemapEntry::for_position(DVec2::new(63.9, 63.6), 64, 64);
        assert_eq!((e.x, e.y, e.w), (62, 62, [0, 0, 0, 16384]));
        assert!(RemapEntry::for_position(DVec2::new(64.0, 3.0), 64, 64).is_invalid());
        assert!(RemapEntry::for_position(DVec2::new(-0.01, 3.0), 64, 64).is_invalid());
    }

    #[test]
    fn build_validates_and_marks_outside_invalid() {
        let lens = Lens::Equidistant(Equidistant::new(20.0, 32.0, 32.0, 190.0).unwrap());
        let calib = Calibration::new(64, 64, lens, Mount::IDENTITY).unwrap();
        let spec = EquirectSpec {
            width_px: 40,
            height_px: 40,
            fov_h_deg: 180.0,
            fov_v_deg: 180.0,
            view: View::AXIS,
        };
        let mut out = [RemapEntry::default(); 1600];
        let valid = build_into(&calib, &spec, &mut out).unwrap();
        // r at 90 deg = 31.4 px < 32: the whole hemisphere lands on the sensor.
        assert_eq!(valid, 1600);
        let t = RemapTable::new(64, 64, 40, 40, &out[..]).unwrap();
        assert_eq!(t.valid_count(), 1600);
        // A tighter sensor crops the circle: corners of the equirect are invalid.
        let lens = Lens::Equidistant(Equidistant::new(40.0, 32.0, 32.0, 190.0).unwrap());
        let calib = Calibration::new(64, 64, lens, Mount::IDENTITY).unwrap();
        let valid = build_into(&calib, &spec, &mut out).unwrap();
        assert!(valid < 1600 && out[0].is_invalid() && !out[20 * 40 + 20].is_invalid());
        assert!(matches!(
            build_into(&calib, &spec, &mut out[1..]),
            Err(RemapError::OutputLen { .. })
        ));
        let bad = [RemapEntry {
            x: 63,
            y: 0,
            w: [16384, 0, 0, 0],
        }];
        assert!(matches!(
            RemapTable::new(64, 64, 1, 1, &bad[..]),
            Err(RemapError::EntryBounds { .. })
        ));
        let bad = [RemapEntry {
            x: 1,
            y: 0,
            w: [16383, 0, 0, 0],
        }];
        assert!(matches!(
            RemapTable::new(64, 64, 1, 1, &bad[..]),
            Err(RemapError::EntryWeights { .. })
        ));
    }
}
