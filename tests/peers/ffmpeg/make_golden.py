#!/usr/bin/env python3
"""Golden images for the equirect remap from ffmpeg's v360 filter.

Writes (deterministic; rerun to regenerate):
  tests/golden/ffmpeg_fisheye_in.png     256x256 synthetic 180-degree equidistant fisheye:
      soft-edged 20-degree checkerboard over longitude/latitude plus colour gradients,
      black outside the image circle.
  tests/golden/ffmpeg_equirect_out.png   ffmpeg's
      v360=input=fisheye:output=equirect:ih_fov=180:iv_fov=180 output, cropped to its
      centre 180x180-degree part (256x256).
  tests/golden/ffmpeg_fisheye_in.rgb, ffmpeg_equirect_out.rgb: the same pixels as packed
      RGB8 (the Rust tests read these; they have no PNG decoder).

ffmpeg's equirect output always spans 360 x 180 degrees, so a 512x256 output holds the
front hemisphere in columns [128, 384). ffmpeg samples pixel centres: output column i is
at longitude ((2i + 1) / 512 - 1) * 180 deg, i.e. this crate's (u / W - 0.5) * fov_h with
u = i + 0.5 after the crop; on the fisheye side the outermost pixel centres (not edges) lie
at 90 degrees, i.e. f = (256 - 1) / pi pixels per radian about the image centre (128, 128)
(`Equidistant::ffmpeg`).

Run from the repository root:  python tests/peers/ffmpeg/make_golden.py
"""
import pathlib
import subprocess

import cv2
import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[3]
GOLDEN = ROOT / "tests" / "golden"
SIZE = 256


def fisheye_image():
    n = SIZE
    f = (n - 1) / np.pi  # pixels per radian, ffmpeg's fisheye convention
    c = n / 2.0  # centre in pixel-edge coordinates
    v, u = np.mgrid[0:n, 0:n].astype(np.float64) + 0.5
    dx, dy = u - c, v - c
    r = np.hypot(dx, dy)
    theta = r / f
    rr = np.where(r > 0, r, 1.0)
    x = np.sin(theta) * dx / rr
    y = np.sin(theta) * dy / rr
    z = np.cos(theta)
    lon = np.degrees(np.arctan2(x, z))
    lat = np.degrees(np.arcsin(np.clip(-y, -1, 1)))
    # Soft checkerboard: product of smooth square waves, ~1.5 px transitions.
    sq = lambda t: np.tanh(6.0 * np.sin(np.radians(t) * 9.0))
    check = 0.5 + 0.5 * sq(lon) * sq(lat)
    red = 40 + 170 * check + 40 * (lon / 90.0)
    green = 60 + 120 * check + 60 * (lat / 90.0)
    blue = 200 - 150 * check
    img = np.stack([red, green, blue], axis=-1)
    img[theta > np.pi / 2 + 0.5 / f] = 0.0
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def main():
    GOLDEN.mkdir(parents=True, exist_ok=True)
    src = GOLDEN / "ffmpeg_fisheye_in.png"
    out = GOLDEN / "ffmpeg_equirect_out.png"
    rgb = fisheye_image()
    cv2.imwrite(str(src), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    vf = f"v360=input=fisheye:output=equirect:ih_fov=180:iv_fov=180:w={2 * SIZE}:h={SIZE},crop={SIZE}:{SIZE}:{SIZE // 2}:0"
    subprocess.run(
        ["ffmpeg", "-loglevel", "error", "-y", "-i", str(src), "-vf", vf, "-pix_fmt", "rgb24", "-frames:v", "1", str(out)],
        check=True,
    )
    # Re-encode through OpenCV so the PNG bytes do not depend on ffmpeg's encoder.
    eq = cv2.imread(str(out), cv2.IMREAD_COLOR)
    cv2.imwrite(str(out), eq)
    src.with_suffix(".rgb").write_bytes(rgb.tobytes())
    out.with_suffix(".rgb").write_bytes(cv2.cvtColor(eq, cv2.COLOR_BGR2RGB).tobytes())
    version = subprocess.run(["ffmpeg", "-version"], capture_output=True, text=True).stdout.splitlines()[0]
    print(f"{version}\nwrote {src} and {out} ({eq.shape[1]}x{eq.shape[0]})")


if __name__ == "__main__":
    main()
