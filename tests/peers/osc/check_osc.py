"""Independent receiver for `f2m replay --link vmc:` / `vrchat:` (docs/interop.md).

A python-osc `BlockingOSCUDPServer` (one thread, so messages are handled in arrival order) on 127.0.0.1 (ephemeral port) receives everything
`f2m replay <rec> --link <proto>:127.0.0.1:<port> --out replay.jsonl` sends; a catch-all
dispatcher handler records every message with its address and argument types. Then:

- VMC: each bundle's messages are `/VMC/Ext/OK` (iiii = 1 3 0 1), `/VMC/Ext/T` (f),
  `/VMC/Ext/Root/Pos` and 22 `/VMC/Ext/Bone/Pos` (s fffffff, Unity HumanBodyBones names).
  Global positions are rebuilt from the root and the bones' local positions and
  rotations along Unity's Humanoid hierarchy (quaternion maths written out below) and
  compared with the replay's `link_joints_in_head_m` mirrored (x -> -x) and raised by the
  root height: within 1 mm.
- VRChat: per pose `/tracking/trackers/head/position|rotation` (fff, zeros) and
  `/tracking/trackers/{1..8}/position|rotation` (fff); positions within 1 mm of the
  mirrored joints (hip 0, chest 9, feet 7 8, knees 4 5, elbows 18 19).

Pure Python besides python-osc (requirements.txt). Prints `vmc: OK ...` / `vrchat: OK ...`.
Run: python tests/peers/osc/check_osc.py --f2m target/release/f2m --rec models/demo/demo.f2mrec
"""

import argparse
import json
import math
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from pythonosc.dispatcher import Dispatcher
from pythonosc.osc_server import BlockingOSCUDPServer

HUMANOID = [  # bone, parent, SMPL joint
    ("Hips", None, 0), ("Spine", "Hips", 3), ("Chest", "Spine", 6), ("UpperChest", "Chest", 9),
    ("Neck", "UpperChest", 12), ("Head", "Neck", 15),
    ("LeftShoulder", "UpperChest", 13), ("LeftUpperArm", "LeftShoulder", 16),
    ("LeftLowerArm", "LeftUpperArm", 18), ("LeftHand", "LeftLowerArm", 20),
    ("RightShoulder", "UpperChest", 14), ("RightUpperArm", "RightShoulder", 17),
    ("RightLowerArm", "RightUpperArm", 19), ("RightHand", "RightLowerArm", 21),
    ("LeftUpperLeg", "Hips", 1), ("LeftLowerLeg", "LeftUpperLeg", 4), ("LeftFoot", "LeftLowerLeg", 7),
    ("LeftToes", "LeftFoot", 10),
    ("RightUpperLeg", "Hips", 2), ("RightLowerLeg", "RightUpperLeg", 5), ("RightFoot", "RightLowerLeg", 8),
    ("RightToes", "RightFoot", 11),
]
TRACKER_JOINTS = {1: 0, 2: 9, 3: 7, 4: 8, 5: 4, 6: 5, 7: 18, 8: 19}
ROOT_HEIGHT_M = 1.6


def qmul(a, b):
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz)


def qrot(q, v):
    p = qmul(qmul(q, (v[0], v[1], v[2], 0.0)), (-q[0], -q[1], -q[2], q[3]))
    return p[:3]


def dist(a, b):
    return math.sqrt(sum((x - y) ** 2 for x, y in zip(a, b)))


def receive(f2m, rec, proto, extra):
    got = []
    lock = threading.Lock()

    def handler(address, *args):
        with lock:
            got.append((address, args, time.monotonic()))

    d = Dispatcher()
    d.set_default_handler(handler)
    server = BlockingOSCUDPServer(("127.0.0.1", 0), d)
    port = server.server_address[1]
    t = threading.Thread(target=server.serve_forever, daemon=True)
    t.start()
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "replay.jsonl"
        cmd = [f2m, "replay", rec, "--link", f"{proto}:127.0.0.1:{port}", "--out", str(out), "-q", *extra]
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
        if r.returncode != 0:
            sys.exit(f"f2m failed: {r.stdout}\n{r.stderr}")
        time.sleep(0.5)
        lines = [json.loads(l) for l in out.read_text().splitlines() if l.strip()]
    server.shutdown()
    return got, lines


def types(args):
    return "".join({int: "i", float: "f", str: "s"}[type(a)] for a in args)


def check_vmc(f2m, rec):
    got, lines = receive(f2m, rec, "vmc", [])
    # Group by bundle: each starts with /VMC/Ext/OK (python-osc delivers bundle elements in order).
    frames = []
    for addr, args, _ in got:
        if addr == "/VMC/Ext/OK":
            assert types(args) == "iiii" and list(args) == [1, 3, 0, 1], args
            frames.append({})
        elif addr == "/VMC/Ext/T":
            assert types(args) == "f"
        elif addr in ("/VMC/Ext/Root/Pos", "/VMC/Ext/Bone/Pos"):
            assert types(args) == "sfffffff", (addr, args)
            frames[-1][args[0]] = (args[1:4], args[4:8])
        else:
            raise AssertionError(f"unexpected address {addr}")
    assert len(frames) == len(lines), (len(frames), len(lines))
    worst = 0.0
    for f, line in zip(frames, lines):
        assert set(f) == {"root"} | {b for b, _, _ in HUMANOID}, sorted(f)
        g = {None: f["root"]}
        for bone, parent, smpl in HUMANOID:
            pp, pq = g[parent]
            lp, lq = f[bone]
            pos = tuple(a + b for a, b in zip(pp, qrot(pq, lp)))
            g[bone] = (pos, qmul(pq, lq))
            j = line["link_joints_in_head_m"][smpl]
            want = (-j[0], j[1] + ROOT_HEIGHT_M, j[2])
            worst = max(worst, dist(pos, want))
    assert worst < 1e-3, worst
    print(f"vmc: OK {len(frames)} bundles, {len(got)} messages, worst rebuilt joint {worst:.3e} m")


def check_vrchat(f2m, rec):
    got, lines = receive(f2m, rec, "vrchat", ["--filter", "off"])
    frames = []
    for addr, args, _ in got:
        assert types(args) == "fff", (addr, args)
        parts = addr.split("/")
        assert parts[:3] == ["", "tracking", "trackers"] and parts[4] in ("position", "rotation"), addr
        if parts[3] == "head":
            assert list(args) == [0.0, 0.0, 0.0]
            if parts[4] == "position":
                frames.append({})
            continue
        n = int(parts[3])
        assert 1 <= n <= 8, addr
        frames[-1][(n, parts[4])] = args
    assert len(frames) == len(lines), (len(frames), len(lines))
    worst = 0.0
    for f, line in zip(frames, lines):
        assert len(f) == 16
        for n, j in TRACKER_JOINTS.items():
            p = line["link_joints_in_head_m"][j]
            worst = max(worst, dist(f[(n, "position")], (-p[0], p[1], p[2])))
    assert worst < 1e-3, worst
    print(f"vrchat: OK {len(frames)} poses, {len(got)} messages, worst tracker position {worst:.3e} m")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--f2m", required=True)
    ap.add_argument("--rec", required=True)
    a = ap.parse_args()
    check_vmc(a.f2m, a.rec)
    check_vrchat(a.f2m, a.rec)


if __name__ == "__main__":
    main()
