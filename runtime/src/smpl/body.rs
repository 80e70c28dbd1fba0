//! The full SMPL-layout body model and linear blend skinning (`std`).
//!
//! [`BodyModel::load`] reads any SMPL-layout `.npz` (the shipped open body, or a user's
//! licensed `SMPL_NEUTRAL.npz`): `v_template (V,3)`, `f (F,3)`, `shapedirs (V,3,K>=10)`
//! (the first 10 kept), `J_regressor (24,V)` dense, `weights (V,24)`,
//! `kintree_table (2,24)` (row 0 the parents, root -1 or 4294967295), optional
//! `posedirs (V,3,207)`; floats f32 or f64, integers of any width; extra keys ignored.
//!
//! Load time does the heavy lifting so that [`BodyModel::skin`] is one pass over the
//! vertices with no allocation: shape directions laid out per vertex, skinning weights
//! kept sparse (every non-zero weight, so the result equals dense LBS), pose blend shapes
//! per vertex and axis (dropped when all zero), the [`JointDecoder`] regressed in f64.
//! Skinning is smplx's `lbs`: `v_shaped = v_template + shapedirs . betas`,
//! `v_posed = v_shaped + posedirs . (R_1.. - I)`, `v = sum_k w_k A_k v_posed` with
//! `A_k = G_k [I | -J_k]`, then `+ transl`.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use glam::{Affine3A, Mat3, Mat3A, Vec3, Vec3A};

use super::decoder::{BuildError, DecodeError, JointDecoder};
use super::npz::{Array, Npz, NpzError};
use super::{NUM_BETAS, NUM_JOINTS, NUM_POSE_FEATURES, ROOT_PARENT};

/// Pose features padded to a multiple of 16 lanes, so the dot products vectorise.
const POSE_LANES: usize = 208;
const _: () = assert!(POSE_LANES >= NUM_POSE_FEATURES && POSE_LANES & 15 == 0);

/// Why a body model could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    /// Reading the archive or one of its arrays failed (missing key, bad dtype, ...).
    #[error(transparent)]
    Npz(#[from] NpzError),
    /// An array has the wrong number of dimensions or a wrong fixed dimension.
    #[error("{}: key `{key}` has shape {found:?} (expected {expected})", path.display())]
    Shape {
        /// The file.
        path: PathBuf,
        /// The key.
        key: &'static str,
        /// The expected shape, in words.
        expected: &'static str,
        /// The shape found.
        found: Vec<usize>,
    },
    /// An array disagrees with `v_template` on the vertex count.
    #[error("{}: key `{key}` has {found} vertices along axis {axis} (expected {expected}, from `v_template`)", path.display())]
    VertexCount {
        /// The file.
        path: PathBuf,
        /// The key.
        key: &'static str,
        /// The axis holding the vertices.
        axis: usize,
        /// `v_template`'s vertex count.
        expected: usize,
        /// The count found.
        found: usize,
    },
    /// A float is NaN or infinite.
    #[error("{}: key `{key}` has a NaN or infinite value at flat index {index} (expected finite values)", path.display())]
    NonFinite {
        /// The file.
        path: PathBuf,
        /// The key.
        key: &'static str,
        /// Index into the C-order data.
        index: usize,
    },
    /// The kinematic tree is not SMPL-ordered.
    #[error("{}: `kintree_table[0][{joint}]` (parent of joint {joint}) is {parent} (expected {})", path.display(),
        if *joint == 0 { "-1 or 4294967295 for the root" } else { "a joint index below the joint's own" })]
    BadParent {
        /// The file.
        path: PathBuf,
        /// The joint.
        joint: usize,
        /// The parent found.
        parent: i64,
    },
    /// A face refers to a vertex that does not exist.
    #[error("{}: `f[{face}]` refers to vertex {index} (expected 0..{vertices})", path.display())]
    FaceIndex {
        /// The file.
        path: PathBuf,
        /// The face.
        face: usize,
        /// The vertex index found.
        index: i64,
        /// The vertex count.
        vertices: usize,
    },
    /// The derived joint decoder is invalid (non-finite regressed joints).
    #[error("{}: the joint decoder regressed from it is invalid", path.display())]
    Decoder {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: BuildError,
    },
}

/// Why [`BodyModel::skin`] rejected its input.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum SkinError {
    /// A non-finite beta or rotation.
    #[error(transparent)]
    Decode(#[from] DecodeError),
    /// The translation is NaN or infinite.
    #[error("transl is NaN or infinite (expected a finite translation in metres)")]
    NonFiniteTranslation,
    /// The vertex buffer has the wrong length.
    #[error("verts_out holds {got} vertices (expected the model's {expected})")]
    VertexBuffer {
        /// The model's vertex count.
        expected: usize,
        /// The buffer's length.
        got: usize,
    },
}

/// Why [`write_obj`] failed.
#[derive(Debug, thiserror::Error)]
pub enum ObjError {
    /// Writing the file failed.
    #[error("{}: cannot write OBJ", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// A face refers to a vertex beyond `verts`.
    #[error("{}: face {face} refers to vertex {index} (expected 0..{vertices})", path.display())]
    FaceIndex {
        /// The file.
        path: PathBuf,
        /// The face.
        face: usize,
        /// The vertex index.
        index: u32,
        /// The number of vertices.
        vertices: usize,
    },
}

/// An SMPL-layout body model prepared for skinning. See the module docs.
#[derive(Debug, Clone)]
pub struct BodyModel {
    template_m: Vec<Vec3>,
    /// `[vertex][beta]`.
    shape_dirs_m: Vec<[Vec3; NUM_BETAS]>,
    /// `[vertex][xyz][POSE_LANES]`, zero padded; `None` when the model has none.
    pose_dirs_m: Option<Vec<[[f32; POSE_LANES]; 3]>>,
    /// Sparse skinning weights: vertex `v` uses `skin_bones/skin_weights[skin_start[v]..skin_start[v+1]]`.
    skin_start: Vec<u32>,
    skin_bones: Vec<u8>,
    skin_weights: Vec<f32>,
    faces: Vec<[u32; 3]>,
    decoder: JointDecoder,
}

fn check_finite(path: &Path, key: &'static str, a: &Array<f64>) -> Result<(), LoadError> {
    match a.data.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(LoadError::NonFinite { path: path.to_path_buf(), key, index }),
        None => Ok(()),
    }
}

fn shape_error(path: &Path, key: &'static str, expected: &'static str, found: &[usize]) -> LoadError {
    LoadError::Shape { path: path.to_path_buf(), key, expected, found: found.to_vec() }
}

fn check_vertices(path: &Path, key: &'static str, axis: usize, shape: &[usize], expected: usize) -> Result<(), LoadError> {
    match shape.get(axis) {
        Some(&found) if found != expected => {
            Err(LoadError::VertexCount { path: path.to_path_buf(), key, axis, expected, found })
        }
        _ => Ok(()),
    }
}

impl BodyModel {
    /// Loads an SMPL-layout `.npz` (see the module docs for the keys).
    pub fn load(path: &Path) -> Result<Self, LoadError> {
        Self::from_npz(Npz::open(path)?)
    }

    /// [`Self::load`] from an archive already open (a file, or bytes in memory: the
    /// fuzz target); errors name the archive's path.
    pub fn from_npz<R: std::io::Read + std::io::Seek>(mut npz: Npz<R>) -> Result<Self, LoadError> {
        let path = npz.path().to_path_buf();
        let path = path.as_path();

        let v_template = npz.f64("v_template")?;
        let &[nv, 3] = v_template.shape.as_slice() else {
            return Err(shape_error(path, "v_template", "(V, 3) with V >= 1", &v_template.shape));
        };
        if nv == 0 || nv > u32::MAX as usize {
            return Err(shape_error(path, "v_template", "(V, 3) with V >= 1", &v_template.shape));
        }
        check_finite(path, "v_template", &v_template)?;

        let shapedirs = npz.f64("shapedirs")?;
        check_vertices(path, "shapedirs", 0, &shapedirs.shape, nv)?;
        let &[_, 3, n_shape] = shapedirs.shape.as_slice() else {
            return Err(shape_error(path, "shapedirs", "(V, 3, K) with K >= 10", &shapedirs.shape));
        };
        if n_shape < NUM_BETAS {
            return Err(shape_error(path, "shapedirs", "(V, 3, K) with K >= 10", &shapedirs.shape));
        }
        check_finite(path, "shapedirs", &shapedirs)?;

        let j_regressor = npz.f64("J_regressor")?;
        check_vertices(path, "J_regressor", 1, &j_regressor.shape, nv)?;
        if j_regressor.shape.as_slice() != [NUM_JOINTS, nv] {
            return Err(shape_error(path, "J_regressor", "(24, V), dense", &j_regressor.shape));
        }
        check_finite(path, "J_regressor", &j_regressor)?;

        let weights = npz.f64("weights")?;
        check_vertices(path, "weights", 0, &weights.shape, nv)?;
        if weights.shape.as_slice() != [nv, NUM_JOINTS] {
            return Err(shape_error(path, "weights", "(V, 24)", &weights.shape));
        }
        check_finite(path, "weights", &weights)?;

        let kintree = npz.i64("kintree_table")?;
        if kintree.shape.as_slice() != [2, NUM_JOINTS] {
            return Err(shape_error(path, "kintree_table", "(2, 24)", &kintree.shape));
        }
        let mut parents = [ROOT_PARENT; NUM_JOINTS];
        for (joint, (slot, &parent)) in parents.iter_mut().zip(kintree.data.iter()).enumerate() {
            let ok = if joint == 0 { parent == -1 || parent == u32::MAX as i64 } else { (0..joint as i64).contains(&parent) };
            if !ok {
                return Err(LoadError::BadParent { path: path.to_path_buf(), joint, parent });
            }
            if joint > 0 {
                *slot = parent as u8;
            }
        }

        let f = npz.i64("f")?;
        let &[n_faces, 3] = f.shape.as_slice() else {
            return Err(shape_error(path, "f", "(F, 3)", &f.shape));
        };
        let mut faces = Vec::with_capacity(n_faces);
        for (face, tri) in f.data.chunks_exact(3).enumerate() {
            let mut out = [0u32; 3];
            for (o, &index) in out.iter_mut().zip(tri.iter()) {
                if !(0..nv as i64).contains(&index) {
                    return Err(LoadError::FaceIndex { path: path.to_path_buf(), face, index, vertices: nv });
                }
                *o = index as u32;
            }
            faces.push(out);
        }

        let posedirs = npz.f64_opt("posedirs")?;
        let pose_dirs_m = match posedirs {
            None => None,
            Some(p) => {
                check_vertices(path, "posedirs", 0, &p.shape, nv)?;
                if p.shape.as_slice() != [nv, 3, NUM_POSE_FEATURES] {
                    return Err(shape_error(path, "posedirs", "(V, 3, 207)", &p.shape));
                }
                check_finite(path, "posedirs", &p)?;
                if p.data.iter().all(|&v| v == 0.0) {
                    None
                } else {
                    let mut out = vec![[[0.0f32; POSE_LANES]; 3]; nv];
                    for (dst, src) in out.iter_mut().flat_map(|v| v.iter_mut()).zip(p.data.chunks_exact(NUM_POSE_FEATURES)) {
                        for (d, &s) in dst.iter_mut().zip(src.iter()) {
                            *d = s as f32;
                        }
                    }
                    Some(out)
                }
            }
        };

        let template_m: Vec<Vec3> =
            v_template.data.chunks_exact(3).map(|c| Vec3::new(c[0] as f32, c[1] as f32, c[2] as f32)).collect();
        let shape_dirs_m: Vec<[Vec3; NUM_BETAS]> = shapedirs
            .data
            .chunks_exact(3 * n_shape)
            .map(|v| {
                core::array::from_fn(|k| Vec3::new(v[k] as f32, v[n_shape + k] as f32, v[2 * n_shape + k] as f32))
            })
            .collect();

        let mut skin_start = Vec::with_capacity(nv + 1);
        let mut skin_bones = Vec::new();
        let mut skin_weights = Vec::new();
        skin_start.push(0u32);
        for row in weights.data.chunks_exact(NUM_JOINTS) {
            for (bone, &w) in row.iter().enumerate() {
                if w != 0.0 {
                    skin_bones.push(bone as u8);
                    skin_weights.push(w as f32);
                }
            }
            skin_start.push(skin_bones.len() as u32);
        }

        // The joint decoder, regressed in f64 and rounded once.
        let mut rest = [Vec3::ZERO; NUM_JOINTS];
        let mut dirs = [[Vec3::ZERO; NUM_BETAS]; NUM_JOINTS];
        for (j, reg) in j_regressor.data.chunks_exact(nv).enumerate().take(NUM_JOINTS) {
            let mut acc_rest = [0.0f64; 3];
            let mut acc_dirs = [[0.0f64; NUM_BETAS]; 3];
            for ((&r, vt), sd) in reg.iter().zip(v_template.data.chunks_exact(3)).zip(shapedirs.data.chunks_exact(3 * n_shape)) {
                if r == 0.0 {
                    continue;
                }
                for axis in 0..3 {
                    acc_rest[axis] += r * vt[axis];
                    for (k, acc) in acc_dirs[axis].iter_mut().enumerate() {
                        *acc += r * sd[axis * n_shape + k];
                    }
                }
            }
            rest[j] = Vec3::new(acc_rest[0] as f32, acc_rest[1] as f32, acc_rest[2] as f32);
            for (k, d) in dirs[j].iter_mut().enumerate() {
                *d = Vec3::new(acc_dirs[0][k] as f32, acc_dirs[1][k] as f32, acc_dirs[2][k] as f32);
            }
        }
        let decoder = JointDecoder::new(rest, dirs, parents)
            .map_err(|source| LoadError::Decoder { path: path.to_path_buf(), source })?;

        Ok(Self { template_m, shape_dirs_m, pose_dirs_m, skin_start, skin_bones, skin_weights, faces, decoder })
    }

    /// The number of vertices `V`.
    pub fn num_vertices(&self) -> usize {
        self.template_m.len()
    }

    /// The triangles, vertex indices `< V`.
    pub fn faces(&self) -> &[[u32; 3]] {
        &self.faces
    }

    /// The rest template (betas 0), metres.
    pub fn template_m(&self) -> &[Vec3] {
        &self.template_m
    }

    /// Whether the model has non-zero pose blend shapes.
    pub fn has_pose_blend_shapes(&self) -> bool {
        self.pose_dirs_m.is_some()
    }

    /// The largest number of bones influencing one vertex.
    pub fn max_bones_per_vertex(&self) -> usize {
        self.skin_start.windows(2).map(|w| (w[1] - w[0]) as usize).max().unwrap_or(0)
    }

    /// The compact joint decoder of this model.
    pub fn joint_decoder(&self) -> &JointDecoder {
        &self.decoder
    }

    /// Full linear blend skinning: posed vertices and joints, body frame plus `transl`,
    /// metres, written into the caller's buffers (`verts_out.len()` must be `V`). No
    /// allocation. `joints_out` equals the [`JointDecoder`]'s joints plus `transl`.
    pub fn skin(
        &self,
        betas: &[f32; NUM_BETAS],
        rotations: &[Mat3; NUM_JOINTS],
        transl: Vec3,
        verts_out: &mut [Vec3],
        joints_out: &mut [Vec3; NUM_JOINTS],
    ) -> Result<(), SkinError> {
        if verts_out.len() != self.template_m.len() {
            return Err(SkinError::VertexBuffer { expected: self.template_m.len(), got: verts_out.len() });
        }
        if !transl.is_finite() {
            return Err(SkinError::NonFiniteTranslation);
        }
        let mut frames = [Affine3A::IDENTITY; NUM_JOINTS];
        self.decoder.decode_joints_and_frames(betas, rotations, joints_out, &mut frames)?;
        let mut rest = [Vec3::ZERO; NUM_JOINTS];
        self.decoder.shaped_rest_joints(betas, &mut rest)?;

        // A_k = G_k [I | -J_k], with transl folded into the translation (the weights of a
        // vertex need not sum to 1, so transl is added after blending, not per bone).
        let mut bone_m = [Mat3A::IDENTITY; NUM_JOINTS];
        let mut bone_t = [Vec3A::ZERO; NUM_JOINTS];
        for ((m, t), (g, j)) in bone_m.iter_mut().zip(bone_t.iter_mut()).zip(frames.iter().zip(rest.iter())) {
            *m = g.matrix3;
            *t = g.translation - g.matrix3 * Vec3A::from(*j);
        }
        let transl_a = Vec3A::from(transl);
        for j in joints_out.iter_mut() {
            *j += transl;
        }

        let mut pose_feature = [0.0f32; POSE_LANES];
        for (chunk, r) in pose_feature.chunks_exact_mut(9).zip(rotations.iter().skip(1)) {
            // Row-major (R - I), as smplx flattens its (3, 3) matrices.
            for (row, out) in chunk.chunks_exact_mut(3).enumerate() {
                let d = r.row(row) - Vec3::AXES[row];
                out.copy_from_slice(&d.to_array());
            }
        }

        let skin = self.skin_start.windows(2).map(|w| (w[0] as usize, w[1] as usize));
        let mut pose_dirs = self.pose_dirs_m.as_deref().map(|p| p.iter());
        for (((out, &t), dirs), (a, b)) in verts_out.iter_mut().zip(&self.template_m).zip(&self.shape_dirs_m).zip(skin) {
            let mut p = t;
            for (d, &beta) in dirs.iter().zip(betas.iter()) {
                p += *d * beta;
            }
            if let Some(pd) = pose_dirs.as_mut().and_then(|it| it.next()) {
                p += Vec3::new(dot(&pose_feature, &pd[0]), dot(&pose_feature, &pd[1]), dot(&pose_feature, &pd[2]));
            }
            let bones = self.skin_bones.get(a..b).unwrap_or(&[]);
            let weights = self.skin_weights.get(a..b).unwrap_or(&[]);
            let mut m = Mat3A::ZERO;
            let mut tr = Vec3A::ZERO;
            for (&bone, &w) in bones.iter().zip(weights) {
                let k = bone as usize;
                if let (Some(bm), Some(bt)) = (bone_m.get(k), bone_t.get(k)) {
                    m += *bm * w;
                    tr += *bt * w;
                }
            }
            *out = Vec3::from(m * Vec3A::from(p) + tr + transl_a);
        }
        Ok(())
    }
}

/// A 16-lane dot product (the compiler turns the lanes into SIMD registers).
#[inline]
fn dot(a: &[f32; POSE_LANES], b: &[f32; POSE_LANES]) -> f32 {
    let mut acc = [0.0f32; 16];
    for (ca, cb) in a.chunks_exact(16).zip(b.chunks_exact(16)) {
        for ((s, &x), &y) in acc.iter_mut().zip(ca).zip(cb) {
            *s += x * y;
        }
    }
    acc.iter().sum()
}

impl JointDecoder {
    /// The compact decoder of a loaded body model (a copy of [`BodyModel::joint_decoder`]).
    pub fn from_body(body: &BodyModel) -> Self {
        body.decoder.clone()
    }
}

/// Writes a triangle mesh as Wavefront OBJ (`v x y z` lines, then 1-based `f a b c`).
pub fn write_obj(path: &Path, verts: &[Vec3], faces: &[[u32; 3]]) -> Result<(), ObjError> {
    for (face, tri) in faces.iter().enumerate() {
        if let Some(&index) = tri.iter().find(|&&i| i as usize >= verts.len()) {
            return Err(ObjError::FaceIndex { path: path.to_path_buf(), face, index, vertices: verts.len() });
        }
    }
    let io = |source| ObjError::Io { path: path.to_path_buf(), source };
    let mut w = BufWriter::new(File::create(path).map_err(io)?);
    for v in verts {
        writeln!(w, "v {} {} {}", v.x, v.y, v.z).map_err(io)?;
    }
    for [a, b, c] in faces {
        writeln!(w, "f {} {} {}", a + 1, b + 1, c + 1).map_err(io)?;
    }
    w.flush().map_err(io)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::smpl::decoder::tests::SMPL_PARENTS;
    use crate::smpl::rotation::axis_angle_to_mat3;
    use npyz::npz::NpzWriter;
    use npyz::WriterBuilder;

    /// A small synthetic SMPL-layout model: V vertices near the joints, sparse weights,
    /// J_regressor averaging 3 vertices per joint.
    pub struct Synth {
        pub v: usize,
        pub arrays: Vec<(&'static str, Vec<u64>, Vec<f64>)>,
        pub ints: Vec<(&'static str, Vec<u64>, Vec<i64>)>,
    }

    fn val(i: usize, salt: f64) -> f64 {
        ((i as f64 + 1.0) * (0.618_034 + salt)).sin()
    }

    pub fn synth(v: usize, with_posedirs: bool) -> Synth {
        let vt: Vec<f64> = (0..v * 3).map(|i| 0.5 * val(i, 0.1)).collect();
        let sd: Vec<f64> = (0..v * 3 * 12).map(|i| 0.02 * val(i, 0.2)).collect();
        let mut jr = vec![0.0; NUM_JOINTS * v];
        for j in 0..NUM_JOINTS {
            for t in 0..3 {
                jr[j * v + (j * 3 + t) % v] += 1.0 / 3.0;
            }
        }
        let mut w = vec![0.0; v * NUM_JOINTS];
        for i in 0..v {
            let n = 1 + i % 4;
            for t in 0..n {
                w[i * NUM_JOINTS + (i * 7 + t * 5) % NUM_JOINTS] += 1.0 / n as f64;
            }
        }
        let mut kin = vec![0i64; 2 * NUM_JOINTS];
        for j in 0..NUM_JOINTS {
            kin[j] = if j == 0 { -1 } else { SMPL_PARENTS[j] as i64 };
            kin[NUM_JOINTS + j] = j as i64;
        }
        let f: Vec<i64> = (0..(v - 2) * 3).map(|i| (i / 3 + i % 3) as i64).collect();
        let mut arrays = vec![
            ("v_template", vec![v as u64, 3], vt),
            ("shapedirs", vec![v as u64, 3, 12], sd),
            ("J_regressor", vec![NUM_JOINTS as u64, v as u64], jr),
            ("weights", vec![v as u64, NUM_JOINTS as u64], w),
        ];
        if with_posedirs {
            let pd: Vec<f64> = (0..v * 3 * 207).map(|i| 0.01 * val(i, 0.3)).collect();
            arrays.push(("posedirs", vec![v as u64, 3, 207], pd));
        }
        Synth { v, arrays, ints: vec![("kintree_table", vec![2, NUM_JOINTS as u64], kin), ("f", vec![(v - 2) as u64, 3], f)] }
    }

    impl Synth {
        pub fn write(&self, path: &Path, f32_floats: bool) {
            let mut npz = NpzWriter::create(path).unwrap();
            for (name, shape, data) in &self.arrays {
                if f32_floats {
                    let mut w = npz.array::<f32>(name, Default::default()).unwrap().default_dtype().shape(shape).begin_nd().unwrap();
                    w.extend(data.iter().map(|&x| x as f32)).unwrap();
                    w.finish().unwrap();
                } else {
                    let mut w = npz.array::<f64>(name, Default::default()).unwrap().default_dtype().shape(shape).begin_nd().unwrap();
                    w.extend(data.iter().copied()).unwrap();
                    w.finish().unwrap();
                }
            }
            for (name, shape, data) in &self.ints {
                if f32_floats && *name == "kintree_table" {
                    // uint32 with the root as 4294967295, as in SMPL's own files.
                    let mut w = npz.array::<u32>(name, Default::default()).unwrap().default_dtype().shape(shape).begin_nd().unwrap();
                    w.extend(data.iter().map(|&x| x as u32)).unwrap();
                    w.finish().unwrap();
                } else {
                    let mut w = npz.array::<i64>(name, Default::default()).unwrap().default_dtype().shape(shape).begin_nd().unwrap();
                    w.extend(data.iter().copied()).unwrap();
                    w.finish().unwrap();
                }
            }
            npz.zip_writer().finish().unwrap();
        }

        fn set(&mut self, key: &str, shape: Vec<u64>, data: Vec<f64>) {
            self.arrays.retain(|a| a.0 != key);
            let key = ["v_template", "shapedirs", "J_regressor", "weights", "posedirs"].into_iter().find(|k| *k == key).unwrap();
            self.arrays.push((key, shape, data));
        }
    }

    fn tmp(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("f2m-smpl-unit-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir.join(name)
    }

    /// Dense f64 LBS straight from the arrays: the reference the sparse f32 path must match.
    fn reference_lbs(s: &Synth, betas: &[f64; 10], aa: &[Vec3; 24], transl: [f64; 3]) -> (Vec<[f64; 3]>, Vec<[f64; 3]>) {
        use crate::smpl::rotation::axis_angle_to_dmat3;
        use glam::{DMat3, DVec3};
        let get = |k: &str| &s.arrays.iter().find(|a| a.0 == k).unwrap().2;
        let (vt, sd, jr, w) = (get("v_template"), get("shapedirs"), get("J_regressor"), get("weights"));
        let v = s.v;
        let mut shaped = vec![DVec3::ZERO; v];
        for i in 0..v {
            for a in 0..3 {
                let mut x = vt[i * 3 + a];
                for k in 0..10 {
                    x += sd[(i * 3 + a) * 12 + k] * betas[k];
                }
                shaped[i][a] = x;
            }
        }
        let mut j = [DVec3::ZERO; 24];
        for jj in 0..24 {
            for i in 0..v {
                j[jj] += shaped[i] * jr[jj * v + i];
            }
        }
        let rots: Vec<DMat3> = aa.iter().map(|a| axis_angle_to_dmat3(a.as_dvec3())).collect();
        if let Some(pd) = s.arrays.iter().find(|a| a.0 == "posedirs").map(|a| &a.2) {
            for i in 0..v {
                for a in 0..3 {
                    let mut off = 0.0;
                    for jj in 1..24 {
                        for r in 0..3 {
                            for c in 0..3 {
                                let f = rots[jj].col(c)[r] - if r == c { 1.0 } else { 0.0 };
                                off += f * pd[(i * 3 + a) * 207 + (jj - 1) * 9 + r * 3 + c];
                            }
                        }
                    }
                    shaped[i][a] += off;
                }
            }
        }
        let mut g = [glam::DAffine3::IDENTITY; 24];
        for jj in 0..24 {
            let local = if jj == 0 { j[0] } else { j[jj] - j[SMPL_PARENTS[jj] as usize] };
            let t = glam::DAffine3::from_mat3_translation(rots[jj], local);
            g[jj] = if jj == 0 { t } else { g[SMPL_PARENTS[jj] as usize] * t };
        }
        let tr = DVec3::from_array(transl);
        let joints = g.iter().map(|x| (x.translation + tr).to_array()).collect();
        let verts = (0..v)
            .map(|i| {
                let mut out = DVec3::ZERO;
                for jj in 0..24 {
                    let wt = w[i * 24 + jj];
                    let a = g[jj] * glam::DAffine3::from_translation(-j[jj]);
                    out += a.transform_point3(shaped[i]) * wt;
                }
                (out + tr).to_array()
            })
            .collect();
        (verts, joints)
    }

    fn test_pose() -> ([f32; 10], [Vec3; 24], Vec3) {
        let betas = [1.0, -0.5, 0.3, 2.0, -1.5, 0.0, 0.7, -0.2, 0.9, -2.5];
        let aa = core::array::from_fn(|j| Vec3::new(0.3 * (j as f32).sin(), 0.5 * (j as f32 * 0.7).cos(), -0.2 + 0.02 * j as f32));
        (betas, aa, Vec3::new(0.1, -0.2, 1.5))
    }

    #[test]
    fn skinning_matches_dense_f64_lbs() {
        for (with_pd, f32_floats) in [(true, false), (false, true), (true, true)] {
            let s = synth(300, with_pd);
            let path = tmp(&format!("body-{with_pd}-{f32_floats}.npz"));
            s.write(&path, f32_floats);
            let body = BodyModel::load(&path).unwrap();
            assert_eq!(body.num_vertices(), 300);
            assert_eq!(body.has_pose_blend_shapes(), with_pd);
            assert_eq!(body.max_bones_per_vertex(), 4);
            let (betas, aa, transl) = test_pose();
            let rots: [Mat3; 24] = core::array::from_fn(|j| axis_angle_to_mat3(aa[j]).unwrap());
            let mut verts = vec![Vec3::ZERO; 300];
            let mut joints = [Vec3::ZERO; 24];
            body.skin(&betas, &rots, transl, &mut verts, &mut joints).unwrap();
            // The reference sees the same (possibly f32-rounded) arrays as the loader.
            let mut s_ref = s;
            if f32_floats {
                for a in s_ref.arrays.iter_mut() {
                    a.2.iter_mut().for_each(|x| *x = *x as f32 as f64);
                }
            }
            let betas64 = betas.map(f64::from);
            let (rv, rj) = reference_lbs(&s_ref, &betas64, &aa, transl.as_dvec3().to_array());
            let dv = verts.iter().zip(&rv).map(|(a, b)| (a.as_dvec3() - glam::DVec3::from_array(*b)).length()).fold(0.0, f64::max);
            let dj = joints.iter().zip(&rj).map(|(a, b)| (a.as_dvec3() - glam::DVec3::from_array(*b)).length()).fold(0.0, f64::max);
            assert!(dv < 2e-6 && dj < 2e-6, "pd {with_pd} f32 {f32_floats}: vertex {dv:e} joint {dj:e}");
            // Decoder joints + transl equal skinned joints.
            let mut dec = [Vec3::ZERO; 24];
            JointDecoder::from_body(&body).decode_joints(&betas, &rots, &mut dec).unwrap();
            for j in 0..24 {
                assert!((dec[j] + transl - joints[j]).length() < 1e-6);
            }
        }
    }

    #[test]
    fn rest_pose_reproduces_the_template() {
        let s = synth(50, true);
        let path = tmp("rest.npz");
        s.write(&path, false);
        let body = BodyModel::load(&path).unwrap();
        let mut verts = vec![Vec3::ZERO; 50];
        let mut joints = [Vec3::ZERO; 24];
        body.skin(&[0.0; 10], &[Mat3::IDENTITY; 24], Vec3::ZERO, &mut verts, &mut joints).unwrap();
        // Weights sum to 1 in the synthetic model, so the rest pose is the template.
        for (v, t) in verts.iter().zip(body.template_m()) {
            assert!((*v - *t).length() < 1e-6);
        }
        for (j, r) in joints.iter().zip(body.joint_decoder().rest_joints_m()) {
            assert!((*j - *r).length() < 1e-6);
        }
    }

    fn load_err(s: &Synth, name: &str) -> String {
        let path = tmp(name);
        s.write(&path, false);
        let e = BodyModel::load(&path).unwrap_err();
        let msg = e.to_string();
        assert!(msg.contains(name), "message does not name the file: {msg}");
        msg
    }

    #[test]
    fn a_size_bomb_is_refused_from_its_header() {
        // 208 bytes on disk declaring a 2^31 x 3 f64 `v_template` (48 GiB).
        let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures/size_bomb.npz");
        let t0 = std::time::Instant::now();
        let e = BodyModel::load(&p).err().expect("a size bomb must be refused");
        let mut chain = e.to_string();
        let mut src = std::error::Error::source(&e);
        while let Some(x) = src {
            chain.push_str(&format!(": {x}"));
            src = x.source();
        }
        assert!(chain.contains("v_template") && chain.contains("at most"), "{chain}");
        assert!(t0.elapsed() < std::time::Duration::from_secs(2), "refused quickly");
    }

    #[test]
    fn load_errors_name_file_key_and_expectation() {
        let mut s = synth(20, false);
        s.arrays.retain(|a| a.0 != "weights");
        let msg = load_err(&s, "missing.npz");
        assert!(msg.contains("missing key `weights`"), "{msg}");

        let mut s = synth(20, false);
        s.set("shapedirs", vec![20, 3, 8], vec![0.0; 20 * 3 * 8]);
        let msg = load_err(&s, "few-betas.npz");
        assert!(msg.contains("`shapedirs`") && msg.contains("K >= 10") && msg.contains("[20, 3, 8]"), "{msg}");

        let mut s = synth(20, false);
        s.set("weights", vec![19, 24], vec![0.0; 19 * 24]);
        let msg = load_err(&s, "v-mismatch.npz");
        assert!(msg.contains("`weights`") && msg.contains("19 vertices") && msg.contains("expected 20"), "{msg}");

        let mut s = synth(20, false);
        s.set("J_regressor", vec![24, 20, 1], vec![0.0; 24 * 20]);
        let msg = load_err(&s, "wrong-dims.npz");
        assert!(msg.contains("`J_regressor`") && msg.contains("(24, V)"), "{msg}");

        let mut s = synth(20, false);
        let mut vt = s.arrays[0].2.clone();
        vt[7] = f64::NAN;
        s.set("v_template", vec![20, 3], vt);
        let msg = load_err(&s, "nan.npz");
        assert!(msg.contains("`v_template`") && msg.contains("index 7"), "{msg}");

        let mut s = synth(20, false);
        s.ints[0].2[5] = 9;
        let msg = load_err(&s, "bad-parent.npz");
        assert!(msg.contains("joint 5") && msg.contains("is 9"), "{msg}");

        let mut s = synth(20, false);
        s.ints[0].2[0] = 0;
        let msg = load_err(&s, "bad-root.npz");
        assert!(msg.contains("joint 0") && msg.contains("-1 or 4294967295"), "{msg}");

        let mut s = synth(20, false);
        s.ints[1].2[4] = 20;
        let msg = load_err(&s, "bad-face.npz");
        assert!(msg.contains("`f[1]`") && msg.contains("vertex 20"), "{msg}");

        let mut s = synth(20, false);
        s.set("posedirs", vec![20, 3, 206], vec![0.0; 20 * 3 * 206]);
        let msg = load_err(&s, "posedirs.npz");
        assert!(msg.contains("`posedirs`") && msg.contains("(V, 3, 207)"), "{msg}");

        let path = tmp("not-a-zip.npz");
        std::fs::write(&path, b"hello").unwrap();
        let msg = BodyModel::load(&path).unwrap_err().to_string();
        assert!(msg.contains("not-a-zip.npz") && msg.contains("cannot open"), "{msg}");
    }

    #[test]
    fn all_zero_posedirs_are_dropped() {
        let mut s = synth(20, false);
        s.set("posedirs", vec![20, 3, 207], vec![0.0; 20 * 3 * 207]);
        let path = tmp("zero-posedirs.npz");
        s.write(&path, false);
        assert!(!BodyModel::load(&path).unwrap().has_pose_blend_shapes());
    }

    #[test]
    fn skin_rejects_bad_buffers_and_params() {
        let s = synth(20, false);
        let path = tmp("skin-args.npz");
        s.write(&path, false);
        let body = BodyModel::load(&path).unwrap();
        let mut joints = [Vec3::ZERO; 24];
        let mut verts = vec![Vec3::ZERO; 19];
        let rots = [Mat3::IDENTITY; 24];
        assert_eq!(
            body.skin(&[0.0; 10], &rots, Vec3::ZERO, &mut verts, &mut joints),
            Err(SkinError::VertexBuffer { expected: 20, got: 19 })
        );
        let mut verts = vec![Vec3::ZERO; 20];
        assert_eq!(
            body.skin(&[0.0; 10], &rots, Vec3::new(0.0, f32::NAN, 0.0), &mut verts, &mut joints),
            Err(SkinError::NonFiniteTranslation)
        );
        let mut betas = [0.0; 10];
        betas[2] = f32::INFINITY;
        assert_eq!(
            body.skin(&betas, &rots, Vec3::ZERO, &mut verts, &mut joints),
            Err(SkinError::Decode(DecodeError::NonFiniteBeta { index: 2 }))
        );
    }

    #[test]
    fn obj_round_trip_and_bad_faces() {
        let path = tmp("mesh.obj");
        let verts = [Vec3::ZERO, Vec3::X, Vec3::Y];
        write_obj(&path, &verts, &[[0, 1, 2]]).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert_eq!(text, "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n");
        assert!(matches!(write_obj(&path, &verts, &[[0, 1, 3]]), Err(ObjError::FaceIndex { face: 0, index: 3, .. })));
    }

    #[test]
    fn fortran_order_arrays_load_like_c_order() {
        // v_template written column-major must give the same model.
        let s = synth(30, false);
        let path_c = tmp("order-c.npz");
        s.write(&path_c, false);
        let path_f = tmp("order-f.npz");
        {
            let mut npz = NpzWriter::create(&path_f).unwrap();
            for (name, shape, data) in &s.arrays {
                // Transpose the C-order data into Fortran order.
                let n = data.len();
                let mut fdata = vec![0.0; n];
                let dims: Vec<usize> = shape.iter().map(|&d| d as usize).collect();
                let mut idx = vec![0usize; dims.len()];
                for &value in data.iter() {
                    let mut f_off = 0;
                    for (&i, &d) in idx.iter().zip(&dims).rev() {
                        f_off = f_off * d + i;
                    }
                    fdata[f_off] = value;
                    for (i, &d) in idx.iter_mut().zip(&dims).rev() {
                        *i += 1;
                        if *i < d {
                            break;
                        }
                        *i = 0;
                    }
                }
                let mut w = npz
                    .array::<f64>(name, Default::default())
                    .unwrap()
                    .default_dtype()
                    .shape(shape)
                    .order(npyz::Order::Fortran)
                    .begin_nd()
                    .unwrap();
                w.extend(fdata).unwrap();
                w.finish().unwrap();
            }
            for (name, shape, data) in &s.ints {
                let mut w = npz.array::<i64>(name, Default::default()).unwrap().default_dtype().shape(shape).begin_nd().unwrap();
                w.extend(data.iter().copied()).unwrap();
                w.finish().unwrap();
            }
            npz.zip_writer().finish().unwrap();
        }
        let a = BodyModel::load(&path_c).unwrap();
        let b = BodyModel::load(&path_f).unwrap();
        assert_eq!(a.template_m(), b.template_m());
        assert_eq!(a.joint_decoder(), b.joint_decoder());
    }
}
