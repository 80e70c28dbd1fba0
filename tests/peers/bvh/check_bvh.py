"""Independent BVH check for `f2m export bvh` (docs/interop.md): `bvhio` (PyPI) reads the
file, poses its hierarchy frame by frame and gives each joint's world position; those must
match the replay's `joints_in_head_m` (the JSON lines the BVH was made from) within
`--tol-m`. Also checks the frame count, the frame time and the joint names (SMPL's).

Run: python tests/peers/bvh/check_bvh.py --bvh walk.bvh --jsonl walk.jsonl [--tol-m 1e-3]
Prints `bvh: OK ...` and the worst error; exits 1 on a mismatch.
"""

import argparse
import json
import sys

import bvhio

SMPL = ["pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2",
        "left_ankle", "right_ankle", "spine3", "left_foot", "right_foot", "neck", "left_collar",
        "right_collar", "head", "left_shoulder", "right_shoulder", "left_elbow", "right_elbow",
        "left_wrist", "right_wrist", "left_hand", "right_hand"]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bvh", required=True)
    ap.add_argument("--jsonl", required=True)
    ap.add_argument("--tol-m", type=float, default=1e-3)
    ap.add_argument("--fps", type=float, default=30.0)
    a = ap.parse_args()
    lines = [json.loads(l) for l in open(a.jsonl) if l.strip()]
    container = bvhio.readAsBvh(a.bvh)
    assert container.FrameCount == len(lines), (container.FrameCount, len(lines))
    assert abs(container.FrameTime - 1.0 / a.fps) < 1e-6, container.FrameTime
    root = bvhio.readAsHierarchy(a.bvh)
    joints = {j.Name: j for j, _, _ in root.layout()}
    assert sorted(joints) == sorted(SMPL), sorted(joints)
    worst = 0.0
    for f, line in enumerate(lines):
        root.loadPose(f, recursive=True)
        for i, name in enumerate(SMPL):
            p = joints[name].PositionWorld
            want = line["joints_in_head_m"][i]
            d = sum((p[k] - want[k]) ** 2 for k in range(3)) ** 0.5
            worst = max(worst, d)
    ok = worst <= a.tol_m
    print(f"bvh: {'OK' if ok else 'MISMATCH'} {len(lines)} frames, 24 joints, worst joint error {worst:.3e} m (tolerance {a.tol_m} m)")
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()
