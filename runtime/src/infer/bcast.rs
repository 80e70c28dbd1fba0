//! A broadcasting f32 `Add` / `Mul` for the optimised plan, put in by
//! [`accelerate_broadcast`].
//!
//! tract 0.23 runs a binary op whose operands differ in shape (a bias of one value per
//! channel added after a reshape, the shifted-window mask `[windows, 1, N, N]` added to
//! the scores `[1, windows, heads, N, N]`, a position table added to the tokens) through
//! its generic broadcasting path, element by element with a multi-index per element, on
//! one thread. In the authors' graph those nodes took 24 % of an inference (35.6 of 150 ms,
//! `tract_latency /tmp/o.onnx --profile`, AVX-512 host) and in the edge graph 19 % (two
//! nodes, 0.75 of 3.9 ms).
//!
//! [`BroadcastBin`] walks the output as runs: the longest trailing block over which both
//! operands are laid out like the output (a contiguous run in each) or over which one
//! operand is laid out like the output and the other is constant (a run and a scalar).
//! Each run is a plain slice loop the compiler vectorises; the runs split across tract's
//! intra-op pool. It writes into the operand that already has the output's shape when
//! tract hands over its buffer (as [`super::RowSoftmax`] does), so it allocates nothing
//! then. Results are bit-identical to tract's: the same single f32 operation per element.

use tract_onnx::prelude::*;
use tract_onnx::tract_core::internal::*;
use tract_onnx::tract_core::ops::binary::TypedBinOp;
use tract_onnx::tract_core::ops::math::{Add, Mul};

/// Which operation a [`BroadcastBin`] runs (both are commutative, so the operand that
/// carries the output's shape can always be the one written).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Bin {
    Add,
    Mul,
}

impl Bin {
    #[inline(always)]
    fn apply(self, a: f32, b: f32) -> f32 {
        match self {
            Bin::Add => a + b,
            Bin::Mul => a * b,
        }
    }
}

/// Replace, in an optimised model, every f32 `Add` / `Mul` that tract left as a generic
/// broadcasting `TypedBinOp` (operands of different shapes, all dimensions known, one of
/// them the output's) by a
/// [`BroadcastBin`]. Same-shape operands (tract's own unicast kernels handle those) and
/// anything symbolic or of another type are left alone. Returns how many were replaced.
pub fn accelerate_broadcast(model: &mut TypedModel) -> TractResult<usize> {
    let mut n = 0;
    for id in 0..model.nodes.len() {
        let node = &model.nodes[id];
        let Some(op) = node.op_as::<TypedBinOp>() else { continue };
        let bin = if op.0.is::<Add>() {
            Bin::Add
        } else if op.0.is::<Mul>() {
            Bin::Mul
        } else {
            continue;
        };
        if op.1.is_some() || node.inputs.len() != 2 {
            continue;
        }
        let (fa, fb) = (model.outlet_fact(node.inputs[0])?, model.outlet_fact(node.inputs[1])?);
        let concrete = |f: &TypedFact| f.shape.as_concrete().map(|s| s.to_vec());
        let (Some(sa), Some(sb)) = (concrete(fa), concrete(fb)) else { continue };
        if fa.datum_type != f32::datum_type() || fb.datum_type != f32::datum_type() || sa == sb {
            continue;
        }
        // One operand must already have the output's shape (it is the one written). Shapes
        // are fixed, so the walk is planned here, once.
        let full = match broadcast_shape(&sa, &sb) {
            Some(out) if *out == *sa => 0,
            Some(out) if *out == *sb => 1,
            _ => continue,
        };
        let (out, other) = if full == 0 { (sa, sb) } else { (sb, sa) };
        let walk = Walk::plan(&out, &other);
        model.nodes[id].op = Box::new(BroadcastBin { bin, full, out: out.into(), other: other.into(), walk });
        n += 1;
    }
    Ok(n)
}

/// The broadcast (numpy / ONNX rules) of two shapes, or `None` where they do not broadcast.
fn broadcast_shape(a: &[usize], b: &[usize]) -> Option<TVec<usize>> {
    let rank = a.len().max(b.len());
    (0..rank)
        .map(|i| match (padded(a, rank, i), padded(b, rank, i)) {
            (x, y) if x == y => Some(x),
            (1, y) => Some(y),
            (x, 1) => Some(x),
            _ => None,
        })
        .collect()
}

/// Axis `i` of `s` with leading axes of size 1 added up to `rank`.
fn padded(s: &[usize], rank: usize, i: usize) -> usize {
    if i + s.len() >= rank { s[i + s.len() - rank] } else { 1 }
}

/// How the output is walked: `outer` runs of `run` elements; `full` is the operand with the
/// output's shape (read at the run's own offset), `other` the broadcast one, read at
/// `offsets[r]` for run `r`, either as `run` contiguous values (`other_run`) or one value.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
struct Walk {
    run: usize,
    other_run: bool,
    /// Per outer axis (slowest first): its length and the other operand's element stride.
    outer: TVec<(usize, usize)>,
}

impl Walk {
    /// `full` has the output's shape `out`; `other` broadcasts to it (same rank, padded).
    fn plan(out: &[usize], other: &[usize]) -> Walk {
        let rank = out.len();
        let pad: TVec<usize> = (0..rank).map(|i| padded(other, rank, i)).collect();
        // Trailing axes where `other` matches the output (contiguous runs in both) ...
        let mut same = 0;
        while same < rank && pad[rank - 1 - same] == out[rank - 1 - same] {
            same += 1;
        }
        // ... or where it is constant (size 1): a scalar against a run of the output.
        let mut ones = 0;
        while ones < rank && pad[rank - 1 - ones] == 1 {
            ones += 1;
        }
        let prod = |k: usize| out[rank - k..].iter().product::<usize>();
        let (k, other_run) = if prod(same) >= prod(ones) { (same, true) } else { (ones, false) };
        let strides: TVec<usize> = {
            let mut s: TVec<usize> = tvec![0; rank];
            let mut acc = 1;
            for i in (0..rank).rev() {
                s[i] = if pad[i] == 1 { 0 } else { acc };
                acc *= pad[i];
            }
            s
        };
        let outer = (0..rank - k).map(|i| (out[i], strides[i])).collect();
        Walk { run: prod(k), other_run, outer }
    }

    /// The other operand's offset for run number `r`.
    #[inline]
    fn offset(&self, mut r: usize) -> usize {
        let mut off = 0;
        for &(d, s) in self.outer.iter().rev() {
            off += (r % d) * s;
            r /= d;
        }
        off
    }
}

/// f32 `a (op) b` with numpy broadcasting, one operand of the output's shape (input
/// `full`, written in place); the walk over the other is planned at load.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct BroadcastBin {
    pub bin: Bin,
    full: usize,
    out: TVec<usize>,
    other: TVec<usize>,
    walk: Walk,
}

impl Op for BroadcastBin {
    fn name(&self) -> StaticName {
        "F2mBroadcastBin".into()
    }
    fn info(&self) -> TractResult<Vec<String>> {
        Ok(vec![format!("{:?}", self.bin)])
    }
    op_as_typed_op!();
}

impl EvalOp for BroadcastBin {
    op_out_of_plan!();

    fn eval(&self, _ctx: &EvalContext, inputs: TVec<TValue>) -> TractResult<TVec<TValue>> {
        let (a, b) = args_2!(inputs);
        let (full, other) = if self.full == 0 { (a, b) } else { (b, a) };
        ensure!(
            full.shape() == &*self.out && other.shape() == &*self.other,
            "F2mBroadcastBin planned for {:?} and {:?}, given {:?} and {:?}",
            self.out,
            self.other,
            full.shape(),
            other.shape()
        );
        // tract hands the written operand's buffer over when no other node reads it, so
        // nothing is allocated.
        let t = full.into_tensor();
        Ok(tvec!(eval_into(self.bin, &self.walk, t, &other)?.into_tvalue()))
    }
}

/// In place: `t = t (op) other`, `other` broadcasting to `t`'s shape.
fn eval_into(bin: Bin, walk: &Walk, mut t: Tensor, other: &Tensor) -> TractResult<Tensor> {
    ensure!(
        t.strides() == &*Tensor::natural_strides(t.shape()) && other.strides() == &*Tensor::natural_strides(other.shape()),
        "broadcast op on a strided tensor"
    );
    let ov = other.to_plain_array_view::<f32>()?;
    let ov = ov.as_slice().context("broadcast operand not contiguous")?;
    {
        let mut plain = t.try_as_plain_ram_mut()?;
        let data = plain.as_slice_mut::<f32>()?;
        let (run, total) = (walk.run.max(1), data.len());
        if total == 0 {
            return Ok(t);
        }
        super::split::par_rows(data, run, 1, total, |first, chunk| {
            for (j, r) in chunk.chunks_exact_mut(run).enumerate() {
                let off = walk.offset(first + j);
                if walk.other_run {
                    let o = &ov[off..off + run];
                    match bin {
                        Bin::Add => r.iter_mut().zip(o).for_each(|(x, y)| *x += *y),
                        Bin::Mul => r.iter_mut().zip(o).for_each(|(x, y)| *x *= *y),
                    }
                } else {
                    let y = ov[off];
                    r.iter_mut().for_each(|x| *x = bin.apply(*x, y));
                }
            }
            Ok(())
        })?;
    }
    Ok(t)
}

impl TypedOp for BroadcastBin {
    fn output_facts(&self, _inputs: &[&TypedFact]) -> TractResult<TVec<TypedFact>> {
        Ok(tvec!(f32::fact(&*self.out)))
    }
    as_op!();
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::infer::rows::tests::xorshift;
    use tract_onnx::tract_core::ops::math::{add, mul};

    #[test]
    fn walks_pick_the_longest_run() {
        // The shifted-window mask: runs of N x N, the heads axis broadcast.
        let w = Walk::plan(&[1, 4, 3, 5, 5], &[4, 1, 5, 5]);
        assert_eq!(w, Walk { run: 25, other_run: true, outer: tvec![(1, 0), (4, 25), (3, 0)] });
        // A per-channel bias: runs of the channels.
        let w = Walk::plan(&[6, 7, 8], &[8]);
        assert_eq!(w, Walk { run: 8, other_run: true, outer: tvec![(6, 0), (7, 0)] });
        // A per-row scale: a scalar against each row.
        let w = Walk::plan(&[6, 8], &[6, 1]);
        assert_eq!(w, Walk { run: 8, other_run: false, outer: tvec![(6, 1)] });
        assert_eq!(broadcast_shape(&[2, 3], &[3, 3]), None);
        assert_eq!(broadcast_shape(&[2, 1], &[1, 3]).unwrap().to_vec(), vec![2, 3]);
    }

    /// Through whole plans against tract's own generic op: the same f32 operation per
    /// element, so the outputs are bit-identical.
    #[test]
    fn broadcast_plans_agree_with_tracts_bit_for_bit() {
        // Typed operands have equal ranks (tract inserts the leading axes).
        let cases: [(&[usize], &[usize], bool, bool); 6] = [
            (&[1, 16, 3, 49, 49], &[1, 16, 1, 49, 49], true, true),
            (&[16, 49, 48], &[1, 1, 48], true, true),
            (&[1, 1, 48], &[16, 49, 48], true, false),
            (&[1, 1024, 32], &[1, 1024, 1], false, false),
            (&[8, 9], &[1, 9], false, true),
            (&[2, 3, 4], &[1, 3, 1], true, false),
        ];
        for (sa, sb, konst, is_add) in cases {
            let mut m = TypedModel::default();
            let x = m.add_source("x", f32::fact(sa)).unwrap();
            let nb: usize = sb.iter().product();
            let bt = Tensor::from_shape(sb, &xorshift(nb, 3, 4.0)).unwrap();
            let y = if konst { m.add_const("b", bt.clone()).unwrap() } else { m.add_source("y", f32::fact(sb)).unwrap() };
            let z = m.wire_node("op", if is_add { add() } else { mul() }, &[x, y]).unwrap();
            m.select_output_outlets(&z).unwrap();
            let reference = m.clone().into_runnable().unwrap();
            let mut fast = m;
            assert_eq!(accelerate_broadcast(&mut fast).unwrap(), 1, "{sa:?} {sb:?}");
            let na: usize = sa.iter().product();
            let xt = Tensor::from_shape(sa, &xorshift(na, 9, 10.0)).unwrap();
            let inputs = || if konst { tvec![xt.clone().into()] } else { tvec![xt.clone().into(), bt.clone().into()] };
            let want = reference.run(inputs()).unwrap();
            let got = fast.into_runnable().unwrap().run(inputs()).unwrap();
            assert_eq!(want[0].shape(), got[0].shape(), "{sa:?} {sb:?}");
            let (w, g) = (want[0].to_plain_array_view::<f32>().unwrap(), got[0].to_plain_array_view::<f32>().unwrap());
            assert!(w.iter().zip(g.iter()).all(|(a, b)| a.to_bits() == b.to_bits()), "{sa:?} {sb:?}: outputs differ");
        }
    }

    #[test]
    fn same_shapes_and_other_ops_are_left_to_tract() {
        let mut m = TypedModel::default();
        let x = m.add_source("x", f32::fact([4, 4])).unwrap();
        let y = m.add_source("y", f32::fact([4, 4])).unwrap();
        let z = m.wire_node("op", add(), &[x, y]).unwrap();
        // Both operands broadcast ([5, 1] x [1, 6]): neither can be written in place.
        let p = m.add_source("p", f32::fact([5, 1])).unwrap();
        let q = m.add_source("q", f32::fact([1, 6])).unwrap();
        let r = m.wire_node("outer", mul(), &[p, q]).unwrap();
        m.select_output_outlets(&[z[0], r[0]]).unwrap();
        assert_eq!(accelerate_broadcast(&mut m).unwrap(), 0);
    }
}
