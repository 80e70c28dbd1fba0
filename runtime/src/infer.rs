//! tract inference for the Fish2Mesh graph: load once, run per frame.
//!
//! Contract:
//! - [`Engine::load`] reads an ONNX file (or a tract NNEF archive, `.nnef.tgz` / `.nnef.tar`),
//!   and [`Engine::load_compiled`] the compiled form `f2m compile` wrote beside it (the
//!   decluttered graph as NNEF, tagged with the model id: half the cold start), pins the input facts
//!   to the model's fixed shapes (`image` `[1, 3, H, W]`, `epe` `[1, T, C]`), optimises the
//!   graph, and spawns one `SimpleState` that every frame reuses.
//! - The image tensor is allocated once. Per frame the caller writes the remapped,
//!   normalised pixels straight into it ([`Engine::image_mut`]) and calls [`Engine::run`];
//!   the tensor is handed to tract as a shared reference (no copy), and so is the EPE
//!   tensor, which is set once ([`Engine::set_epe`]) from its table.
//! - tract allocates its intermediate tensors inside `run` (it has no arena on CPU); the
//!   project's own code around it allocates nothing per frame. `tests/tests/alloc_*.rs`
//!   counts both.
//! - The output `params` (157 f32, or 229 for the official checkpoint's `rotmat229`
//!   form; `ARCHITECTURE.md` "Model graph") is copied into a caller-owned slice of that
//!   length ([`Engine::n_params`]).

use std::path::{Path, PathBuf};
use std::sync::Arc;

use tract_linalg::multithread::{multithread_tract_scope, Executor};
use tract_onnx::prelude::*;

mod attn;
mod bcast;
mod linear;
mod rows;
mod split;
pub use attn::{accelerate_einsums, SmallBatchMatMul};
pub use bcast::{accelerate_broadcast, Bin, BroadcastBin};
pub use linear::{accelerate_linear, Backend as LinearBackend, PackedLinear};
pub use rows::{accelerate, Accelerated, RowLayerNorm, RowSoftmax};

/// Length of the `params` output of the `params157` form (the graph contract's constant,
/// kept with the rest of the contract in [`crate::model::meta`]).
pub use crate::model::meta::N_PARAMS;
/// Lengths of `params` the runtime decodes: `params157` and `rotmat229`.
pub const PARAM_LENS: [usize; 2] = [N_PARAMS, 229];
/// The longest of [`PARAM_LENS`].
pub const MAX_PARAMS: usize = 229;
/// Name of the optional auxiliary output: f32 `[1, 24, 3]`, the 24 SMPL joints relative
/// to the pelvis joint, camera-frame axes, metres, from an auxiliary head
/// (`ARCHITECTURE.md`, "Model graph"). The pipeline's confidence comes from it.
pub const JOINTS_AUX_OUTPUT: &str = "joints_aux";
/// Length of the `joints_aux` output (24 joints x 3).
pub const N_JOINTS_AUX: usize = 3 * crate::smpl::NUM_JOINTS;
/// Name of the optional error output: f32 `[1, 1]`, the model's own estimate of this
/// frame's MPJPE in millimetres (an error head trained on the frozen model,
/// `models/fish2mesh/train_conf.py`). When present, the pipeline's confidence comes from it.
pub const ERROR_OUTPUT: &str = "error_mm";

/// The two forms of a shipped graph (`models/edge/edge_f32.onnx`, `edge_int8.onnx`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GraphForm {
    F32,
    Int8,
}

/// Which form runs faster on this CPU, and why (measured per host in
/// `models/edge/MODEL_CARD.md`, "Latency"):
/// - aarch64: int8. tract's aarch64 int8 kernels use the dot-product instructions
///   (SDOT: 4 MACs per lane per instruction, against 1 for f32 FMLA); the runtime's own
///   Linear kernels ([`PackedLinear`]) are x86-only, so f32 there is tract's.
/// - x86_64 with AVX2 + FMA (every host measured): f32, its Linear layers on the runtime's
///   register tiles ([`PackedLinear`]): 3.4 ms against 3.9 ms for int8 on tract's VNNI
///   kernels on an AVX-512 VNNI host (AMD Zen 5, `tract_latency`, alternating, 2026-12-24),
///   and exact where int8 is not. Without those kernels: int8 where VNNI is there (within
///   about 10 % of tract's f32), else f32 (tract's AVX2 int8 kernel, `avx2_mmm_i32_8x8`,
///   ran the int8 graph at 189 ms against 11-15 ms for f32).
pub fn preferred_form() -> (GraphForm, &'static str) {
    #[cfg(target_arch = "aarch64")]
    {
        (GraphForm::Int8, "aarch64: int8 on tract's dot-product kernels")
    }
    #[cfg(target_arch = "x86_64")]
    {
        if LinearBackend::detect().is_some() {
            (GraphForm::F32, "x86_64: f32, its Linear layers on the runtime's AVX-512 / AVX2 kernels")
        } else if std::arch::is_x86_feature_detected!("avx512vnni") {
            (GraphForm::Int8, "x86_64 with AVX-512 VNNI: int8 on tract's VNNI kernels")
        } else if std::arch::is_x86_feature_detected!("avxvnni") {
            (GraphForm::Int8, "x86_64 with AVX-VNNI: int8 on tract's VNNI kernels")
        } else {
            (GraphForm::F32, "x86_64 without VNNI: tract's AVX2 int8 kernel is ~15x slower than its f32 one")
        }
    }
    #[cfg(not(any(target_arch = "aarch64", target_arch = "x86_64")))]
    {
        (GraphForm::F32, "no int8 kernel measured on this architecture")
    }
}

/// The graph to run by default from a shipped pair: the `preferred` form if its file is
/// there, else the other one if that is there, else the preferred path (so that loading it
/// names the missing file).
pub fn pick_graph(f32_path: PathBuf, int8_path: PathBuf, preferred: GraphForm, exists: impl Fn(&Path) -> bool) -> PathBuf {
    let (first, second) = match preferred {
        GraphForm::Int8 => (int8_path, f32_path),
        GraphForm::F32 => (f32_path, int8_path),
    };
    if exists(&first) || !exists(&second) {
        first
    } else {
        second
    }
}

/// The default of the tools and the daemon: of a shipped pair, the graph
/// [`preferred_form`] picks through [`pick_graph`], and a line saying why (including when
/// only the other form is there).
pub fn default_graph(f32_path: PathBuf, int8_path: PathBuf, exists: impl Fn(&Path) -> bool) -> (PathBuf, String) {
    let (form, why) = preferred_form();
    let preferred = match form {
        GraphForm::F32 => f32_path.clone(),
        GraphForm::Int8 => int8_path.clone(),
    };
    let path = pick_graph(f32_path, int8_path, form, exists);
    let note = if path == preferred {
        why.to_string()
    } else {
        format!("{why}; but only {} is there", path.display())
    };
    (path, note)
}

#[derive(Debug, thiserror::Error)]
pub enum EngineError {
    #[error("{path}: cannot load the model: {source:#}")]
    Load { path: PathBuf, source: TractError },
    #[error("{path}: the graph has {found} inputs, expected {expected} (image{epe})", epe = if *.expected == 2 { ", epe" } else { "" })]
    InputCount { path: PathBuf, expected: usize, found: usize },
    #[error("{path}: output `params` has {found} values, expected {expected}")]
    OutputLen { path: PathBuf, expected: usize, found: usize },
    #[error("{path}: output `params` has {found} values, expected 157 (params157) or 229 (rotmat229)")]
    UnknownOutput { path: PathBuf, found: usize },
    #[error("{path}: output `joints_aux` has {found} values, expected {expected} (f32 [1, 24, 3])")]
    AuxLen { path: PathBuf, expected: usize, found: usize },
    #[error("{path}: output `error_mm` has {found} values, expected 1 (f32 [1, 1])")]
    ErrorLen { path: PathBuf, found: usize },
    #[error("inference threads: {found}, expected 1..={MAX_THREADS}")]
    Threads { found: usize },
    #[error("{path}: cannot optimise the graph for input image {h}x{w}: {source:#}")]
    Optimise { path: PathBuf, h: usize, w: usize, source: TractError },
    #[error("epe tensor: expected [1, {tokens}, {dim}] ({} values), found {found} values", tokens * dim)]
    EpeShape { tokens: usize, dim: usize, found: usize },
    #[error("the model was built without an `epe` input, but an EPE tensor was given")]
    NoEpeInput,
    #[error("the `epe` input has not been set (Engine::set_epe)")]
    EpeMissing,
    #[error("inference failed: {0:#}")]
    Run(TractError),
    #[error("inference failed: starting {threads} inference threads: {source}")]
    Pool { threads: usize, source: rayon::ThreadPoolBuildError },
    #[error("inference failed: {what}")]
    Tensor { what: &'static str },
    #[error("inference failed: the graph returned no `{name}` output")]
    NoOutput { name: &'static str },
    #[error("inference failed: `{name}` is {problem}")]
    BadOutput { name: &'static str, problem: &'static str },
    #[error("the image tensor is still shared with tract after the previous run")]
    ImageShared,
}

/// Fixed shapes of the graph.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shapes {
    pub input_h: usize,
    pub input_w: usize,
    /// `(tokens, channels)` of the `epe` input, if the graph has one.
    pub epe: Option<(usize, usize)>,
}

impl Shapes {
    /// The shapes a model's metadata states (`epe` for `sphere` and `learned2d` graphs).
    pub fn of(meta: &crate::model::meta::ModelMeta) -> Shapes {
        Shapes {
            input_h: meta.input_h as usize,
            input_w: meta.input_w as usize,
            epe: meta.has_epe_input().then(|| (meta.tokens(), meta.epe_dim as usize)),
        }
    }
}

/// Whether [`Engine::load_compiled`] used the compiled graph.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum CompiledUse {
    /// None beside the model: loaded from ONNX.
    None,
    /// Loaded from this archive.
    Used(PathBuf),
    /// This archive is there but was not used (another model's, or unreadable): loaded
    /// from ONNX.
    Stale { path: PathBuf, why: String },
}

impl CompiledUse {
    /// Where the graph came from, in a few words (`compiled <file>` or `ONNX`).
    pub fn describe(&self) -> String {
        match self {
            CompiledUse::Used(p) => format!("compiled {}", p.display()),
            CompiledUse::None | CompiledUse::Stale { .. } => "ONNX".to_string(),
        }
    }

    /// A warning to print when a compiled graph was there but passed over.
    pub fn warning(&self) -> Option<String> {
        match self {
            CompiledUse::Stale { path, why } => Some(format!(
                "not using the compiled graph {} ({why}); loaded the ONNX graph (run `f2m compile` again)",
                path.display()
            )),
            _ => None,
        }
    }
}

pub struct Engine {
    path: PathBuf,
    plan: Arc<TypedRunnableModel>,
    state: TypedSimpleState,
    image: Arc<Tensor>,
    epe: Option<TValue>,
    shapes: Shapes,
    n_params: usize,
    /// Index of the `joints_aux` output, when the graph has one.
    aux_output: Option<usize>,
    joints_aux: [f32; N_JOINTS_AUX],
    /// Index of the `error_mm` output, when the graph has one.
    error_output: Option<usize>,
    error_mm: f32,
    /// Who runs tract's kernels for this engine: the calling thread, or a pool
    /// ([`Engine::set_threads`]).
    executor: Executor,
    threads: usize,
}

/// The most intra-op threads [`Engine::set_threads`] accepts.
pub const MAX_THREADS: usize = 64;

fn is_nnef(path: &Path) -> bool {
    let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
    name.ends_with(".nnef.tgz") || name.ends_with(".nnef.tar") || name.ends_with(".nnef")
}

/// The property of a compiled graph ([`compile`]) that names the model it was compiled
/// from ([`crate::model::meta::ModelMeta::model_id`], as i64 bits).
pub const COMPILED_MODEL_ID: &str = "f2m.model_id";

/// Where [`compile`] puts the compiled form of `model.onnx`, and where
/// [`Engine::load_compiled`] looks for it: `model.nnef.tar` beside it.
pub fn compiled_path(onnx: &Path) -> PathBuf {
    onnx.with_extension("nnef.tar")
}

/// The ONNX graph read, its input facts pinned, typed (not yet decluttered).
fn typed_from_onnx(path: &Path, shapes: Shapes) -> Result<TypedModel, EngineError> {
    let load_err = |e: TractError| EngineError::Load { path: path.to_path_buf(), source: e };
    let expected_inputs = if shapes.epe.is_some() { 2 } else { 1 };
    let (h, w) = (shapes.input_h, shapes.input_w);
    let mut m = tract_onnx::onnx().model_for_path(path).map_err(load_err)?;
    if m.inputs.len() != expected_inputs {
        return Err(EngineError::InputCount { path: path.to_path_buf(), expected: expected_inputs, found: m.inputs.len() });
    }
    let opt = |e: TractError| EngineError::Optimise { path: path.to_path_buf(), h, w, source: e };
    m.set_input_fact(0, f32::fact([1, 3, h, w]).into()).map_err(opt)?;
    if let Some((t, c)) = shapes.epe {
        m.set_input_fact(1, f32::fact([1, t, c]).into()).map_err(opt)?;
    }
    m.into_typed().map_err(opt)
}

/// Translate time: the ONNX graph at `onnx` with its shapes pinned and tract's declutter
/// passes done, written as an uncompressed tract NNEF archive at `out` (through
/// `out.partial`, renamed when complete), tagged with `model_id`. Loading it
/// ([`Engine::load_compiled`]) skips the protobuf, the typing and the declutter passes,
/// about half of a cold start.
pub fn compile(onnx: &Path, shapes: Shapes, model_id: u64, out: &Path) -> Result<(), EngineError> {
    let (h, w) = (shapes.input_h, shapes.input_w);
    let opt = |e: TractError| EngineError::Optimise { path: onnx.to_path_buf(), h, w, source: e };
    let mut m = typed_from_onnx(onnx, shapes)?.into_decluttered().map_err(opt)?;
    m.properties.insert(COMPILED_MODEL_ID.to_string(), tract_onnx::prelude::tensor0(model_id as i64).into_arc_tensor());
    let write_err = |e: TractError| EngineError::Load { path: out.to_path_buf(), source: e };
    let mut partial = out.as_os_str().to_owned();
    partial.push(".partial");
    let partial = PathBuf::from(partial);
    let file = std::fs::File::create(&partial).map_err(|e| write_err(e.into()))?;
    let nnef = tract_nnef::nnef().with_onnx();
    let written = nnef.write_to_tar(&m, std::io::BufWriter::new(file)).and_then(|mut w| {
        std::io::Write::flush(&mut w)?;
        Ok(())
    });
    if let Err(e) = written {
        let _ = std::fs::remove_file(&partial);
        return Err(write_err(e));
    }
    std::fs::rename(&partial, out).map_err(|e| write_err(e.into()))?;
    Ok(())
}

/// The model id a compiled archive was made from (its [`COMPILED_MODEL_ID`] property).
fn compiled_model_id(m: &TypedModel) -> Option<u64> {
    let t = m.properties.get(COMPILED_MODEL_ID)?;
    t.cast_to_scalar::<i64>().ok().map(|v| v as u64)
}

/// The plan the runtime runs: tract's declutter passes (unless `decluttered` already),
/// then with [`RowOps::Runtime`] window attention's small batched matmuls as
/// [`SmallBatchMatMul`] ([`accelerate_einsums`]), tract's codegen, and the short-row
/// softmax and LayerNorm ([`accelerate`]), then the broadcasting `Add` / `Mul` tract left
/// generic ([`accelerate_broadcast`]). Returns the model and what was replaced.
pub fn optimise(mut typed: TypedModel, decluttered: bool, row_ops: RowOps) -> TractResult<(TypedModel, Accelerated)> {
    if !decluttered {
        typed.declutter()?;
    }
    let batch_matmul = if row_ops == RowOps::Runtime { accelerate_einsums(&mut typed)? } else { 0 };
    let linear = if row_ops == RowOps::Runtime { accelerate_linear(&mut typed, None)? } else { 0 };
    typed.optimize()?;
    let mut n = if row_ops == RowOps::Runtime { accelerate(&mut typed)? } else { Accelerated::default() };
    n.batch_matmul = batch_matmul;
    n.linear = linear;
    if row_ops == RowOps::Runtime {
        n.broadcast = accelerate_broadcast(&mut typed)?;
    }
    Ok((typed, n))
}

/// Keep the large blocks of freed intermediates in the heap for the next frame (glibc).
///
/// tract allocates every intermediate tensor inside `run` (it has no arena on CPU). glibc
/// serves a block over its mmap threshold (128 KiB at first, raised as large blocks are
/// freed) with a fresh `mmap` and gives freed memory back past its trim threshold, so each
/// frame page-faulted its large intermediates (the edge graph's `[1024, 128]` activations,
/// 512 KiB) in again. This fixes the mmap threshold at glibc's largest (32 MiB on 64-bit)
/// and the trim threshold at 512 MiB, once per process: the heap then stays at the size of
/// one inference's working set and is reused. Measured on the edge graph, single-threaded
/// (`tract_latency`, AVX-512 host): 3.0 -> 2.7 ms median; the authors' graph 123 -> 111 ms.
/// A no-op on other C libraries. Called by [`Engine::load_with`] and
/// [`Engine::load_compiled`].
pub fn tune_allocator() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        static ONCE: std::sync::Once = std::sync::Once::new();
        // SAFETY: mallopt only changes glibc's thresholds; both values are in its range.
        ONCE.call_once(|| unsafe {
            libc::mallopt(libc::M_MMAP_THRESHOLD, 32 << 20);
            libc::mallopt(libc::M_TRIM_THRESHOLD, 512 << 20);
        });
    }
}

/// Whose softmax and LayerNorm an [`Engine`] runs ([`Engine::load_with`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RowOps {
    /// The runtime's ([`RowSoftmax`], [`RowLayerNorm`], [`SmallBatchMatMul`]): the default.
    Runtime,
    /// tract's own, as `into_optimized` leaves them.
    Tract,
}

impl Engine {
    /// Load, pin shapes, optimise (with the runtime's short-row softmax and LayerNorm,
    /// [`accelerate`]), and spawn the state.
    pub fn load(path: impl AsRef<Path>, shapes: Shapes) -> Result<Engine, EngineError> {
        Self::load_with(path, shapes, RowOps::Runtime)
    }

    /// [`Engine::load`] choosing whose softmax and LayerNorm run: the runtime's
    /// ([`RowOps::Runtime`], what every binary uses) or tract's own ([`RowOps::Tract`],
    /// the peer benchmark's comparison).
    pub fn load_with(path: impl AsRef<Path>, shapes: Shapes, row_ops: RowOps) -> Result<Engine, EngineError> {
        tune_allocator();
        let path = path.as_ref().to_path_buf();
        let load_err = |e: TractError| EngineError::Load { path: path.clone(), source: e };
        let expected_inputs = if shapes.epe.is_some() { 2 } else { 1 };
        if is_nnef(&path) {
            let nnef = tract_nnef::nnef().with_onnx();
            let m = nnef.model_for_path(&path).map_err(load_err)?;
            if m.inputs.len() != expected_inputs {
                return Err(EngineError::InputCount { path, expected: expected_inputs, found: m.inputs.len() });
            }
            // Ours (tagged by `compile`) are decluttered already; anything else gets the
            // whole pipeline.
            let decluttered = compiled_model_id(&m).is_some();
            return Self::from_typed(path, m, shapes, decluttered, row_ops);
        }
        let typed = typed_from_onnx(&path, shapes)?;
        Self::from_typed(path, typed, shapes, false, row_ops)
    }

    /// [`Engine::load`] of `onnx` through its compiled form ([`compile`],
    /// [`compiled_path`]) when that exists and was made from this very model
    /// (`model_id`); otherwise from the ONNX file. Returns the engine and whether the
    /// compiled form was used, or why not (`Err(reason)`; `Ok` when none is there).
    pub fn load_compiled(onnx: impl AsRef<Path>, shapes: Shapes, model_id: u64) -> Result<(Engine, CompiledUse), EngineError> {
        tune_allocator();
        let onnx = onnx.as_ref();
        let compiled = compiled_path(onnx);
        if onnx.extension().is_some_and(|e| e == "onnx") && compiled.is_file() {
            let expected_inputs = if shapes.epe.is_some() { 2 } else { 1 };
            let nnef = tract_nnef::nnef().with_onnx();
            match nnef.model_for_path(&compiled) {
                Ok(m) if compiled_model_id(&m) == Some(model_id) && m.inputs.len() == expected_inputs => {
                    let e = Self::from_typed(onnx.to_path_buf(), m, shapes, true, RowOps::Runtime)?;
                    return Ok((e, CompiledUse::Used(compiled)));
                }
                Ok(m) => {
                    let why = match compiled_model_id(&m) {
                        Some(id) => format!("made from model {id:016x}, this is {model_id:016x}"),
                        None => format!("no `{COMPILED_MODEL_ID}` property: not written by `f2m compile`"),
                    };
                    let e = Self::load(onnx, shapes)?;
                    return Ok((e, CompiledUse::Stale { path: compiled, why }));
                }
                Err(err) => {
                    let e = Self::load(onnx, shapes)?;
                    return Ok((e, CompiledUse::Stale { path: compiled, why: format!("{err:#}") }));
                }
            }
        }
        Ok((Self::load(onnx, shapes)?, CompiledUse::None))
    }

    fn from_typed(path: PathBuf, typed: TypedModel, shapes: Shapes, decluttered: bool, row_ops: RowOps) -> Result<Engine, EngineError> {
        let (h, w) = (shapes.input_h, shapes.input_w);
        let opt = |e: TractError| EngineError::Optimise { path: path.clone(), h, w, source: e };
        let outlets = typed.output_outlets().map_err(opt)?;
        // An optional output, found by name (never the first one, which is `params`).
        let named = |name: &str| {
            outlets
                .iter()
                .position(|o| typed.outlet_label(*o) == Some(name) || typed.node(o.node).name == name)
                .filter(|&i| i > 0)
        };
        let (aux_output, error_output) = (named(JOINTS_AUX_OUTPUT), named(ERROR_OUTPUT));
        let (optimised, _) = optimise(typed, decluttered, row_ops).map_err(opt)?;
        let len_of = |i: usize| -> Result<usize, EngineError> {
            Ok(optimised.output_fact(i).map_err(opt)?.shape.as_concrete().map(|d| d.iter().product()).unwrap_or(0))
        };
        if let Some(n) = error_output.map(len_of).transpose()?.filter(|&n| n != 1) {
            return Err(EngineError::ErrorLen { path, found: n });
        }
        if let Some(n) = aux_output.map(len_of).transpose()?.filter(|&n| n != N_JOINTS_AUX) {
            return Err(EngineError::AuxLen { path, expected: N_JOINTS_AUX, found: n });
        }
        let out_len = len_of(0)?;
        if !PARAM_LENS.contains(&out_len) {
            return Err(EngineError::UnknownOutput { path, found: out_len });
        }
        let plan = optimised.into_runnable().map_err(opt)?;
        let state = plan.spawn().map_err(opt)?;
        let image = Arc::new(Tensor::zero::<f32>(&[1, 3, h, w]).map_err(opt)?);
        Ok(Engine {
            path,
            plan,
            state,
            image,
            epe: None,
            shapes,
            n_params: out_len,
            aux_output,
            joints_aux: [0.0; N_JOINTS_AUX],
            error_output,
            error_mm: f32::NAN,
            executor: Executor::SingleThread,
            threads: 1,
        })
    }

    /// Run every inference on `n` threads (tract's matmuls, packing and elementwise ops
    /// split across a private pool; 1: the calling thread alone, the default). Outputs do
    /// not depend on `n` beyond float summation order within a matmul tile split. The
    /// pool is made here, once; runs allocate nothing of the project's own, but rayon's
    /// job dispatch inside tract may.
    pub fn set_threads(&mut self, n: usize) -> Result<(), EngineError> {
        if n == 0 || n > MAX_THREADS {
            return Err(EngineError::Threads { found: n });
        }
        self.executor = if n == 1 {
            Executor::SingleThread
        } else {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(n)
                .thread_name(|i| format!("f2m-tract-{i}"))
                .build()
                .map_err(|source| EngineError::Pool { threads: n, source })?;
            Executor::MultiThread(Arc::new(pool))
        };
        self.threads = n;
        Ok(())
    }

    /// A second engine on the same optimised graph (shared, not reloaded): its own state
    /// and input tensor, the same EPE input and thread setting.
    pub fn fork(&self) -> Result<Engine, EngineError> {
        let (h, w) = (self.shapes.input_h, self.shapes.input_w);
        let opt = |e: TractError| EngineError::Optimise { path: self.path.clone(), h, w, source: e };
        Ok(Engine {
            path: self.path.clone(),
            plan: self.plan.clone(),
            state: self.plan.spawn().map_err(opt)?,
            image: Arc::new(Tensor::zero::<f32>(&[1, 3, h, w]).map_err(opt)?),
            epe: self.epe.clone(),
            shapes: self.shapes,
            n_params: self.n_params,
            aux_output: self.aux_output,
            joints_aux: [0.0; N_JOINTS_AUX],
            error_output: self.error_output,
            error_mm: f32::NAN,
            executor: self.executor.clone(),
            threads: self.threads,
        })
    }

    /// Intra-op threads of every run ([`Engine::set_threads`]).
    pub fn threads(&self) -> usize {
        self.threads
    }

    /// The `error_mm` output of the last run (the model's estimate of this frame's
    /// MPJPE, mm), when the graph has that output.
    pub fn error_mm(&self) -> Option<f32> {
        self.error_output.map(|_| self.error_mm)
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn shapes(&self) -> Shapes {
        self.shapes
    }

    /// Number of values of the `params` output (157 or 229).
    pub fn n_params(&self) -> usize {
        self.n_params
    }

    /// The `joints_aux` output of the last run (pelvis-relative joints, camera axes,
    /// metres, `[x, y, z]` per joint), when the graph has that output.
    pub fn joints_aux(&self) -> Option<&[f32; N_JOINTS_AUX]> {
        self.aux_output.map(|_| &self.joints_aux)
    }

    /// Set the EPE input once (from its table); every run shares it.
    pub fn set_epe(&mut self, epe_tc: &[f32]) -> Result<(), EngineError> {
        let (t, c) = self.shapes.epe.ok_or(EngineError::NoEpeInput)?;
        if epe_tc.len() != t * c {
            return Err(EngineError::EpeShape { tokens: t, dim: c, found: epe_tc.len() });
        }
        let tensor = Tensor::from_shape(&[1, t, c], epe_tc).map_err(EngineError::Run)?;
        self.epe = Some(tensor.into_tvalue());
        Ok(())
    }

    /// The `[1, 3, H, W]` input, to be filled in place before [`Engine::run`].
    pub fn image_mut(&mut self) -> Result<&mut [f32], EngineError> {
        let t = Arc::get_mut(&mut self.image).ok_or(EngineError::ImageShared)?;
        let view = t.to_plain_array_view_mut::<f32>().map_err(EngineError::Run)?;
        view.into_slice()
            .ok_or(EngineError::Tensor { what: "the image tensor is not contiguous" })
    }

    /// One inference on the current image; `params` (exactly [`Engine::n_params`] long)
    /// receives the output.
    pub fn run(&mut self, params: &mut [f32]) -> Result<(), EngineError> {
        if params.len() != self.n_params {
            return Err(EngineError::OutputLen { path: self.path.clone(), expected: params.len(), found: self.n_params });
        }
        // A `TVec` holds up to four values inline: building it allocates nothing.
        let mut inputs: TVec<TValue> = tvec![TValue::from_const(self.image.clone())];
        if self.shapes.epe.is_some() {
            let epe = self.epe.as_ref().ok_or(EngineError::EpeMissing)?;
            inputs.push(epe.clone());
        }
        let state = &mut self.state;
        let outputs = match &self.executor {
            Executor::SingleThread => state.run(inputs),
            // The whole run goes onto one of the pool's own threads: each op's split is
            // then a rayon `join` there, the other half stolen by the next worker, instead
            // of every op handing its work from this thread to the pool and sleeping on a
            // latch until it is done (two cross-thread wake-ups per op, hundreds of ops a
            // frame: slower on two threads than on one). One hand-off per run remains.
            // `Arc` clones: no allocation.
            Executor::MultiThread(pool) => {
                let executor = self.executor.clone();
                pool.install(move || multithread_tract_scope(executor, move || state.run(inputs)))
            }
            other => multithread_tract_scope(other.clone(), || state.run(inputs)),
        }
        .map_err(EngineError::Run)?;
        let out = outputs
            .first()
            .ok_or(EngineError::Tensor { what: "the graph returned no output" })?;
        let arr = out.to_plain_array_view::<f32>().map_err(EngineError::Run)?;
        let view = arr
            .as_slice()
            .ok_or(EngineError::Tensor { what: "the output is not contiguous" })?;
        if view.len() != params.len() {
            return Err(EngineError::OutputLen {
                path: self.path.clone(),
                expected: params.len(),
                found: view.len(),
            });
        }
        params.copy_from_slice(view);
        if let Some(i) = self.aux_output {
            let view = output_slice(&outputs, i, JOINTS_AUX_OUTPUT)?;
            if view.len() != N_JOINTS_AUX {
                return Err(EngineError::AuxLen { path: self.path.clone(), expected: N_JOINTS_AUX, found: view.len() });
            }
            self.joints_aux.copy_from_slice(view);
        }
        if let Some(i) = self.error_output {
            let view = output_slice(&outputs, i, ERROR_OUTPUT)?;
            self.error_mm = *view
                .first()
                .ok_or(EngineError::BadOutput { name: ERROR_OUTPUT, problem: "empty" })?;
        }
        Ok(())
    }
}

/// Output `i` (named `name` in messages) as a contiguous f32 slice.
fn output_slice<'a>(outputs: &'a TVec<TValue>, i: usize, name: &'static str) -> Result<&'a [f32], EngineError> {
    let t = outputs
        .get(i)
        .ok_or(EngineError::NoOutput { name })?;
    t.to_plain_array_view::<f32>()
        .map_err(EngineError::Run)?
        .to_slice()
        .ok_or(EngineError::BadOutput { name, problem: "not contiguous" })
}


#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pick_graph_prefers_the_form_and_falls_back_to_the_file_that_exists() {
        let (f, i) = (PathBuf::from("m/edge_f32.onnx"), PathBuf::from("m/edge_int8.onnx"));
        let pick = |form, have: &[&PathBuf]| {
            let have: Vec<PathBuf> = have.iter().map(|p| (*p).clone()).collect();
            pick_graph(f.clone(), i.clone(), form, |p| have.iter().any(|h| h == p))
        };
        assert_eq!(pick(GraphForm::Int8, &[&f, &i]), i);
        assert_eq!(pick(GraphForm::F32, &[&f, &i]), f);
        assert_eq!(pick(GraphForm::Int8, &[&f]), f);
        assert_eq!(pick(GraphForm::F32, &[&i]), i);
        // Neither there: the preferred path, so the load error names it.
        assert_eq!(pick(GraphForm::Int8, &[]), i);
        assert_eq!(pick(GraphForm::F32, &[]), f);
    }

    /// Two intra-op threads compute what one does (the fixture edge graph with random
    /// weights: real attention, matmuls above tract's threading gates); 0 and too many
    /// threads are refused by value.
    #[test]
    fn the_runtimes_ops_agree_with_tracts_on_the_whole_edge_graph() {
        let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures/random_edge.onnx");
        let shapes = Shapes { input_h: 128, input_w: 128, epe: Some((1024, 32)) };
        // What the runtime's plan replaces: every Linear layer where this host has a kernel.
        let (_, n) = optimise(typed_from_onnx(&path, shapes).unwrap(), false, RowOps::Runtime).unwrap();
        assert!(n.softmax > 0 && n.layer_norm > 0 && n.batch_matmul > 0, "{n:?}");
        if LinearBackend::detect().is_some() {
            assert!(n.linear >= 40, "{n:?}: the edge graph's qkv, proj, fc1, fc2, merges and heads");
        } else {
            assert_eq!(n.linear, 0);
        }
        // The compiled form the device loads (decluttered NNEF, whose weights are `[1, K, N]`)
        // gets the same kernels.
        let compiled = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../models/edge/edge_f32.nnef.tar");
        let m = tract_nnef::nnef().with_onnx().model_for_path(&compiled).unwrap();
        let (_, nc) = optimise(m, true, RowOps::Runtime).unwrap();
        if LinearBackend::detect().is_some() {
            assert!(nc.linear >= 40, "the shipped compiled graph: {nc:?}");
        }
        let epe: Vec<f32> = (0..1024 * 32).map(|i| ((i * 7919) % 1000) as f32 / 5000.0 - 0.1).collect();
        let mut outs = vec![];
        for ops in [RowOps::Runtime, RowOps::Tract] {
            let mut e = Engine::load_with(&path, shapes, ops).unwrap();
            e.set_epe(&epe).unwrap();
            for (i, v) in e.image_mut().unwrap().iter_mut().enumerate() {
                *v = ((i * 104_729) % 2001) as f32 / 1000.0 - 1.0;
            }
            let mut p = vec![0.0f32; e.n_params()];
            e.run(&mut p).unwrap();
            outs.push(p);
        }
        let scale = outs[1].iter().fold(0f32, |m, v| m.max(v.abs()));
        let diff = outs[0].iter().zip(&outs[1]).fold(0f32, |m, (a, b)| m.max((a - b).abs()));
        assert!(scale > 0.0 && diff <= 1e-5 * scale, "runtime's ops differ from tract's by {diff} (scale {scale})");
    }

    #[test]
    fn threads_change_no_output_and_bad_counts_are_refused() {
        let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures/random_edge.onnx");
        let shapes = Shapes { input_h: 128, input_w: 128, epe: Some((1024, 32)) };
        let mut e = Engine::load(&path, shapes).unwrap();
        let epe: Vec<f32> = (0..1024 * 32).map(|i| ((i * 7919) % 1000) as f32 / 5000.0 - 0.1).collect();
        e.set_epe(&epe).unwrap();
        for (i, v) in e.image_mut().unwrap().iter_mut().enumerate() {
            *v = ((i * 104_729) % 2001) as f32 / 1000.0 - 1.0;
        }
        let mut one = vec![0.0f32; e.n_params()];
        e.run(&mut one).unwrap();
        e.set_threads(2).unwrap();
        assert_eq!(e.threads(), 2);
        let mut two = vec![0.0f32; e.n_params()];
        for _ in 0..3 {
            e.run(&mut two).unwrap();
        }
        let scale = one.iter().fold(0f32, |m, v| m.max(v.abs()));
        let diff = one.iter().zip(&two).fold(0f32, |m, (a, b)| m.max((a - b).abs()));
        assert!(scale > 0.0 && diff <= 1e-5 * scale, "2 threads differ from 1 by {diff} (scale {scale})");
        for bad in [0, MAX_THREADS + 1] {
            let err = e.set_threads(bad).unwrap_err().to_string();
            assert!(err.contains(&format!("{bad}")) && err.contains("expected 1..=64"), "{err}");
        }
        assert_eq!(e.threads(), 2, "a refused count leaves the engine as it was");
        e.set_threads(1).unwrap();
        let mut again = vec![0.0f32; e.n_params()];
        e.run(&mut again).unwrap();
        assert_eq!(again, one);
    }
}
