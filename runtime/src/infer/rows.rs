//! Short-row replacements for two of tract's ops, put into the optimised plan by
//! [`accelerate`].
//!
//! Window attention normalises many short rows: a softmax over the 16 keys of a 4 x 4
//! window (4,608 rows per inference of the edge graph) and a LayerNorm over 32 to 256
//! channels per token (1,344 rows before the third stage). tract 0.23 runs both row by
//! row through its vector kernels, paying a kernel dispatch, an alignment copy and a
//! tail per call (three calls a row for the softmax, two for the LayerNorm): on x86, where
//! tract has no batched softmax-rows kernel, the softmax alone took 10.7 % of an
//! inference and the LayerNorm 8.1 % (`tract_latency --profile`, `docs/performance.md`).
//!
//! The replacements work on the whole buffer at once: the row maxima subtracted in one
//! pass, tract's own vectorised `exp` kernel called once over every row together, the sums
//! and the scaling in a second pass; the LayerNorm's statistics in eight-lane accumulators
//! that the compiler turns into vector code (with AVX2 + FMA chosen at run time on x86).
//! Outputs agree with tract's within float rounding (tests below, and the graph-level
//! check in `tests/tests/compiled_graph.rs`).
//!
//! Both are stateless and allocate nothing: they work in place on the tensor they are
//! handed (tract hands over its own buffer when no other node reads it).

use tract_onnx::prelude::*;
use tract_onnx::tract_core::internal::*;
use tract_onnx::tract_core::ops::binary::{OptBinChain, TypedBinOp};
use tract_onnx::tract_core::ops::math::{Add, Mul};
use tract_onnx::tract_core::ops::nn::{LayerNorm, Softmax, SoftmaxKind};
use tract_onnx::tract_core::tract_linalg::BinOp;
use tract_onnx::tract_core::tract_linalg::reduce::MapReduce;
use tract_onnx::tract_core::tract_linalg::routines::Func;

/// How many nodes [`accelerate`] replaced.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct Accelerated {
    pub softmax: usize,
    pub layer_norm: usize,
    /// LayerNorms whose following per-channel `x * gamma + beta` was folded in.
    pub affine_folded: usize,
    /// Small batched matmuls (window attention) run as `SmallBatchMatMul`
    /// (`accelerate_einsums`, before codegen; not counted by [`accelerate`]).
    pub batch_matmul: usize,
    /// Broadcasting f32 `Add` / `Mul` run as `BroadcastBin` (`accelerate_broadcast`,
    /// after [`accelerate`]; not counted by it).
    pub broadcast: usize,
    /// Linear layers (a constant weight, with their bias) run as `PackedLinear`
    /// (`accelerate_linear`, before tract's codegen; not counted by [`accelerate`]).
    pub linear: usize,
}

/// Replace, in an optimised model, every f32 `Softmax` over one axis by [`RowSoftmax`]
/// and every f32 `LayerNorm` over the last axis by [`RowLayerNorm`], folding into it the
/// per-channel scale and shift that follows (tract keeps that as a separate
/// `OptBinChain(Mul+Add)` pass on the CPU). Anything else (several axes, other types,
/// a quantised softmax, a `LogSoftmax`, an affine LayerNorm of tract's own) is left as it
/// is.
pub fn accelerate(model: &mut TypedModel) -> TractResult<Accelerated> {
    let mut n = Accelerated::default();
    for id in 0..model.nodes.len() {
        let node = &model.nodes[id];
        if node.inputs.is_empty() {
            continue;
        }
        let fact = model.outlet_fact(node.inputs[0])?;
        if fact.datum_type != f32::datum_type() || fact.rank() == 0 {
            continue;
        }
        let rank = fact.rank();
        if let Some(sm) = node.op_as::<Softmax>() {
            if sm.axes.len() == 1 && sm.kind == SoftmaxKind::Softmax && sm.quant_output_dt.is_none() {
                let axis = sm.axes[0];
                model.nodes[id].op = Box::new(RowSoftmax { axis });
                n.softmax += 1;
            }
        } else if let Some(ln) = node.op_as::<LayerNorm>() {
            if let (Ok(eps), true) = (ln.eps.cast_to_scalar::<f32>(), ln.axis == rank - 1 && node.inputs.len() == 1) {
                let affine = following_affine(model, id)?;
                let op = RowLayerNorm { eps_bits: eps.to_bits(), affine: affine.as_ref().map(|a| (a.gamma.clone(), a.beta.clone())) };
                match affine {
                    Some(a) => {
                        let mut patch = TypedModelPatch::default();
                        let x = patch.tap_model(model, model.nodes[id].inputs[0])?;
                        let y = patch.wire_node(model.nodes[id].name.clone(), op, &[x])?;
                        patch.shunt_outside(model, OutletId::new(a.end, 0), y[0])?;
                        patch.apply(model)?;
                        n.affine_folded += 1;
                    }
                    None => model.nodes[id].op = Box::new(op),
                }
                n.layer_norm += 1;
            }
        }
    }
    if n.affine_folded > 0 {
        model.compact()?;
    }
    Ok(n)
}

/// A LayerNorm's only consumer when that is `x * gamma + beta` with constant `gamma` and
/// `beta` of one value per channel (the last axis): either tract's fused
/// `OptBinChain(Mul+Add)` or, where tract left them apart (large activations), a `Mul`
/// followed by an `Add` as separate nodes. `end` is the node whose output the folded
/// LayerNorm replaces.
struct Affine {
    end: usize,
    gamma: Arc<Tensor>,
    beta: Arc<Tensor>,
}

/// The only consumer of `node`'s single output, unless that output is a model output.
fn sole_successor(model: &TypedModel, node: usize) -> TractResult<Option<usize>> {
    let n = &model.nodes[node];
    let out = OutletId::new(node, 0);
    if n.outputs.len() != 1 || n.outputs[0].successors.len() != 1 || model.output_outlets()?.contains(&out) {
        return Ok(None);
    }
    Ok(Some(n.outputs[0].successors[0].node))
}

fn following_affine(model: &TypedModel, ln: usize) -> TractResult<Option<Affine>> {
    let out = OutletId::new(ln, 0);
    let Some(next) = sole_successor(model, ln)? else { return Ok(None) };
    let channels = model.outlet_fact(out)?.shape.last().and_then(|d| d.to_usize().ok());
    let per_channel = |o: OutletId| -> TractResult<Option<Arc<Tensor>>> {
        let f = model.outlet_fact(o)?;
        let Some(k) = f.konst.clone() else { return Ok(None) };
        let shape = k.shape();
        let ok = k.datum_type() == f32::datum_type()
            && Some(k.len()) == channels
            && shape.last().copied() == channels
            && shape[..shape.len().saturating_sub(1)].iter().all(|&d| d == 1);
        Ok(ok.then_some(k))
    };
    let next_node = &model.nodes[next];
    if let Some(chain) = next_node.op_as::<OptBinChain>() {
        let ops: Vec<BinOp> = chain.steps.iter().map(|s| s.linalg_op).collect();
        if ops != [BinOp::Mul, BinOp::Add] || next_node.inputs.len() != 3 || next_node.inputs[0] != out {
            return Ok(None);
        }
        return match (per_channel(next_node.inputs[1])?, per_channel(next_node.inputs[2])?) {
            (Some(gamma), Some(beta)) => Ok(Some(Affine { end: next, gamma, beta })),
            _ => Ok(None),
        };
    }
    // Separate nodes: Mul(x, gamma) then Add(., beta), either operand order.
    let other = |node: usize, of: OutletId| -> Option<OutletId> {
        let n = &model.nodes[node];
        match n.inputs.as_slice() {
            [a, b] if *a == of => Some(*b),
            [a, b] if *b == of => Some(*a),
            _ => None,
        }
    };
    let is = |node: usize, want: BinOp| {
        model.nodes[node].op_as::<TypedBinOp>().is_some_and(|op| {
            op.1.is_none()
                && match want {
                    BinOp::Mul => op.0.is::<Mul>(),
                    BinOp::Add => op.0.is::<Add>(),
                    _ => false,
                }
        })
    };
    if !is(next, BinOp::Mul) {
        return Ok(None);
    }
    let Some(g) = other(next, out) else { return Ok(None) };
    let Some(add) = sole_successor(model, next)? else { return Ok(None) };
    if !is(add, BinOp::Add) {
        return Ok(None);
    }
    let Some(b) = other(add, OutletId::new(next, 0)) else { return Ok(None) };
    // The result must keep the LayerNorm's shape (no broadcast growing it).
    if model.outlet_fact(OutletId::new(add, 0))?.shape != model.outlet_fact(out)?.shape {
        return Ok(None);
    }
    match (per_channel(g)?, per_channel(b)?) {
        (Some(gamma), Some(beta)) => Ok(Some(Affine { end: add, gamma, beta })),
        _ => Ok(None),
    }
}

/// The length of the last axis of a tensor tract handed over, checked contiguous.
fn row_len(t: &Tensor) -> TractResult<usize> {
    let row = *t.shape().last().context("row op on a scalar")?;
    ensure!(t.strides() == &*Tensor::natural_strides(t.shape()), "row op on a strided tensor");
    Ok(row)
}

/// Softmax over one axis of a contiguous f32 tensor.
#[derive(Debug, Clone, PartialEq, Eq, Hash, Default)]
pub struct RowSoftmax {
    pub axis: usize,
}

impl Op for RowSoftmax {
    fn name(&self) -> StaticName {
        "F2mRowSoftmax".into()
    }
    fn info(&self) -> TractResult<Vec<String>> {
        Ok(vec![format!("axis: {}", self.axis)])
    }
    op_as_typed_op!();
}

impl EvalOp for RowSoftmax {
    op_out_of_plan!();

    fn eval(&self, _ctx: &EvalContext, inputs: TVec<TValue>) -> TractResult<TVec<TValue>> {
        let input = args_1!(inputs);
        let mut t = input.into_tensor();
        row_len(&t)?;
        let shape = t.shape();
        ensure!(self.axis < shape.len(), "softmax axis {} of a rank-{} tensor", self.axis, shape.len());
        let (dim, inner) = (shape[self.axis], shape[self.axis + 1..].iter().product::<usize>());
        {
            let mut plain = t.try_as_plain_ram_mut()?;
            let data = plain.as_slice_mut::<f32>()?;
            if inner == 1 {
                // Rows split across tract's intra-op pool when one is set (`Engine::set_threads`).
                let exp = exp_kernel()?;
                let total = data.len();
                // About four passes over each row (max, exp, sum, scale).
                super::split::par_rows(data, dim, 1, 4 * total, |_, chunk| softmax_rows(chunk, dim, exp))?;
            } else {
                softmax_strided(data, dim, inner, exp_kernel()?)?;
            }
        }
        Ok(tvec!(t.into_tvalue()))
    }
}

impl TypedOp for RowSoftmax {
    fn output_facts(&self, inputs: &[&TypedFact]) -> TractResult<TVec<TypedFact>> {
        Ok(tvec!(inputs[0].without_value()))
    }
    as_op!();
}

/// LayerNorm over the last axis of a contiguous f32 tensor, with an optional per-channel
/// scale and shift (`gamma`, `beta`, one value per channel).
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct RowLayerNorm {
    eps_bits: u32,
    affine: Option<(Arc<Tensor>, Arc<Tensor>)>,
}

impl Op for RowLayerNorm {
    fn name(&self) -> StaticName {
        "F2mRowLayerNorm".into()
    }
    fn info(&self) -> TractResult<Vec<String>> {
        Ok(vec![format!("eps: {}, affine: {}", f32::from_bits(self.eps_bits), self.affine.is_some())])
    }
    op_as_typed_op!();
}

impl EvalOp for RowLayerNorm {
    op_out_of_plan!();

    fn eval(&self, _ctx: &EvalContext, inputs: TVec<TValue>) -> TractResult<TVec<TValue>> {
        let input = args_1!(inputs);
        let mut t = input.into_tensor();
        let row = row_len(&t)?;
        let eps = f32::from_bits(self.eps_bits);
        {
            let mut plain = t.try_as_plain_ram_mut()?;
            let data = plain.as_slice_mut::<f32>()?;
            let views = match &self.affine {
                Some((g, b)) => Some((g.to_plain_array_view::<f32>()?, b.to_plain_array_view::<f32>()?)),
                None => None,
            };
            let affine = match &views {
                Some((g, b)) => {
                    let (g, b) = (g.as_slice().context("gamma")?, b.as_slice().context("beta")?);
                    ensure!(g.len() == row && b.len() == row, "LayerNorm affine of {} / {} values for rows of {row}", g.len(), b.len());
                    Some((g, b))
                }
                None => None,
            };
            // Rows split across tract's intra-op pool when one is set (`Engine::set_threads`).
            let total = data.len();
            // About four passes over each row (mean, variance, normalise, affine).
            super::split::par_rows(data, row, 1, 4 * total, |_, chunk| {
                layer_norm_rows(chunk, row, eps, affine);
                Ok(())
            })?;
        }
        Ok(tvec!(t.into_tvalue()))
    }
}

impl TypedOp for RowLayerNorm {
    fn output_facts(&self, inputs: &[&TypedFact]) -> TractResult<TVec<TypedFact>> {
        Ok(tvec!(inputs[0].without_value()))
    }
    as_op!();
}

/// tract's `exp(x - max)`-and-sum kernel for this host, made once per process.
fn exp_kernel() -> TractResult<&'static dyn MapReduce<f32, f32>> {
    static KERNEL: std::sync::OnceLock<Option<Box<dyn MapReduce<f32, f32>>>> = std::sync::OnceLock::new();
    KERNEL
        .get_or_init(|| Func::Softmax2.map_reduce_f32().ok())
        .as_deref()
        .context("tract-linalg has no softmax kernel on this host")
}

/// In place: every `row`-long row of `data` becomes its softmax.
pub fn softmax_rows(data: &mut [f32], row: usize, exp: &dyn MapReduce<f32, f32>) -> TractResult<()> {
    ensure!(row > 0 && data.len() % row == 0, "softmax rows: {} values are not rows of {row}", data.len());
    for r in data.chunks_exact_mut(row) {
        let m = max_of(r);
        r.iter_mut().for_each(|x| *x -= m);
    }
    // Every value is now <= 0 relative to its own row's maximum: one kernel call computes
    // exp over all rows (its sum, over everything, is not needed).
    exp.run_with_params(data, 0.0)?;
    for r in data.chunks_exact_mut(row) {
        let inv = sum_of(r).recip();
        r.iter_mut().for_each(|x| *x *= inv);
    }
    Ok(())
}

/// In place: softmax along the middle axis of `data` seen as `[outer, dim, inner]`
/// (strided lanes; used for the few softmaxes over a leading axis, as the pooling head's).
pub fn softmax_strided(data: &mut [f32], dim: usize, inner: usize, exp: &dyn MapReduce<f32, f32>) -> TractResult<()> {
    let block = dim * inner;
    ensure!(block > 0 && data.len() % block == 0, "softmax: {} values are not blocks of {dim} x {inner}", data.len());
    for b in data.chunks_exact_mut(block) {
        for j in 0..inner {
            let m = (0..dim).map(|d| b[d * inner + j]).fold(f32::NEG_INFINITY, f32::max);
            (0..dim).for_each(|d| b[d * inner + j] -= m);
        }
    }
    exp.run_with_params(data, 0.0)?;
    for b in data.chunks_exact_mut(block) {
        for j in 0..inner {
            let inv = (0..dim).map(|d| b[d * inner + j]).sum::<f32>().recip();
            (0..dim).for_each(|d| b[d * inner + j] *= inv);
        }
    }
    Ok(())
}

/// In place: every `row`-long row of `data` normalised to zero mean and unit variance,
/// then scaled and shifted per channel by `affine` (`gamma`, `beta`, `row` values each).
pub fn layer_norm_rows(data: &mut [f32], row: usize, eps: f32, affine: Option<(&[f32], &[f32])>) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
            // SAFETY: the features this function was compiled for are present.
            unsafe { layer_norm_rows_avx2(data, row, eps, affine) };
            return;
        }
    }
    layer_norm_rows_generic(data, row, eps, affine);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn layer_norm_rows_avx2(data: &mut [f32], row: usize, eps: f32, affine: Option<(&[f32], &[f32])>) {
    layer_norm_rows_generic(data, row, eps, affine)
}

#[inline(always)]
fn layer_norm_rows_generic(data: &mut [f32], row: usize, eps: f32, affine: Option<(&[f32], &[f32])>) {
    if row == 0 {
        return;
    }
    let inv_n = 1.0 / row as f32;
    for r in data.chunks_exact_mut(row) {
        let mean = sum_of(r) * inv_n;
        let var = sq_dev_sum(r, mean) * inv_n;
        let inv = (var + eps).sqrt().recip();
        match affine {
            Some((g, b)) => r.iter_mut().zip(g).zip(b).for_each(|((x, g), b)| *x = (*x - mean) * inv * g + b),
            None => r.iter_mut().for_each(|x| *x = (*x - mean) * inv),
        }
    }
}

const LANES: usize = 8;

#[inline(always)]
fn max_of(r: &[f32]) -> f32 {
    let mut acc = [f32::NEG_INFINITY; LANES];
    let mut chunks = r.chunks_exact(LANES);
    for c in &mut chunks {
        for (a, x) in acc.iter_mut().zip(c) {
            *a = if *x > *a { *x } else { *a };
        }
    }
    let mut m = acc.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    for x in chunks.remainder() {
        m = m.max(*x);
    }
    m
}

#[inline(always)]
fn sum_of(r: &[f32]) -> f32 {
    let mut acc = [0.0f32; LANES];
    let mut chunks = r.chunks_exact(LANES);
    for c in &mut chunks {
        for (a, x) in acc.iter_mut().zip(c) {
            *a += *x;
        }
    }
    acc.iter().sum::<f32>() + chunks.remainder().iter().sum::<f32>()
}

#[inline(always)]
fn sq_dev_sum(r: &[f32], mean: f32) -> f32 {
    let mut acc = [0.0f32; LANES];
    let mut chunks = r.chunks_exact(LANES);
    for c in &mut chunks {
        for (a, x) in acc.iter_mut().zip(c) {
            let d = *x - mean;
            *a += d * d;
        }
    }
    acc.iter().sum::<f32>() + chunks.remainder().iter().map(|x| (x - mean) * (x - mean)).sum::<f32>()
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// `n` deterministic values in [-scale / 2, scale / 2) (xorshift), for the tests here and in `attn`.
    pub(crate) fn xorshift(n: usize, seed: u64, scale: f32) -> Vec<f32> {
        let mut s = seed;
        (0..n)
            .map(|_| {
                s ^= s << 13;
                s ^= s >> 7;
                s ^= s << 17;
                ((s >> 40) as f32 / (1u64 << 24) as f32 - 0.5) * scale
            })
            .collect()
    }

    fn max_rel(a: &[f32], b: &[f32]) -> f32 {
        a.iter().zip(b).map(|(x, y)| (x - y).abs() / y.abs().max(1e-6)).fold(0.0, f32::max)
    }

    #[test]
    fn softmax_rows_match_the_definition() {
        for row in [1usize, 3, 8, 16, 17, 64] {
            let x = xorshift(row * 37, row as u64 + 1, 30.0);
            let mut got = x.clone();
            softmax_rows(&mut got, row, exp_kernel().unwrap()).unwrap();
            let mut want = Vec::new();
            for r in x.chunks(row) {
                let m = r.iter().cloned().fold(f64::NEG_INFINITY, |a, b| a.max(b as f64));
                let e: Vec<f64> = r.iter().map(|v| (*v as f64 - m).exp()).collect();
                let s: f64 = e.iter().sum();
                want.extend(e.iter().map(|v| (v / s) as f32));
            }
            let err = got.iter().zip(&want).map(|(g, w)| (g - w).abs()).fold(0.0, f32::max);
            assert!(err < 2e-6, "row {row}: max abs error {err}");
            for r in got.chunks(row) {
                let s: f32 = r.iter().sum();
                assert!((s - 1.0).abs() < 1e-5, "row {row} sums to {s}");
            }
        }
    }

    #[test]
    fn softmax_rows_refuse_a_ragged_buffer() {
        let mut x = vec![0.0f32; 10];
        let err = softmax_rows(&mut x, 4, exp_kernel().unwrap()).unwrap_err();
        assert!(format!("{err}").contains("not rows of 4"), "{err}");
    }

    #[test]
    fn layer_norm_rows_match_the_definition() {
        for row in [1usize, 5, 32, 33, 128] {
            let x: Vec<f32> = xorshift(row * 19, row as u64 + 7, 8.0).iter().map(|v| v + 3.0).collect();
            let mut got = x.clone();
            layer_norm_rows(&mut got, row, 1e-5, None);
            let mut want = Vec::new();
            for r in x.chunks(row) {
                let n = row as f64;
                let mean = r.iter().map(|v| *v as f64).sum::<f64>() / n;
                let var = r.iter().map(|v| (*v as f64 - mean).powi(2)).sum::<f64>() / n;
                want.extend(r.iter().map(|v| ((*v as f64 - mean) / (var + 1e-5).sqrt()) as f32));
            }
            let err = got.iter().zip(&want).map(|(g, w)| (g - w).abs()).fold(0.0, f32::max);
            assert!(err < 1e-4, "row {row}: max abs error {err}");
        }
    }

    /// The replaced ops against tract's own on the same inputs, through whole plans:
    /// softmax over the last, a middle and the first axis, LayerNorm with and without the
    /// per-channel affine that follows it in the exported graphs.
    #[test]
    fn accelerated_plans_agree_with_tracts() {
        use tract_onnx::tract_core::ops::math::{add, mul};
        #[derive(Debug, Clone, Copy)]
        enum Case {
            Softmax(usize),
            Ln,
            LnAffine,
            LnAffineSeparate,
        }
        let cases = [
            (vec![4usize, 64, 16, 16], Case::Softmax(3)),
            (vec![4, 64, 24], Case::Softmax(1)),
            (vec![64, 24], Case::Softmax(0)),
            (vec![1, 1024, 32], Case::Ln),
            (vec![1, 1024, 32], Case::LnAffine),
            (vec![1, 64, 128], Case::LnAffine),
            // The Mul and the Add as separate nodes (as tract leaves them in the authors'
            // graph's first stages): the plan is run as wired, not fused by codegen.
            (vec![1, 3136, 128], Case::LnAffineSeparate),
        ];
        for (shape, case) in cases {
            let mut m = TypedModel::default();
            let x = m.add_source("x", f32::fact(&shape)).unwrap();
            let rank = shape.len();
            let c = shape[rank - 1];
            let y = match case {
                Case::Softmax(axis) => m.wire_node("sm", Softmax::new(tvec![axis], None, SoftmaxKind::Softmax), &[x]).unwrap(),
                Case::Ln | Case::LnAffine | Case::LnAffineSeparate => {
                    let y = m.wire_node("ln", LayerNorm { axis: rank - 1, eps: rctensor0(1e-5f32) }, &[x]).unwrap();
                    if let Case::LnAffine | Case::LnAffineSeparate = case {
                        let mut cshape = vec![1usize; rank];
                        cshape[rank - 1] = c;
                        let g = Tensor::from_shape(&cshape, &xorshift(c, 5, 2.0)).unwrap();
                        let b = Tensor::from_shape(&cshape, &xorshift(c, 6, 2.0)).unwrap();
                        let g = m.add_const("gamma", g).unwrap();
                        let b = m.add_const("beta", b).unwrap();
                        let y = m.wire_node("scale", mul(), &[y[0], g]).unwrap();
                        m.wire_node("shift", add(), &[y[0], b]).unwrap()
                    } else {
                        y
                    }
                }
            };
            m.select_output_outlets(&y).unwrap();
            let reference = m.clone().into_optimized().unwrap();
            let mut fast = if let Case::LnAffineSeparate = case { m } else { m.into_optimized().unwrap() };
            let n = accelerate(&mut fast).unwrap();
            let want_n = match case {
                Case::Softmax(_) => Accelerated { softmax: 1, ..Default::default() },
                Case::Ln => Accelerated { layer_norm: 1, ..Default::default() },
                Case::LnAffine | Case::LnAffineSeparate => Accelerated { layer_norm: 1, affine_folded: 1, ..Default::default() },
            };
            assert_eq!(n, want_n, "{shape:?} {case:?}");
            let n_in: usize = shape.iter().product();
            let input = Tensor::from_shape(&shape, &xorshift(n_in, 99, 12.0)).unwrap();
            let want = reference.into_runnable().unwrap().run(tvec![input.clone().into()]).unwrap();
            let got = fast.into_runnable().unwrap().run(tvec![input.into()]).unwrap();
            let (w, g) = (want[0].to_plain_array_view::<f32>().unwrap(), got[0].to_plain_array_view::<f32>().unwrap());
            let (w, g) = (w.as_slice().unwrap(), g.as_slice().unwrap());
            let abs = g.iter().zip(w).map(|(a, b)| (a - b).abs()).fold(0.0, f32::max);
            assert!(abs < 2e-5, "{shape:?} {case:?}: max abs {abs}, rel {}", max_rel(g, w));
        }
    }
}
