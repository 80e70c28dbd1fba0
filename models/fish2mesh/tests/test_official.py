"""The official-checkpoint import: parity with the authors' code (committed goldens),
the exported graph, and refusal of bad checkpoints.

    python -m pytest models/fish2mesh/tests/test_official.py -q      (from the repository root)
"""
from __future__ import annotations

import os
import pickle
import sys
from collections import OrderedDict

import numpy as np
import onnx
import pytest
import torch
from onnx import numpy_helper

from models.fish2mesh import import_official
from models.fish2mesh.official.checkpoint import CheckpointError, load_official
from models.fish2mesh.official.make_golden import OpenBody, nearest_rotation, normalise
from models.fish2mesh.official.port import REDUCED
from models.fish2mesh.official.random_ckpt import make_checkpoint

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", "..", ".."))
GOLDEN = os.path.join(ROOT, "tests", "golden", "official_reduced.npz")
FIXTURE = os.path.join(ROOT, "tests", "fixtures", "official_reduced.onnx")


@pytest.fixture(scope="module")
def ckpt(tmp_path_factory):
    path = tmp_path_factory.mktemp("ckpt") / "reduced.ckpt"
    torch.save(make_checkpoint(REDUCED, 0), path)
    return str(path)


@pytest.fixture(scope="module")
def golden():
    return dict(np.load(GOLDEN))


def rel(a, b):
    return float(np.abs(a - b).max() / np.abs(b).max())


def test_port_matches_the_official_code(ckpt, golden):
    model, report = load_official(ckpt)
    assert model.cfg == REDUCED
    with torch.no_grad():
        out = model(torch.tensor(normalise(golden["pixels"]))).numpy()
    assert rel(out, golden["params"]) <= 1e-4
    body = OpenBody()
    raw = torch.tensor(out[:, :216].reshape(-1, 24, 3, 3))
    _, joints = body.joints(torch.tensor(out[:, 216:226]), raw)
    assert np.abs(joints.numpy() - golden["joints_raw"]).max() <= 1e-4
    _, joints = body.joints(torch.tensor(out[:, 216:226]), torch.tensor(nearest_rotation(out[:, :216].reshape(-1, 24, 3, 3))))
    assert np.abs(joints.numpy() - golden["joints_ortho"]).max() <= 1e-4
    # Every key accounted for: 8 shifted + 8 plain blocks -> 16 ignored pairs' worth.
    assert report["used"] == len(model.state_dict())
    assert sum(report["ignored"].values()) == 2 * sum(REDUCED.depths)
    assert report["dropped_smpl_buffers"]["count"] == 10


def test_import_writes_the_graph_contract(ckpt, golden, tmp_path):
    out = tmp_path / "o.onnx"
    assert import_official.main(["--ckpt", ckpt, "--out", str(out)]) == 0
    m = onnx.load(str(out))
    meta = {p.key: p.value for p in m.metadata_props}
    assert meta["fish2mesh.output"] == "rotmat229" and meta["fish2mesh.epe"] == "image"
    assert meta["fish2mesh.input_hw"] == "224,224" and meta["fish2mesh.fov_deg"] == "125,125"
    assert meta["fish2mesh.view_rot_deg"] == "90" and meta["fish2mesh.view_center_deg"] == "0,0"
    assert [i.name for i in m.graph.input] == ["image"] and [o.name for o in m.graph.output] == ["params"]
    assert out.stat().st_size < 2_000_000
    import onnxruntime as ort
    sess = ort.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    x = normalise(golden["pixels"])
    for k in range(len(x)):
        got = sess.run(["params"], {"image": x[k:k + 1]})[0][0]
        assert rel(got, golden["params"][k]) <= 1e-4


def test_smpl_buffers_never_reach_the_graph(tmp_path):
    ck = make_checkpoint(REDUCED, 0)
    marker = 1234.5678
    for k, v in ck["state_dict"].items():
        if k.startswith("smpl_model.") and v.is_floating_point():
            v.fill_(marker)
    p = tmp_path / "marked.ckpt"
    torch.save(ck, p)
    out = tmp_path / "o.onnx"
    assert import_official.main(["--ckpt", str(p), "--out", str(out)]) == 0
    m = onnx.load(str(out))
    for init in m.graph.initializer:
        assert "smpl" not in init.name.lower()
        assert not np.any(numpy_helper.to_array(init) == np.float32(marker)), init.name
    assert np.float32(marker).tobytes() not in out.read_bytes()


def save_with(tmp_path, edit):
    ck = make_checkpoint(REDUCED, 0)
    edit(ck["state_dict"])
    p = tmp_path / "bad.ckpt"
    torch.save(ck, p)
    return str(p)


def error_of(path) -> str:
    with pytest.raises(CheckpointError) as e:
        load_official(path, REDUCED)
    return str(e.value)


def test_missing_key_names_key_and_shape(tmp_path):
    p = save_with(tmp_path, lambda sd: sd.pop("encoder_layers.1.blocks.1.mlp.fc2.weight"))
    e = error_of(p)
    assert "missing key `encoder_layers.1.blocks.1.mlp.fc2.weight`" in e and "[16, 64]" in e and p in e


def test_extra_key_is_refused(tmp_path):
    p = save_with(tmp_path, lambda sd: sd.__setitem__("decoder.extra.weight", torch.zeros(2, 3)))
    e = error_of(p)
    assert "unexpected key `decoder.extra.weight` [2, 3]" in e


def test_wrong_shape_names_expected_shape(tmp_path):
    p = save_with(tmp_path, lambda sd: sd.__setitem__("regressHead.weight", torch.zeros(229, 390)))
    e = error_of(p)
    assert "key `regressHead.weight`: expected shape [229, 392], found [229, 390]" in e
    p = save_with(tmp_path, lambda sd: sd.__setitem__(
        "encoder_layers.0.blocks.0.attention.relative_position_bias_table", torch.zeros(169, 5)))
    assert "relative_position_bias_table`: expected shape [169, 1]" in error_of(p)


def test_non_float_and_non_tensor_values(tmp_path):
    p = save_with(tmp_path, lambda sd: sd.__setitem__("pos_embedding", torch.zeros(3, 224, 224, dtype=torch.int32)))
    assert "key `pos_embedding`: expected a float tensor" in error_of(p)
    p = save_with(tmp_path, lambda sd: sd.__setitem__("pos_embedding", [1.0, 2.0]))
    assert "key `pos_embedding`: expected a tensor, found list" in error_of(p)


class Payload:
    """An object whose unpickling would run code."""

    def __reduce__(self):
        return (os.system, ("echo pwned > /dev/null",))


def test_pickle_with_code_is_refused(tmp_path):
    p = tmp_path / "evil.ckpt"
    with open(p, "wb") as f:
        pickle.dump({"state_dict": OrderedDict(x=Payload())}, f)
    e = error_of(str(p))
    assert "refused" in e and "plain tensors" in e
    # A torch.save'd object of a class is refused too.
    p2 = tmp_path / "obj.ckpt"
    torch.save({"state_dict": {"x": Payload()}}, p2)
    assert "refused" in error_of(str(p2))


def test_module_prefix_and_cli_exit_code(tmp_path, capsys):
    ck = make_checkpoint(REDUCED, 0)
    ck["state_dict"] = OrderedDict(("module." + k, v) for k, v in ck["state_dict"].items())
    p = tmp_path / "ddp.ckpt"
    torch.save(ck, p)
    _, report = load_official(str(p))
    assert report["stripped_prefix"] == "module."
    bad = save_with(tmp_path, lambda sd: sd.pop("pos_embedding"))
    assert import_official.main(["--ckpt", bad, "--out", str(tmp_path / "x.onnx")]) == 2
    assert "pos_embedding" in capsys.readouterr().err
