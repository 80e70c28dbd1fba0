"""Model, loss, training and export checks (pytest; run from the workspace root:
`.venv/bin/python -m pytest models/fish2mesh/tests`)."""
from __future__ import annotations

import json
import os

import numpy as np
import pytest
import torch

from models.fish2mesh import train as T
from models.fish2mesh.epe import epe_index, token_rays_in_cam
from models.fish2mesh.model import N_PARAMS, VARIANTS, Fish2Mesh, build, config_with, set_fused

from .fake_data import write_split

HERE = os.path.dirname(__file__)
GOLDEN = os.path.join(HERE, "..", "golden")


def test_edge_shapes_and_aux_outputs():
    m = build("edge").eval()
    x = torch.randn(2, 3, *m.cfg.input_hw)
    e = m.epe_tensor().expand(2, -1, -1)
    out = m.forward_train(x, e)
    assert out["params"].shape == (2, N_PARAMS)
    assert out["joints_aux"].shape == (2, 24, 3)
    assert out["heat_uv"].shape == (2, 24, 2)
    u = out["heat_uv"]
    assert float(u.min()) >= 0.0 and float(u.max()) <= 1.0
    params, joints_aux = m(x, e)  # the export form: two outputs, no heatmap
    torch.testing.assert_close(params, out["params"])


def test_fused_attention_equals_explicit():
    torch.manual_seed(1)
    m = build("edge").eval()
    x = torch.randn(3, 3, *m.cfg.input_hw)
    e = m.epe_tensor().expand(3, -1, -1)
    set_fused(m, False)
    a = m.forward_train(x, e)
    set_fused(m, True)
    b = m.forward_train(x, e)
    for k in a:
        torch.testing.assert_close(a[k], b[k], rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("variant,golden", [("edge", "epe_index_edge.npy"), ("paper", "epe_index_paper.npy")])
def test_epe_index_matches_golden(variant, golden):
    cfg = VARIANTS[variant]
    got = epe_index(cfg.input_hw, cfg.patch, cfg.fov_deg, cfg.epe_bins)
    want = np.load(os.path.join(GOLDEN, golden))
    np.testing.assert_array_equal(got, want)


def test_equirect_uv_inverts_the_token_rays():
    cfg = VARIANTS["edge"]
    rays = token_rays_in_cam(cfg.input_hw, cfg.patch, cfg.fov_deg)
    uv, inside = T.equirect_uv((rays * 1.5)[None].astype(np.float32), cfg.fov_deg)
    th, tw = cfg.tokens_hw
    gv, gu = np.meshgrid((np.arange(th) + 0.5) / th, (np.arange(tw) + 0.5) / tw, indexing="ij")
    np.testing.assert_allclose(uv[0, :, 0], gu.reshape(-1), atol=1e-5)
    np.testing.assert_allclose(uv[0, :, 1], gv.reshape(-1), atol=1e-5)
    assert inside.all()
    behind, inside_b = T.equirect_uv(np.array([[[0.0, 0.0, -1.0]]], np.float32), cfg.fov_deg)
    assert not inside_b.any()


def test_schedule_warms_up_then_holds_then_cools_down():
    assert T.lr_at(0, 1.0, 10) == pytest.approx(0.1)
    assert T.lr_at(10, 1.0, 10) == 1.0
    assert T.lr_at(10**6, 1.0, 10) == 1.0  # no guessed end
    assert T.lr_at(150, 1.0, 10, decay_at=100, decay_steps=100) == pytest.approx(1.0 - 0.95 * 0.5)
    assert T.lr_at(10**6, 1.0, 10, decay_at=100, decay_steps=100) == pytest.approx(0.05)
    # A run continued from grown weights warms up again from where it was.
    assert T.lr_at(3000, 1.0, 10, warm_from=3000) == pytest.approx(0.1)
    assert T.lr_at(3010, 1.0, 10, warm_from=3000) == 1.0


def test_training_runs_checkpoints_and_resumes(tmp_path):
    data = str(tmp_path / "data")
    write_split(data, "shard_000", 24, 0)
    write_split(data, "shard_001", 24, 1)
    write_split(data, "val", 16, 2)
    out = str(tmp_path / "run")
    args = ["--data", data, "--train-splits", "shard_*", "--out", out, "--batch", "8", "--threads", "1",
            "--ckpt-every", "2", "--val-every", "5", "--val-n", "16", "--train-eval-n", "8", "--warmup", "2",
            "--log-every", "1"]
    assert T.main(args + ["--steps", "5"]) == 0
    ck = torch.load(os.path.join(out, "last.pt"), weights_only=False)
    assert ck["step"] == 5 and ck["images"] == 40
    assert ck["shards"] == ["shard_000", "shard_001"]
    rows = [json.loads(l) for l in open(os.path.join(out, "log.jsonl"))]
    tr = [r for r in rows if r["kind"] == "train"]
    assert len(tr) == 5 and all(np.isfinite(r["loss"]) for r in tr)
    assert [r for r in rows if r["kind"] == "val"][0]["n"] == 16
    assert T.main(args + ["--steps", "7"]) == 0  # resumes at 5, stops at 7
    ck = torch.load(os.path.join(out, "last.pt"), weights_only=False)
    assert ck["step"] == 7 and ck["images"] == 56


def test_the_pool_takes_new_shards_while_training(tmp_path, monkeypatch):
    # `--reload-every` a multiple of `--ckpt-every` (as in run_edge.sh): the pool is read
    # again every `--reload-every` steps, so shards rendered meanwhile join without a restart.
    data = str(tmp_path / "data")
    write_split(data, "shard_000", 24, 0)
    write_split(data, "shard_001", 24, 1)
    write_split(data, "val", 16, 2)
    loads = []
    real = T.load_train
    monkeypatch.setattr(T, "load_train", lambda a: loads.append(1) or real(a))
    args = ["--data", data, "--train-splits", "shard_*", "--pool-shards", "1", "--reload-every", "2",
            "--out", str(tmp_path / "run"), "--batch", "8", "--threads", "1", "--ckpt-every", "2",
            "--val-every", "100", "--val-n", "16", "--train-eval-n", "8", "--warmup", "2", "--log-every", "1"]
    assert T.main(args + ["--steps", "6"]) == 0
    assert len(loads) == 3  # at the start, then at steps 2 and 4
    ck = torch.load(str(tmp_path / "run" / "last.pt"), weights_only=False)
    assert ck["step"] == 6 and ck["shards"] == ["shard_001"]


def test_grown_heads_compute_what_the_old_model_did():
    # `--init --init-continue` grows a trained model by the per-joint pooling head: the new
    # trunk columns start at zero, so the grown model's outputs are the old ones.
    torch.manual_seed(1)
    old = build("edge").eval()
    with torch.no_grad():
        for p in old.parameters():
            p.add_(0.05 * torch.randn_like(p))
    new = build("edge", joint_pool_dim=16).eval()
    missing = T.load_expanding(new, old.state_dict(), "old")
    assert missing and all(k.startswith("joint_") for k in missing)
    x = torch.randn(2, 3, *old.cfg.input_hw)
    e = old.epe_tensor().expand(2, -1, -1)
    with torch.no_grad():
        a, b = old.forward_train(x, e), new.forward_train(x, e)
    torch.testing.assert_close(a["params"], b["params"])
    torch.testing.assert_close(a["joints_aux"], b["joints_aux"])
    assert b["pool_uv"].shape == (2, 24, 2)
    with pytest.raises(SystemExit):  # a shape that is not a growth is refused by name
        T.load_expanding(build("edge", dim=16), old.state_dict(), "old")


@pytest.mark.parametrize("over", [{}, {"joint_pool_dim": 16}, {"stem": "conv", "joint_pool_dim": 16}])
def test_export_matches_onnxruntime_with_both_outputs(tmp_path, over):
    onnx = pytest.importorskip("onnx")
    ort = pytest.importorskip("onnxruntime")
    from models.fish2mesh.export import export_onnx

    torch.manual_seed(0)
    m = build("edge", **over).eval()
    path = str(tmp_path / "m.onnx")
    export_onnx(m, path)
    g = onnx.load(path)
    assert [o.name for o in g.graph.output] == ["params", "joints_aux"]
    assert {p.key: p.value for p in g.metadata_props}["fish2mesh.variant"] == "edge"
    x = torch.randn(1, 3, *m.cfg.input_hw)
    e = m.epe_tensor().detach()
    with torch.no_grad():
        ref_p, ref_j = m(x, e)
    sess = ort.InferenceSession(path, providers=["CPUExecutionProvider"])
    p, j = sess.run(["params", "joints_aux"], {"image": x.numpy(), "epe": e.numpy()})
    np.testing.assert_allclose(p, ref_p.numpy(), rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(j, ref_j.numpy(), rtol=1e-4, atol=1e-5)


def test_bf16_detection_follows_the_cpu_flags(monkeypatch):
    monkeypatch.setattr(T, "cpu_flags", lambda: {"avx2", "fma"})
    assert not T.native_bf16("cpu")
    monkeypatch.setattr(T, "cpu_flags", lambda: {"avx512f", "avx512_bf16"})
    assert T.native_bf16("cpu")


def test_error_head_changes_no_pose_and_exports_error_mm(tmp_path):
    # The error head reads detached features: adding it (train_conf.py) leaves every pose
    # output as it was, its gradient never reaches the pose model, and the exported graph
    # gains a third output `error_mm` = exp(log_err_mm) that onnxruntime reproduces.
    onnx = pytest.importorskip("onnx")
    ort = pytest.importorskip("onnxruntime")
    from models.fish2mesh.export import export_onnx
    from models.fish2mesh.train_conf import fit, fold_normalisation, spearman

    torch.manual_seed(2)
    base = build("edge", joint_pool_dim=16).eval()
    m = build("edge", joint_pool_dim=16, err_head_dim=8).eval()
    missing = m.load_state_dict(base.state_dict(), strict=False)
    assert sorted(missing.missing_keys) == sorted(k for k in m.state_dict() if k.startswith("err_head."))
    x = torch.randn(2, 3, *m.cfg.input_hw)
    e = m.epe_tensor().detach().expand(2, -1, -1)
    a, b = base.forward_train(x, e, heat=False), m.forward_train(x, e, heat=False)
    torch.testing.assert_close(a["params"], b["params"])
    b["log_err_mm"].sum().backward()
    assert all(p.grad is None for n, p in m.named_parameters() if not n.startswith("err_head."))
    assert b["err_in"].shape == (2, m.trunk[0].out_features + 4 * 24)

    # fit on a synthetic target the features determine; folding the normalisation keeps
    # the predictions
    rng = np.random.default_rng(0)
    z = rng.normal(size=(512, 12)).astype(np.float32)
    y = np.exp(3.0 + 0.5 * z[:, 0]).astype(np.float32)
    head = torch.nn.Sequential(torch.nn.Linear(12, 8), torch.nn.GELU(), torch.nn.Linear(8, 1))
    res, curve = fit(head, z[:384], y[:384], z[384:], y[384:], np.full(128, np.nan, np.float32), 400, 1e-2, 0)
    head.load_state_dict(res["state"])
    with torch.no_grad():
        before = head((torch.from_numpy(z) - res["mu"]) / res["sd"]).view(-1).numpy()
        fold_normalisation(head, res["mu"], res["sd"])
        after = head(torch.from_numpy(z)).view(-1).numpy()
    np.testing.assert_allclose(after, before, rtol=1e-4, atol=1e-4)
    assert spearman(-after[384:], y[384:]) < -0.9, curve[-1]

    path = str(tmp_path / "m.onnx")
    export_onnx(m, path)
    g = onnx.load(path)
    assert [o.name for o in g.graph.output] == ["params", "joints_aux", "error_mm"]
    x1, e1 = x[:1], e[:1].contiguous()
    with torch.no_grad():
        ref = m(x1, e1)
    sess = ort.InferenceSession(path, providers=["CPUExecutionProvider"])
    got = sess.run(["params", "joints_aux", "error_mm"], {"image": x1.numpy(), "epe": e1.numpy()})
    assert got[2].shape == (1, 1) and float(got[2][0, 0]) > 0
    for r, o in zip(ref, got):
        np.testing.assert_allclose(o, r.numpy(), rtol=1e-4, atol=1e-5)
