//! Window attention's small batched matmuls `Q K^T` and `softmax(.) V` (over 64, 32 or 16
//! windows of 16 tokens in the edge graph, 256 .. 4 of 49 in the authors'), computed by the
//! runtime instead of tract: [`accelerate_einsums`] replaces, in a decluttered model, every
//! f32 `EinSum` of two computed operands that is a batched matmul with a small per-batch
//! product, C running along the output's columns and B along them (`P V`) or, where the
//! runtime's register tiles run (`infer::linear`, x86), along the reduced axis (`Q K^T`),
//! by a [`SmallBatchMatMul`].
//!
//! tract runs each of these as a packing of both operands (one `OptMatMulPack` per
//! operand, per batch element) and one tiny 8 x 8 kernel tile loop per batch element:
//! for the edge graph's first stage, 0.55 ms per block for 1 M multiply-adds (about
//! 4 GFLOP/s; `tract_latency --profile`, F2M_PROFILE_NODES=1). Here a product runs on the
//! register tiles of `infer::linear`: `P V` reading V's rows in place (widths 16 and 32
//! with AVX-512F, 8 and 16 with AVX2), `Q K^T` packing K into panels in a per-thread
//! buffer first. Elsewhere each output row is one sum of B's rows scaled by A's entries,
//! broadcast multiply-adds the compiler vectorises. Like every tract op with a new shape,
//! it returns a freshly allocated output tensor.

use tract_onnx::prelude::*;
use tract_onnx::tract_core::internal::*;
use tract_onnx::tract_core::ops::einsum::EinSum;

/// Largest `m * n * k` of one batch element handed to [`SmallBatchMatMul`]; bigger ones
/// are tract's (its packed kernels win once a batch element has real tiles).
pub const MAX_MNK: usize = 64 * 64 * 64;

/// Where one axis of the matmul sits in A, B and C (`None`: absent there).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
struct Place {
    a: Option<usize>,
    b: Option<usize>,
    c: Option<usize>,
}

/// `C = A . B` batched: `batch` axes in all three, `m` in A and C, `n` in B and C, `k` in A
/// and B (summed). Operands are contiguous f32 tensors in any axis order.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct SmallBatchMatMul {
    batch: TVec<Place>,
    m: Place,
    n: Place,
    k: Place,
    c_rank: usize,
}

impl SmallBatchMatMul {
    /// The matmul an `EinSum` of operands shaped `sa`, `sb` describes, if it is a plain
    /// batched one: one `m`, `n`, `k` axis each, every other axis either a batch axis
    /// present in A, B and C or of size 1 wherever it appears (tract's ONNX import leaves
    /// those from the heads reshape; they are ignored).
    fn from_einsum(e: &EinSum, sa: &[usize], sb: &[usize]) -> Option<SmallBatchMatMul> {
        if e.q_params.is_some() || e.operating_dt != f32::datum_type() || e.axes.input_count() != 2 || e.axes.output_count() != 1 {
            return None;
        }
        let one = |v: &TVec<usize>| -> Option<Option<usize>> {
            match v.len() {
                0 => Some(None),
                1 => Some(Some(v[0])),
                _ => None,
            }
        };
        let (mut batch, mut m, mut n, mut k) = (tvec![], None, None, None);
        for axis in e.axes.iter_all_axes() {
            let p = Place { a: one(&axis.inputs[0])?, b: one(&axis.inputs[1])?, c: one(&axis.outputs[0])? };
            if p.a.is_none_or(|i| sa.get(i) == Some(&1)) && p.b.is_none_or(|i| sb.get(i) == Some(&1)) {
                continue;
            }
            match (p.a.is_some(), p.b.is_some(), p.c.is_some()) {
                (true, true, true) => batch.push(p),
                (true, false, true) if m.is_none() => m = Some(p),
                (false, true, true) if n.is_none() => n = Some(p),
                (true, true, false) if k.is_none() => k = Some(p),
                _ => return None,
            }
        }
        Some(SmallBatchMatMul { batch, m: m?, n: n?, k: k?, c_rank: e.axes.rank(InOut::Out(0)) })
    }
}

/// Replace, in a decluttered model, the small batched matmuls of two computed f32
/// operands (at least two batch elements, `m * n * k <=` [`MAX_MNK`], B and C running
/// along n: attention's `P V`) by [`SmallBatchMatMul`]. Returns how many were replaced.
pub fn accelerate_einsums(model: &mut TypedModel) -> TractResult<usize> {
    let mut n = 0;
    for id in 0..model.nodes.len() {
        let node = &model.nodes[id];
        let Some(e) = node.op_as::<EinSum>() else { continue };
        if node.inputs.len() != 2 {
            continue;
        }
        let (fa, fb) = (model.outlet_fact(node.inputs[0])?, model.outlet_fact(node.inputs[1])?);
        if fa.konst.is_some() || fb.konst.is_some() || fa.datum_type != f32::datum_type() || fb.datum_type != f32::datum_type() {
            continue;
        }
        let (Some(sa), Some(sb)) = (fa.shape.as_concrete(), fb.shape.as_concrete()) else { continue };
        let Some(op) = SmallBatchMatMul::from_einsum(e, sa, sb) else { continue };
        let dim = |p: Place| p.a.map(|i| sa[i]).or(p.b.map(|i| sb[i])).unwrap_or(1);
        let batch: usize = op.batch.iter().map(|p| dim(*p)).product();
        let batch_equal = op.batch.iter().all(|p| sa[p.a.unwrap_or(0)] == sb[p.b.unwrap_or(0)]);
        let mnk = dim(op.m) * dim(op.n) * dim(op.k);
        // Only where B's and C's rows run along n (`P V`): measured faster than tract
        // there (`attn_timing`), while tract's packed kernel wins for `Q K^T`.
        let cshape = op.c_shape(sa, sb)?;
        let unit = |shape: &[usize], i: Option<usize>| i.is_some_and(|i| shape[i + 1..].iter().all(|&d| d == 1));
        let rows_along_n = unit(sb, op.n.b) && unit(&cshape, op.n.c);
        // `Q K^T` (B's rows along k) where the runtime's register tiles run (B is packed per
        // product in L1; faster than tract's packing of both operands, `tract_latency
        // --profile`).
        let rows_along_k = super::linear::Backend::detect().is_some() && unit(sb, op.k.b) && unit(sa, op.k.a) && unit(&cshape, op.n.c);
        if batch >= 2 && batch_equal && mnk <= MAX_MNK && (rows_along_n || rows_along_k) {
            model.nodes[id].op = Box::new(op);
            n += 1;
        }
    }
    Ok(n)
}

impl Op for SmallBatchMatMul {
    fn name(&self) -> StaticName {
        "F2mSmallBatchMatMul".into()
    }
    op_as_typed_op!();
}

impl EvalOp for SmallBatchMatMul {
    op_out_of_plan!();

    fn eval(&self, _ctx: &EvalContext, inputs: TVec<TValue>) -> TractResult<TVec<TValue>> {
        let (a, b) = args_2!(inputs);
        let (sa, sb) = (a.shape(), b.shape());
        ensure!(a.strides() == &*Tensor::natural_strides(sa) && b.strides() == &*Tensor::natural_strides(sb));
        let (st_a, st_b) = (a.strides().to_vec(), b.strides().to_vec());
        let cshape = self.c_shape(sa, sb)?;
        let mut c = Tensor::zero::<f32>(&cshape)?;
        let st_c: TVec<isize> = c.strides().into();
        let av = a.to_plain_array_view::<f32>()?;
        let bv = b.to_plain_array_view::<f32>()?;
        let (av, bv) = (av.as_slice().context("A not contiguous")?, bv.as_slice().context("B not contiguous")?);
        let stride = |s: &[isize], i: Option<usize>| i.map(|i| s[i] as usize).unwrap_or(0);
        let dim = |p: Place| p.a.map(|i| sa[i]).or(p.b.map(|i| sb[i])).unwrap_or(1);
        let g = Geometry {
            m: dim(self.m),
            n: dim(self.n),
            k: dim(self.k),
            a_m: stride(&st_a, self.m.a),
            a_k: stride(&st_a, self.k.a),
            b_k: stride(&st_b, self.k.b),
            b_n: stride(&st_b, self.n.b),
            c_m: stride(&st_c, self.m.c),
            c_n: stride(&st_c, self.n.c),
        };
        // Batch elements in C's order (at most a handful of axes: windows, heads).
        let mut batch: TVec<(usize, usize, usize, usize)> = self
            .batch
            .iter()
            .map(|p| (dim(*p), stride(&st_a, p.a), stride(&st_b, p.b), stride(&st_c, p.c)))
            .collect();
        batch.sort_by_key(|&(_, _, _, sc)| std::cmp::Reverse(sc));
        let total: usize = batch.iter().map(|b| b.0).product();
        let block = g.m * g.n;
        // Element `bi`'s offsets in A, B and C, its index decomposed over `batch`.
        let offsets = |mut bi: usize| {
            let (mut oa, mut ob, mut oc) = (0, 0, 0);
            for &(d, sa, sb, sc) in batch.iter().rev() {
                let i = bi % d;
                bi /= d;
                oa += i * sa;
                ob += i * sb;
                oc += i * sc;
            }
            (oa, ob, oc)
        };
        // C holds one contiguous m x n block per batch element, in batch order, when the
        // batch axes lead it: then the elements split across tract's intra-op pool.
        let mut expect = block;
        let blocks = batch.iter().rev().all(|&(d, _, _, sc)| {
            let ok = sc == expect;
            expect *= d;
            ok
        }) && g.c_n == 1 && g.c_m == g.n;
        {
            let mut cp = c.try_as_plain_ram_mut()?;
            let cv = cp.as_slice_mut::<f32>()?;
            if blocks && block > 0 {
                let work = total * block * g.k;
                super::split::par_rows(cv, block, 1, work, |first, chunk| {
                    for (j, cb) in chunk.chunks_exact_mut(block).enumerate() {
                        let (oa, ob, _) = offsets(first + j);
                        matmul(&g, &av[oa..], &bv[ob..], cb);
                    }
                    Ok(())
                })?;
            } else if g.m > 0 && g.n > 0 {
                // C's batch elements interleave (e.g. heads inside tokens, `[B, N, heads, d]`,
                // where the graph's transpose was folded into the product): each element
                // still owns its own m rows of n, disjoint from every other element's, so
                // the elements split across the pool too, each writing only its rows.
                let len = cv.len();
                let last = |oc: usize| oc + (g.m - 1) * g.c_m + g.n;
                ensure!(total == 0 || last(offsets(total - 1).2) <= len, "P V output rows out of the C buffer");
                let c0 = SendPtr(cv.as_mut_ptr());
                let mut units = vec![(); total]; // zero-sized: no allocation
                let work = total * block * g.k;
                super::split::par_rows(&mut units, 1, 1, work, |first, chunk| {
                    for bi in first..first + chunk.len() {
                        let (oa, ob, oc) = offsets(bi);
                        ensure!(last(oc) <= len, "P V output rows out of the C buffer");
                        // SAFETY: element bi's m rows (stride c_m, n each) lie in C (checked)
                        // and are written by this element only (see below).
                        if g.b_n == 1 && g.a_k == 1 && unsafe { super::linear::small_matmul_into(&av[oa..], g.a_m, g.m, g.k, &bv[ob..], g.b_k, g.n, c0.at(oc), g.c_m) } {
                            continue;
                        }
                        // SAFETY: as above.
                        if g.b_k == 1 && g.a_k == 1 && unsafe { super::linear::small_matmul_bt_into(&av[oa..], g.a_m, g.m, g.k, &bv[ob..], g.b_n, g.n, c0.at(oc), g.c_m) } {
                            continue;
                        }
                        for i in 0..g.m {
                            // SAFETY: in bounds (checked above); row i of element bi is written
                            // by this element only (C's batch and m axes are distinct axes of
                            // a fresh natural-strided tensor, so no two (bi, i) share a row).
                            let cr = unsafe { std::slice::from_raw_parts_mut(c0.at(oc + i * g.c_m), g.n) };
                            let row = Geometry { m: 1, ..g };
                            matmul(&row, &av[oa + i * g.a_m..], &bv[ob..], cr);
                        }
                    }
                    Ok(())
                })?;
            }
        }
        Ok(tvec!(c.into_tvalue()))
    }
}

impl SmallBatchMatMul {
    fn c_shape(&self, sa: &[usize], sb: &[usize]) -> TractResult<TVec<usize>> {
        let mut s: TVec<usize> = tvec![1; self.c_rank];
        for p in self.batch.iter().chain([&self.m, &self.n]) {
            let d = p.a.map(|i| sa[i]).or(p.b.map(|i| sb[i])).context("axis in neither operand")?;
            if let (Some(i), Some(j)) = (p.a, p.b) {
                ensure!(sa[i] == sb[j], "batch axis of {} in A and {} in B", sa[i], sb[j]);
            }
            s[p.c.context("output axis")?] = d;
        }
        if let (Some(i), Some(j)) = (self.k.a, self.k.b) {
            ensure!(sa[i] == sb[j], "reduced axis of {} in A and {} in B", sa[i], sb[j]);
        }
        Ok(s)
    }
}

impl TypedOp for SmallBatchMatMul {
    fn output_facts(&self, inputs: &[&TypedFact]) -> TractResult<TVec<TypedFact>> {
        let (sa, sb) = (&inputs[0].shape, &inputs[1].shape);
        let mut s: TVec<TDim> = tvec![TDim::from(1); self.c_rank];
        for p in self.batch.iter().chain([&self.m, &self.n]) {
            let d = p.a.map(|i| sa[i].clone()).or(p.b.map(|i| sb[i].clone())).context("axis in neither operand")?;
            s[p.c.context("output axis")?] = d;
        }
        Ok(tvec!(f32::fact(s)))
    }
    as_op!();
}

/// One batch element's sizes and element strides.
/// C's base pointer, shared by the pool's workers (each writes only its own rows).
#[derive(Clone, Copy)]
struct SendPtr(*mut f32);
// SAFETY: used only to form disjoint row slices, one writer per row (see `eval`).
unsafe impl Send for SendPtr {}
unsafe impl Sync for SendPtr {}

impl SendPtr {
    /// # Safety
    /// `off` within the buffer the pointer came from.
    unsafe fn at(self, off: usize) -> *mut f32 {
        unsafe { self.0.add(off) }
    }
}

#[derive(Clone, Copy)]
struct Geometry {
    m: usize,
    n: usize,
    k: usize,
    a_m: usize,
    a_k: usize,
    b_k: usize,
    b_n: usize,
    c_m: usize,
    c_n: usize,
}

fn matmul(g: &Geometry, a: &[f32], b: &[f32], c: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
            // SAFETY: the features this function was compiled for are present.
            unsafe { matmul_avx2(g, a, b, c) };
            return;
        }
    }
    matmul_generic(g, a, b, c)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn matmul_avx2(g: &Geometry, a: &[f32], b: &[f32], c: &mut [f32]) {
    matmul_generic(g, a, b, c)
}

const LANES: usize = 8;

#[inline(always)]
fn matmul_generic(g: &Geometry, a: &[f32], b: &[f32], c: &mut [f32]) {
    let c_fits = g.m == 0 || (g.m - 1) * g.c_m + g.n <= c.len();
    if g.b_n == 1 && g.c_n == 1 && g.a_k == 1 && super::linear::small_matmul(a, g.a_m, g.m, g.k, b, g.b_k, g.n, c, g.c_m) {
        // Register tiles (`infer::linear`): the sums of a block of rows stay in registers.
    } else if g.b_k == 1 && g.c_n == 1 && g.a_k == 1 && c_fits
        // SAFETY: C's m rows of n at stride c_m lie in `c` (checked), borrowed exclusively.
        && unsafe { super::linear::small_matmul_bt_into(a, g.a_m, g.m, g.k, b, g.b_n, g.n, c.as_mut_ptr(), g.c_m) }
    {
        // `Q K^T`: B's rows along k, packed per product into panels, then the same tiles.
    } else if g.b_n == 1 && g.c_n == 1 {
        // B's and C's rows run along n: each output row is a sum of B's rows scaled by
        // A's entries, broadcast multiply-adds over whole rows. `c` arrives zeroed.
        for i in 0..g.m {
            let cr = &mut c[i * g.c_m..][..g.n];
            for kk in 0..g.k {
                axpy(cr, a[i * g.a_m + kk * g.a_k], &b[kk * g.b_k..][..g.n]);
            }
        }
    } else {
        // Not chosen by `accelerate_einsums`; exact for any layout.
        for i in 0..g.m {
            for j in 0..g.n {
                let mut s = 0.0f32;
                for kk in 0..g.k {
                    s += a[i * g.a_m + kk * g.a_k] * b[kk * g.b_k + j * g.b_n];
                }
                c[i * g.c_m + j * g.c_n] = s;
            }
        }
    }
}

/// `c += s * b` in eight-lane blocks (vectorised as such).
#[inline(always)]
fn axpy(c: &mut [f32], s: f32, b: &[f32]) {
    let mut cc = c.chunks_exact_mut(LANES);
    let mut bc = b.chunks_exact(LANES);
    for (c8, b8) in (&mut cc).zip(&mut bc) {
        for l in 0..LANES {
            c8[l] += s * b8[l];
        }
    }
    for (c, b) in cc.into_remainder().iter_mut().zip(bc.remainder()) {
        *c += s * b;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn values(n: usize, seed: u64) -> Vec<f32> {
        crate::infer::rows::tests::xorshift(n, seed, 1.0)
    }

    /// Not a check: the time of one stage-0 `Q K^T` and `P V` here and in tract
    /// (`cargo test --release -p f2m-runtime --lib attn_timing -- --ignored --nocapture`).
    #[test]
    #[ignore]
    fn attn_timing() {
        for (expr, sa, sb) in [("amk,ank->amn", vec![64usize, 16, 32], vec![64usize, 16, 32]), ("amk,akn->amn", vec![64, 16, 16], vec![64, 16, 32])] {
            for ours in [false, true] {
                let mut m = TypedModel::default();
                let a = m.add_source("a", f32::fact(&sa)).unwrap();
                let b = m.add_source("b", f32::fact(&sb)).unwrap();
                let y = m.wire_node("mm", EinSum::new(expr.parse().unwrap(), f32::datum_type()), &[a, b]).unwrap();
                m.select_output_outlets(&y).unwrap();
                m.declutter().unwrap();
                if ours && accelerate_einsums(&mut m).unwrap() == 0 {
                    println!("{expr}: left to tract");
                    continue;
                }
                m.optimize().unwrap();
                let plan = m.into_runnable().unwrap();
                let ta = Tensor::from_shape(&sa, &values(sa.iter().product(), 3)).unwrap().into_tvalue();
                let tb = Tensor::from_shape(&sb, &values(sb.iter().product(), 4)).unwrap().into_tvalue();
                let mut best = f64::INFINITY;
                for _ in 0..2000 {
                    let t = std::time::Instant::now();
                    plan.run(tvec![ta.clone(), tb.clone()]).unwrap();
                    best = best.min(t.elapsed().as_secs_f64() * 1e6);
                }
                println!("{expr} ours={ours}: best {best:.1} us");
            }
        }
    }

    /// Each layout against tract's own EinSum on the same operands: `P V` (B and C along
    /// n; with tract's size-1 axes; two batch axes; heads interleaved inside C's tokens, as
    /// in the authors' graph) replaced, and those left to tract: `Q K^T` (B along k), a
    /// transposed output, too big, a single batch element. Replaced ones also run on a
    /// two-thread pool (the rows split across it), with the same result.
    #[test]
    fn small_batched_matmuls_agree_with_tracts_einsum() {
        use tract_onnx::tract_core::tract_linalg::multithread::{multithread_tract_scope, Executor};
        // Who runs each product: tract, the runtime, or the runtime where its register tiles
        // run (`Q K^T`; tract's elsewhere).
        #[derive(Clone, Copy)]
        enum Who {
            Tract,
            Runtime,
            Tiles,
        }
        use Who::*;
        let cases: [(&str, Vec<usize>, Vec<usize>, Who); 11] = [
            // The authors' windows: 49 tokens (row tails of the register tiles), heads of 16.
            ("whij,whjc->whic", vec![8, 3, 49, 49], vec![8, 3, 49, 16], Runtime),
            ("whij,whjc->wihc", vec![64, 3, 16, 16], vec![64, 3, 16, 16], Runtime),
            // `Q K^T`: the runtime's where its register tiles run, else tract's.
            ("amdbk,ancbk->amn", vec![64, 16, 1, 1, 32], vec![64, 16, 1, 1, 32], Tiles),
            ("amk,akcbn->amn", vec![64, 16, 16], vec![64, 16, 1, 1, 32], Runtime),
            ("wik,wjk->wij", vec![64, 16, 32], vec![64, 16, 32], Tiles),
            ("whik,whjk->whij", vec![8, 3, 49, 16], vec![8, 3, 49, 16], Tiles),
            ("wij,wjc->wic", vec![64, 16, 16], vec![64, 16, 32], Runtime),
            ("whij,whjc->whic", vec![16, 2, 16, 16], vec![16, 2, 16, 32], Runtime),
            ("wik,wkj->wji", vec![8, 5, 7], vec![8, 7, 3], Tract),
            ("wik,wjk->wij", vec![4, 128, 128], vec![4, 128, 128], Tract),
            ("ik,jk->ij", vec![16, 32], vec![16, 32], Tract),
        ];
        for (expr, sa, sb, who) in cases {
            let replaced = match who {
                Tract => false,
                Runtime => true,
                Tiles => crate::infer::LinearBackend::detect().is_some(),
            };
            let mut m = TypedModel::default();
            let a = m.add_source("a", f32::fact(&sa)).unwrap();
            let b = m.add_source("b", f32::fact(&sb)).unwrap();
            let op = EinSum::new(expr.parse().unwrap(), f32::datum_type());
            let y = m.wire_node("mm", op, &[a, b]).unwrap();
            m.select_output_outlets(&y).unwrap();
            let reference = m.clone().into_optimized().unwrap();
            let mut fast = m;
            fast.declutter().unwrap();
            let n = accelerate_einsums(&mut fast).unwrap();
            assert_eq!(n == 1, replaced, "{expr} {sa:?} {sb:?}: replaced {n}");
            fast.optimize().unwrap();
            let ta = Tensor::from_shape(&sa, &values(sa.iter().product(), 3)).unwrap();
            let tb = Tensor::from_shape(&sb, &values(sb.iter().product(), 4)).unwrap();
            let inputs = tvec![ta.into_tvalue(), tb.into_tvalue()];
            let want = reference.into_runnable().unwrap().run(inputs.clone()).unwrap();
            let plan = fast.into_runnable().unwrap();
            let got = plan.run(inputs.clone()).unwrap();
            assert_eq!(want[0].shape(), got[0].shape(), "{expr}");
            let (w, g) = (want[0].to_plain_array_view::<f32>().unwrap(), got[0].to_plain_array_view::<f32>().unwrap());
            let err = w.iter().zip(g.iter()).map(|(a, b)| (a - b).abs()).fold(0.0, f32::max);
            assert!(err < 1e-5, "{expr}: max abs {err}");
            if replaced {
                let pooled = multithread_tract_scope(Executor::multithread(2), || plan.run(inputs)).unwrap();
                assert_eq!(got[0], pooled[0], "{expr}: two threads differ from one");
            }
        }
    }
}
