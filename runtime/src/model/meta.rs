//! Reading a Fish2Mesh ONNX model's metadata and learned EPE table, without building the
//! graph.
//!
//! Contract (`ARCHITECTURE.md`, "Model graph"):
//! - `metadata_props` must hold `fish2mesh.format` = `1`, `fish2mesh.variant`,
//!   `fish2mesh.input_hw` (`"H,W"`), `fish2mesh.patch`, `fish2mesh.fov_deg`
//!   (`"fov_h,fov_v"`), `fish2mesh.epe` (`sphere` | `learned2d` | `image` | `none`),
//!   `fish2mesh.epe_bins` (B) and `fish2mesh.epe_dim` (C).
//! - Optional keys (absent: the value in brackets): `fish2mesh.output` (`params157` |
//!   `rotmat229`) [`params157`], `fish2mesh.view_rot_deg` (0 | 90 | 180 | 270) [0] and
//!   `fish2mesh.view_center_deg` (`"lon,lat"`) [`0,0`]: the input view.
//! - The initializer `fish2mesh.epe_table` (f32; `[B^3, C]` for `sphere`, `[T, C]` for
//!   `learned2d`; absent or ignored for `none` and `image`) is read; it is used by no node.
//!   (`image`: the learned `[3, H, W]` tensor is a constant added to the image inside the
//!   graph, so there is nothing to feed.)
//! - Graph inputs `image` f32 `[1, 3, H, W]` and (for `sphere` and `learned2d`) `epe` f32
//!   `[1, T, C]`, output `params` f32 `[1, N]` (N = 157 or 229 by `fish2mesh.output`),
//!   with `T = (H/p) (W/p)`.
//! - [`ModelMeta::input_id`] (what tables are bound to) is FNV-1a 64 over `"f2m.model.v1"`, then for each of the
//!   eight keys above in that order `key 0x00 value 0x00`, then for each optional key
//!   that is present, in the order above, `key 0x00 value 0x00`, then the table's dims
//!   (u64 LE each) and its f32 values (LE bytes). Tables made for the model carry it.
//! - [`ModelMeta::model_id`] covers the weights as well: see `graph_digest`.

use std::path::{Path, PathBuf};

use tract_onnx::pb;
use tract_onnx::prelude::Framework;

use crate::epe::EpeSpec;
use crate::remap::{EquirectSpec, View};
use crate::table::Fnv1a64;

/// The metadata keys, in model-id order.
pub const KEYS: [&str; 8] = [
    "fish2mesh.format",
    "fish2mesh.variant",
    "fish2mesh.input_hw",
    "fish2mesh.patch",
    "fish2mesh.fov_deg",
    "fish2mesh.epe",
    "fish2mesh.epe_bins",
    "fish2mesh.epe_dim",
];
/// Optional keys, hashed into the model id only when present (so ids of graphs
/// without them are unchanged).
pub const OPTIONAL_KEYS: [&str; 3] = [
    "fish2mesh.output",
    "fish2mesh.view_rot_deg",
    "fish2mesh.view_center_deg",
];
/// Name of the learned-table initializer.
pub const EPE_TABLE: &str = "fish2mesh.epe_table";
/// Length of the `params` output of the `params157` form.
pub const N_PARAMS: usize = 157;

/// What the `params` output holds (`fish2mesh.output`, ARCHITECTURE.md "Model graph").
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OutputForm {
    /// 24 x 6D rotations, 10 betas, `cam_t_m` (157 values).
    Params157,
    /// The official Fish2Mesh head: 24 raw row-major 3x3 matrices (global orientation
    /// first), 10 betas, 3 `pred_cam` (229 values); the pose is root-relative.
    Rotmat229,
}

impl OutputForm {
    /// Number of values of `params`.
    #[allow(clippy::len_without_is_empty)]
    pub fn len(self) -> usize {
        match self {
            OutputForm::Params157 => 157,
            OutputForm::Rotmat229 => 229,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            OutputForm::Params157 => "params157",
            OutputForm::Rotmat229 => "rotmat229",
        }
    }
}

/// Kind of position embedding the model was trained with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EpeKind {
    /// The paper's EPE: `[B^3, C]` table indexed through the sphere (eqs. 5-6).
    Sphere,
    /// A plain learned `[T, C]` table per token.
    Learned2d,
    /// A learned `[3, H, W]` image-space tensor added to the image inside the graph
    /// (the official Fish2Mesh checkpoint); no `epe` input.
    Image,
    /// No position embedding input.
    None,
}

/// One graph input or output.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct IoSpec {
    pub name: String,
    /// ONNX `TensorProto.DataType` (1 = float).
    pub elem_type: i32,
    /// Dims; `None` for symbolic or missing ones.
    pub shape: Vec<Option<i64>>,
}

/// What a Fish2Mesh ONNX file says about itself.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelMeta {
    pub path: PathBuf,
    pub variant: String,
    pub input_h: u32,
    pub input_w: u32,
    pub patch: u32,
    pub fov_h_deg: f64,
    pub fov_v_deg: f64,
    pub epe: EpeKind,
    pub epe_bins: u32,
    pub epe_dim: u32,
    /// `fish2mesh.epe_table`, row-major (empty for `EpeKind::None`).
    pub epe_table: Vec<f32>,
    pub epe_table_dims: Vec<usize>,
    /// What `params` holds.
    pub output: OutputForm,
    /// The input view (turn and centre of the equirect window).
    pub view: View,
    pub inputs: Vec<IoSpec>,
    pub outputs: Vec<IoSpec>,
    /// All `metadata_props`, in file order.
    pub metadata: Vec<(String, String)>,
    /// The input contract's id: the metadata and the learned EPE table, i.e. what the
    /// remap and EPE tables depend on (the f32 and int8 forms of one model share it).
    /// Tables made for the model carry it.
    pub input_id: u64,
    /// The model's id: the input contract plus every weight and node of the graph
    /// (SHA-256, first 8 bytes). Two files with one `model_id` run the same network.
    pub model_id: u64,
}

/// Why a model's metadata cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ModelMetaError {
    #[error("{file}: cannot read the ONNX model: {msg}")]
    Read { file: String, msg: String },
    #[error("{file}: metadata_props: missing key `{key}` (expected {expected})")]
    MissingKey {
        file: String,
        key: &'static str,
        expected: &'static str,
    },
    #[error("{file}: metadata_props `{key}`: expected {expected}, found `{found}`")]
    BadValue {
        file: String,
        key: &'static str,
        expected: String,
        found: String,
    },
    #[error("{file}: missing initializer `{name}` (expected {expected})")]
    MissingInitializer {
        file: String,
        name: &'static str,
        expected: String,
    },
    #[error("{file}: initializer `{name}` {field}: expected {expected}, found {found}")]
    BadInitializer {
        file: String,
        name: &'static str,
        field: &'static str,
        expected: String,
        found: String,
    },
    #[error("{file}: graph {what} `{name}`: missing (expected {expected})")]
    MissingIo {
        file: String,
        what: &'static str,
        name: &'static str,
        expected: String,
    },
    #[error("{file}: graph {what} `{name}`: expected {expected}, found {found}")]
    BadIo {
        file: String,
        what: &'static str,
        name: &'static str,
        expected: String,
        found: String,
    },
}

fn io_spec(v: &pb::ValueInfoProto) -> IoSpec {
    let mut elem_type = 0;
    let mut shape = Vec::new();
    if let Some(pb::type_proto::Value::TensorType(t)) =
        v.r#type.as_ref().and_then(|t| t.value.as_ref())
    {
        elem_type = t.elem_type;
        if let Some(s) = &t.shape {
            shape = s
                .dim
                .iter()
                .map(|d| match d.value {
                    Some(pb::tensor_shape_proto::dimension::Value::DimValue(n)) => Some(n),
                    _ => None,
                })
                .collect();
        }
    }
    IoSpec {
        name: v.name.clone(),
        elem_type,
        shape,
    }
}

fn shape_str(s: &[Option<i64>]) -> String {
    let parts: Vec<String> = s
        .iter()
        .map(|d| d.map_or("?".into(), |n| n.to_string()))
        .collect();
    format!("[{}]", parts.join(", "))
}

/// [`ModelMeta::model_id`]: SHA-256 over `"f2m.model.v2\0"`, the input id (u64 LE),
/// then every initializer (name, dims, data type, all data fields) and every node (op
/// type, domain, name, inputs, outputs, attributes with their tensors) in file order;
/// the first 8 bytes, big endian.
fn graph_digest(input_id: u64, graph: &pb::GraphProto) -> u64 {
    use sha2::{Digest, Sha256};
    /// A count, then each item hashed by `f`.
    fn list<T>(h: &mut Sha256, items: &[T], mut f: impl FnMut(&mut Sha256, &T)) {
        h.update((items.len() as u64).to_le_bytes());
        for x in items {
            f(h, x);
        }
    }
    fn text(h: &mut Sha256, s: &[u8]) {
        h.update((s.len() as u64).to_le_bytes());
        h.update(s);
    }
    fn tensor(h: &mut Sha256, t: &pb::TensorProto) {
        text(h, t.name.as_bytes());
        list(h, &t.dims, |h, d| h.update(d.to_le_bytes()));
        h.update(t.data_type.to_le_bytes());
        text(h, &t.raw_data);
        list(h, &t.float_data, |h, x| h.update(x.to_le_bytes()));
        list(h, &t.int32_data, |h, x| h.update(x.to_le_bytes()));
        list(h, &t.int64_data, |h, x| h.update(x.to_le_bytes()));
        list(h, &t.double_data, |h, x| h.update(x.to_le_bytes()));
        list(h, &t.uint64_data, |h, x| h.update(x.to_le_bytes()));
        list(h, &t.string_data, |h, x| text(h, x));
    }
    let mut h = Sha256::new();
    h.update(b"f2m.model.v2\0");
    h.update(input_id.to_le_bytes());
    list(&mut h, &graph.initializer, tensor);
    list(&mut h, &graph.node, |h, n| {
        text(h, n.op_type.as_bytes());
        text(h, n.domain.as_bytes());
        text(h, n.name.as_bytes());
        list(h, &n.input, |h, i| text(h, i.as_bytes()));
        list(h, &n.output, |h, o| text(h, o.as_bytes()));
        list(h, &n.attribute, |h, a| {
            text(h, a.name.as_bytes());
            h.update(a.f.to_le_bytes());
            h.update(a.i.to_le_bytes());
            text(h, &a.s);
            list(h, &a.floats, |h, x| h.update(x.to_le_bytes()));
            list(h, &a.ints, |h, x| h.update(x.to_le_bytes()));
            list(h, &a.strings, |h, x| text(h, x));
            match &a.t {
                Some(t) => {
                    h.update([1]);
                    tensor(h, t);
                }
                None => h.update([0]),
            }
            list(h, &a.tensors, tensor);
        });
    });
    let d = h.finalize();
    u64::from_be_bytes([d[0], d[1], d[2], d[3], d[4], d[5], d[6], d[7]])
}

/// The metadata keys of the contract, parsed and checked (errors name the key and what
/// was expected).
struct Keys {
    variant: String,
    input_h: u32,
    input_w: u32,
    patch: u32,
    fov_h_deg: f64,
    fov_v_deg: f64,
    epe: EpeKind,
    output: OutputForm,
    view: View,
    epe_bins: u32,
    epe_dim: u32,
}

fn read_keys(metadata: &[(String, String)], file: &String) -> Result<Keys, ModelMetaError> {
    let get = |key: &'static str, expected: &'static str| -> Result<&str, ModelMetaError> {
        metadata
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.trim())
            .ok_or(ModelMetaError::MissingKey {
                file: file.clone(),
                key,
                expected,
            })
    };
    let bad = |key: &'static str, expected: &str, found: &str| ModelMetaError::BadValue {
        file: file.clone(),
        key,
        expected: expected.into(),
        found: found.into(),
    };
    let format = get(KEYS[0], "`1`")?;
    if format != "1" {
        return Err(bad(KEYS[0], "`1`", format));
    }
    let variant = get(KEYS[1], "the model variant's name")?.to_string();
    let hw = get(KEYS[2], "`H,W`")?;
    let (input_h, input_w) = hw
        .split_once(',')
        .and_then(|(h, w)| {
            Some((h.trim().parse::<u32>().ok()?, w.trim().parse::<u32>().ok()?))
        })
        .filter(|&(h, w)| h > 0 && w > 0)
        .ok_or_else(|| bad(KEYS[2], "`H,W` (two whole numbers > 0)", hw))?;
    let patch_s = get(KEYS[3], "the patch size in pixels")?;
    let patch = patch_s
        .parse::<u32>()
        .ok()
        .filter(|&p| p > 0 && input_h % p == 0 && input_w % p == 0)
        .ok_or_else(|| {
            bad(
                KEYS[3],
                &format!("a whole number > 0 dividing {input_h} and {input_w}"),
                patch_s,
            )
        })?;
    let fov = get(KEYS[4], "`fov_h,fov_v` in degrees")?;
    let (fov_h_deg, fov_v_deg) = fov
        .split_once(',')
        .and_then(|(h, v)| {
            Some((h.trim().parse::<f64>().ok()?, v.trim().parse::<f64>().ok()?))
        })
        .filter(|&(h, v)| h > 0.0 && h <= 360.0 && v > 0.0 && v <= 180.0)
        .ok_or_else(|| {
            bad(
                KEYS[4],
                "`fov_h,fov_v` in degrees, fov_h in (0, 360], fov_v in (0, 180]",
                fov,
            )
        })?;
    const EPE_KINDS: &str = "`sphere`, `learned2d`, `image` or `none`";
    let epe_s = get(KEYS[5], EPE_KINDS)?;
    let epe = match epe_s {
        "sphere" => EpeKind::Sphere,
        "learned2d" => EpeKind::Learned2d,
        "image" => EpeKind::Image,
        "none" => EpeKind::None,
        other => return Err(bad(KEYS[5], EPE_KINDS, other)),
    };
    let optional = |key: &'static str| metadata.iter().find(|(k, _)| k == key).map(|(_, v)| v.trim());
    let output = match optional(OPTIONAL_KEYS[0]) {
        None | Some("params157") => OutputForm::Params157,
        Some("rotmat229") => OutputForm::Rotmat229,
        Some(other) => return Err(bad(OPTIONAL_KEYS[0], "`params157` or `rotmat229`", other)),
    };
    let rot_ccw_deg = match optional(OPTIONAL_KEYS[1]) {
        None => 0,
        Some(s) => s
            .parse::<u16>()
            .ok()
            .filter(|r| matches!(r, 0 | 90 | 180 | 270))
            .ok_or_else(|| bad(OPTIONAL_KEYS[1], "0, 90, 180 or 270", s))?,
    };
    let (center_lon_deg, center_lat_deg) = match optional(OPTIONAL_KEYS[2]) {
        None => (0.0, 0.0),
        Some(s) => s
            .split_once(',')
            .and_then(|(a, b)| Some((a.trim().parse::<f64>().ok()?, b.trim().parse::<f64>().ok()?)))
            .filter(|&(lon, lat)| lon.abs() <= 180.0 && lat.abs() <= 90.0)
            .ok_or_else(|| bad(OPTIONAL_KEYS[2], "`lon,lat` in degrees, |lon| <= 180, |lat| <= 90", s))?,
    };
    let view = View { rot_ccw_deg, center_lon_deg, center_lat_deg };
    let num = |key: &'static str,
               expected: &'static str,
               range: core::ops::RangeInclusive<u32>| {
        let s = get(key, expected)?;
        s.parse::<u32>()
            .ok()
            .filter(|v| range.contains(v))
            .ok_or_else(|| bad(key, expected, s))
    };
    let (epe_bins, epe_dim) = match epe {
        EpeKind::None | EpeKind::Image => (
            metadata
                .iter()
                .find(|(k, _)| k == KEYS[6])
                .and_then(|(_, v)| v.trim().parse().ok())
                .unwrap_or(0),
            metadata
                .iter()
                .find(|(k, _)| k == KEYS[7])
                .and_then(|(_, v)| v.trim().parse().ok())
                .unwrap_or(0),
        ),
        _ => (
            num(
                KEYS[6],
                "the bin count B, 1 to 40",
                1..=crate::epe::MAX_BINS,
            )?,
            num(KEYS[7], "the embedding width C, at least 1", 1..=u32::MAX)?,
        ),
    };
    Ok(Keys { variant, input_h, input_w, patch, fov_h_deg, fov_v_deg, epe, output, view, epe_bins, epe_dim })
}

/// The learned EPE table `fish2mesh.epe_table` (`[rows, dim]` f32, finite, inside the
/// file), or nothing for `epe = none | image`.
fn read_epe_table(
    graph: &pb::GraphProto,
    file: &String,
    epe: EpeKind,
    rows: usize,
    epe_dim: u32,
) -> Result<(Vec<f32>, Vec<usize>), ModelMetaError> {
    Ok(if matches!(epe, EpeKind::None | EpeKind::Image) {
        (Vec::new(), Vec::new())
    } else {
        let expected_dims = format!("[{rows}, {epe_dim}]");
        let t = graph
            .initializer
            .iter()
            .find(|t| t.name == EPE_TABLE)
            .ok_or_else(|| ModelMetaError::MissingInitializer {
                file: file.clone(),
                name: EPE_TABLE,
                expected: format!("f32 {expected_dims}"),
            })?;
        let bad_init = |field: &'static str, expected: String, found: String| {
            ModelMetaError::BadInitializer {
                file: file.clone(),
                name: EPE_TABLE,
                field,
                expected,
                found,
            }
        };
        if t.data_type != pb::tensor_proto::DataType::Float as i32 {
            return Err(bad_init(
                "data_type",
                "1 (FLOAT)".into(),
                t.data_type.to_string(),
            ));
        }
        if t.data_location == Some(pb::tensor_proto::DataLocation::External as i32) {
            return Err(bad_init(
                "data_location",
                "data inside the model file".into(),
                "EXTERNAL".into(),
            ));
        }
        let dims: Vec<usize> = t.dims.iter().map(|&d| d.max(0) as usize).collect();
        if dims != [rows, epe_dim as usize] {
            return Err(bad_init("dims", expected_dims, format!("{:?}", t.dims)));
        }
        let n = rows * epe_dim as usize;
        let values: Vec<f32> = if !t.raw_data.is_empty() {
            if t.raw_data.len() != n * 4 {
                return Err(bad_init(
                    "raw_data",
                    format!("{} bytes", n * 4),
                    format!("{} bytes", t.raw_data.len()),
                ));
            }
            t.raw_data
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect()
        } else {
            if t.float_data.len() != n {
                return Err(bad_init(
                    "float_data",
                    format!("{n} values"),
                    format!("{} values", t.float_data.len()),
                ));
            }
            t.float_data.clone()
        };
        if let Some(i) = values.iter().position(|x| !x.is_finite()) {
            return Err(bad_init(
                "values",
                "finite numbers".into(),
                format!("{} at index {i}", values[i]),
            ));
        }
        (values, dims)
    })
}

/// The graph's inputs and outputs, checked against the contract: `image` `[1, 3, H, W]`,
/// `epe` `[1, T, C]` when the EPE is fed, `params` `[1, N]`.
fn read_io(graph: &pb::GraphProto, file: &String, k: &Keys, tokens: usize) -> Result<(Vec<IoSpec>, Vec<IoSpec>), ModelMetaError> {
    let (input_h, input_w, epe, epe_dim, output) = (k.input_h, k.input_w, k.epe, k.epe_dim, k.output);
    let initializers: Vec<&str> =
        graph.initializer.iter().map(|t| t.name.as_str()).collect();
    let inputs: Vec<IoSpec> = graph
        .input
        .iter()
        .filter(|i| !initializers.contains(&i.name.as_str()))
        .map(io_spec)
        .collect();
    let outputs: Vec<IoSpec> = graph.output.iter().map(io_spec).collect();
    let check_io =
        |what: &'static str, list: &[IoSpec], name: &'static str, want: &[i64]| {
            let want_s = format!(
                "f32 {}",
                shape_str(&want.iter().map(|&d| Some(d)).collect::<Vec<_>>())
            );
            let io = list.iter().find(|i| i.name == name).ok_or_else(|| {
                ModelMetaError::MissingIo {
                    file: file.clone(),
                    what,
                    name,
                    expected: want_s.clone(),
                }
            })?;
            let ok = io.elem_type == 1
                && io.shape.len() == want.len()
                && io
                    .shape
                    .iter()
                    .zip(want)
                    .enumerate()
                    .all(|(i, (d, &w))| *d == Some(w) || (i == 0 && d.is_none()));
            if ok {
                Ok(())
            } else {
                Err(ModelMetaError::BadIo {
                    file: file.clone(),
                    what,
                    name,
                    expected: want_s,
                    found: format!("elem_type {} {}", io.elem_type, shape_str(&io.shape)),
                })
            }
        };
    check_io(
        "input",
        &inputs,
        "image",
        &[1, 3, i64::from(input_h), i64::from(input_w)],
    )?;
    if matches!(epe, EpeKind::Sphere | EpeKind::Learned2d) {
        check_io(
            "input",
            &inputs,
            "epe",
            &[1, tokens as i64, i64::from(epe_dim)],
        )?;
    }
    check_io("output", &outputs, "params", &[1, output.len() as i64])?;

    Ok((inputs, outputs))
}

/// [`ModelMeta::input_id`]: what the tables are bound to (module docs).
fn input_id(metadata: &[(String, String)], epe_table_dims: &[usize], epe_table: &[f32]) -> u64 {
    let mut h = Fnv1a64::new();
    h.bytes(b"f2m.model.v1");
    for key in KEYS {
        h.bytes(key.as_bytes());
        h.bytes(&[0]);
        let v = metadata
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.as_str())
            .unwrap_or("");
        h.bytes(v.as_bytes());
        h.bytes(&[0]);
    }
    for key in OPTIONAL_KEYS {
        if let Some((_, v)) = metadata.iter().find(|(k, _)| k == key) {
            h.bytes(key.as_bytes());
            h.bytes(&[0]);
            h.bytes(v.as_bytes());
            h.bytes(&[0]);
        }
    }
    for &d in epe_table_dims {
        h.u64(d as u64);
    }
    for x in epe_table {
        h.bytes(&x.to_le_bytes());
    }

    h.finish()
}

impl ModelMeta {
    /// Read `path` (protobuf only; the graph is not built).
    pub fn from_onnx(path: impl AsRef<Path>) -> Result<ModelMeta, ModelMetaError> {
        let path = path.as_ref();
        let file = path.display().to_string();
        let proto = tract_onnx::onnx().proto_model_for_path(path).map_err(|e| {
            ModelMetaError::Read {
                file: file.clone(),
                msg: format!("{e:#}"),
            }
        })?;
        Self::from_proto(&proto, path)
    }

    /// Read an already-decoded `ModelProto`; `path` is used in messages.
    pub fn from_proto(
        proto: &pb::ModelProto,
        path: &Path,
    ) -> Result<ModelMeta, ModelMetaError> {
        let file = path.display().to_string();
        let metadata: Vec<(String, String)> = proto
            .metadata_props
            .iter()
            .map(|p| (p.key.clone(), p.value.clone()))
            .collect();
        let keys = read_keys(&metadata, &file)?;
        let tokens = (keys.input_h / keys.patch) as usize * (keys.input_w / keys.patch) as usize;
        let rows = match keys.epe {
            EpeKind::Sphere => (keys.epe_bins as usize).pow(3),
            EpeKind::Learned2d => tokens,
            EpeKind::None | EpeKind::Image => 0,
        };
        let graph = proto.graph.as_ref().ok_or_else(|| ModelMetaError::Read {
            file: file.clone(),
            msg: "the ModelProto has no graph".into(),
        })?;
        let (epe_table, epe_table_dims) = read_epe_table(graph, &file, keys.epe, rows, keys.epe_dim)?;
        let (inputs, outputs) = read_io(graph, &file, &keys, tokens)?;
        let input_id = input_id(&metadata, &epe_table_dims, &epe_table);
        let model_id = graph_digest(input_id, graph);
        let Keys { variant, input_h, input_w, patch, fov_h_deg, fov_v_deg, epe, output, view, epe_bins, epe_dim } = keys;
        Ok(ModelMeta {
            path: path.to_path_buf(),
            variant,
            input_h,
            input_w,
            patch,
            fov_h_deg,
            fov_v_deg,
            epe,
            epe_bins,
            epe_dim,
            epe_table,
            epe_table_dims,
            output,
            view,
            inputs,
            outputs,
            metadata,
            input_id,
            model_id,
        })
    }

    /// The equirect geometry the model was trained on.
    pub fn equirect_spec(&self) -> EquirectSpec {
        EquirectSpec {
            width_px: self.input_w,
            height_px: self.input_h,
            fov_h_deg: self.fov_h_deg,
            fov_v_deg: self.fov_v_deg,
            view: self.view,
        }
    }

    /// Whether the graph has an `epe` input to feed.
    pub fn has_epe_input(&self) -> bool {
        matches!(self.epe, EpeKind::Sphere | EpeKind::Learned2d)
    }

    /// Token grid and bins for the EPE (bins 0 unless `epe = sphere`).
    pub fn epe_spec(&self) -> EpeSpec {
        EpeSpec {
            equirect: self.equirect_spec(),
            patch_px: self.patch,
            bins: self.epe_bins,
        }
    }

    /// Number of tokens `T`.
    pub fn tokens(&self) -> usize {
        (self.input_h / self.patch) as usize * (self.input_w / self.patch) as usize
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fixture(name: &str) -> PathBuf {
        PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("../tests/fixtures")
            .join(name)
    }

    fn proto() -> pb::ModelProto {
        tract_onnx::onnx()
            .proto_model_for_path(fixture("tiny_sphere.onnx"))
            .unwrap()
    }

    fn set(p: &mut pb::ModelProto, key: &str, value: Option<&str>) {
        p.metadata_props.retain(|e| e.key != key);
        if let Some(v) = value {
            p.metadata_props.push(pb::StringStringEntryProto {
                key: key.into(),
                value: v.into(),
            });
        }
    }

    fn err(p: &pb::ModelProto) -> String {
        ModelMeta::from_proto(p, Path::new("m.onnx"))
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn reads_the_fixture() {
        let m = ModelMeta::from_proto(&proto(), Path::new("m.onnx")).unwrap();
        assert_eq!(
            (m.input_h, m.input_w, m.patch, m.epe_bins, m.epe_dim),
            (32, 32, 8, 4, 8)
        );
        assert_eq!(m.epe, EpeKind::Sphere);
        assert_eq!(m.epe_table_dims, vec![64, 8]);
        assert_eq!(m.tokens(), 16);
        assert_eq!(m.variant, "tiny-sphere");
        // Model id changes with any metadata value or table value.
        let mut p = proto();
        set(&mut p, "fish2mesh.variant", Some("other"));
        let m2 = ModelMeta::from_proto(&p, Path::new("m.onnx")).unwrap();
        assert_ne!(m.input_id, m2.input_id);
        assert_ne!(m.model_id, m2.model_id);
        // A weight changes the model id but not the input id (tables stay valid).
        let mut p = proto();
        let g = p.graph.as_mut().unwrap();
        let t = g.initializer.iter_mut().find(|t| t.name != "fish2mesh.epe_table").expect("a weight");
        if let Some(b) = t.raw_data.first_mut() {
            *b ^= 1;
        } else {
            t.float_data[0] += 1.0;
        }
        let m3 = ModelMeta::from_proto(&p, Path::new("m.onnx")).unwrap();
        assert_eq!(m3.input_id, m.input_id);
        assert_ne!(m3.model_id, m.model_id);
        assert_eq!(ModelMeta::from_proto(&proto(), Path::new("m.onnx")).unwrap().model_id, m.model_id);
    }

    #[test]
    fn reads_the_official_form() {
        let p = tract_onnx::onnx()
            .proto_model_for_path(fixture("official_reduced.onnx"))
            .unwrap();
        let m = ModelMeta::from_proto(&p, Path::new("o.onnx")).unwrap();
        assert_eq!((m.epe, m.output, m.output.len()), (EpeKind::Image, OutputForm::Rotmat229, 229));
        assert_eq!(m.view, View { rot_ccw_deg: 90, center_lon_deg: 0.0, center_lat_deg: 0.0 });
        assert_eq!((m.fov_h_deg, m.fov_v_deg, m.input_h, m.patch), (125.0, 125.0, 224, 2));
        assert!(!m.has_epe_input() && m.epe_table.is_empty());
        // The view is part of the model id; a bad value names the key.
        let mut q = p.clone();
        set(&mut q, "fish2mesh.view_rot_deg", Some("0"));
        assert_ne!(ModelMeta::from_proto(&q, Path::new("o.onnx")).unwrap().input_id, m.input_id);
        set(&mut q, "fish2mesh.view_rot_deg", Some("45"));
        let e = err(&q);
        assert!(e.contains("fish2mesh.view_rot_deg") && e.contains("0, 90, 180 or 270"), "{e}");
        let mut q = p.clone();
        set(&mut q, "fish2mesh.output", Some("params157"));
        let e = err(&q);
        assert!(e.contains("output `params`") && e.contains("[1, 157]"), "{e}");
        // Graphs without the optional keys keep their ids.
        let old = ModelMeta::from_proto(&proto(), Path::new("m.onnx")).unwrap();
        assert_eq!(old.output, OutputForm::Params157);
        assert_eq!(old.view, View::AXIS);
    }

    #[test]
    fn errors_name_the_file_and_key() {
        let mut p = proto();
        set(&mut p, "fish2mesh.patch", None);
        let e = err(&p);
        assert!(e.contains("m.onnx") && e.contains("fish2mesh.patch"), "{e}");
        let mut p = proto();
        set(&mut p, "fish2mesh.patch", Some("5"));
        assert!(err(&p).contains("dividing 32 and 32"), "{}", err(&p));
        let mut p = proto();
        set(&mut p, "fish2mesh.epe", Some("cube"));
        assert!(err(&p).contains("`sphere`, `learned2d`, `image` or `none`"));
        let mut p = proto();
        set(&mut p, "fish2mesh.format", Some("2"));
        assert!(err(&p).contains("fish2mesh.format"));
        let mut p = proto();
        set(&mut p, "fish2mesh.epe_bins", Some("5"));
        let e = err(&p);
        assert!(
            e.contains("fish2mesh.epe_table") && e.contains("[125, 8]"),
            "{e}"
        );
        let mut p = proto();
        p.graph
            .as_mut()
            .unwrap()
            .initializer
            .retain(|t| t.name != EPE_TABLE);
        assert!(err(&p).contains("missing initializer `fish2mesh.epe_table`"));
        let mut p = proto();
        p.graph.as_mut().unwrap().input.retain(|i| i.name != "epe");
        let e = err(&p);
        assert!(e.contains("input `epe`") && e.contains("[1, 16, 8]"), "{e}");
        let mut p = proto();
        set(&mut p, "fish2mesh.input_hw", Some("32,40"));
        let e = err(&p);
        assert!(
            e.contains("input `image`") && e.contains("[1, 3, 32, 40]"),
            "{e}"
        );
        let e = ModelMeta::from_onnx(fixture("missing.onnx"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("missing.onnx"), "{e}");
    }
}
