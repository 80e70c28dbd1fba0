//! The graph's Linear layers (`x W + b`, a computed `[..., K]` times a constant `[K, N]`)
//! computed by the runtime instead of tract: [`accelerate_linear`] replaces, in a
//! decluttered model, every f32 `EinSum` of one computed and one constant operand that is
//! such a product by a [`PackedLinear`], folding in the per-channel bias `Add` that follows.
//!
//! Why: tract packs the activations (A) for every matmul at run time (`OptMatMulPack`, one
//! per operand that is not constant) before its kernel runs, and its kernel tiles are
//! tuned for larger products than these (the edge graph's are `M = 16 .. 1024` tokens by
//! `K, N = 32 .. 512` channels). On the edge graph, single-threaded on an AVX-512 host,
//! tract's `OptMatMul` took 52 % and `OptMatMulPack` 18 % of an inference
//! (`tract_latency models/edge/edge_f32.onnx --profile`: 2.63 + 0.92 ms of 5.1 ms for
//! 0.26 GFLOP, about 73 GFLOP/s), where onnxruntime's whole inference took 3.3 ms
//! (`docs/performance.md`). onnxruntime's kernels (MLAS) read A where it lies, broadcasting
//! one element of a row at a time, and pack only the constant B; this does the same:
//! - B is packed once, when the op is put in: panels of `NR` columns (zero-padded), each
//!   `K x NR` contiguous, with the bias padded alongside.
//! - A tile of `MR` rows by `NR` columns keeps its `MR x NR` sums in registers; per step of
//!   the reduction it loads one row of the panel and multiplies it by each of the `MR` rows'
//!   element (a broadcast), `MR x NR / lanes` fused multiply-adds. Rows stay in A's own
//!   layout (no packing at run time).
//! - Tiles: `8 x 32` with AVX-512F (16 accumulators of 16 lanes), `6 x 16` with AVX2 + FMA
//!   (12 of 8); the backend is picked when the op is put in, from the host's features.
//!   Elsewhere (no backend; on aarch64 tract's hand-written kernels stay) nothing is
//!   replaced.
//! - Rows split across tract's intra-op pool (`Engine::set_threads`) in whole-row chunks.
//!
//! Sums run in a different order from tract's kernels (one accumulator per output, over
//! `k` in order), so outputs differ from tract's by rounding only; the tests bound the
//! difference against a double-precision reference and run whole plans both ways.

use tract_onnx::prelude::*;
use tract_onnx::tract_core::internal::*;
use tract_onnx::tract_core::ops::binary::TypedBinOp;
use tract_onnx::tract_core::ops::einsum::EinSum;
use tract_onnx::tract_core::ops::element_wise::ElementWiseOp;
use tract_onnx::tract_core::ops::math::Add;
use tract_onnx::tract_core::ops::nn::GeluExact;
use tract_onnx::tract_core::tract_linalg::routines::Func;

/// A kernel family: its tile and the instructions it needs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Backend {
    /// `8 x 32` tiles, AVX-512F.
    Avx512,
    /// `6 x 16` tiles, AVX2 + FMA.
    Avx2,
}

impl Backend {
    /// The best backend this host runs, if any.
    pub fn detect() -> Option<Backend> {
        static BACKEND: std::sync::OnceLock<Option<Backend>> = std::sync::OnceLock::new();
        *BACKEND.get_or_init(|| {
            #[cfg(target_arch = "x86_64")]
            {
                // F2M_LINEAR_AVX2=1: the AVX2 tiles on an AVX-512 host (for comparison).
                if std::env::var_os("F2M_LINEAR_AVX2").is_none() && std::is_x86_feature_detected!("avx512f") {
                    return Some(Backend::Avx512);
                }
                if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
                    return Some(Backend::Avx2);
                }
            }
            None
        })
    }

    /// Rows of one tile.
    pub fn mr(self) -> usize {
        match self {
            Backend::Avx512 => 8,
            Backend::Avx2 => 6,
        }
    }

    /// Columns of one tile (the panel width B is packed in).
    pub fn nr(self) -> usize {
        match self {
            Backend::Avx512 => 32,
            Backend::Avx2 => 16,
        }
    }
}

/// `y = x W + b` over the last axis of a contiguous f32 `x` (`[..., K]` -> `[..., N]`),
/// `W` constant, packed for [`Backend`].
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct PackedLinear {
    backend: Backend,
    k: usize,
    n: usize,
    /// Where the rows come from and go: the input's and output's shapes (the graph's
    /// reshapes and transposes around a Linear layer are folded into its `EinSum` by
    /// tract's declutter, e.g. the window partition before `qkv`) and, per output row, the
    /// input row it is computed from (`None`: the identity).
    rows: Option<RowMap>,
    /// `ceil(N / NR)` panels of `K x NR`, zero-padded past `N`.
    packed: Arc<Tensor>,
    /// `ceil(N / NR) * NR` values, the bias (zeros when the graph has none), zero-padded.
    bias: Arc<Tensor>,
    has_bias: bool,
    /// GELU (exact, tract's `GeluExact`) applied to the result, in registers, with the erf
    /// of the tract kernel named.
    gelu: Option<ErfForm>,
}

/// Which of tract-linalg's f32 erf kernels a fused GELU reproduces, operation for
/// operation (all are Abramowitz and Stegun's six-coefficient polynomial, `p^16`,
/// `1 - 1 / p^16`; they differ in which steps are fused multiply-adds, so in their last
/// bits, which `1 + erf` near -1 turns into visible differences).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ErfForm {
    /// `x86_64/erf.rs`, AVX-512: five fused Horner steps, then `* |x|` and `+ 1` apart.
    Avx512,
    /// `x86_64/erf.rs`, AVX2 + FMA: six fused steps, `+ 1` included.
    Fma,
    /// `generic/erf.rs` (`serf`): every step rounded apart, `(a + y) * |x|`.
    Portable,
}

impl ErfForm {
    /// The form of the erf kernel tract runs here (`Func::Erf`, chosen by the host's
    /// features and `TRACT_CPU_ISA`, not by which matmul kernel ran); `None` for a kernel
    /// this runtime does not reproduce, and then no GELU is fused.
    pub fn of_tracts() -> Option<ErfForm> {
        let kernel = Func::Erf.ew_f32().ok()?;
        match kernel.name() {
            "x86_64_avx512_erf_f32_64n" => Some(ErfForm::Avx512),
            "x86_64_fma_erf_f32_32n" => Some(ErfForm::Fma),
            "generic_erf_f32_4n" => Some(ErfForm::Portable),
            _ => None,
        }
    }
}

impl PackedLinear {
    /// Pack `w` (`[K, N]` when `k_first`, else `[N, K]`) and the optional per-channel bias
    /// (`N` values) for `backend`.
    pub fn new(backend: Backend, w: &Tensor, k_first: bool, bias: Option<&[f32]>) -> TractResult<PackedLinear> {
        ensure!(w.datum_type() == f32::datum_type() && w.rank() == 2, "Linear weight: expected f32 of rank 2, got {:?} {:?}", w.datum_type(), w.shape());
        let (k, n) = if k_first { (w.shape()[0], w.shape()[1]) } else { (w.shape()[1], w.shape()[0]) };
        let wv = w.to_plain_array_view::<f32>()?;
        let wv = wv.as_slice().context("Linear weight not contiguous")?;
        let nr = backend.nr();
        let panels = n.div_ceil(nr);
        let mut packed = vec![0f32; panels * k * nr];
        for p in 0..panels {
            for kk in 0..k {
                for j in 0..nr.min(n - p * nr) {
                    let col = p * nr + j;
                    packed[(p * k + kk) * nr + j] = if k_first { wv[kk * n + col] } else { wv[col * k + kk] };
                }
            }
        }
        let mut b = vec![0f32; panels * nr];
        if let Some(bias) = bias {
            ensure!(bias.len() == n, "Linear bias of {} values for {n} output channels", bias.len());
            b[..n].copy_from_slice(bias);
        }
        // Aligned to a cache line so no panel row straddles two.
        let aligned = |v: Vec<f32>| -> TractResult<Arc<Tensor>> {
            let len = v.len();
            let mut t = Tensor::zero_aligned::<f32>(&[len], 64)?;
            t.try_as_plain_ram_mut()?.as_slice_mut::<f32>()?.copy_from_slice(&v);
            Ok(Arc::new(t))
        };
        Ok(PackedLinear { backend, k, n, rows: None, packed: aligned(packed)?, bias: aligned(b)?, has_bias: bias.is_some(), gelu: None })
    }

    /// The same layer followed by GELU (`0.5 x (1 + erf(x / sqrt 2))`) with the erf of
    /// `form`: given [`ErfForm::of_tracts`], results are bit-identical to tract's
    /// `GeluExact` of the same sums on this host.
    pub fn with_gelu(mut self, form: ErfForm) -> PackedLinear {
        self.gelu = Some(form);
        self
    }

    /// The same layer reading its rows through `map` (see [`RowMap`]).
    fn with_rows(mut self, map: RowMap) -> PackedLinear {
        self.rows = Some(map);
        self
    }

    /// `c = a W + b` for `rows` rows (`a`: `rows x K`, `c`: `rows x N`, both row-major),
    /// on this thread.
    pub fn compute(&self, a: &[f32], c: &mut [f32]) -> TractResult<()> {
        let k = self.k;
        ensure!(k > 0 && a.len() % k == 0, "Linear input of {} values is not rows of K = {k}", a.len());
        self.compute_rows(a, None, c)
    }

    /// Output rows `c` (`c.len() / N` of them) from the rows of `a` that `from` names (A's
    /// row index per output row), or from `a`'s rows in order when `from` is `None`.
    fn compute_rows(&self, a: &[f32], from: Option<&[u32]>, c: &mut [f32]) -> TractResult<()> {
        let n = self.n;
        ensure!(n > 0 && c.len() % n == 0, "Linear output of {} values is not rows of N = {n}", c.len());
        let panels = n.div_ceil(self.backend.nr());
        // SAFETY: `c` is `rows x N`, exclusively borrowed.
        unsafe { self.compute_panels(a, from, c.len() / n, c.as_mut_ptr(), 0..panels) }
    }

    /// Panels `panels` (columns `panels.start * NR ..` up to N) of all `rows` output rows,
    /// into `c` (`rows x N`, row-major), from the rows of `a` as in [`Self::compute_rows`].
    ///
    /// # Safety
    /// `c` is valid for writes of `rows x N` values, and nothing else reads or writes those
    /// columns of those rows meanwhile (other calls may write other panels).
    #[cfg_attr(not(target_arch = "x86_64"), allow(unused_variables, unreachable_code))]
    unsafe fn compute_panels(&self, a: &[f32], from: Option<&[u32]>, rows: usize, c: *mut f32, panels: std::ops::Range<usize>) -> TractResult<()> {
        let (k, n) = (self.k, self.n);
        ensure!(panels.start <= panels.end && panels.end <= n.div_ceil(self.backend.nr()), "Linear panels {panels:?} of {n} columns");
        match from {
            Some(f) => {
                ensure!(f.len() == rows, "Linear row table of {} for {rows} output rows", f.len());
                let a_rows = a.len() / k.max(1);
                ensure!(f.iter().all(|&r| (r as usize) < a_rows), "Linear row table names a row past the input's {a_rows}");
            }
            None => ensure!(a.len() == rows * k, "Linear output of {} values for {} input rows of N = {n}", rows * n, a.len() / k.max(1)),
        }
        let pv = self.packed.try_as_plain_ram()?;
        let bv = self.bias.try_as_plain_ram()?;
        let (packed, bias) = (pv.as_slice::<f32>()?, bv.as_slice::<f32>()?);
        ensure!(packed.len() == n.div_ceil(self.backend.nr()) * k * self.backend.nr() && bias.len() * k == packed.len());
        match self.backend {
            #[cfg(target_arch = "x86_64")]
            // SAFETY: the backend was picked from the host's features (`Backend::detect`, or a
            // test that checked them); slice lengths and the panel range are checked above, `c`
            // by the caller's promise.
            Backend::Avx512 => unsafe { x86::gemm_avx512(a, from, rows, k, n, packed, bias, self.gelu, c, panels) },
            #[cfg(target_arch = "x86_64")]
            // SAFETY: as above.
            Backend::Avx2 => unsafe { x86::gemm_avx2(a, from, rows, k, n, packed, bias, self.gelu, c, panels) },
            #[cfg(not(target_arch = "x86_64"))]
            _ => bail!("Linear backend {:?} is not built for this architecture", self.backend),
        }
        Ok(())
    }
}

impl Op for PackedLinear {
    fn name(&self) -> StaticName {
        "F2mPackedLinear".into()
    }
    fn info(&self) -> TractResult<Vec<String>> {
        Ok(vec![format!("{:?}, K {} N {}, bias: {}, gelu: {:?}, rows mapped: {}", self.backend, self.k, self.n, self.has_bias, self.gelu, self.rows.is_some())])
    }
    op_as_typed_op!();
}

impl EvalOp for PackedLinear {
    op_out_of_plan!();

    fn eval(&self, _ctx: &EvalContext, inputs: TVec<TValue>) -> TractResult<TVec<TValue>> {
        let a = args_1!(inputs);
        Ok(tvec!(self.apply(&a)?.into_tvalue()))
    }
}

impl PackedLinear {
    /// The op on one input, its rows split across the intra-op pool in whole row tiles.
    fn apply(&self, a: &Tensor) -> TractResult<Tensor> {
        let sa = a.shape();
        let shape: TVec<usize> = match &self.rows {
            Some(map) => {
                ensure!(*sa == *map.a_shape, "Linear input {sa:?}: expected {:?}", map.a_shape);
                map.c_shape.clone()
            }
            None => {
                ensure!(sa.last() == Some(&self.k), "Linear input {sa:?}: expected a last axis of {}", self.k);
                let mut s: TVec<usize> = sa.into();
                *s.last_mut().unwrap() = self.n;
                s
            }
        };
        // SAFETY: every element is written below (each row's N outputs, whole rows).
        let mut c = unsafe { Tensor::uninitialized::<f32>(&shape)? };
        {
            let view = a.to_plain_array_view::<f32>()?;
            // A strided input (tract hands some slices over as views) is copied into rows.
            let copied: Vec<f32>;
            let av = match view.as_slice() {
                Some(s) => s,
                None => {
                    copied = view.iter().copied().collect();
                    &copied
                }
            };
            let mut cp = c.try_as_plain_ram_mut()?;
            let cv = cp.as_slice_mut::<f32>()?;
            if self.n > 0 && !cv.is_empty() {
                let (k, n) = (self.k, self.n);
                let work = cv.len() * k;
                let from = self.rows.as_ref().map(|m| &m.from[..]);
                let rows = cv.len() / n;
                let panels = n.div_ceil(self.backend.nr());
                if n > rows && panels > 1 {
                    // Few rows, wide W (the late stages; the weight is the larger operand):
                    // split the columns, so each thread streams its share of W once, and the
                    // pieces are whole panels (a 16-row layer in 6-row tiles split by rows
                    // is 12 rows against 4).
                    let c = super::split::SharedOut(cv.as_mut_ptr());
                    super::split::par_ranges(panels, work, |p| {
                        // SAFETY: `c` is this op's `rows x N` output; the pieces' panel ranges
                        // are disjoint, so are the columns they write.
                        unsafe { self.compute_panels(av, from, rows, c.get(), p) }
                    })?;
                } else {
                    super::split::par_rows(cv, n, self.backend.mr(), work, |first, chunk| {
                        let rows = chunk.len() / n;
                        match from {
                            Some(f) => self.compute_rows(av, Some(&f[first..first + rows]), chunk),
                            None => self.compute_rows(&av[first * k..(first + rows) * k], None, chunk),
                        }
                    })?;
                }
            }
        }
        Ok(c)
    }
}

impl TypedOp for PackedLinear {
    fn output_facts(&self, inputs: &[&TypedFact]) -> TractResult<TVec<TypedFact>> {
        if let Some(map) = &self.rows {
            ensure!(inputs[0].shape.as_concrete() == Some(&*map.a_shape), "Linear input {:?}: expected {:?}", inputs[0].shape, map.a_shape);
            return Ok(tvec!(f32::fact(&*map.c_shape)));
        }
        let mut shape = inputs[0].shape.to_tvec();
        ensure!(shape.last() == Some(&TDim::from(self.k)), "Linear input {:?}: expected a last axis of {}", inputs[0].shape, self.k);
        *shape.last_mut().unwrap() = self.n.into();
        Ok(tvec!(f32::fact(shape)))
    }
    as_op!();
}

/// Rows in, rows out, for a Linear layer whose `EinSum` also moves axes.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
struct RowMap {
    a_shape: TVec<usize>,
    c_shape: TVec<usize>,
    /// Per output row (C's leading axes, in C's order), the input row (A's leading axes).
    from: Arc<Vec<u32>>,
}

/// Whether `rows` rows of `row` values at stride `stride` lie inside a buffer of `len`.
fn fits(len: usize, rows: usize, stride: usize, row: usize) -> bool {
    rows == 0 || (rows - 1) * stride + row <= len
}

/// `C = A B` for one small product of two computed operands with B's and C's rows along
/// `n` (attention's `P V`, [`super::SmallBatchMatMul`]): A `m x k` with row stride `lda`
/// and unit element stride, B `k x n` with row stride `ldb`, C `m x n` with row stride
/// `ldc`, on this host's register tiles. `false` (nothing written) where no tile fits:
/// no backend here, or `n` not one of its widths (16 or 32 with AVX-512F, 8 or 16 with
/// AVX2), or a slice too short for the rows.
#[allow(clippy::too_many_arguments)]
pub(super) fn small_matmul(a: &[f32], lda: usize, m: usize, k: usize, b: &[f32], ldb: usize, n: usize, c: &mut [f32], ldc: usize) -> bool {
    if !fits(c.len(), m, ldc, n) {
        return false;
    }
    // SAFETY: C's rows lie inside `c` (checked), which this call borrows exclusively.
    unsafe { small_matmul_into(a, lda, m, k, b, ldb, n, c.as_mut_ptr(), ldc) }
}

/// [`small_matmul`] writing C through a pointer: for C's rows interleaved with other
/// products' rows that other threads write at the same time.
///
/// # Safety
/// `c` points to `m` rows of `n` writable f32 at stride `ldc`, which nothing else reads or
/// writes during the call.
#[allow(clippy::too_many_arguments)]
#[cfg_attr(not(target_arch = "x86_64"), allow(unused_variables, unreachable_code))]
pub(super) unsafe fn small_matmul_into(a: &[f32], lda: usize, m: usize, k: usize, b: &[f32], ldb: usize, n: usize, c: *mut f32, ldc: usize) -> bool {
    let Some(backend) = Backend::detect() else { return false };
    let widths: &[usize] = match backend {
        Backend::Avx512 => &[16, 32],
        Backend::Avx2 => &[8, 16],
    };
    if m == 0 || k == 0 || !widths.contains(&n) || !fits(a.len(), m, lda, k) || !fits(b.len(), k, ldb, n) {
        return false;
    }
    match backend {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: the backend's features were detected; A's and B's extents are checked
        // above, C's are the caller's promise.
        Backend::Avx512 => unsafe { x86::small_avx512(a.as_ptr(), lda, m, k, b.as_ptr(), ldb, n, c, ldc) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as above.
        Backend::Avx2 => unsafe { x86::small_avx2(a.as_ptr(), lda, m, k, b.as_ptr(), ldb, n, c, ldc) },
        #[cfg(not(target_arch = "x86_64"))]
        _ => return false,
    }
    true
}

/// `C = A B^T` for one small product of two computed operands (attention's `Q K^T`): A
/// `m x k` (row stride `lda`, unit element stride), B `n x k` (row stride `ldb`, unit
/// element stride), C `m x n` (row stride `ldc`, unit element stride). B is packed into a
/// per-thread scratch buffer (grown once, then reused) and the product runs on this host's
/// register tiles. `false` (nothing written) where no backend runs here or A or B is too
/// short for its rows.
///
/// # Safety
/// `c` points to `m` rows of `n` writable f32 at stride `ldc`, which nothing else reads or
/// writes during the call.
#[allow(clippy::too_many_arguments)]
#[cfg_attr(not(target_arch = "x86_64"), allow(unused_variables, unreachable_code))]
pub(super) unsafe fn small_matmul_bt_into(a: &[f32], lda: usize, m: usize, k: usize, b: &[f32], ldb: usize, n: usize, c: *mut f32, ldc: usize) -> bool {
    thread_local! {
        static SCRATCH: std::cell::RefCell<Vec<f32>> = const { std::cell::RefCell::new(Vec::new()) };
    }
    let Some(backend) = Backend::detect() else { return false };
    if m == 0 || k == 0 || n == 0 || !fits(a.len(), m, lda, k) || !fits(b.len(), n, ldb, k) {
        return false;
    }
    SCRATCH.with_borrow_mut(|scratch| match backend {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: the backend's features were detected; A's and B's extents are checked
        // above, C's are the caller's promise.
        Backend::Avx512 => unsafe { x86::small_bt_avx512(a.as_ptr(), lda, m, k, b.as_ptr(), ldb, n, c, ldc, scratch) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as above.
        Backend::Avx2 => unsafe { x86::small_bt_avx2(a.as_ptr(), lda, m, k, b.as_ptr(), ldb, n, c, ldc, scratch) },
        #[cfg(not(target_arch = "x86_64"))]
        _ => unreachable!(),
    });
    true
}

/// The Linear layer an `EinSum` node computes, if it is one: a computed f32 A whose
/// trailing axes are the reduced ones (`K` their product, contiguous), times a constant
/// f32 W holding those axes in the same order plus one output axis `n` first or last
/// (`k_first`), giving C with `n` last. A's leading axes may be permuted in C and axes of
/// size 1 dropped or added (tract's declutter folds the graph's reshapes and transposes
/// into the `EinSum`): the rows are then read through a [`RowMap`].
/// Returns `(W as [K, N] or [N, K], k_first, row map)`.
fn linear_of(model: &TypedModel, id: usize) -> TractResult<Option<(Tensor, bool, Option<RowMap>)>> {
    let node = &model.nodes[id];
    let Some(e) = node.op_as::<EinSum>() else { return Ok(None) };
    if node.inputs.len() != 2 || e.q_params.is_some() || e.operating_dt != f32::datum_type() {
        return Ok(None);
    }
    let (fa, fb) = (model.outlet_fact(node.inputs[0])?, model.outlet_fact(node.inputs[1])?);
    let Some(w) = fb.konst.clone() else { return Ok(None) };
    if fa.konst.is_some() || fa.datum_type != f32::datum_type() || w.datum_type() != f32::datum_type() {
        return Ok(None);
    }
    let Some(sa) = fa.shape.as_concrete().map(|s| s.to_vec()) else { return Ok(None) };
    let Some(sc) = model.outlet_fact(OutletId::new(id, 0))?.shape.as_concrete().map(|s| s.to_vec()) else { return Ok(None) };
    let sw = w.shape().to_vec();
    let (ra, rc) = (sa.len(), sc.len());
    if ra == 0 || rc == 0 || e.axes.input_count() != 2 || e.axes.output_count() != 1 {
        return Ok(None);
    }
    // (A position, W position) of each reduced axis; W position of n; (C, A) of leading axes.
    let (mut reduced, mut n_at, mut lead) = (vec![], None, vec![]);
    for axis in e.axes.iter_all_axes() {
        let (ia, ib, ic) = (&axis.inputs[0], &axis.inputs[1], &axis.outputs[0]);
        match (ia.as_slice(), ib.as_slice(), ic.as_slice()) {
            ([x], [y], []) => reduced.push((*x, *y)),
            ([], [y], [z]) if *z == rc - 1 && n_at.is_none() => n_at = Some(*y),
            ([x], [], [z]) => lead.push((*z, *x)),
            // An axis of size 1 in W present in all three (the compiled NNEF form keeps the
            // weight as `[1, K, N]`): W is broadcast along it, a leading axis of A and C.
            ([x], [y], [z]) if sw[*y] == 1 && sa[*x] == sc[*z] => lead.push((*z, *x)),
            ([x], [], []) if sa[*x] == 1 => {}
            ([], [], [z]) if sc[*z] == 1 => {}
            ([], [y], []) if sw[*y] == 1 => {}
            _ => return Ok(None),
        }
    }
    let Some(n_at) = n_at else { return Ok(None) };
    if reduced.is_empty() {
        return Ok(None);
    }
    reduced.sort();
    // Reduced axes: A's trailing ones, in W in the same order and adjacent, n beside them.
    let j = reduced.len();
    let a_trailing = reduced.iter().enumerate().all(|(i, &(x, _))| x == ra - j + i);
    let w_run = reduced.windows(2).all(|p| p[1].1 == p[0].1 + 1);
    let (w_first, w_last) = (reduced[0].1, reduced[j - 1].1);
    let k_first = match n_at {
        y if y == w_last + 1 => true,
        y if y + 1 == w_first => false,
        _ => return Ok(None),
    };
    // Every W axis is a reduced one, n, or of size 1 (then the run must still be adjacent).
    let w_axes_ok = (0..sw.len()).all(|y| y == n_at || reduced.iter().any(|r| r.1 == y) || sw[y] == 1);
    if !a_trailing || !w_run || !w_axes_ok {
        return Ok(None);
    }
    let k: usize = reduced.iter().map(|&(x, _)| sa[x]).product();
    let n = sw[n_at];
    if sc[rc - 1] != n || k == 0 || n == 0 {
        return Ok(None);
    }
    let w2 = w.clone().into_tensor().into_shape(&if k_first { [k, n] } else { [n, k] })?;
    // Rows: identity when C's leading axes are A's leading ones in order, size-1 axes aside.
    lead.sort();
    let a_lead: Vec<usize> = (0..ra - j).filter(|&x| sa[x] != 1).collect();
    let c_lead: Vec<usize> = lead.iter().filter(|&&(_, x)| sa[x] != 1).map(|&(_, x)| x).collect();
    if c_lead.len() != a_lead.len() {
        return Ok(None);
    }
    if c_lead == a_lead {
        return Ok(Some((w2, k_first, if sa.last() == Some(&k) && sc.len() == sa.len() { None } else { Some(RowMap::identity(&sa, &sc, k, n)?) })));
    }
    // A's row stride of each C leading axis (0 for C's size-1 axes that A lacks).
    let mut a_row_stride = vec![0usize; ra - j];
    let mut acc = 1usize;
    for x in (0..ra - j).rev() {
        a_row_stride[x] = acc;
        acc *= sa[x];
    }
    let c_rows: usize = sc[..rc - 1].iter().product();
    if c_rows > u32::MAX as usize || acc > u32::MAX as usize {
        return Ok(None);
    }
    let stride_of_c: Vec<(usize, usize)> = (0..rc - 1)
        .map(|z| (sc[z], lead.iter().find(|l| l.0 == z).map_or(0, |&(_, x)| a_row_stride[x])))
        .collect();
    let mut from = Vec::with_capacity(c_rows);
    for mut i in 0..c_rows {
        let mut off = 0;
        for &(d, st) in stride_of_c.iter().rev() {
            off += (i % d) * st;
            i /= d;
        }
        from.push(off as u32);
    }
    Ok(Some((w2, k_first, Some(RowMap { a_shape: sa.into(), c_shape: sc.into(), from: Arc::new(from) }))))
}

impl RowMap {
    /// Rows in order, only the shapes differing from `[..., K]` -> `[..., N]`.
    fn identity(sa: &[usize], sc: &[usize], k: usize, n: usize) -> TractResult<RowMap> {
        let rows = sa.iter().product::<usize>() / k;
        ensure!(sc.iter().product::<usize>() == rows * n, "Linear {sa:?} -> {sc:?}: row counts differ");
        Ok(RowMap { a_shape: sa.into(), c_shape: sc.into(), from: Arc::new((0..rows as u32).collect()) })
    }
}

/// The per-channel bias `Add` that is `node`'s only consumer: `(add node, N values)`.
fn following_bias(model: &TypedModel, node: usize, n: usize) -> TractResult<Option<(usize, Vec<f32>)>> {
    let out = OutletId::new(node, 0);
    let nd = &model.nodes[node];
    if nd.outputs.len() != 1 || nd.outputs[0].successors.len() != 1 || model.output_outlets()?.contains(&out) {
        return Ok(None);
    }
    let next = nd.outputs[0].successors[0].node;
    let add = &model.nodes[next];
    if !add.op_as::<TypedBinOp>().is_some_and(|op| op.1.is_none() && op.0.is::<Add>()) {
        return Ok(None);
    }
    let other = match add.inputs.as_slice() {
        [a, b] if *a == out => *b,
        [a, b] if *b == out => *a,
        _ => return Ok(None),
    };
    let Some(k) = model.outlet_fact(other)?.konst.clone() else { return Ok(None) };
    let shape = k.shape();
    if k.datum_type() != f32::datum_type() || k.len() != n || shape.last() != Some(&n) {
        return Ok(None);
    }
    if model.outlet_fact(OutletId::new(next, 0))?.shape != model.outlet_fact(out)?.shape {
        return Ok(None);
    }
    let v = k.to_plain_array_view::<f32>()?;
    Ok(Some((next, v.iter().copied().collect())))
}

/// The `GeluExact` that is `node`'s only consumer.
fn following_gelu(model: &TypedModel, node: usize) -> TractResult<Option<usize>> {
    let out = OutletId::new(node, 0);
    let nd = &model.nodes[node];
    if nd.outputs.len() != 1 || nd.outputs[0].successors.len() != 1 || model.output_outlets()?.contains(&out) {
        return Ok(None);
    }
    let next = nd.outputs[0].successors[0].node;
    let is_gelu = model.nodes[next].op_as::<ElementWiseOp>().is_some_and(|ew| ew.0.is::<GeluExact>() && ew.1.is_none());
    Ok(is_gelu.then_some(next))
}

/// Replace, in a decluttered model, every f32 Linear layer (see [`linear_of`]) by a
/// [`PackedLinear`] for `backend` (or this host's, [`Backend::detect`]), with the bias `Add`
/// that follows folded in. Returns how many were replaced (0 where no backend runs here).
pub fn accelerate_linear(model: &mut TypedModel, backend: Option<Backend>) -> TractResult<usize> {
    let Some(backend) = backend.or_else(Backend::detect) else { return Ok(0) };
    let mut replaced = 0;
    for id in 0..model.nodes.len() {
        let Some((w, k_first, rows)) = linear_of(model, id)? else {
            // F2M_DEBUG_LINEAR=1: which `EinSum`s stay tract's, and why not (at load).
            if std::env::var_os("F2M_DEBUG_LINEAR").is_some() {
                if let Some(e) = model.nodes[id].op_as::<EinSum>() {
                    let n = &model.nodes[id];
                    eprintln!("not linear: {} {} {:?}", n.name, e.axes, n.inputs.iter().map(|i| model.outlet_fact(*i).map(|f| format!("{:?} konst {}", f.shape, f.konst.is_some()))).collect::<Vec<_>>());
                }
            }
            continue;
        };
        let n = if k_first { w.shape()[1] } else { w.shape()[0] };
        let bias = following_bias(model, id, n)?;
        let mut op = PackedLinear::new(backend, &w, k_first, bias.as_ref().map(|(_, b)| b.as_slice()))?;
        if let Some(map) = rows {
            op = op.with_rows(map);
        }
        let mut end = bias.as_ref().map_or(id, |(add, _)| *add);
        if let (Some(g), Some(form)) = (following_gelu(model, end)?, ErfForm::of_tracts()) {
            op = op.with_gelu(form);
            end = g;
        }
        let mut patch = TypedModelPatch::default();
        let x = patch.tap_model(model, model.nodes[id].inputs[0])?;
        let y = patch.wire_node(model.nodes[id].name.clone(), op, &[x])?;
        patch.shunt_outside(model, OutletId::new(end, 0), y[0])?;
        patch.apply(model)?;
        replaced += 1;
    }
    if replaced > 0 {
        model.compact()?;
    }
    Ok(replaced)
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    //! The two x86 kernel families. Each tile's sums live in registers (`[[V; P]; R]`,
    //! unrolled: `R` and `P` are constants); the panel row is `P` vector loads, each A
    //! element one broadcast.
    use std::arch::x86_64::*;

    /// One SIMD register of f32 lanes and the operations a tile needs.
    trait Lanes: Copy {
        const W: usize;
        unsafe fn zero() -> Self;
        unsafe fn load(p: *const f32) -> Self;
        unsafe fn splat(p: *const f32) -> Self;
        unsafe fn fma(a: Self, b: Self, c: Self) -> Self;
        unsafe fn add(a: Self, b: Self) -> Self;
        unsafe fn sub(a: Self, b: Self) -> Self;
        unsafe fn mul(a: Self, b: Self) -> Self;
        unsafe fn div(a: Self, b: Self) -> Self;
        unsafe fn set(x: f32) -> Self;
        /// `|self|`, and `mag` with `self`'s sign.
        unsafe fn abs(self) -> Self;
        unsafe fn with_sign_of(mag: Self, x: Self) -> Self;
        unsafe fn store(self, p: *mut f32);
    }

    use super::ErfForm;

    /// tract-linalg's f32 erf, lane-wise, the same operations in the same order as its
    /// kernel of form `F` (0: [`ErfForm::Avx512`], 1: [`ErfForm::Fma`], 2:
    /// [`ErfForm::Portable`]).
    #[inline(always)]
    #[allow(clippy::excessive_precision)] // tract-linalg's constants, as written there
    unsafe fn erf<V: Lanes, const F: u8>(x: V) -> V {
        const A: [f32; 6] = [0.0705230784, 0.0422820123, 0.0092705272, 0.0001520143, 0.0002765672, 0.0000430638];
        unsafe {
            let abs = x.abs();
            let p = match F {
                0 | 1 => {
                    let mut y = V::set(A[5]);
                    for a in [A[4], A[3], A[2], A[1], A[0]] {
                        y = V::fma(y, abs, V::set(a));
                    }
                    if F == 0 { V::add(V::mul(y, abs), V::set(1.0)) } else { V::fma(y, abs, V::set(1.0)) }
                }
                _ => {
                    let mut y = V::mul(V::set(A[5]), abs);
                    for a in [A[4], A[3], A[2], A[1], A[0]] {
                        y = V::mul(V::add(V::set(a), y), abs);
                    }
                    V::add(y, V::set(1.0))
                }
            };
            let p2 = V::mul(p, p);
            let p4 = V::mul(p2, p2);
            let p8 = V::mul(p4, p4);
            let p16 = V::mul(p8, p8);
            let y = V::sub(V::set(1.0), V::div(V::set(1.0), p16));
            V::with_sign_of(y, x)
        }
    }

    /// tract's `GeluExact`: `(x * 0.5) * (erf(x * (1 / sqrt 2)) + 1)`.
    #[inline(always)]
    unsafe fn gelu<V: Lanes, const F: u8>(x: V) -> V {
        unsafe {
            let e = erf::<V, F>(V::mul(x, V::set(std::f32::consts::SQRT_2.recip())));
            V::mul(V::mul(x, V::set(0.5)), V::add(e, V::set(1.0)))
        }
    }

    #[derive(Clone, Copy)]
    struct Z(__m512);
    impl Lanes for Z {
        const W: usize = 16;
        #[inline]
        #[target_feature(enable = "avx512f")]
        unsafe fn zero() -> Self {
            Z(_mm512_setzero_ps())
        }
        #[inline]
        #[target_feature(enable = "avx512f")]
        unsafe fn load(p: *const f32) -> Self {
            Z(unsafe { _mm512_loadu_ps(p) })
        }
        #[inline]
        #[target_feature(enable = "avx512f")]
        unsafe fn splat(p: *const f32) -> Self {
            Z(_mm512_set1_ps(unsafe { *p }))
        }
        #[inline]
        #[target_feature(enable = "avx512f")]
        unsafe fn fma(a: Self, b: Self, c: Self) -> Self {
            Z(_mm512_fmadd_ps(a.0, b.0, c.0))
        }
        #[inline]
        #[target_feature(enable = "avx512f")]
        unsafe fn add(a: Self, b: Self) -> Self {
            Z(_mm512_add_ps(a.0, b.0))
        }
        #[inline]
        #[target_feature(enable = "avx512f")]
        unsafe fn sub(a: Self, b: Self) -> Self {
            Z(_mm512_sub_ps(a.0, b.0))
        }
        #[inline]
        #[target_feature(enable = "avx512f")]
        unsafe fn mul(a: Self, b: Self) -> Self {
            Z(_mm512_mul_ps(a.0, b.0))
        }
        #[inline]
        #[target_feature(enable = "avx512f")]
        unsafe fn div(a: Self, b: Self) -> Self {
            Z(_mm512_div_ps(a.0, b.0))
        }
        #[inline]
        #[target_feature(enable = "avx512f")]
        unsafe fn set(x: f32) -> Self {
            Z(_mm512_set1_ps(x))
        }
        #[inline]
        #[target_feature(enable = "avx512f")]
        unsafe fn abs(self) -> Self {
            Z(_mm512_castsi512_ps(_mm512_andnot_si512(_mm512_set1_epi32(i32::MIN), _mm512_castps_si512(self.0))))
        }
        #[inline]
        #[target_feature(enable = "avx512f")]
        unsafe fn with_sign_of(mag: Self, x: Self) -> Self {
            let sign = _mm512_set1_epi32(i32::MIN);
            let (m, x) = (_mm512_castps_si512(mag.0), _mm512_castps_si512(x.0));
            Z(_mm512_castsi512_ps(_mm512_or_si512(_mm512_andnot_si512(sign, m), _mm512_and_si512(sign, x))))
        }
        #[inline]
        #[target_feature(enable = "avx512f")]
        unsafe fn store(self, p: *mut f32) {
            unsafe { _mm512_storeu_ps(p, self.0) }
        }
    }

    #[derive(Clone, Copy)]
    struct Y(__m256);
    impl Lanes for Y {
        const W: usize = 8;
        #[inline]
        #[target_feature(enable = "avx2,fma")]
        unsafe fn zero() -> Self {
            Y(_mm256_setzero_ps())
        }
        #[inline]
        #[target_feature(enable = "avx2,fma")]
        unsafe fn load(p: *const f32) -> Self {
            Y(unsafe { _mm256_loadu_ps(p) })
        }
        #[inline]
        #[target_feature(enable = "avx2,fma")]
        unsafe fn splat(p: *const f32) -> Self {
            Y(unsafe { _mm256_broadcast_ss(&*p) })
        }
        #[inline]
        #[target_feature(enable = "avx2,fma")]
        unsafe fn fma(a: Self, b: Self, c: Self) -> Self {
            Y(_mm256_fmadd_ps(a.0, b.0, c.0))
        }
        #[inline]
        #[target_feature(enable = "avx2,fma")]
        unsafe fn add(a: Self, b: Self) -> Self {
            Y(_mm256_add_ps(a.0, b.0))
        }
        #[inline]
        #[target_feature(enable = "avx2,fma")]
        unsafe fn sub(a: Self, b: Self) -> Self {
            Y(_mm256_sub_ps(a.0, b.0))
        }
        #[inline]
        #[target_feature(enable = "avx2,fma")]
        unsafe fn mul(a: Self, b: Self) -> Self {
            Y(_mm256_mul_ps(a.0, b.0))
        }
        #[inline]
        #[target_feature(enable = "avx2,fma")]
        unsafe fn div(a: Self, b: Self) -> Self {
            Y(_mm256_div_ps(a.0, b.0))
        }
        #[inline]
        #[target_feature(enable = "avx2,fma")]
        unsafe fn set(x: f32) -> Self {
            Y(_mm256_set1_ps(x))
        }
        #[inline]
        #[target_feature(enable = "avx2,fma")]
        unsafe fn abs(self) -> Self {
            Y(_mm256_andnot_ps(_mm256_set1_ps(-0.0), self.0))
        }
        #[inline]
        #[target_feature(enable = "avx2,fma")]
        unsafe fn with_sign_of(mag: Self, x: Self) -> Self {
            let sign = _mm256_set1_ps(-0.0);
            Y(_mm256_or_ps(_mm256_andnot_ps(sign, mag.0), _mm256_and_ps(sign, x.0)))
        }
        #[inline]
        #[target_feature(enable = "avx2,fma")]
        unsafe fn store(self, p: *mut f32) {
            unsafe { _mm256_storeu_ps(p, self.0) }
        }
    }

    /// One `R x (P * W)` tile: rows `a[r][..k]`, panel `bp` (`k` rows of
    /// `P * W`), bias `bias` (`P * W`), written to `c[r * ldc ..][..P * W]`.
    #[inline(always)]
    unsafe fn tile<V: Lanes, const R: usize, const P: usize>(
        a: &[*const f32; 8],
        bp: *const f32,
        ldb: usize,
        k: usize,
        bias: *const f32,
        gelu_after: Option<ErfForm>,
        c: *mut f32,
        ldc: usize,
    ) {
        unsafe {
            let mut acc = [[V::zero(); P]; R];
            for kk in 0..k {
                let row = bp.add(kk * ldb);
                let mut b = [V::zero(); P];
                for (p, bv) in b.iter_mut().enumerate() {
                    *bv = V::load(row.add(p * V::W));
                }
                for (r, acc_r) in acc.iter_mut().enumerate() {
                    let x = V::splat(a[r].add(kk));
                    for p in 0..P {
                        acc_r[p] = V::fma(x, b[p], acc_r[p]);
                    }
                }
            }
            let mut bv = [V::zero(); P];
            for (p, b) in bv.iter_mut().enumerate() {
                *b = V::load(bias.add(p * V::W));
            }
            for (r, acc_r) in acc.iter().enumerate() {
                for (p, v) in acc_r.iter().enumerate() {
                    V::add(*v, bv[p]).store(c.add(r * ldc + p * V::W));
                }
            }
            // GELU over the tile just stored (still in L1), as a loop of its own: folded into
            // the loop above, the compiler keeps the sums in memory through the reduction.
            macro_rules! gelu_tile {
                ($form:literal) => {
                    for r in 0..R {
                        for p in 0..P {
                            let at = c.add(r * ldc + p * V::W);
                            gelu::<V, $form>(V::load(at)).store(at);
                        }
                    }
                };
            }
            match gelu_after {
                None => {}
                Some(ErfForm::Avx512) => gelu_tile!(0),
                Some(ErfForm::Fma) => gelu_tile!(1),
                Some(ErfForm::Portable) => gelu_tile!(2),
            }
        }
    }

    /// All of `c = a W + b`: row blocks of `MR` (outer, so a block of A stays in L1 while the
    /// panels stream past), panels of `NR` columns (inner); the last panel, when `n` is not
    /// a multiple of `NR`, goes through a stack tile and only its `n` columns are copied.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    unsafe fn gemm<V: Lanes, const MR: usize, const P: usize>(a: &[f32], from: Option<&[u32]>, rows: usize, k: usize, n: usize, packed: &[f32], bias: &[f32], gelu_after: Option<ErfForm>, c: *mut f32, panels: std::ops::Range<usize>) {
        let nr = P * V::W;
        let all = n.div_ceil(nr);
        debug_assert!(from.is_some_and(|f| f.len() == rows && f.iter().all(|&r| (r as usize + 1) * k <= a.len())) || a.len() >= rows * k);
        debug_assert!(packed.len() >= all * k * nr && bias.len() >= all * nr && panels.end <= all);
        if panels.start >= panels.end {
            return;
        }
        // Columns `panels.start * nr ..` of every row, `cols` of them; C's rows keep stride `n`.
        let (p0, cols) = (panels.start, n.min(panels.end * nr) - panels.start * nr);
        // SAFETY: the caller checked the lengths: rows of A (in order or through `from`), the
        // packed panels and bias, and promised C's `rows x n` (these columns its own).
        unsafe { gemm_ptr::<V, MR, P>(a.as_ptr(), k, from, rows, k, cols, packed.as_ptr().add(p0 * k * nr), nr, bias.as_ptr().add(p0 * nr), gelu_after, c.add(p0 * nr), n) }
    }

    /// [`gemm`] on pointers and row strides: A's row `i` at `a + from[i] * lda` (or
    /// `i * lda`), C's at `c + i * ldc`; row `kk` of panel `p` of B at
    /// `packed + (p * k + kk) * ldb` (`ldb = P * W` for packed panels; a single panel read in
    /// place, `n <= P * W`, may have any row stride).
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    unsafe fn gemm_ptr<V: Lanes, const MR: usize, const P: usize>(
        a: *const f32,
        lda: usize,
        from: Option<&[u32]>,
        rows: usize,
        k: usize,
        n: usize,
        packed: *const f32,
        ldb: usize,
        bias: *const f32,
        gelu_after: Option<ErfForm>,
        c: *mut f32,
        ldc: usize,
    ) {
        let nr = P * V::W;
        let panels = n.div_ceil(nr);
        let mut spill = [0f32; 8 * 32];
        debug_assert!(MR * nr <= spill.len());
        // Panels in groups that stay in L2 while every row block passes them; without the
        // groups a weight larger than L2 (the authors' graph: 4 to 16 MB) streamed from L3
        // once per 6 or 8 rows, and two threads shared that bandwidth.
        let group = (panel_budget() / (k * ldb * 4).max(1)).clamp(1, panels.max(1));
        let mut p0 = 0;
        while p0 < panels {
        let p1 = (p0 + group).min(panels);
        let mut r0 = 0;
        while r0 < rows {
            let mr = MR.min(rows - r0);
            for p in p0..p1 {
                let cols = nr.min(n - p * nr);
                // SAFETY: in bounds by the caller's promise: rows r0..r0 + mr of A and C,
                // panel p of the packed weights and bias, columns p * nr .. + cols.
                unsafe {
                    let mut ap = [a; 8];
                    for (r, q) in ap.iter_mut().enumerate().take(mr) {
                        let src = from.map_or(r0 + r, |f| f[r0 + r] as usize);
                        *q = a.add(src * lda);
                    }
                    let ap = &ap;
                    let bp = packed.add(p * k * ldb);
                    let bi = bias.add(p * nr);
                    let (dst, ld) = if cols == nr { (c.add(r0 * ldc + p * nr), ldc) } else { (spill.as_mut_ptr(), nr) };
                    macro_rules! rows {
                        ($($r:literal)*) => {
                            match mr {
                                $($r => tile::<V, $r, P>(ap, bp, ldb, k, bi, gelu_after, dst, ld),)*
                                _ => unreachable!(),
                            }
                        };
                    }
                    if mr == MR {
                        tile::<V, MR, P>(ap, bp, ldb, k, bi, gelu_after, dst, ld);
                    } else {
                        rows!(1 2 3 4 5 6 7);
                    }
                    if cols != nr {
                        for r in 0..mr {
                            std::ptr::copy_nonoverlapping(spill.as_ptr().add(r * nr), c.add((r0 + r) * ldc + p * nr), cols);
                        }
                    }
                }
            }
            r0 += mr;
        }
        p0 = p1;
        }
    }

    /// Bytes of packed weight panels a row block sweeps before the next row block
    /// (`F2M_LINEAR_PANEL_BYTES` overrides it, for measuring): about half of the smallest
    /// L2 of the x86 hosts measured (Zen 3: 512 KiB a core).
    fn panel_budget() -> usize {
        static B: std::sync::OnceLock<usize> = std::sync::OnceLock::new();
        *B.get_or_init(|| std::env::var("F2M_LINEAR_PANEL_BYTES").ok().and_then(|v| v.parse().ok()).unwrap_or(256 * 1024))
    }

    /// `C = A B^T` for a small product of two computed operands (attention's `Q K^T`): B
    /// given as `n x k` (row stride `ldb`, unit element stride), packed here into
    /// `scratch` as panels of `P * W` columns (zero-padded), then [`gemm_ptr`].
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    unsafe fn small_bt<V: Lanes, const MR: usize, const P: usize>(a: *const f32, lda: usize, m: usize, k: usize, b: *const f32, ldb: usize, n: usize, c: *mut f32, ldc: usize, scratch: &mut Vec<f32>) {
        let nr = P * V::W;
        let panels = n.div_ceil(nr);
        let len = panels * k * nr + panels * nr;
        if scratch.len() < len {
            scratch.resize(len, 0.0);
        }
        let (packed, bias) = scratch[..len].split_at_mut(panels * k * nr);
        bias.fill(0.0);
        for p in 0..panels {
            let panel = &mut packed[p * k * nr..(p + 1) * k * nr];
            let cols = nr.min(n - p * nr);
            for kk in 0..k {
                let row = &mut panel[kk * nr..(kk + 1) * nr];
                for (j, v) in row.iter_mut().enumerate() {
                    // SAFETY: B's row p * nr + j < n, element kk < k (the caller's promise).
                    *v = if j < cols { unsafe { *b.add((p * nr + j) * ldb + kk) } } else { 0.0 };
                }
            }
        }
        // SAFETY: as the caller promised for A and C; the panels and bias were just written.
        unsafe { gemm_ptr::<V, MR, P>(a, lda, None, m, k, n, packed.as_ptr(), nr, bias.as_ptr(), None, c, ldc) }
    }

    /// # Safety
    /// AVX-512F present; A, B (`n x k`) and C hold the rows (see [`small_bt`]).
    #[target_feature(enable = "avx512f")]
    #[allow(clippy::too_many_arguments)]
    pub unsafe fn small_bt_avx512(a: *const f32, lda: usize, m: usize, k: usize, b: *const f32, ldb: usize, n: usize, c: *mut f32, ldc: usize, scratch: &mut Vec<f32>) {
        unsafe { small_bt::<Z, 8, 2>(a, lda, m, k, b, ldb, n, c, ldc, scratch) }
    }

    /// # Safety
    /// AVX2 and FMA present; A, B (`n x k`) and C hold the rows (see [`small_bt`]).
    #[target_feature(enable = "avx2,fma")]
    #[allow(clippy::too_many_arguments)]
    pub unsafe fn small_bt_avx2(a: *const f32, lda: usize, m: usize, k: usize, b: *const f32, ldb: usize, n: usize, c: *mut f32, ldc: usize, scratch: &mut Vec<f32>) {
        unsafe { small_bt::<Y, 6, 2>(a, lda, m, k, b, ldb, n, c, ldc, scratch) }
    }

    /// `C = A B` for a small product of two computed operands (attention's `P V`): A `m x k`
    /// (row stride `lda`, unit element stride), B `k x (P * W)` (row stride `ldb`), C
    /// (row stride `ldc`): [`gemm_ptr`] with B's rows read in place as its one panel.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    unsafe fn small<V: Lanes, const MR: usize, const P: usize>(a: *const f32, lda: usize, m: usize, k: usize, b: *const f32, ldb: usize, c: *mut f32, ldc: usize) {
        let zero = [0f32; 32];
        // SAFETY: the caller checked A, B and C hold these rows; the bias is P * W <= 32 zeros.
        unsafe { gemm_ptr::<V, MR, P>(a, lda, None, m, k, P * V::W, b, ldb, zero.as_ptr(), None, c, ldc) }
    }

    /// # Safety
    /// AVX-512F present; `n` is 16 or 32; the slices hold the rows (see [`small`]).
    #[target_feature(enable = "avx512f")]
    pub unsafe fn small_avx512(a: *const f32, lda: usize, m: usize, k: usize, b: *const f32, ldb: usize, n: usize, c: *mut f32, ldc: usize) {
        unsafe {
            match n {
                16 => small::<Z, 8, 1>(a, lda, m, k, b, ldb, c, ldc),
                32 => small::<Z, 8, 2>(a, lda, m, k, b, ldb, c, ldc),
                _ => unreachable!(),
            }
        }
    }

    /// # Safety
    /// AVX2 and FMA present; `n` is 8 or 16; the slices hold the rows (see [`small`]).
    #[target_feature(enable = "avx2,fma")]
    pub unsafe fn small_avx2(a: *const f32, lda: usize, m: usize, k: usize, b: *const f32, ldb: usize, n: usize, c: *mut f32, ldc: usize) {
        unsafe {
            match n {
                8 => small::<Y, 6, 1>(a, lda, m, k, b, ldb, c, ldc),
                16 => small::<Y, 6, 2>(a, lda, m, k, b, ldb, c, ldc),
                _ => unreachable!(),
            }
        }
    }

    /// Panels `panels` of `c = a W + b` (`c`: `rows x n`, those columns).
    ///
    /// # Safety
    /// AVX-512F present; `packed` and `bias` packed for 32-column panels; `c` valid for
    /// `rows x n` and those columns written by no one else meanwhile.
    #[target_feature(enable = "avx512f")]
    #[allow(clippy::too_many_arguments)]
    pub unsafe fn gemm_avx512(a: &[f32], from: Option<&[u32]>, rows: usize, k: usize, n: usize, packed: &[f32], bias: &[f32], gelu_after: Option<ErfForm>, c: *mut f32, panels: std::ops::Range<usize>) {
        unsafe { gemm::<Z, 8, 2>(a, from, rows, k, n, packed, bias, gelu_after, c, panels) }
    }

    /// As [`gemm_avx512`], for AVX2 + FMA.
    ///
    /// # Safety
    /// AVX2 and FMA present; `packed` and `bias` packed for 16-column panels; `c` as for
    /// [`gemm_avx512`].
    #[target_feature(enable = "avx2,fma")]
    #[allow(clippy::too_many_arguments)]
    pub unsafe fn gemm_avx2(a: &[f32], from: Option<&[u32]>, rows: usize, k: usize, n: usize, packed: &[f32], bias: &[f32], gelu_after: Option<ErfForm>, c: *mut f32, panels: std::ops::Range<usize>) {
        unsafe { gemm::<Y, 6, 2>(a, from, rows, k, n, packed, bias, gelu_after, c, panels) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn backends() -> Vec<Backend> {
        let mut v = vec![];
        #[cfg(target_arch = "x86_64")]
        {
            if std::is_x86_feature_detected!("avx512f") {
                v.push(Backend::Avx512);
            }
            if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
                v.push(Backend::Avx2);
            }
        }
        v
    }

    /// A deterministic pseudo-random f32 in [-1, 1).
    fn rnd(state: &mut u64) -> f32 {
        *state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((*state >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
    }

    #[test]
    fn packed_linear_matches_a_double_precision_reference() {
        let mut s = 7u64;
        // Full tiles, row and column tails, K of 1, N below one panel, the graph's shapes.
        for &(rows, k, n) in &[(64, 128, 512), (13, 7, 33), (1, 1, 1), (9, 64, 24), (1024, 32, 96), (5, 3, 16), (16, 256, 17), (1, 256, 896)] {
            let a: Vec<f32> = (0..rows * k).map(|_| rnd(&mut s)).collect();
            let w: Vec<f32> = (0..k * n).map(|_| rnd(&mut s)).collect();
            let bias: Vec<f32> = (0..n).map(|_| rnd(&mut s)).collect();
            let wt = Tensor::from_shape(&[k, n], &w).unwrap();
            // The same weights given as [N, K].
            let wt_t = Tensor::from_shape(&[n, k], &(0..n * k).map(|i| w[(i % k) * n + i / k]).collect::<Vec<_>>()).unwrap();
            for backend in backends() {
                for (wm, k_first) in [(&wt, true), (&wt_t, false)] {
                    for with_bias in [true, false] {
                        let op = PackedLinear::new(backend, wm, k_first, with_bias.then_some(&bias[..])).unwrap();
                        let mut c = vec![f32::NAN; rows * n];
                        op.compute(&a, &mut c).unwrap();
                        for r in 0..rows {
                            for j in 0..n {
                                let want: f64 = (0..k).map(|i| a[r * k + i] as f64 * w[i * n + j] as f64).sum::<f64>() + if with_bias { bias[j] as f64 } else { 0.0 };
                                let bound = 1e-6 * (k as f64).sqrt() * 4.0 + 1e-6;
                                let got = c[r * n + j] as f64;
                                assert!((got - want).abs() <= bound, "{backend:?} {rows}x{k}x{n} bias {with_bias} k_first {k_first} [{r},{j}]: {got} vs {want}");
                            }
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn fused_gelu_is_bit_identical_to_tracts_gelu_exact_of_the_same_sums() {
        let mut s = 3u64;
        let (rows, k, n) = (19, 40, 70);
        let a: Vec<f32> = (0..rows * k).map(|_| 3.0 * rnd(&mut s)).collect();
        let w = Tensor::from_shape(&[k, n], &(0..k * n).map(|_| rnd(&mut s)).collect::<Vec<_>>()).unwrap();
        let bias: Vec<f32> = (0..n).map(|_| rnd(&mut s)).collect();
        let form = ErfForm::of_tracts().expect("tract's erf kernel here is one the runtime reproduces");
        println!("tract's erf here: {form:?}");
        for backend in backends() {
            let plain = PackedLinear::new(backend, &w, true, Some(&bias)).unwrap();
            let fused = plain.clone().with_gelu(form);
            let (mut c0, mut c1) = (vec![0f32; rows * n], vec![0f32; rows * n]);
            plain.compute(&a, &mut c0).unwrap();
            fused.compute(&a, &mut c1).unwrap();
            // tract's GeluExact on the unfused sums, plus edge cases (zeros, large magnitudes
            // where erf saturates, tiny values) through a 1 x 1 identity layer both ways.
            let edges = [0.0f32, -0.0, 8.0, -8.0, 1e-30, -1e-30, 0.5, -3.0];
            let one = Tensor::from_shape(&[1, 1], &[1.0f32]).unwrap();
            let ident = PackedLinear::new(backend, &one, true, None).unwrap();
            let (mut e0, mut e1) = (vec![0f32; edges.len()], vec![0f32; edges.len()]);
            ident.compute(&edges, &mut e0).unwrap();
            ident.clone().with_gelu(form).compute(&edges, &mut e1).unwrap();
            c0.extend_from_slice(&e0);
            c1.extend_from_slice(&e1);
            let mut t = Tensor::from_shape(&[c0.len()], &c0).unwrap();
            GeluExact {}.eval_in_place(&mut t, None).unwrap();
            let want = t.to_plain_array_view::<f32>().unwrap();
            for (i, (g, w)) in c1.iter().zip(want.iter()).enumerate() {
                assert_eq!(g.to_bits(), w.to_bits(), "{backend:?} element {i}: {g} vs tract's {w}");
            }
        }
    }

    /// Each erf form, scalar, as its tract kernel writes it.
    fn erf_scalar(x: f32, form: ErfForm) -> f32 {
        const A: [f32; 6] = [0.0705230784, 0.0422820123, 0.0092705272, 0.0001520143, 0.0002765672, 0.0000430638];
        let abs = x.abs();
        let p = match form {
            ErfForm::Avx512 | ErfForm::Fma => {
                let y = A[..5].iter().rev().fold(A[5], |y, &a| y.mul_add(abs, a));
                if form == ErfForm::Fma { y.mul_add(abs, 1.0) } else { y * abs + 1.0 }
            }
            ErfForm::Portable => A[..5].iter().rev().fold(A[5] * abs, |y, &a| (a + y) * abs) + 1.0,
        };
        let p4 = (p * p) * (p * p);
        let p16 = (p4 * p4) * (p4 * p4);
        (1.0 - 1.0 / p16).copysign(x)
    }

    /// Every form on every backend against its scalar statement: the forms the host's tract
    /// does not run are checked too (the AVX-512 form on an AVX2 host, and so on).
    #[test]
    fn every_erf_form_matches_its_scalar_statement_bit_for_bit() {
        let mut s = 5u64;
        let xs: Vec<f32> = (0..517).map(|i| if i < 500 { 5.0 * rnd(&mut s) } else { [0.0, -0.0, 1e-30, -1e-30, 8.0, -8.0, 30.0, -30.0, 0.5, -0.5, 3.5, -3.5, 1e-8, 2.0, -2.0, 4.0, -4.0][i - 500] }).collect();
        let one = Tensor::from_shape(&[1, 1], &[1.0f32]).unwrap();
        for backend in backends() {
            for form in [ErfForm::Avx512, ErfForm::Fma, ErfForm::Portable] {
                let ident = PackedLinear::new(backend, &one, true, None).unwrap().with_gelu(form);
                let mut got = vec![0f32; xs.len()];
                ident.compute(&xs, &mut got).unwrap();
                for (i, (&x, g)) in xs.iter().zip(&got).enumerate() {
                    // The layer's sum: `0 + x * 1` (-0 becomes +0), plus the zero bias.
                    let x = x.mul_add(1.0, 0.0) + 0.0;
                    let c = x * std::f32::consts::SQRT_2.recip();
                    let want = (x * 0.5) * (erf_scalar(c, form) + 1.0);
                    assert_eq!(g.to_bits(), want.to_bits(), "{backend:?} {form:?} element {i} (x = {x}): {g} vs {want}");
                }
            }
        }
    }

    #[test]
    fn wrong_sized_buffers_are_errors() {
        for backend in backends() {
            let w = Tensor::zero::<f32>(&[4, 5]).unwrap();
            let op = PackedLinear::new(backend, &w, true, None).unwrap();
            let err = op.compute(&[0.0; 7], &mut [0.0; 10]).unwrap_err().to_string();
            assert!(err.contains("K = 4"), "{err}");
            let err = op.compute(&[0.0; 8], &mut [0.0; 9]).unwrap_err().to_string();
            assert!(err.contains("N = 5"), "{err}");
            let err = PackedLinear::new(backend, &w, true, Some(&[0.0; 4])).unwrap_err().to_string();
            assert!(err.contains("4 values for 5"), "{err}");
        }
    }

    /// GFLOP/s of the kernels on the edge graph's shapes (`cargo test --release ... --
    /// --ignored linear_timing --nocapture`); a measurement, not a check.
    #[test]
    #[ignore]
    fn linear_timing() {
        let mut s = 1u64;
        for &(rows, k, n) in &[(1024, 32, 96), (1024, 32, 32), (1024, 32, 128), (1024, 128, 32), (256, 64, 192), (256, 64, 256), (256, 256, 64), (64, 128, 384), (64, 128, 128), (64, 128, 512), (64, 512, 128), (16, 256, 768), (1, 256, 896)] {
            let a: Vec<f32> = (0..rows * k).map(|_| rnd(&mut s)).collect();
            let w = Tensor::from_shape(&[k, n], &(0..k * n).map(|_| rnd(&mut s)).collect::<Vec<_>>()).unwrap();
            let mut c = vec![0f32; rows * n];
            for backend in backends() {
                let op = PackedLinear::new(backend, &w, true, None).unwrap();
                let reps = (2e8 / (rows * k * n) as f64).max(3.0) as usize;
                let mut best = f64::MAX;
                for _ in 0..5 {
                    let t = std::time::Instant::now();
                    for _ in 0..reps {
                        op.compute(&a, &mut c).unwrap();
                    }
                    best = best.min(t.elapsed().as_secs_f64() / reps as f64);
                }
                println!("{backend:?} {rows}x{k}x{n}: {:.1} us, {:.1} GFLOP/s", best * 1e6, 2.0 * (rows * k * n) as f64 / best / 1e9);
            }
        }
    }

    /// Two threads against one through `eval` (the pool split), on the authors' graph's
    /// shapes; a measurement, not a check.
    #[test]
    #[ignore]
    fn linear_thread_timing() {
        use tract_onnx::tract_core::tract_linalg::multithread::{multithread_tract_scope, Executor};
        let mut s = 1u64;
        let pool = Executor::MultiThread(std::sync::Arc::new(rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap()));
        for &(rows, k, n) in &[(3136, 96, 288), (3136, 96, 384), (3136, 384, 96), (784, 192, 768), (196, 384, 1536), (64, 128, 512)] {
            let a = Tensor::from_shape(&[rows, k], &(0..rows * k).map(|_| rnd(&mut s)).collect::<Vec<_>>()).unwrap();
            let w = Tensor::from_shape(&[k, n], &(0..k * n).map(|_| rnd(&mut s)).collect::<Vec<_>>()).unwrap();
            let op = PackedLinear::new(Backend::detect().unwrap(), &w, true, None).unwrap();
            let time = || {
                let mut best = f64::MAX;
                for _ in 0..20 {
                    let t = std::time::Instant::now();
                    let _ = op.apply(&a).unwrap();
                    best = best.min(t.elapsed().as_secs_f64());
                }
                best
            };
            let one = time();
            let two = multithread_tract_scope(pool.clone(), time);
            println!("{rows}x{k}x{n}: 1 thread {:.0} us, 2 threads {:.0} us ({:.2}x)", one * 1e6, two * 1e6, one / two);
        }
    }
}
