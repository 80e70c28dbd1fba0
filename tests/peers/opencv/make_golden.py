#!/usr/bin/env python3
"""Golden vectors for the Kannala-Brandt lens from OpenCV's cv::fisheye.

Writes (deterministic; rerun to regenerate):
  tests/golden/opencv_fisheye_golden.json  random KB calibrations; rays across the FOV
      (theta up to 89 deg, OpenCV's x/z formulation stops at 90) -> cv2.fisheye.projectPoints;
      pixels (theta up to 85 deg, theta_d < pi/2 where OpenCV does not clamp) ->
      cv2.fisheye.undistortPoints (normalised x/z, y/z).
      Pixels are in OpenCV's convention (centre of the top-left pixel at 0, 0).
  tests/golden/opencv_fisheye_calib.yaml   case 0 written by cv2.FileStorage, to test the
      YAML importer against the real writer.

Run from the repository root:  python tests/peers/opencv/make_golden.py
"""
import json
import pathlib

import cv2
import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[3]
GOLDEN = ROOT / "tests" / "golden"
SEED = 20240611
N_CASES = 6
N_THETA = 24
N_AZIMUTH = 10


def theta_d(k, t):
    t2 = t * t
    return t * (1 + k[0] * t2 + k[1] * t2**2 + k[2] * t2**3 + k[3] * t2**4)


def dtheta_d(k, t):
    t2 = t * t
    return 1 + 3 * k[0] * t2 + 5 * k[1] * t2**2 + 7 * k[2] * t2**3 + 9 * k[3] * t2**4


def random_case(rng):
    w, h = [(640, 480), (1280, 1024), (256, 256), (800, 800)][rng.integers(0, 4)]
    while True:
        # Image circle of ~190 deg inside the shorter side.
        f = rng.uniform(0.26, 0.34) * min(w, h)
        fx, fy = f, f * rng.uniform(0.98, 1.02)
        cx = w / 2 - 0.5 + rng.uniform(-8, 8)
        cy = h / 2 - 0.5 + rng.uniform(-8, 8)
        k = [rng.uniform(-0.06, 0.06), rng.uniform(-0.012, 0.012), rng.uniform(-0.004, 0.004), rng.uniform(-0.0008, 0.0008)]
        ts = np.linspace(0, np.radians(95), 2000)
        if np.all(dtheta_d(k, ts) > 0.05):
            return w, h, np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]]), np.array(k)


def rays(rng, max_theta_deg):
    out = []
    for i in range(N_THETA + 1):
        theta = np.radians(max_theta_deg) * i / N_THETA
        for j in range(N_AZIMUTH):
            az = 2 * np.pi * j / N_AZIMUTH + rng.uniform(0, 0.5)
            r = rng.uniform(0.5, 3.0)  # arbitrary length: projection must not care
            out.append([r * np.sin(theta) * np.cos(az), r * np.sin(theta) * np.sin(az), r * np.cos(theta)])
    return np.array(out)


def main():
    rng = np.random.default_rng(SEED)
    cases = []
    for c in range(N_CASES):
        w, h, K, D = random_case(rng)
        obj = rays(rng, 89.0)
        px, _ = cv2.fisheye.projectPoints(obj.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, D)
        px = px.reshape(-1, 2)
        und_src = cv2.fisheye.projectPoints(rays(rng, 85.0).reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, D)[0]
        und_src = und_src.reshape(-1, 2) + rng.uniform(-0.5, 0.5, size=(len(und_src), 2))
        # OpenCV clamps theta_d to pi/2 before inverting (undistortPoints), so pixels past
        # that radius have no faithful OpenCV answer: keep the ones inside.
        pw = (und_src - K[[0, 1], [2, 2]]) / K[[0, 1], [0, 1]]
        und_src = und_src[np.hypot(pw[:, 0], pw[:, 1]) < np.pi / 2 - 1e-3]
        und = cv2.fisheye.undistortPoints(und_src.reshape(-1, 1, 2), K, D).reshape(-1, 2)
        cases.append({
            "width": w,
            "height": h,
            "K": K.reshape(-1).tolist(),
            "D": D.tolist(),
            "rays": obj.tolist(),
            "pixels": px.tolist(),
            "undistort_pixels": und_src.tolist(),
            "undistorted": und.tolist(),
        })
        print(f"case {c}: {w}x{h}, {len(obj)} rays, {len(und_src)} undistorted pixels")
        if c == 0:
            fs = cv2.FileStorage(str(GOLDEN / "opencv_fisheye_calib.yaml"), cv2.FILE_STORAGE_WRITE)
            fs.write("image_width", w)
            fs.write("image_height", h)
            fs.write("camera_matrix", K)
            fs.write("distortion_coefficients", D.reshape(4, 1))
            fs.release()
    doc = {
        "generator": "tests/peers/opencv/make_golden.py",
        "opencv_version": cv2.__version__,
        "pixel_convention": "OpenCV: centre of the top-left pixel at (0, 0)",
        "cases": cases,
    }
    (GOLDEN / "opencv_fisheye_golden.json").write_text(json.dumps(doc, indent=None, separators=(",", ":")) + "\n")
    print(f"wrote {N_CASES} cases to {GOLDEN / 'opencv_fisheye_golden.json'}")


if __name__ == "__main__":
    main()
