"""Golden byte vectors for the joints link (PROTOCOL.md), from peer implementations.

Packets are built with Python's `struct` (little-endian layout as PROTOCOL.md gives it)
and `zlib.crc32` (CRC-32/ISO-HDLC); frames with the `cobs` package (PyPI) plus the 0x00
delimiter. Nothing here imports the Rust code: the Rust side must produce the same bytes.

Rerun: .venv/bin/python tests/peers/link/golden_packets.py --rust (with requirements.txt installed)
Writes tests/golden/link_packets.json and the fuzz seed corpus
fuzz/corpus/link_decode/seed-* (each packet alone, and one byte stream of frames with
garbage, a cut frame and an empty frame). Deterministic: same bytes every run.
"""

import json
import struct
import sys
import zlib
from pathlib import Path

from cobs import cobs

MAGIC = b"FM"
VERSION = 2
KIND_POSE, KIND_HEARTBEAT, KIND_STATUS = 1, 2, 3
FLAG_ROTATIONS, FLAG_BETAS, FLAG_ROOT_RELATIVE, FLAG_IN_VIEW = 0x0001, 0x0002, 0x0004, 0x0008
JOINTS = 24
BETAS = 10


def header(kind, flags, length, sequence, ts_emit_ns):
    # magic[2] version u8 kind u8 flags u16 length u16 sequence u32 ts_emit_ns u64 = 20 bytes
    return MAGIC + struct.pack("<BBHHIQ", VERSION, kind, flags, length, sequence, ts_emit_ns)


def seal(body):
    return body + struct.pack("<I", zlib.crc32(body) & 0xFFFFFFFF)


def f32(x):
    # Every value below is a dyadic rational, exact in f32: no rounding question.
    b = struct.pack("<f", x)
    assert struct.unpack("<f", b)[0] == x, x
    return b


def joints():
    return [[j / 16.0, -(j / 8.0) - 0.25, 0.5 + j / 32.0] for j in range(JOINTS)]


def rotations():
    return [[0.5, 0.5, 0.5, 0.5] if j % 2 else [0.0, 0.0, 0.0, 1.0] for j in range(JOINTS)]


def betas():
    return [-1.0 + 0.25 * i for i in range(BETAS)]


def pose(sequence, ts_capture_ns, ts_emit_ns, confidence, rot, bet, in_view=None, root_relative=False):
    flags = (FLAG_ROTATIONS if rot is not None else 0) | (FLAG_BETAS if bet is not None else 0) \
        | (FLAG_IN_VIEW if in_view is not None else 0) | (FLAG_ROOT_RELATIVE if root_relative else 0)
    # root_relative changes no layout: the length is the same with or without it.
    length = 20 + 8 + 4 + JOINTS * 12 + (JOINTS * 16 if rot is not None else 0) \
        + (BETAS * 4 if bet is not None else 0) + (4 if in_view is not None else 0) + 4
    out = header(KIND_POSE, flags, length, sequence, ts_emit_ns)
    out += struct.pack("<Q", ts_capture_ns) + f32(confidence)
    for xyz in joints():
        out += b"".join(f32(c) for c in xyz)
    if rot is not None:
        for q in rot:
            out += b"".join(f32(c) for c in q)
    if bet is not None:
        out += b"".join(f32(b) for b in bet)
    if in_view is not None:
        out += struct.pack("<I", in_view)
    out = seal(out)
    assert len(out) == length
    return out


def heartbeat(sequence, ts_emit_ns, uptime_ns, frames_captured, frames_dropped):
    # frames_captured u32 @20, frames_dropped u32 @24, uptime_ns u64 @28, crc @36
    out = header(KIND_HEARTBEAT, 0, 40, sequence, ts_emit_ns)
    out += struct.pack("<IIQ", frames_captured, frames_dropped, uptime_ns)
    return seal(out)


def status(sequence, ts_emit_ns, state, code, captured, stale, corrupt, reopens):
    # frames_captured @20, dropped_stale @24, dropped_corrupt @28, camera_reopens @32 (u32),
    # state u8 @36, reserved u8 @37, code u16 @38, crc @40
    out = header(KIND_STATUS, 0, 44, sequence, ts_emit_ns)
    out += struct.pack("<IIIIBBH", captured, stale, corrupt, reopens, state, 0, code)
    return seal(out)


def case(name, fields, packet):
    frame = cobs.encode(packet) + b"\x00"
    return {"name": name, "fields": fields, "packet_hex": packet.hex(), "frame_hex": frame.hex()}


def main():
    cases = []
    base = {"ts_capture_ns": 1_000_000_000, "ts_emit_ns": 1_012_500_000, "confidence": 0.75,
            "joints_in_head_m": joints()}
    cases.append(case("pose_full", {"kind": "pose", "sequence": 7, **base,
                                    "rotations": rotations(), "betas": betas()},
                      pose(7, 1_000_000_000, 1_012_500_000, 0.75, rotations(), betas())))
    cases.append(case("pose_joints_only", {"kind": "pose", "sequence": 8, **base},
                      pose(8, 1_000_000_000, 1_012_500_000, 0.75, None, None)))
    cases.append(case("pose_rotations", {"kind": "pose", "sequence": 0xFFFFFFFF, **base,
                                         "rotations": rotations()},
                      pose(0xFFFFFFFF, 1_000_000_000, 1_012_500_000, 0.75, rotations(), None)))
    cases.append(case("pose_betas", {"kind": "pose", "sequence": 0, **base, "betas": betas()},
                      pose(0, 1_000_000_000, 1_012_500_000, 0.75, None, betas())))
    cases.append(case("pose_in_view", {"kind": "pose", "sequence": 11, **base,
                                       "rotations": rotations(), "betas": betas(),
                                       "in_view_mask": 0x00F0F0F5},
                      pose(11, 1_000_000_000, 1_012_500_000, 0.75, rotations(), betas(), 0x00F0F0F5)))
    cases.append(case("pose_confidence_unknown",
                      {"kind": "pose", "sequence": 12, **base, "confidence": -1.0,
                       "in_view_mask": 0x00FFFFFF},
                      pose(12, 1_000_000_000, 1_012_500_000, -1.0, None, None, 0x00FFFFFF)))
    cases.append(case("heartbeat", {"kind": "heartbeat", "sequence": 9, "ts_emit_ns": 2_000_000_000,
                                    "uptime_ns": 61_000_000_000, "frames_captured": 1830,
                                    "frames_dropped": 12},
                      heartbeat(9, 2_000_000_000, 61_000_000_000, 1830, 12)))
    cases.append(case("status_no_camera", {"kind": "status", "sequence": 10,
                                           "ts_emit_ns": 3_000_000_000, "state": "no_camera",
                                           "code": 19, "frames_captured": 1830,
                                           "dropped_stale": 40, "dropped_corrupt": 2,
                                           "camera_reopens": 3},
                      status(10, 3_000_000_000, 1, 19, 1830, 40, 2, 3)))
    # A root-relative pose (rotmat229 graph) as fish2meshd sends it: no joints_aux, so the
    # confidence is unknown; no projection, so the in-view mask is 0. Last, so that the
    # cases above keep their indices.
    cases.append(case("pose_root_relative",
                      {"kind": "pose", "sequence": 13, **base, "confidence": -1.0,
                       "rotations": rotations(), "betas": betas(), "in_view_mask": 0,
                       "root_relative": True},
                      pose(13, 1_000_000_000, 1_012_500_000, -1.0, rotations(), betas(), 0, True)))
    root = Path(__file__).resolve().parents[3]
    corpus = root / "fuzz" / "corpus" / "link_decode"
    corpus.mkdir(parents=True, exist_ok=True)
    frames = b"".join(bytes.fromhex(c["frame_hex"]) for c in cases)
    for c in cases:
        (corpus / f"seed-{c['name']}").write_bytes(bytes.fromhex(c["packet_hex"]))
    cut = bytes.fromhex(cases[6]["frame_hex"])[:-5]
    (corpus / "seed-stream").write_bytes(b"\x00" + frames + b"\x41" * 9 + b"\x00\x00" + cut + b"\x00" + frames)
    out = root / "tests" / "golden" / "link_packets.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"generator": "tests/peers/link/golden_packets.py",
                               "cases": cases}, indent=1) + "\n")
    if "--rust" in sys.argv:
        for c in cases:
            if c["name"] in ("heartbeat", "status_no_camera", "pose_joints_only"):
                b = bytes.fromhex(c["packet_hex"])
                print(c["name"])
                for i in range(0, len(b), 16):
                    print("    " + " ".join(f"0x{x:02x}," for x in b[i:i + 16]))
    print(f"wrote {out}", file=sys.stderr)


if __name__ == "__main__":
    main()
