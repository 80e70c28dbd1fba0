"""Cross-check: the numpy reader models/fish2mesh/f2mrec.py against the Rust writer.

Reads tests/fixtures/recording/tiny.f2mrec (written by the Rust test
`recording_format::fixture_matches_the_writer`) and checks every field against the
same deterministic content formula the Rust test uses; then checks torn-tail and
flipped-byte handling on copies, and the YUYV conversion against OpenCV's golden.
Run: .venv/bin/python tests/peers/recording/check_f2mrec.py  (exit 0 = pass)
"""
import pathlib
import sys
import tempfile

import numpy as np

root = pathlib.Path(__file__).resolve().parents[3]
sys.path.insert(0, str(root / "models" / "fish2mesh"))
import f2mrec  # noqa: E402

CALIB = "# test lens\nmodel = \"equidistant\"\nwidth_px = 8\nheight_px = 4\nf_px = 2.5\n"
LAYOUTS = [("YUYV", 8, 4, 18), ("GREY", 6, 3, 6), ("RGB24", 4, 3, 12), ("MJPEG", 16, 8, 0)]


def payload_for(i):
    fmt, w, h, s = LAYOUTS[i % 4]
    n = 40 + i % 7 if fmt == "MJPEG" else s * h
    return np.array([(i * 31 + k * 7 + 3) % 251 for k in range(n)], dtype=np.uint8)


def gt_for(i):
    if i % 3 == 2:
        return None
    f = np.float32(i)
    j = np.arange(24, dtype=np.float32)
    return {
        "subject_id": 100 + i,
        "flags": f2mrec.MOUNT_KNOWN,
        "betas": (f * np.float32(0.1) + np.arange(10, dtype=np.float32)).astype(np.float32),
        "pose_axis_angle": np.stack([f + j * np.float32(0.01), -j, np.full(24, 0.5, np.float32)], 1),
        "joints_in_cam_m": np.stack([j * np.float32(0.02), np.full(24, np.float32(0.3) + f * np.float32(0.001)), np.full(24, 0.7, np.float32)], 1),
        "joints_2d_px": np.stack([j * np.float32(10.0) + f, np.float32(5.0) * j], 1),
        "transl_m": np.array([np.float32(0.01) * f, 0.2, 0.9], np.float32),
        "cam_from_head": np.array([[1, 0, 0, 0], [0, 0, -1, 0.05], [0, 1, 0, np.float32(0.1) + f]], np.float32),
        "in_image": 0x00FFFF00 | i,
        "visible": 0x0000FF00 | i,
    }


def check(path, n, indexed):
    rec = f2mrec.Recording(path)
    assert rec.indexed == indexed, (rec.indexed, indexed)
    assert len(rec) == n, len(rec)
    assert rec.calibration_toml == CALIB
    assert rec.metadata == {"producer": "f2m-tests", "split": "val", "synth_seed": "7"}, rec.metadata
    for i in range(n):
        m, p, gt = rec.read(i)
        fmt, w, h, s = LAYOUTS[i % 4]
        assert (m.pixel_format, m.width_px, m.height_px, m.stride_bytes) == (fmt, w, h, s), m
        assert m.v4l2_sequence == 10 + 2 * i and m.ts_capture_ns == 1_000_000_000 + i * 33_333_333, m
        assert np.array_equal(p, payload_for(i)), i
        want = gt_for(i)
        assert (gt is None) == (want is None), i
        if want is not None:
            for k, v in want.items():
                got = gt[k]
                assert np.array_equal(np.asarray(got, dtype=np.asarray(v).dtype), np.asarray(v)), (i, k, got, v)
        if fmt != "MJPEG":
            assert rec.rgb(i).shape == (h, w, 3)
    return rec


fixture = root / "tests" / "fixtures" / "recording" / "tiny.f2mrec"
data = fixture.read_bytes()
rec = check(fixture, 5, True)
last, frames_end = rec.offsets[-1], rec.data_end
with tempfile.TemporaryDirectory() as d:
    d = pathlib.Path(d)
    # Without the footer: the scan finds the same frames.
    (d / "noindex.f2mrec").write_bytes(data[:frames_end])
    check(d / "noindex.f2mrec", 5, False)
    # Cut inside the last frame: tail reported, 4 frames read.
    for cut in range(last + 1, frames_end, 37):
        (d / "cut.f2mrec").write_bytes(data[:cut])
        r = check(d / "cut.f2mrec", 4, False)
        assert r.truncated_tail == last, (cut, r.truncated_tail)
    # A flipped payload byte in frame 1 fails frame 1 only.
    b = bytearray(data)
    b[rec.offsets[1] + 60] ^= 0x5A
    (d / "flip.f2mrec").write_bytes(bytes(b))
    r = f2mrec.Recording(d / "flip.f2mrec")
    try:
        r.read(1)
        raise SystemExit("flipped frame 1 read as valid")
    except f2mrec.CorruptFrame as e:
        assert e.index == 1 and e.field == "record_crc", e
    for i in (0, 2, 3, 4):
        r.read(i)

# YUYV -> RGB matches OpenCV's golden bit for bit.
g = root / "tests" / "golden"
yuyv = np.frombuffer((g / "recording_yuyv_64x16.yuyv").read_bytes(), np.uint8).reshape(16, 64, 2)
want = np.frombuffer((g / "recording_yuyv_64x16.rgb").read_bytes(), np.uint8).reshape(16, 64, 3)
assert np.array_equal(f2mrec.yuyv_to_rgb(yuyv), want)
print("f2mrec.py: fixture, scan, torn tail, corruption and YUYV checks passed")
