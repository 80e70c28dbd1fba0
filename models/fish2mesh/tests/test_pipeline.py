"""The training loss on a hand-computed case, and the pipeline on the `tiny` variant: a
5-step training run (checkpoint, resume), the evaluation tools on its checkpoint, export
with onnxruntime parity, quantisation, and tract parity through the runtime's
`tract_latency` example (built by `cargo test --workspace --release`)."""
from __future__ import annotations

import dataclasses
import json
import math
import os
import subprocess

import numpy as np
import onnx
import pytest
import torch

from models.fish2mesh import contract as C
from models.fish2mesh import baseline, evaluate, export, graph, quantize, report
from models.fish2mesh import train as T
from models.fish2mesh.body import JointDecoder
from models.fish2mesh.lens import equirect_uv, project_kb
from models.fish2mesh.model import VARIANTS, build

from .fake_data import write_split

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", "..", ".."))
TINY = VARIANTS["tiny"]
SMPL_PARENTS = [-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21]


# ---------------------------------------------------------------------------- the loss
def rz90():
    return torch.tensor([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])


def test_loss_on_a_hand_computed_case():
    # A body whose vertices are its joints (J_regressor = I, no shape space): with identity
    # rotations and zero betas the decoded joints are the rest joints + cam_t.
    rng = np.random.default_rng(0)
    rest = rng.normal(0, 0.2, (24, 3))
    body = {"J_regressor": np.eye(24), "v_template": rest, "shapedirs": np.zeros((24, 3, 10)),
            "parents": np.array(SMPL_PARENTS)}
    dec = JointDecoder(body)
    cam_t = torch.tensor([0.0, 0.1, 1.0])
    ident6 = torch.tensor([1.0, 0.0, 0.0, 0.0, 1.0, 0.0])
    params = torch.cat([ident6.repeat(24), torch.zeros(10), cam_t])[None]
    joints = torch.tensor(rest, dtype=torch.float32)[None] + cam_t  # [1, 24, 3]

    rot_gt = torch.eye(3).repeat(1, 24, 1, 1)
    rot_gt[0, 0] = torch.diag(torch.tensor([1.0, -1.0, -1.0]))  # global orientation off by 180 deg about x
    rot_gt[0, 7] = rz90()  # one body joint off by 90 deg about z
    gt = joints.clone()
    gt[0, 5, 0] += 0.24  # one joint 24 cm off in x
    lens = torch.tensor([77.0, 78.0, 128.0, 127.0, 0.1, -0.02, 0.003, -0.0004])
    j2d = project_kb(joints, lens).clone()
    j2d[0, 3, 0] += 10.0  # one in-image joint 10 px off in u
    mask2d = torch.zeros(1, 24)
    mask2d[0, [3, 4]] = 1.0  # two joints in the image
    uv = torch.rand(1, 24, 2)
    mask_uv = torch.zeros(1, 24)
    mask_uv[0, :4] = 1.0
    b = {"rotmats": rot_gt, "betas": torch.ones(1, 10), "joints_in_cam_m": gt, "lens": lens[None],
         "fisheye_wh": torch.tensor([[256.0, 256.0]]), "joints_2d_px": j2d, "mask_2d": mask2d,
         "uv_equirect": uv, "mask_uv": mask_uv}
    heat = uv.clone()
    heat[0, 2, 1] += 0.05  # one heatmap joint off by 0.05 in v
    heat[0, 9, 0] += 1.0  # outside mask_uv: no loss
    pool = uv.clone()
    pool[0, 1, 0] -= 0.02
    pool[0, 3, 1] += 0.03
    aux = (gt - gt[:, :1]) + torch.tensor([0.0, 0.0, 0.1]) * (torch.arange(24) == 6)[None, :, None]
    out = {"params": params, "joints_aux": aux, "heat_uv": heat, "pool_uv": pool}
    w = {"a": 1.0, "b": 5.0, "c": 3.0, "w_beta": 0.1, "j3d_frame": "root", "w_aux3d": 5.0, "w_heat": 5.0}
    total, parts, pred = T.losses(out, b, dec, w)

    want = {
        # |Rz(90) - I|^2 = 4 over 23 joints x 9 entries; betas: (0 - 1)^2 everywhere
        "smpl": 4.0 / (23 * 9) + 0.1 * 1.0,
        "orient": 4.0 / 9,  # |I - diag(1, -1, -1)| = 0 + 2 + 2 over 9
        "3d": 0.24 / 72,  # pelvis-relative: 0.24 over 24 x 3; the pelvis itself is right
        "2d": (10.0 / 256) / (2 * 2),  # |du| / width over 2 joints x 2 coordinates
        "aux3d": 0.1 / 72,
        "heat": 0.05 / (2 * 4),
        "pool": (0.02 + 0.03) / (2 * 4),
    }
    torch.testing.assert_close(pred, joints)
    for k, v in want.items():
        assert parts[k] == pytest.approx(v, rel=1e-5, abs=1e-7), k
    expect = (1.0 * (want["smpl"] + want["orient"]) + 5.0 * want["3d"] + 3.0 * want["2d"]
              + 5.0 * want["aux3d"] + 5.0 * want["heat"] + 5.0 * want["pool"])
    assert float(total) == pytest.approx(expect, rel=1e-5)
    # the camera-frame 3D loss: the same 24 cm, over every joint
    w["j3d_frame"] = "cam"
    _, parts, _ = T.losses(out, b, dec, w)
    assert parts["3d"] == pytest.approx(0.24 / 72, rel=1e-5)


# ---------------------------------------------------------------------------- tiny pipeline
@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """5 training steps of `tiny`, logging every step; returns (data, out, args)."""
    root = tmp_path_factory.mktemp("tiny")
    data, out = str(root / "data"), str(root / "run")
    write_split(data, "shard_000", 16, 0, TINY.input_hw)
    write_split(data, "val", 8, 1, TINY.input_hw)
    args = ["--variant", "tiny", "--data", data, "--train-splits", "shard_*", "--out", out, "--batch", "4",
            "--threads", "1", "--warmup", "1", "--lr", "3e-3", "--ckpt-every", "5", "--log-every", "1",
            "--val-every", "5", "--train-eval-n", "4", "--body", os.path.join(ROOT, "models/body/open_body.npz")]
    assert T.main(args + ["--steps", "5"]) == 0
    return data, out, args


def test_tiny_training_smoke_checkpoint_and_resume(tiny_run):
    data, out, args = tiny_run
    rows = [json.loads(line) for line in open(os.path.join(out, "log.jsonl"))]
    loss = [r["loss"] for r in rows if r["kind"] == "train"]
    assert len(loss) == 5 and all(math.isfinite(v) for v in loss)
    assert len(set(loss)) > 1, loss  # the weights move
    assert [r for r in rows if r["kind"] == "val"][0]["n"] == 8
    last = os.path.join(out, "last.pt")
    ck = torch.load(last, weights_only=False)
    assert ck["step"] == 5 and ck["images"] == 20 and ck["shards"] == ["shard_000"]
    assert os.path.isfile(os.path.join(out, "ema.pt"))
    # resuming to the same step trains nothing and keeps the state as it was
    assert T.main(args + ["--steps", "5"]) == 0
    ck2 = torch.load(last, weights_only=False)
    assert ck2["step"] == 5 and ck2["images"] == 20
    for k, v in ck["model"].items():
        assert torch.equal(v, ck2["model"][k]), k
    ends = [r for r in (json.loads(line) for line in open(os.path.join(out, "log.jsonl"))) if r["kind"] == "end"]
    assert [r["step"] for r in ends] == [5, 5]


def test_evaluation_tools_on_the_tiny_checkpoint(tiny_run, tmp_path, capsys):
    data, out, _ = tiny_run
    body = os.path.join(ROOT, "models/body/open_body.npz")
    ema = os.path.join(out, "ema.pt")
    j = str(tmp_path / "eval.json")
    assert evaluate.main(["--data", data, "--split", "val", "--ckpt", ema, "--body", body, "--mesh-n", "2",
                          "--json", j]) == 0
    r = json.load(open(j))
    assert r["n"] == 8 and r["mesh_n"] == 2 and all(math.isfinite(r[k]) for k in ("mpjpe_mm", "pa_mpjpe_mm", "pa_mpvpe_mm"))
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1]) == r
    assert baseline.main(["--data", data, "--train-splits", "shard_*", "--split", "val", "--body", body,
                          "--json", j]) == 0
    assert set(json.load(open(j))) >= {"mean", "mean-local"}
    assert report.main(["--data", data, "--mean-from", "shard_*", "--split", "val", "--ckpt", ema, "--body", body,
                        "--json", j]) == 0
    s = json.load(open(j))["splits"][0]
    assert s["n"] == 8 and len(s["per_joint_pa_mm"]) == 24 and "confidence" in s


OVERRIDES = [{}, {"joint_pool_dim": 4, "err_head_dim": 8}]


def export_tiny(tmp_path, over):
    """A seeded `tiny` model (with `over`), exported; the check npz of `export.check_ort`."""
    torch.manual_seed(3)
    m = build("tiny", **over).eval()
    with torch.no_grad():  # spread the heads so the outputs have structure
        for head in (m.head_orient, m.head_pose, m.head_betas, m.head_cam):
            head.weight.mul_(10.0)
    path, npz = str(tmp_path / "tiny.onnx"), str(tmp_path / "tiny_check.npz")
    export.export_onnx(m, path)
    assert export.check_ort(m, path, seed=0, npz_out=npz) <= 1e-5
    return m, path, npz


@pytest.mark.parametrize("over", OVERRIDES)
def test_tiny_export_matches_onnxruntime(tmp_path, over):
    m, path, _ = export_tiny(tmp_path, over)
    g = onnx.load(path)
    meta = C.read_metadata(g)
    assert list(meta)[:8] == [C.META_FORMAT, C.META_VARIANT, C.META_INPUT_HW, C.META_PATCH, C.META_FOV_DEG,
                              C.META_EPE, C.META_EPE_BINS, C.META_EPE_DIM]
    assert meta[C.META_VARIANT] == "tiny" and C.input_hw(meta) == TINY.input_hw
    # the whole config, for tools that rebuild the eager model (benches/peers/run.py)
    assert json.loads(meta[C.META_CONFIG]) == json.loads(json.dumps(dataclasses.asdict(m.cfg)))
    assert [i.name for i in g.graph.input] == [C.INPUT_IMAGE, C.INPUT_EPE]
    names = m.output_names()
    assert [o.name for o in g.graph.output] == names
    assert names == ["params", "joints_aux"] + (["error_mm"] if over else [])
    # onnxruntime vs PyTorch, every output, within 1e-5 of each output's largest value
    x = torch.randn(1, 3, *TINY.input_hw, generator=torch.Generator().manual_seed(1))
    e = m.epe_tensor().detach()
    np.testing.assert_array_equal(quantize.epe_input(g), e.numpy())  # the runtime's EPE from the graph alone
    with torch.no_grad():
        ref = m(x, e)
    got = graph.session(path).run(names, {C.INPUT_IMAGE: x.numpy(), C.INPUT_EPE: e.numpy()})
    for name, r, o in zip(names, ref, got):
        assert o.shape == tuple(r.shape)
        assert graph.max_rel(o, r.numpy()) <= 1e-5, name
    # the int8 form (random calibration feeds) runs and stays near
    q = str(tmp_path / "tiny_int8.onnx")
    assert quantize.main(["--onnx", path, "--out", q, "--select", "fc1,fc2", "--fold-bias"]) == 0
    qo = graph.session(q).run([C.OUTPUT_PARAMS], {C.INPUT_IMAGE: x.numpy(), C.INPUT_EPE: e.numpy()})[0]
    assert graph.max_rel(qo, ref[0].numpy()) < 0.2


def tract_latency() -> str | None:
    """The runtime's `tract_latency` example: `<target>/release/examples/tract_latency`,
    `<target>` = `F2M_TARGET_DIR`, else `CARGO_TARGET_DIR`, else the repository's `target`."""
    target = os.environ.get("F2M_TARGET_DIR") or os.environ.get("CARGO_TARGET_DIR") or os.path.join(ROOT, "target")
    exe = os.path.join(target, "release", "examples", "tract_latency")
    return exe if os.access(exe, os.X_OK) else None


@pytest.mark.parametrize("over", OVERRIDES)
def test_tiny_export_matches_tract(tmp_path, over):
    # tract, the runtime's engine, on PyTorch's inputs and output (`params`), within 1e-5
    exe = tract_latency()
    if exe is None:
        msg = ("no target/release/examples/tract_latency (cargo test --workspace --release builds it; "
               "F2M_TARGET_DIR names another target folder)")
        if os.environ.get("F2M_REQUIRE_TRACT"):
            pytest.fail(msg)
        pytest.skip(msg)
    _, path, npz = export_tiny(tmp_path, over)
    r = subprocess.run([exe, path, "--check", npz, "--rtol", "1e-5", "--runs", "2", "--warmup", "0"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "check max rel" in r.stdout and "FAILED" not in r.stdout, r.stdout


def test_equirect_uv_of_the_tiny_token_rays():
    from models.fish2mesh.epe import token_rays_in_cam

    rays = token_rays_in_cam(TINY.input_hw, TINY.patch, TINY.fov_deg)
    uv, inside = equirect_uv(rays[None], TINY.fov_deg)
    th, tw = TINY.tokens_hw
    assert inside.all() and uv.shape == (1, th * tw, 2)
    np.testing.assert_allclose(uv[0, :tw, 0], (np.arange(tw) + 0.5) / tw, atol=1e-6)
