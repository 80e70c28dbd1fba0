"""Golden vectors from the authors' own model code, for the parity tests.

    git clone https://github.com/Santa-Clara-Imaginarium-Lab/Fish2Mesh-Human-Mesh-Recovery /tmp/official
    python -m models.fish2mesh.official.make_golden --official-repo /tmp/official --config reduced \\
        --out tests/golden/official_reduced.npz [--onnx tests/fixtures/official_reduced.onnx]

Runs the official `EgoHMR_pos` (imported from the checkout given, which stays outside
this repository; nothing of it is copied) on the seeded random checkpoint of
`random_ckpt.py` and seeded inputs, and writes (uncompressed npz, float32 unless said):

- `pixels` u8 `[K, 3, 224, 224]`: the seeded input images (uniform RGB8, planar); the
  network's input is their ImageNet normalisation in float32, `(p / 255 - mean) / std`
  (mean 0.485 0.456 0.406, std 0.229 0.224 0.225), computed in that order;
- `params` `[K, 229]`: the official outputs, concatenated as the official slices them
  (global orientation 9, body pose 207, betas 10, pred_cam 3);
- `joints_raw` `[K, 24, 3]`: the official forward's SMPL joints, with the raw matrices
  (`pose2rot=False`) through the shipped open body model (`models/body/open_body.npz`)
  in place of the licensed SMPL;
- `rotations_ortho` `[K, 24, 3, 3]`, `joints_ortho` `[K, 24, 3]`: each raw matrix's
  nearest rotation (SVD, det +1) and the joints with those, what the runtime emits;
- `raw_ortho_dev` `[K]`: max over the 24 matrices of `|M - R|_F`.

Two things of the official code cannot run here and are replaced, outside its network:
its SMPL layer (needs the licensed SMPL files; replaced by `smplx.lbs.lbs` over the open
body model, the same function its `smplx.SMPLLayer` calls) and its `cuda:1` focal-length
tensor (made on the CPU). `timm` (only `to_2tuple`, `DropPath`, `trunc_normal_` are used)
is stubbed when not installed: in eval mode DropPath is the identity and the initialiser
is overwritten by the checkpoint.
"""
from __future__ import annotations

import argparse
import importlib
import os
import sys
import types

import numpy as np
import torch
from torch import nn

from ..contract import IMAGENET_MEAN, IMAGENET_STD
from .port import CONFIGS
from .random_ckpt import make_state_dict

HERE = os.path.dirname(os.path.abspath(__file__))
OPEN_BODY = os.path.join(HERE, "..", "..", "body", "open_body.npz")


def stub_timm():
    try:
        import timm  # noqa: F401
        return
    except ImportError:
        pass

    def to_2tuple(x):
        return tuple(x) if isinstance(x, (tuple, list)) else (x, x)

    class DropPath(nn.Module):
        def __init__(self, p=0.0):
            super().__init__()

        def forward(self, x):
            return x

    def trunc_normal_(t, std=1.0, **kw):
        return nn.init.trunc_normal_(t, std=std)

    mods = {n: types.ModuleType(n) for n in ("timm", "timm.layers", "timm.models", "timm.models.layers")}
    for m in mods.values():
        m.to_2tuple, m.DropPath, m.trunc_normal_ = to_2tuple, DropPath, trunc_normal_
    sys.modules.update(mods)


class OpenBody:
    def __init__(self, path=OPEN_BODY):
        d = np.load(path)
        t = lambda k: torch.tensor(d[k], dtype=torch.float64)
        self.v_template, self.shapedirs, self.J_regressor = t("v_template"), t("shapedirs"), t("J_regressor")
        self.posedirs = t("posedirs").reshape(-1, 207).T.contiguous()
        self.lbs_weights = t("weights")
        parents = d["kintree_table"][0].astype(np.int64).copy()
        parents[0] = -1
        self.parents = torch.tensor(parents)

    def joints(self, betas, rotmats):
        from smplx.lbs import lbs
        verts, joints = lbs(betas.double(), rotmats.double(), self.v_template, self.shapedirs, self.posedirs,
                            self.J_regressor, self.parents, self.lbs_weights, pose2rot=False)
        return verts, joints


def official_model(repo: str, cfg, body: OpenBody):
    stub_timm()
    sys.path.insert(0, os.path.abspath(repo))
    mod = importlib.import_module("model.HMR_Model.EgoHMR_EgoPositionEmbedding")

    class SmplOnOpenBody(nn.Module):  # stands in for the licensed SMPL layer
        def __init__(self, **kw):
            super().__init__()

        def forward(self, global_orient, body_pose, betas, pose2rot=False):
            assert pose2rot is False
            rot = torch.cat([global_orient, body_pose], dim=1)
            verts, joints = body.joints(betas, rot)
            return types.SimpleNamespace(joints=joints.float(), vertices=verts.float())

    class CpuTorch(types.ModuleType):  # the official forward asks for a `cuda:1` tensor
        def __getattr__(self, name):
            return getattr(torch, name)

        @staticmethod
        def ones(*a, device=None, **kw):
            return torch.ones(*a, **kw)

    mod.SMPL = SmplOnOpenBody
    mod.torch = CpuTorch("torch")
    net = mod.EgoHMR_pos(embed_dim=cfg.embed_dim, depths=list(cfg.depths), num_heads=list(cfg.heads),
                         window_size=cfg.window, mlp_ratio=cfg.mlp_ratio, patch_size=cfg.patch)
    return net.eval()


MEAN = IMAGENET_MEAN.reshape(3, 1, 1)
STD = IMAGENET_STD.reshape(3, 1, 1)


def normalise(pixels: np.ndarray) -> np.ndarray:
    """RGB8 planar -> ImageNet-normalised float32, op by op in float32."""
    x = pixels.astype(np.float32) / np.float32(255.0)
    return ((x - MEAN) / STD).astype(np.float32)


def nearest_rotation(m: np.ndarray) -> np.ndarray:
    u, _, vt = np.linalg.svd(m.astype(np.float64))
    d = np.sign(np.linalg.det(u @ vt))
    u[..., :, 2] *= d[..., None]
    return u @ vt


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--official-repo", required=True, help="a checkout of the official repository (kept outside)")
    ap.add_argument("--config", choices=sorted(CONFIGS), default="reduced")
    ap.add_argument("--seed", type=int, default=0, help="state_dict seed (random_ckpt.py)")
    ap.add_argument("--input-seed", type=int, default=1)
    ap.add_argument("--n", type=int, default=2, help="number of seeded inputs")
    ap.add_argument("--out", required=True)
    a = ap.parse_args(argv)
    torch.set_num_threads(1)
    cfg = CONFIGS[a.config]
    body = OpenBody()
    net = official_model(a.official_repo, cfg, body)
    sd = make_state_dict(cfg, a.seed)
    net_sd = {k: v for k, v in sd.items() if not k.startswith("smpl_model.")}
    missing, unexpected = net.load_state_dict(net_sd, strict=False)
    if missing or unexpected:
        raise SystemExit(f"official model vs generated layout: missing {missing}, unexpected {unexpected}")
    g = torch.Generator().manual_seed(a.input_seed)
    pixels = torch.randint(0, 256, (a.n, 3, cfg.img, cfg.img), generator=g, dtype=torch.uint8).numpy()
    image = torch.tensor(normalise(pixels))
    with torch.no_grad():
        out = net(image)
    params = torch.cat([out["out_global_orient"].reshape(a.n, 9), out["out_body_pose"].reshape(a.n, 207),
                        out["out_betas"].reshape(a.n, 10), out["out_pred_cam"].reshape(a.n, 3)], dim=1)
    raw = params[:, :216].reshape(a.n, 24, 3, 3).double().numpy()
    ortho = nearest_rotation(raw)
    _, joints_ortho = body.joints(out["out_betas"].reshape(a.n, 10), torch.tensor(ortho))
    dev = np.sqrt(((raw - ortho) ** 2).sum(axis=(2, 3))).max(axis=1)
    np.savez(a.out, pixels=pixels, params=params.numpy().astype(np.float32),
             joints_raw=out["pred_keypoints_3d"].numpy().astype(np.float32),
             rotations_ortho=ortho.astype(np.float32), joints_ortho=joints_ortho.numpy().astype(np.float32),
             raw_ortho_dev=dev.astype(np.float32), seed=np.array(a.seed), input_seed=np.array(a.input_seed))
    print(f"{a.out}: params range [{params.min():.3f}, {params.max():.3f}], raw->rotation dev {dev}, "
          f"joints_raw |max| {np.abs(out['pred_keypoints_3d'].numpy()).max():.3f} m")
    return 0


if __name__ == "__main__":
    sys.exit(main())
