"""The Python geometry against what the Rust runtime wrote: the EPE index and the EPE
tensor of `f2m tables` (the shipped `models/edge/tables/`, made for `edge_int8.onnx` by
`models/demo/make_demo.sh`, and `tests/fixtures/tables_tiny/` of `tiny_sphere.onnx`), and
the remap replica against the shipped remap table of the demo recording's lens. Also the
plain-assert checks of `selftest.py`, run by pytest."""
from __future__ import annotations

import os

import numpy as np
import onnx
import pytest

from models.fish2mesh import contract as C
from models.fish2mesh import f2mrec, remap_table, selftest
from models.fish2mesh.epe import epe_index
from models.fish2mesh.lens import lens_from_toml
from models.fish2mesh.quantize import epe_input

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", "..", ".."))
TABLES = [("models/edge/edge_int8.onnx", "models/edge/tables"),
          ("tests/fixtures/tiny_sphere.onnx", "tests/fixtures/tables_tiny")]


def at(rel: str) -> str:
    return os.path.join(ROOT, rel)


@pytest.mark.parametrize("graph,tables", TABLES)
def test_epe_index_and_tensor_equal_the_runtime_tables(graph, tables):
    m = onnx.load(at(graph))
    meta = C.read_metadata(m)
    assert meta[C.META_EPE] == "sphere"
    want = remap_table.read_epe_index(at(f"{tables}/epe_index.f2mt"))  # written by the Rust `f2m tables`
    got = epe_index(C.input_hw(meta), int(meta[C.META_PATCH]), C.pair(meta[C.META_FOV_DEG]),
                    int(meta[C.META_EPE_BINS]))
    assert got.dtype == np.uint32 and got.shape == want.shape
    np.testing.assert_array_equal(got, want)
    # the EPE tensor: the graph's table gathered by that index, bit for bit
    np.testing.assert_array_equal(epe_input(m)[0], remap_table.read_epe(at(f"{tables}/epe.f2mt")))


def test_remap_replica_equals_the_runtime_table():
    rec = f2mrec.Recording(at("models/demo/demo.f2mrec"))  # through calib/default.toml, as the shipped tables
    lens = lens_from_toml(rec.calibration_toml)
    rust, sw, sh = remap_table.read_table(at("models/edge/tables/remap.f2mt"))
    assert (sw, sh) == (lens["width"], lens["height"])
    meta = C.read_metadata(onnx.load(at("models/edge/edge_int8.onnx")))
    py = remap_table.build_entries(lens, C.input_hw(meta), C.pair(meta[C.META_FOV_DEG]))
    assert py.shape == rust.shape
    assert int(np.any(py != rust, axis=-1).sum()) == 0


def test_a_damaged_table_is_refused(tmp_path):
    b = bytearray(open(at("tests/fixtures/tables_tiny/epe_index.f2mt"), "rb").read())
    b[-1] ^= 1
    p = tmp_path / "bad.f2mt"
    p.write_bytes(bytes(b))
    with pytest.raises(ValueError, match="crc32"):
        remap_table.read_epe_index(str(p))
    with pytest.raises(ValueError, match="kind/dtype/ndim"):
        remap_table.read_table(at("tests/fixtures/tables_tiny/epe_index.f2mt"))


@pytest.mark.parametrize("check", ["check_golden", "check_rot6d", "check_procrustes", "check_mask", "check_shapes"])
def test_selftest(check):
    f = getattr(selftest, check)
    f(False) if check == "check_golden" else f()


def test_selftest_against_the_rust_index():
    selftest.check_rust(at("models/edge/tables/epe_index.f2mt"), "edge")
