"""Import a BVH from `f2m export bvh` with Blender's own importer, headless, and compare
the imported armature's joint positions with the replay's (docs/interop.md).

Run: blender --background --factory-startup --python tests/peers/bvh/blender_import.py -- \
         --bvh walk.bvh --jsonl walk.jsonl [--tol-m 1e-3]
Blender's importer (io_anim_bvh, default options: forward -Z, up Y, scale 1) turns BVH's
Y-up into Blender's Z-up; the same axis conversion is applied to the expected joints.
Each pose bone's head in world space at scene frame 1 + i is compared with joint i's
`joints_in_head_m`. Prints `blender: OK ...` or `blender: MISMATCH ...`, exits 1 on a
mismatch.
"""

import builtins
import json
import sys

import bpy
from bpy_extras.io_utils import axis_conversion
from mathutils import Vector


# Debian's Blender 3.4 runs on Python 3.11, where open()'s "U" mode is gone, but its BVH
# importer still opens with "rU": drop the "U" (it only meant universal newlines, the
# default since Python 3).
_open = builtins.open


def _open_without_u(file, mode="r", *a, **k):
    return _open(file, mode.replace("U", "") if isinstance(mode, str) else mode, *a, **k)


builtins.open = _open_without_u


def main():
    argv = sys.argv[sys.argv.index("--") + 1:]
    args = dict(zip(argv[0::2], argv[1::2]))
    tol = float(args.get("--tol-m", "1e-3"))
    lines = [json.loads(l) for l in open(args["--jsonl"]) if l.strip()]
    bpy.ops.import_anim.bvh(filepath=args["--bvh"], global_scale=1.0, frame_start=1,
                            use_fps_scale=False, update_scene_fps=True, update_scene_duration=True,
                            axis_forward="-Z", axis_up="Y")
    arm = next(o for o in bpy.context.scene.objects if o.type == "ARMATURE")
    conv = axis_conversion(from_forward="-Z", from_up="Y").to_4x4()
    names = ["pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2",
             "left_ankle", "right_ankle", "spine3", "left_foot", "right_foot", "neck", "left_collar",
             "right_collar", "head", "left_shoulder", "right_shoulder", "left_elbow", "right_elbow",
             "left_wrist", "right_wrist", "left_hand", "right_hand"]
    worst = 0.0
    for i, line in enumerate(lines):
        bpy.context.scene.frame_set(1 + i)
        for j, name in enumerate(names):
            got = arm.matrix_world @ arm.pose.bones[name].head
            want = conv @ Vector(line["joints_in_head_m"][j])
            worst = max(worst, (got - want).length)
    ok = worst <= tol
    print(f"blender: {'OK' if ok else 'MISMATCH'} {len(lines)} frames, worst joint {worst:.3e} m "
          f"(Blender {bpy.app.version_string}, fps {bpy.context.scene.render.fps})")
    sys.exit(0 if ok else 1)


main()
