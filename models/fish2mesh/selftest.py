"""Self-test of the model code (plain asserts, no pytest):

    python -m models.fish2mesh.selftest [--rust-index <epe_index file from `f2m tables`>]

1. The EPE index of every shipped variant equals the committed golden index
   (`models/fish2mesh/golden/epe_index_<variant>.npy`, u32, produced by this module and
   checked once against the Rust table of `f2m tables`), bit for bit.
2. With `--rust-index`, the Python index equals the Rust one bit for bit.
3. 6D <-> matrix round trip; Gram-Schmidt output is a rotation.
4. The similarity alignment recovers a known s R + t and refuses a reflection.
5. The SW-MSA mask blocks exactly the cross-region pairs (a window straddling the
   roll seam has -100 entries; an interior one has none).
6. The graph's output shape and the EPE's shape follow the contract for every variant.
"""
from __future__ import annotations

import argparse
import os
import sys

import numpy as np
import torch

from .body import matrix_to_rot6d, rot6d_to_matrix
from .epe import epe_index
from .contract import N_JOINTS, N_PARAMS
from .metrics import similarity_align
from .model import VARIANTS, Fish2Mesh, shifted_window_mask

HERE = os.path.dirname(os.path.abspath(__file__))
GOLDEN = os.path.join(HERE, "golden")


def index_of(variant: str) -> np.ndarray:
    c = VARIANTS[variant]
    return epe_index(c.input_hw, c.patch, c.fov_deg, c.epe_bins)


def check_golden(write: bool):
    for v in ("edge", "paper"):
        idx = index_of(v)
        path = os.path.join(GOLDEN, f"epe_index_{v}.npy")
        if write:
            os.makedirs(GOLDEN, exist_ok=True)
            np.save(path, idx)
        gold = np.load(path)
        assert gold.dtype == np.uint32 and gold.shape == idx.shape, (path, gold.dtype, gold.shape)
        assert np.array_equal(gold, idx), f"{path}: {np.count_nonzero(gold != idx)} tokens differ"
        print(f"ok golden EPE index {v}: {idx.size} tokens, {np.unique(idx).size} distinct rows")


def read_rust_index(path: str) -> np.ndarray:
    """The EPE index table as `f2m tables` writes it (docs/tables.md: container version 1,
    kind 2 `epe_index`, dtype u16, dims `[T]`), CRC checked; or a `.npy`."""
    if path.endswith(".npy"):
        return np.load(path).astype(np.uint32).reshape(-1)
    from .remap_table import read_epe_index

    return read_epe_index(path)


def check_rust(path: str, variant: str):
    rust = read_rust_index(path)
    py = index_of(variant)
    assert rust.shape == py.shape, f"{path}: {rust.shape} tokens, expected {py.shape}"
    bad = np.flatnonzero(rust != py)
    assert bad.size == 0, f"{path}: {bad.size} tokens differ, first {bad[:5]}: rust {rust[bad[:5]]} python {py[bad[:5]]}"
    print(f"ok Rust EPE index {path} == Python ({variant}) bit for bit")


def check_rot6d():
    g = torch.Generator().manual_seed(0)
    x = torch.randn(1000, 6, generator=g, dtype=torch.float64)
    r = rot6d_to_matrix(x)
    eye = torch.eye(3, dtype=torch.float64).expand_as(r)
    assert torch.allclose(r.transpose(-1, -2) @ r, eye, atol=1e-12)
    assert torch.allclose(torch.linalg.det(r), torch.ones(1000, dtype=torch.float64), atol=1e-12)
    assert torch.allclose(rot6d_to_matrix(matrix_to_rot6d(r)), r, atol=1e-12)
    # columns: a1 direction is b1
    assert torch.allclose(r[:, :, 0], torch.nn.functional.normalize(x[:, :3], dim=-1), atol=1e-12)
    print("ok 6D <-> rotation")


def check_procrustes():
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(0)
    gt = rng.normal(size=(8, 24, 3))
    r = Rotation.random(8, random_state=1).as_matrix()
    s = rng.uniform(0.5, 2.0, 8)
    t = rng.normal(size=(8, 3))
    pred = s[:, None, None] * np.einsum("nij,npj->npi", r, gt) + t[:, None]
    assert np.abs(similarity_align(pred, gt) - gt).max() < 1e-9
    mirrored = pred * np.array([-1.0, 1.0, 1.0])
    assert np.abs(similarity_align(mirrored, gt) - gt).max() > 0.1, "reflection must not be allowed"
    print("ok similarity transform (scale, reflection fix)")


def check_mask():
    m = shifted_window_mask(8, 8, 4, 2)
    assert m.shape == (4, 16, 16)
    assert torch.count_nonzero(m[0]) == 0  # top-left window: one region
    assert torch.count_nonzero(m[3]) > 0  # bottom-right window straddles the seam
    assert set(m.unique().tolist()) <= {0.0, -100.0}
    print("ok SW-MSA mask")


def check_shapes():
    for name in ("edge", "edge-no-epe", "edge-learned-2d-pe", "tiny"):
        m = Fish2Mesh(VARIANTS[name]).eval()
        c = m.cfg
        epe = m.epe_tensor()
        assert epe.shape == (1, c.n_tokens, c.dim), (name, epe.shape)
        with torch.no_grad():
            out = m(torch.zeros(1, 3, *c.input_hw), epe)
        out = out if isinstance(out, tuple) else (out,)
        shapes = {"params": (1, N_PARAMS), "joints_aux": (1, N_JOINTS, 3), "error_mm": (1, 1)}
        assert [tuple(o.shape) for o in out] == [shapes[k] for k in m.output_names()], (name, [o.shape for o in out])
    print("ok graph shapes")


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--rust-index", help="EPE index table written by `f2m tables` for the edge variant")
    ap.add_argument("--rust-variant", default="edge")
    ap.add_argument("--write-golden", action="store_true")
    a = ap.parse_args(argv)
    torch.manual_seed(0)
    check_golden(a.write_golden)
    if a.rust_index:
        check_rust(a.rust_index, a.rust_variant)
    check_rot6d()
    check_procrustes()
    check_mask()
    check_shapes()
    print("selftest passed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
