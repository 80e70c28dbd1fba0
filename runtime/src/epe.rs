//! Egocentric Position Embedding (paper eqs. 5-6): the per-token index into the model's
//! learned table `POS`, and the gathered EPE tensor. Translate time only.
//!
//! Contract (`ARCHITECTURE.md`, "EPE"):
//! - Tokens form a `Tw x Th = W/p x H/p` grid over the equirect image (patch `p`), indexed
//!   row-major `t = ty * Tw + tx`. Token `(tx, ty)` takes the ray at its centre
//!   `u = (tx + 0.5) p`, `v = (ty + 0.5) p` through the equirect geometry of
//!   [`crate::remap::EquirectSpec::ray_in_cam`] (eqs. 1-4 with `R`, `lambda0`, `phi0`,
//!   `phi1` as documented there), in f64. Eq. 5's `(x_3D, y_3D, z_3D)` with `R = 1` is this
//!   unit ray (the paper's colatitude/longitude axes mapped onto the camera frame, see
//!   `docs/tables.md`); eq. 6 discretises it.
//! - Each coordinate `c` in `[-1, 1]` goes to bin `clamp(floor((c + 1) / 2 * B), 0, B - 1)`;
//!   the token's index is `(ix * B + iy) * B + iz` (so `B^3 <= 65536`).
//! - The EPE tensor is `POS[index[t]]` for every token, `[T, C]` f32, where `POS` is the
//!   model's `[B^3, C]` initializer `fish2mesh.epe_table`.
//!
//! Building is `no_std` into caller slices; [`EpeIndex`] is the std convenience.

use crate::remap::{EquirectSpec, RemapError};
use crate::table::{Table, TableError, TableKind};

/// Largest bin count per axis (`B^3` must fit a `u16` index).
pub const MAX_BINS: u32 = 40;
const _: () = assert!(MAX_BINS * MAX_BINS * MAX_BINS <= 65536);

/// Token grid and discretisation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpeSpec {
    pub equirect: EquirectSpec,
    /// Patch size `p` in pixels.
    pub patch_px: u32,
    /// Bins per axis `B`.
    pub bins: u32,
}

/// Why an EPE table cannot be built.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum EpeError {
    #[error(transparent)]
    Spec(#[from] RemapError),
    #[error(
        "epe patch_px: expected a divisor of both {width_px} and {height_px}, found {patch_px}"
    )]
    Patch {
        patch_px: u32,
        width_px: u32,
        height_px: u32,
    },
    #[error("epe bins: expected 1 to 40 (B^3 must fit a u16 index), found {bins}")]
    Bins { bins: u32 },
    #[error("epe {what}: expected {expected} values, found {found}")]
    Len {
        what: &'static str,
        expected: usize,
        found: usize,
    },
    #[error("epe index of token {token} is {index}, past the table's {rows} rows")]
    IndexRange {
        token: usize,
        index: u16,
        rows: usize,
    },
    #[error("epe table: {0}")]
    Table(#[from] TableError),
}

impl EpeSpec {
    pub fn validate(&self) -> Result<(), EpeError> {
        self.equirect.validate()?;
        let (w, h, p) = (
            self.equirect.width_px,
            self.equirect.height_px,
            self.patch_px,
        );
        if p == 0 || w % p != 0 || h % p != 0 {
            return Err(EpeError::Patch {
                patch_px: p,
                width_px: w,
                height_px: h,
            });
        }
        if !(1..=MAX_BINS).contains(&self.bins) {
            return Err(EpeError::Bins { bins: self.bins });
        }
        Ok(())
    }

    /// `(Tw, Th)`.
    pub fn grid(&self) -> (u32, u32) {
        let p = self.patch_px.max(1);
        (self.equirect.width_px / p, self.equirect.height_px / p)
    }

    /// Number of tokens `T`.
    pub fn tokens(&self) -> usize {
        let (tw, th) = self.grid();
        tw as usize * th as usize
    }

    /// Rows of the learned table, `B^3`.
    pub fn rows(&self) -> usize {
        let b = self.bins as usize;
        b * b * b
    }

    /// The bin of one coordinate in `[-1, 1]`.
    pub fn bin(&self, c: f64) -> u32 {
        let b = f64::from(self.bins);
        let i = libm::floor((c + 1.0) * 0.5 * b);
        i.clamp(0.0, b - 1.0) as u32
    }

    /// The index of token `(tx, ty)`.
    pub fn token_index(&self, tx: u32, ty: u32) -> u16 {
        let p = f64::from(self.patch_px);
        let ray = self
            .equirect
            .ray_in_cam((f64::from(tx) + 0.5) * p, (f64::from(ty) + 0.5) * p);
        let (ix, iy, iz) = (self.bin(ray.x), self.bin(ray.y), self.bin(ray.z));
        ((ix * self.bins + iy) * self.bins + iz) as u16
    }

    /// Table params stored with EPE tables: `[B, p, Tw, Th, fov_h_mdeg, fov_v_mdeg, 0, 0]`.
    pub fn table_params(&self) -> [u32; 8] {
        let (tw, th) = self.grid();
        let (fh, fv) = self.equirect.fov_mdeg();
        [self.bins, self.patch_px, tw, th, fh, fv, 0, 0]
    }
}

/// Fill `out` (exactly `T` values) with each token's index.
pub fn build_index_into(spec: &EpeSpec, out: &mut [u16]) -> Result<(), EpeError> {
    spec.validate()?;
    let t = spec.tokens();
    if out.len() != t {
        return Err(EpeError::Len {
            what: "index output",
            expected: t,
            found: out.len(),
        });
    }
    let (tw, _) = spec.grid();
    for (k, o) in out.iter_mut().enumerate() {
        let (tx, ty) = (k as u32 % tw, k as u32 / tw);
        *o = spec.token_index(tx, ty);
    }
    Ok(())
}

/// Gather `pos_table[index[t]]` (rows of `dim` values) into `out` (`[T, dim]`).
pub fn gather_into(
    index: &[u16],
    pos_table: &[f32],
    dim: usize,
    out: &mut [f32],
) -> Result<(), EpeError> {
    if dim == 0 || pos_table.len() % dim != 0 {
        return Err(EpeError::Len {
            what: "table (rows x dim)",
            expected: dim.max(1),
            found: pos_table.len(),
        });
    }
    let rows = pos_table.len() / dim;
    let expected = index.len() * dim;
    if out.len() != expected {
        return Err(EpeError::Len {
            what: "EPE tensor",
            expected,
            found: out.len(),
        });
    }
    for (token, (&i, o)) in index.iter().zip(out.chunks_exact_mut(dim)).enumerate() {
        let start = usize::from(i) * dim;
        let row = pos_table
            .get(start..start + dim)
            .ok_or(EpeError::IndexRange {
                token,
                index: i,
                rows,
            })?;
        o.copy_from_slice(row);
    }
    Ok(())
}

/// View an EPE index table stored in the container (kind `epe_index`, u16 `[T]`).
pub fn index_from_table<'a>(t: &Table<'a>) -> Result<&'a [u16], EpeError> {
    t.expect_kind(TableKind::EPE_INDEX)?;
    t.expect_dims(&[None])?;
    Ok(t.as_u16()?)
}

/// View an EPE tensor stored in the container (kind `epe`, f32 `[T, C]`).
pub fn tensor_from_table<'a>(
    t: &Table<'a>,
    tokens: usize,
    dim: usize,
) -> Result<&'a [f32], EpeError> {
    t.expect_kind(TableKind::EPE)?;
    t.expect_dims(&[Some(tokens as u32), Some(dim as u32)])?;
    Ok(t.as_f32()?)
}

/// The index table of a spec (std).
#[cfg(feature = "std")]
#[derive(Debug, Clone, PartialEq)]
pub struct EpeIndex {
    pub spec: EpeSpec,
    pub index: Vec<u16>,
}

#[cfg(feature = "std")]
impl EpeIndex {
    pub fn build(spec: &EpeSpec) -> Result<EpeIndex, EpeError> {
        spec.validate()?;
        let mut index = vec![0u16; spec.tokens()];
        build_index_into(spec, &mut index)?;
        Ok(EpeIndex { spec: *spec, index })
    }

    /// The EPE tensor `[T, dim]` from the learned `[B^3, dim]` table.
    pub fn gather(&self, pos_table: &[f32], dim: usize) -> Result<Vec<f32>, EpeError> {
        let rows = self.spec.rows();
        if pos_table.len() != rows * dim {
            return Err(EpeError::Len {
                what: "learned table (B^3 x C)",
                expected: rows * dim,
                found: pos_table.len(),
            });
        }
        let mut out = vec![0f32; self.index.len() * dim];
        gather_into(&self.index, pos_table, dim, &mut out)?;
        Ok(out)
    }

    /// Container bytes of the index (kind `epe_index`), bound to a model.
    pub fn to_table_bytes(&self, model: u64) -> Result<Vec<u8>, EpeError> {
        use crate::table::{encode_vec, u16_payload, DType, Dims, TableHeader};
        let header = TableHeader {
            kind: TableKind::EPE_INDEX,
            dtype: DType::U16,
            dims: Dims {
                ndim: 1,
                dims: [self.index.len() as u32, 0, 0, 0],
            },
            scale: 1.0,
            calibration: 0,
            model,
            params: self.spec.table_params(),
        };
        Ok(encode_vec(&header, &u16_payload(&self.index))?)
    }
}

/// Container bytes of an EPE tensor `[T, C]` (kind `epe`), bound to a model (std).
#[cfg(feature = "std")]
pub fn tensor_table_bytes(
    spec: &EpeSpec,
    tensor: &[f32],
    dim: usize,
    model: u64,
) -> Result<Vec<u8>, EpeError> {
    use crate::table::{encode_vec, f32_payload, DType, Dims, TableHeader};
    let t = spec.tokens();
    if tensor.len() != t * dim {
        return Err(EpeError::Len {
            what: "EPE tensor",
            expected: t * dim,
            found: tensor.len(),
        });
    }
    let header = TableHeader {
        kind: TableKind::EPE,
        dtype: DType::F32,
        dims: Dims {
            ndim: 2,
            dims: [t as u32, dim as u32, 0, 0],
        },
        scale: 1.0,
        calibration: 0,
        model,
        params: spec.table_params(),
    };
    Ok(encode_vec(&header, &f32_payload(tensor))?)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(bins: u32) -> EpeSpec {
        EpeSpec {
            equirect: EquirectSpec::default(),
            patch_px: 16,
            bins,
        }
    }

    #[test]
    fn bins_follow_the_contract() {
        let s = spec(8);
        assert_eq!(s.bin(-1.0), 0);
        assert_eq!(s.bin(1.0), 7);
        assert_eq!(s.bin(0.0), 4);
        assert_eq!(s.bin(-0.0001), 3);
        assert_eq!(s.bin(-0.75), 1);
    }

    #[test]
    fn centre_and_corner_tokens() {
        // 224/16 = 14 tokens per side; token (7, 7) has its centre at (120, 120),
        // slightly right of and below the axis: x > 0, y > 0, z ~ 1.
        let s = spec(8);
        let mut idx = [0u16; 196];
        build_index_into(&s, &mut idx).unwrap();
        let ray = s.equirect.ray_in_cam(120.0, 120.0);
        assert!(ray.x > 0.0 && ray.y > 0.0 && ray.z > 0.98);
        assert_eq!(idx[7 * 14 + 7], ((4 * 8 + 4) * 8 + 7) as u16);
        // Token (0, 0): near the upper pole (y ~ -1), a little left (x < 0).
        let r = s.equirect.ray_in_cam(8.0, 8.0);
        let want = ((s.bin(r.x) * 8 + s.bin(r.y)) * 8 + s.bin(r.z)) as u16;
        assert_eq!(idx[0], want);
        assert!(r.x < 0.0 && s.bin(r.y) == 0);
    }

    #[test]
    fn gather_and_errors() {
        let idx = [2u16, 0, 1];
        let table = [0.0, 0.5, 1.0, 1.5, 2.0, 2.5];
        let mut out = [0f32; 6];
        gather_into(&idx, &table, 2, &mut out).unwrap();
        assert_eq!(out, [2.0, 2.5, 0.0, 0.5, 1.0, 1.5]);
        assert!(matches!(
            gather_into(&[3], &table, 2, &mut out[..2]),
            Err(EpeError::IndexRange { .. })
        ));
        assert!(matches!(
            build_index_into(
                &EpeSpec {
                    patch_px: 15,
                    ..spec(8)
                },
                &mut [0; 1]
            ),
            Err(EpeError::Patch { .. })
        ));
        assert!(matches!(
            build_index_into(&spec(41), &mut [0; 196]),
            Err(EpeError::Bins { bins: 41 })
        ));
    }
}
