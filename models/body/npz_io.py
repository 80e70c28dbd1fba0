"""Deterministic `.npz` writing (numpy and the standard library only): shared by
`models/body/convert.py` (`open_body.npz`) and the peer `tests/peers/smplx/make_golden.py`
(`tests/golden/smpl_parity.npz`), which loads it by path."""

from __future__ import annotations

import os
import zipfile
from pathlib import Path

import numpy as np


def save_npz_deterministic(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """Like np.savez_compressed, but with fixed zip timestamps: same arrays, same bytes."""
    tmp = path.with_suffix(path.suffix + ".tmp")
    with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=9) as zf:
        for name, arr in arrays.items():
            info = zipfile.ZipInfo(name + ".npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            with zf.open(info, "w", force_zip64=True) as f:
                np.lib.format.write_array(f, np.ascontiguousarray(arr), allow_pickle=False)
    os.replace(tmp, path)
