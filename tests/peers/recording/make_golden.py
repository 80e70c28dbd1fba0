"""Golden vectors for f2m_runtime::frame::to_rgb8 from OpenCV (the peer).

Writes, under tests/golden/:
  recording_yuyv_64x16.yuyv   random YUYV bytes (every Y/U/V value range exercised)
  recording_yuyv_64x16.rgb    cv2.cvtColor(.., COLOR_YUV2RGB_YUYV), packed RGB8
  recording_mjpeg_48x32.jpg   a smooth colour image encoded by cv2.imencode (q=90, 4:2:0)
  recording_mjpeg_48x32.rgb   cv2.imdecode of that JPEG, RGB8 (libjpeg-turbo)
Deterministic: fixed seed; rerun with `.venv/bin/python tests/peers/recording/make_golden.py`.
"""
import pathlib

import cv2
import numpy as np

root = pathlib.Path(__file__).resolve().parents[2]
out = root / "golden"
rng = np.random.default_rng(20240604)

# YUYV: 64 x 16, uniform random bytes plus rows of extremes.
w, h = 64, 16
yuyv = rng.integers(0, 256, size=(h, w, 2), dtype=np.uint8)
yuyv[0, :, 0] = np.linspace(0, 255, w).astype(np.uint8)       # Y ramp, chroma random
yuyv[1, :, :] = [[0, 0], [255, 255]] * (w // 2)                  # extremes
rgb = cv2.cvtColor(yuyv, cv2.COLOR_YUV2RGB_YUYV)
(out / "recording_yuyv_64x16.yuyv").write_bytes(yuyv.tobytes())
(out / "recording_yuyv_64x16.rgb").write_bytes(np.ascontiguousarray(rgb).tobytes())

# MJPEG: 48 x 32 smooth gradient + a few blocks, 4:2:0 baseline.
w, h = 48, 32
yy, xx = np.mgrid[0:h, 0:w]
img = np.stack([xx * 255 // (w - 1), yy * 255 // (h - 1), (xx + yy) * 255 // (w + h - 2)], -1).astype(np.uint8)
img[8:16, 8:24] = [200, 30, 60]
ok, jpg = cv2.imencode(".jpg", img[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, 90])
assert ok
dec = cv2.imdecode(jpg, cv2.IMREAD_COLOR)[..., ::-1]
(out / "recording_mjpeg_48x32.jpg").write_bytes(jpg.tobytes())
(out / "recording_mjpeg_48x32.rgb").write_bytes(np.ascontiguousarray(dec).tobytes())
print("wrote", sorted(p.name for p in out.glob("recording_*")))
