"""The runtime's fisheye -> equirect remap, in numpy, bit for bit (docs/tables.md).

* `read_table(path)`: a remap table as `f2m tables` writes it (container version 1, kind 1,
  12-byte entries `x u16, y u16, w [u16; 4]`, weights summing to `1 << 14`);
  `read_epe_index`, `read_epe` the EPE tables of the same container (`read_container`).
* `build_entries(lens, input_hw, fov_deg)`: the same entries built here in f64 the way
  `f2m_runtime::remap::build_into` / `RemapEntry::for_position` build them (fraction
  rounded half away from zero to 1/128 px per axis, clamp-to-edge within half a pixel of
  the border, invalid outside the sensor), for when no table file exists yet;
  `python -m models.fish2mesh.remap_table --compare <table> --rec <f2mrec>` checks it
  against the runtime's file.
* `RuntimeRemap`: applies entries as `Remapper::remap_rgb8` does: the integer dot product
  of the four weights, times `1 / 16384` in f32, `+ 0.5`, truncated to u8; invalid
  entries get the fill colour (black).
"""
from __future__ import annotations

import argparse
import struct
import sys
import zlib

import numpy as np

from .lens import equirect_map, lens_from_toml

MAGIC = b"F2MTABLE"
WEIGHT_ONE = 1 << 14
FRAC_STEPS = 128
INVALID = 0xFFFF


# container kinds and dtypes (docs/tables.md): (kind, dtype, ndim, bytes per element)
REMAP = (1, 6, 2, 12)  # 12-byte remap entries, dims [H, W]
EPE_INDEX = (2, 4, 1, 2)  # u16, dims [T]
EPE = (3, 1, 2, 4)  # f32, dims [T, C]


def read_container(path: str, expect: tuple[int, int, int, int]) -> tuple[bytes, tuple[int, ...], tuple[int, ...]]:
    """`(payload, dims, params)` of a table file as `f2m tables` writes it (container
    version 1); checks magic, version, kind, dtype, ndim, payload length and CRC."""
    kind_want, dtype_want, ndim_want, elem = expect
    b = open(path, "rb").read()
    if len(b) < 128 or b[:8] != MAGIC:
        raise ValueError(f"{path}: field `magic`: expected {MAGIC!r}")
    version, kind, dtype, ndim = struct.unpack_from("<HHHH", b, 8)
    dims = struct.unpack_from("<4I", b, 16)[:ndim]
    payload_off, = struct.unpack_from("<I", b, 52)
    payload_len, = struct.unpack_from("<Q", b, 56)
    params = struct.unpack_from("<8I", b, 64)
    crc, = struct.unpack_from("<I", b, 124)
    if version != 1:
        raise ValueError(f"{path}: field `version`: expected 1, found {version}")
    if (kind, dtype, ndim) != (kind_want, dtype_want, ndim_want):
        raise ValueError(f"{path}: fields `kind/dtype/ndim`: expected {kind_want}/{dtype_want}/{ndim_want}, "
                         f"found {kind}/{dtype}/{ndim}")
    payload = b[payload_off:payload_off + payload_len]
    want_len = int(np.prod(dims)) * elem
    if len(payload) != payload_len or payload_len != want_len:
        raise ValueError(f"{path}: field `payload_len`: expected {want_len}, found {len(payload)}")
    if zlib.crc32(payload, zlib.crc32(b[:124])) != crc:
        raise ValueError(f"{path}: field `crc32`: mismatch")
    return payload, dims, params


def read_table(path: str) -> tuple[np.ndarray, int, int]:
    """`(entries [H,W,6] u16, src_w, src_h)` of a remap table."""
    payload, dims, params = read_container(path, REMAP)
    e = np.frombuffer(payload, dtype="<u2").reshape(dims[0], dims[1], 6)
    return e, params[0], params[1]


def read_epe_index(path: str) -> np.ndarray:
    """The EPE index table (kind `epe_index`, u16 `[T]`) as u32."""
    payload, _, _ = read_container(path, EPE_INDEX)
    return np.frombuffer(payload, dtype="<u2").astype(np.uint32)


def read_epe(path: str) -> np.ndarray:
    """The EPE tensor table (kind `epe`, f32 `[T, C]`)."""
    payload, dims, _ = read_container(path, EPE)
    return np.frombuffer(payload, dtype="<f4").reshape(dims)


def _round_half_away(x):
    return np.sign(x) * np.floor(np.abs(x) + 0.5)


def entries_for_positions(uv: np.ndarray, src_w: int, src_h: int) -> np.ndarray:
    """`RemapEntry::for_position` vectorised: fisheye positions `[...,2]` -> entries `[...,6]`."""
    u, v = uv[..., 0], uv[..., 1]
    valid = np.isfinite(u) & np.isfinite(v) & (u >= 0) & (u < src_w) & (v >= 0) & (v < src_h)
    u = np.where(valid, u, 0.0)
    v = np.where(valid, v, 0.0)

    def axis(s, n):
        s = s - 0.5
        i = np.floor(s)
        lo, hi = i < 0, i >= n - 1
        f = np.where(lo, 0.0, np.where(hi, 1.0, s - i))
        i = np.where(lo, 0.0, np.where(hi, n - 2, i))
        q = np.minimum(_round_half_away(f * FRAC_STEPS), FRAC_STEPS).astype(np.int64)
        return i.astype(np.int64), q

    x, ax = axis(u, src_w)
    y, ay = axis(v, src_h)
    bx, by = FRAC_STEPS - ax, FRAC_STEPS - ay
    e = np.stack([x, y, bx * by, ax * by, bx * ay, ax * ay], axis=-1)
    e[~valid] = [INVALID, INVALID, 0, 0, 0, 0]
    return e.astype(np.uint16)


def build_entries(lens: dict, input_hw, fov_deg) -> np.ndarray:
    """The entries of the remap from the fisheye `lens` (`lens.lens_from_toml`) to the
    equirect input."""
    return entries_for_positions(equirect_map(input_hw, fov_deg, lens), lens["width"], lens["height"])


class RuntimeRemap:
    def __init__(self, entries: np.ndarray, src_wh):
        self.h, self.w = entries.shape[:2]
        sw, _ = src_wh
        e = entries.reshape(-1, 6).astype(np.int64)
        self.valid = e[:, 0] != INVALID
        x = np.where(self.valid, e[:, 0], 0)
        y = np.where(self.valid, e[:, 1], 0)
        base = y * sw + x
        self.idx = np.stack([base, base + 1, base + sw, base + sw + 1], axis=1)  # [P,4]
        self.wts = e[:, 2:6].astype(np.uint32)  # [P,4]

    @classmethod
    def from_file(cls, path: str, expect_src_wh=None):
        e, sw, sh = read_table(path)
        if expect_src_wh is not None and (sw, sh) != tuple(expect_src_wh):
            raise ValueError(f"{path}: remap source size {sw}x{sh}, the recording has {expect_src_wh}")
        return cls(e, (sw, sh))

    def __call__(self, rgb: np.ndarray) -> np.ndarray:
        flat = rgb.reshape(-1, 3)
        px = flat[self.idx].astype(np.uint32)  # [P,4,3]
        acc = (px * self.wts[:, :, None]).sum(axis=1)  # exact integers < 2^24
        v = acc.astype(np.float32) * np.float32(1.0 / WEIGHT_ONE) + np.float32(0.5)
        out = v.astype(np.uint8)
        out[~self.valid] = 0
        return out.reshape(self.h, self.w, 3)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--compare", required=True, help="remap table from `f2m tables`")
    ap.add_argument("--rec", required=True, help="a recording with the same lens")
    ap.add_argument("--variant", default="edge")
    a = ap.parse_args(argv)
    from . import f2mrec
    from .model import VARIANTS

    cfg = VARIANTS[a.variant]
    lens = lens_from_toml(f2mrec.Recording(a.rec).calibration_toml)
    rust, sw, sh = read_table(a.compare)
    py = build_entries(lens, cfg.input_hw, cfg.fov_deg)
    diff = np.any(rust != py, axis=-1)
    print(f"{a.compare}: {rust.shape[0]}x{rust.shape[1]} entries, src {sw}x{sh}; "
          f"python replica differs in {int(diff.sum())} entries")
    if diff.any():
        i = np.argwhere(diff)[:5]
        for (r, c) in i:
            print(f"  ({r},{c}) rust {rust[r, c].tolist()} python {py[r, c].tolist()}")
    return 0 if not diff.any() else 1


if __name__ == "__main__":
    sys.exit(main())
