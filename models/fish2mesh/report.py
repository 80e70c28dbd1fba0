"""Where the model fails: per joint, in view vs out of view, per subject, per activity (when
the split's labels carry one), against a constant mean skeleton on the same frames, and
how well the confidence tracks the error.

    python -m models.fish2mesh.report --data models/fish2mesh/runs/data --mean-from 'train_*' \
        --onnx models/edge/edge_f32.onnx --split test --split heldout_style --split heldout_lens \
        --json docs/model_report.json --plot docs/model_report.png

For every split: MPJPE / PA-MPJPE (mm) of the model and of the constant skeleton (the
mean of the training joints in the camera frame, the same for every frame: what a
model that ignores the image scores), their ratio (the generalisation checks ask for at
most 2/3), per-joint errors, errors of joints in the view (the ground truth's
`in_image`) vs out of it, the per-subject distribution, and, when the graph has the
`error_mm` output (the error head, `train_conf.py`) or the `joints_aux` output, the
Spearman correlation between the per-frame confidence and the per-frame MPJPE: the
runtime's formula, `exp(-e / 80 mm)` of the predicted error, or without the error head
`exp(-d / 0.08 m)`, d the mean distance between the SMPL-decoded and the auxiliary
pelvis-relative joints (both are reported when both exist).
"""
from __future__ import annotations

import argparse
import json
import sys

import numpy as np
import torch

from .body import JointDecoder, load_body_npz
from .contract import (CONFIDENCE_HEAD_WEIGHT, CONFIDENCE_SCALE_M, INPUT_EPE, INPUT_IMAGE, JOINT_NAMES, N_JOINTS,
                       OUTPUT_ERROR_MM, OUTPUT_JOINTS_AUX, OUTPUT_PARAMS)
from .metrics import confidence_estimate, similarity_align, spearman
from .train import Split, decode, predict


def onnx_outputs(path: str, split: Split):
    import onnx

    from .graph import session
    from .quantize import epe_input

    epe = epe_input(onnx.load(path))
    sess = session(path, "basic")
    names = [o.name for o in sess.get_outputs()]
    want = [OUTPUT_PARAMS] + [k for k in (OUTPUT_JOINTS_AUX, OUTPUT_ERROR_MM) if k in names]
    ps, ja, em = [], [], []
    for i in range(split.n):
        b = split.batch(np.array([i]))
        out = dict(zip(want, sess.run(want, {INPUT_IMAGE: b["image"].numpy(), INPUT_EPE: epe})))
        ps.append(out[OUTPUT_PARAMS][0])
        if OUTPUT_JOINTS_AUX in out:
            ja.append(out[OUTPUT_JOINTS_AUX][0])
        if OUTPUT_ERROR_MM in out:
            em.append(float(out[OUTPUT_ERROR_MM].reshape(-1)[0]))
    return np.stack(ps), (np.stack(ja) if ja else None), (np.array(em) if em else None)


def split_report(name, split: Split, params, joints_aux, mean_joints_m, dec, error_mm=None) -> dict:
    _, _, _, joints = decode(torch.from_numpy(params.astype(np.float32)), dec)
    pred = joints.numpy().astype(np.float64) * 1000
    gt = split.joints_in_cam_m[:split.n].astype(np.float64) * 1000
    n = len(gt)
    const = np.broadcast_to(mean_joints_m * 1000, gt.shape)
    e = np.linalg.norm(pred - gt, axis=-1)  # [N,24]
    e_pa = np.linalg.norm(similarity_align(pred, gt) - gt, axis=-1)
    c = np.linalg.norm(const - gt, axis=-1)
    c_pa = np.linalg.norm(similarity_align(np.ascontiguousarray(const), gt) - gt, axis=-1)
    vis = split.mask_2d[:n]
    r = {"split": name, "n": n, "mpjpe_mm": float(e.mean()), "pa_mpjpe_mm": float(e_pa.mean()),
         "const_mpjpe_mm": float(c.mean()), "const_pa_mpjpe_mm": float(c_pa.mean()),
         "pa_ratio_to_const": float(e_pa.mean() / c_pa.mean()),
         "per_joint_pa_mm": {JOINT_NAMES[j]: float(e_pa[:, j].mean()) for j in range(N_JOINTS)},
         "per_joint_mpjpe_mm": {JOINT_NAMES[j]: float(e[:, j].mean()) for j in range(N_JOINTS)},
         "in_view": {"joints": int(vis.sum()), "mpjpe_mm": float(e[vis].mean()) if vis.any() else None,
                     "pa_mpjpe_mm": float(e_pa[vis].mean()) if vis.any() else None},
         "out_of_view": {"joints": int((~vis).sum()), "mpjpe_mm": float(e[~vis].mean()) if (~vis).any() else None,
                         "pa_mpjpe_mm": float(e_pa[~vis].mean()) if (~vis).any() else None}}
    if split.subject_id is not None:
        sid = split.subject_id[:n]
        per = np.array([e_pa[sid == s].mean() for s in np.unique(sid)])
        r["per_subject_pa_mm"] = {"subjects": int(per.size), "median": float(np.median(per)),
                                  "p90": float(np.percentile(per, 90)), "worst": float(per.max()),
                                  "best": float(per.min())}
    acts = getattr(split, "activity", None)
    if acts is not None:
        names = split.meta[0].get("activities") if getattr(split, "meta", None) else None
        label = (lambda a: names[int(a)] if names and 0 <= int(a) < len(names) else str(a))
        r["per_activity_pa_mm"] = {label(a): {"pa_mpjpe_mm": float(e_pa[acts[:n] == a].mean()),
                                              "mpjpe_mm": float(e[acts[:n] == a].mean()),
                                              "frames": int((acts[:n] == a).sum())} for a in np.unique(acts[:n])}
    if joints_aux is not None:
        rel = joints.numpy() - joints.numpy()[:, :1]
        d = np.linalg.norm(rel - joints_aux, axis=-1).mean(-1)
        conf = np.exp(-d / CONFIDENCE_SCALE_M)
        r["confidence_disagreement"] = {"formula": f"exp(-d / {CONFIDENCE_SCALE_M} m)", "mean": float(conf.mean()),
                                        "spearman_vs_frame_mpjpe": spearman(conf, e.mean(-1)),
                                        "spearman_vs_frame_pa_mpjpe": spearman(conf, e_pa.mean(-1))}
        r["confidence"] = dict(r["confidence_disagreement"], source="joints_aux disagreement")
        r["aux_joints_pa_mpjpe_mm"] = float(np.linalg.norm(
            similarity_align(joints_aux.astype(np.float64) * 1000, gt - gt[:, :1]) - (gt - gt[:, :1]), axis=-1).mean())
    if error_mm is not None:
        em = np.asarray(error_mm, np.float64)
        head_conf = np.exp(-(em / 1000) / CONFIDENCE_SCALE_M)
        r["confidence_error_head"] = {"formula": f"exp(-error_mm / {CONFIDENCE_SCALE_M * 1000:g} mm)",
                                      "spearman_vs_frame_mpjpe": spearman(head_conf, e.mean(-1)),
                                      "predicted_mpjpe_mm_mean": float(em.mean()), "mpjpe_mm_mean": float(e.mean())}
        if joints_aux is not None:  # the runtime's combination (f2m_runtime::pipeline)
            est = confidence_estimate(em, d * 1000)
            formula = (f"exp(-error_mm^{CONFIDENCE_HEAD_WEIGHT:.3g} * d_mm^{1 - CONFIDENCE_HEAD_WEIGHT:.3g} / "
                       f"{CONFIDENCE_SCALE_M * 1000:g} mm)")
            source = "error head and joints_aux disagreement (weighted geometric mean)"
        else:
            est, formula, source = em, r["confidence_error_head"]["formula"], "error head (graph output error_mm)"
        conf = np.exp(-(est / 1000) / CONFIDENCE_SCALE_M)
        r["confidence"] = {"source": source, "formula": formula, "mean": float(conf.mean()),
                           "spearman_vs_frame_mpjpe": spearman(conf, e.mean(-1)),
                           "spearman_vs_frame_pa_mpjpe": spearman(conf, e_pa.mean(-1))}
    r["_per_frame_pa"] = e_pa.mean(-1)
    r["_per_joint"] = (e_pa.mean(0), c_pa.mean(0))
    r["_vis"] = (float(e_pa[vis].mean()) if vis.any() else np.nan, float(e_pa[~vis].mean()) if (~vis).any() else np.nan)
    return r


def plot(reports: list[dict], png: str, title: str):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 3, figsize=(15, 4.2), gridspec_kw={"width_ratios": [3, 1.2, 1.4]})
    w = 0.8 / max(1, len(reports))
    x = np.arange(N_JOINTS)
    for k, r in enumerate(reports):
        pj, cj = r["_per_joint"]
        ax[0].bar(x + k * w, pj, w, label=f"{r['split']} model")
        ax[0].plot(x + k * w, cj, "k_", markersize=8)
    ax[0].set_xticks(x + 0.4 - w / 2, JOINT_NAMES, rotation=70, fontsize=7)
    ax[0].set_ylabel("PA-MPJPE mm"); ax[0].set_title("per joint (black: constant mean skeleton)")
    ax[0].legend(fontsize=7)
    for k, r in enumerate(reports):
        iv, ov = r["_vis"]
        ax[1].bar([k - 0.2, k + 0.2], [iv, ov], 0.4, color=["C2", "C3"])
    ax[1].set_xticks(range(len(reports)), [r["split"] for r in reports], rotation=20, fontsize=7)
    ax[1].set_title("in view (green) vs out of view (red)"); ax[1].set_ylabel("PA mm")
    for r in reports:
        ax[2].hist(r["_per_frame_pa"], bins=40, histtype="step", label=r["split"])
    ax[2].set_xlabel("per-frame PA-MPJPE mm"); ax[2].set_title("frames"); ax[2].legend(fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(png, dpi=90)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True)
    ap.add_argument("--mean-from", required=True, help="training splits (globs) for the constant skeleton")
    ap.add_argument("--split", action="append", required=True)
    ap.add_argument("--ckpt")
    ap.add_argument("--onnx")
    ap.add_argument("--n", type=int, default=None)
    ap.add_argument("--body", default="models/body/open_body.npz")
    ap.add_argument("--json")
    ap.add_argument("--plot")
    a = ap.parse_args(argv)
    torch.set_num_threads(1)
    dec = JointDecoder(load_body_npz(a.body))
    tr = Split(a.data, a.mean_from, in_ram=False)
    mean_joints = tr.joints_in_cam_m.astype(np.float64).mean(0)
    model = None
    if a.ckpt:
        from .export import load_ckpt
        model = load_ckpt(a.ckpt)
    elif not a.onnx:
        ap.error("--ckpt or --onnx")
    reports = []
    for s in a.split:
        sp = Split(a.data, s, a.n, in_ram=False)
        if model is not None:
            p, ja, em = predict(model, sp, dec, aux=True)
            p, ja, em = p.numpy(), (ja.numpy() if ja is not None else None), (em.numpy() if em is not None else None)
        else:
            p, ja, em = onnx_outputs(a.onnx, sp)
        reports.append(split_report(s, sp, p, ja, mean_joints, dec, em))
    out = {"source": a.ckpt or a.onnx, "splits": [{k: v for k, v in r.items() if not k.startswith("_")} for r in reports]}
    for r in out["splits"]:
        line = (f"{r['split']}: n {r['n']}, MPJPE {r['mpjpe_mm']:.1f}, PA-MPJPE {r['pa_mpjpe_mm']:.1f} mm; "
                f"constant skeleton PA {r['const_pa_mpjpe_mm']:.1f} (ratio {r['pa_ratio_to_const']:.2f}); "
                f"in view PA {r['in_view']['pa_mpjpe_mm']}, out of view {r['out_of_view']['pa_mpjpe_mm']}")
        if "confidence" in r:
            line += f"; confidence ({r['confidence']['source']}) Spearman vs MPJPE {r['confidence']['spearman_vs_frame_mpjpe']:.2f}"
        print(line)
    if a.json:
        json.dump(out, open(a.json, "w"), indent=1)
    if a.plot:
        plot(reports, a.plot, f"{out['source']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
