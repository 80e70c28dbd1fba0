"""A checkpoint of the official layout with seeded random weights (no trained weights,
no SMPL data): what this project builds and tests the import on.

    python -m models.fish2mesh.official.random_ckpt --config full --seed 0 --out /tmp/random_official.ckpt

The container is the official one (`{"epoch", "state_dict", "optimizer",
"lr_scheduler"}`); the state_dict has every key of `EgoHMR_pos`: the network's
parameters (seeded: uniform +-1/sqrt(fan_in) for weights and biases, LayerNorm scales
1 + 0.1 N(0, 1), `pos_embedding` 0.1 N(0, 1)), the unused relative position bias tables
(random) and index buffers, and `smpl_model.*` buffers of SMPL's shapes filled with zeros
(placeholders: the real file holds licensed SMPL data). Values depend only on the seed
and the key list, drawn in key order from one `torch.Generator`.
"""
from __future__ import annotations

import argparse
import sys
from collections import OrderedDict

import torch

from .checkpoint import expected_ignored
from .port import CONFIGS, OfficialConfig, OfficialFish2Mesh

# Shapes of the official SMPL layer's buffers (smplx.SMPLLayer + the 4D-Humans wrapper).
SMPL_BUFFERS = {
    "smpl_model.faces_tensor": ((13776, 3), torch.int64),
    "smpl_model.v_template": ((6890, 3), torch.float32),
    "smpl_model.shapedirs": ((6890, 3, 10), torch.float32),
    "smpl_model.J_regressor": ((24, 6890), torch.float32),
    "smpl_model.posedirs": ((207, 20670), torch.float32),
    "smpl_model.parents": ((24,), torch.int64),
    "smpl_model.lbs_weights": ((6890, 24), torch.float32),
    "smpl_model.vertex_joint_selector.extra_joints_idxs": ((21,), torch.int64),
    "smpl_model.joint_regressor_extra": ((19, 6890), torch.float32),
    "smpl_model.joint_map": ((25,), torch.int64),
}


def relative_position_index(w: int) -> torch.Tensor:
    ys, xs = torch.meshgrid(torch.arange(w), torch.arange(w), indexing="ij")
    c = torch.stack([ys.flatten(), xs.flatten()])
    d = (c[:, :, None] - c[:, None, :]).permute(1, 2, 0) + (w - 1)
    return d[:, :, 0] * (2 * w - 1) + d[:, :, 1]


def make_state_dict(cfg: OfficialConfig, seed: int) -> OrderedDict:
    g = torch.Generator().manual_seed(seed)
    shapes = {k: v.shape for k, v in OfficialFish2Mesh(cfg).state_dict().items()}
    for k, (shape, _) in expected_ignored(cfg).items():
        shapes[k] = torch.Size(shape)
    sd = OrderedDict()
    for k in sorted(shapes):
        shape = shapes[k]
        if k.endswith("relative_position_index"):
            sd[k] = relative_position_index(cfg.window)
        elif k.endswith("relative_position_bias_table"):
            sd[k] = 0.02 * torch.randn(shape, generator=g)
        elif k == "pos_embedding":
            sd[k] = 0.1 * torch.randn(shape, generator=g)
        elif "norm" in k.split(".")[-2] and k.endswith(".weight"):
            sd[k] = 1.0 + 0.1 * torch.randn(shape, generator=g)
        elif "norm" in k.split(".")[-2] and k.endswith(".bias"):
            sd[k] = 0.1 * torch.randn(shape, generator=g)
        else:
            wkey = k[: -len(".bias")] + ".weight" if k.endswith(".bias") else k
            wshape = shapes[wkey]
            fan_in = int(torch.tensor(wshape[1:]).prod()) if len(wshape) > 1 else int(wshape[0])
            bound = fan_in ** -0.5
            sd[k] = (torch.rand(shape, generator=g) * 2 - 1) * bound
    for k, (shape, dtype) in SMPL_BUFFERS.items():
        sd[k] = torch.zeros(shape, dtype=dtype)
    return sd


def make_checkpoint(cfg: OfficialConfig, seed: int) -> dict:
    sd = make_state_dict(cfg, seed)
    n_params = sum(1 for k in sd if not k.startswith("smpl_model.") and not k.endswith("relative_position_index"))
    return {
        "epoch": 0,
        "state_dict": sd,
        "optimizer": {"state": {}, "param_groups": [{
            "lr": 1e-4, "betas": (0.9, 0.999), "eps": 1e-8, "weight_decay": 0, "amsgrad": False,
            "params": list(range(n_params))}]},
        "lr_scheduler": {"factor": 0.8, "min_lrs": [0], "patience": 4, "cooldown": 0, "cooldown_counter": 0,
                          "mode": "min", "threshold": 1e-4, "threshold_mode": "rel", "best": float("inf"),
                          "num_bad_epochs": 0, "mode_worse": float("inf"), "eps": 1e-8, "last_epoch": 0,
                          "_last_lr": [1e-4]},
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", choices=sorted(CONFIGS), default="full")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", required=True)
    a = ap.parse_args(argv)
    torch.save(make_checkpoint(CONFIGS[a.config], a.seed), a.out)
    print(a.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
