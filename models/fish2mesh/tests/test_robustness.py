"""The training-time degradations (`train.degrade`) and the held-out corruption splits
(`corrupt.py`): shapes, determinism, that they change what they claim to and nothing else,
and clear errors on bad input."""
from __future__ import annotations

import json
import os

import numpy as np
import pytest

from models.fish2mesh import corrupt
from models.fish2mesh import train as T

from .fake_data import write_split


def smooth_frames(n=4, hw=(128, 128), seed=0):
    """Frames with structure (gradients and edges), so blur and compression have something to remove."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[:hw[0], :hw[1]].astype(np.float32)
    out = []
    for _ in range(n):
        base = 128 + 60 * np.sin(xx / rng.uniform(3, 9)) * np.cos(yy / rng.uniform(3, 9))
        img = np.stack([base, base[::-1], base[:, ::-1]], -1)
        img[40:80, 40:80] = rng.uniform(0, 255, 3)
        out.append(img)
    return np.clip(np.stack(out), 0, 255).astype(np.float32)


def test_degrade_is_off_at_p0_and_seeded():
    img = smooth_frames()
    assert np.array_equal(T.degrade(img, np.random.default_rng(1), 0.0), img)
    a = T.degrade(img, np.random.default_rng(1), 1.0)
    b = T.degrade(img, np.random.default_rng(1), 1.0)
    assert a.shape == img.shape and a.dtype == np.float32 and np.array_equal(a, b)
    assert a.min() >= 0 and a.max() <= 255
    # At p = 1 every frame is blurred, downsampled and occluded: far from the input.
    assert all(np.abs(a[i] - img[i]).mean() > 2.0 for i in range(len(img)))
    assert not np.array_equal(a, T.degrade(img, np.random.default_rng(2), 1.0))


def test_degrade_reaches_the_training_batch_only_when_asked(tmp_path):
    write_split(str(tmp_path), "s", 8, 0)
    s = T.Split(str(tmp_path), "s")
    idx = np.arange(4)
    plain = s.batch(idx, np.random.default_rng(3))["image"]
    again = s.batch(idx, np.random.default_rng(3), 0.0)["image"]
    deg = s.batch(idx, np.random.default_rng(3), 1.0)["image"]
    assert np.array_equal(plain.numpy(), again.numpy())
    assert not np.allclose(plain.numpy(), deg.numpy())


@pytest.mark.parametrize("kind", corrupt.CORRUPTIONS)
def test_each_corruption_changes_the_frame_and_is_seeded(kind):
    img = smooth_frames(1)[0].astype(np.uint8)
    a = corrupt.corrupt_one(img, kind, np.random.default_rng(5))
    b = corrupt.corrupt_one(img, kind, np.random.default_rng(5))
    assert a.shape == img.shape and a.dtype == np.uint8 and np.array_equal(a, b)
    assert np.abs(a.astype(np.float32) - img).mean() > 1.0, kind


def test_corrupted_split_keeps_labels_and_order(tmp_path):
    write_split(str(tmp_path), "test_x", 6, 1)
    d = corrupt.make(str(tmp_path), "test_x", "jpeg", 7)
    assert os.path.basename(d) == "test_x_c_jpeg"
    src = np.load(tmp_path / "test_x" / "images.npy")
    got = np.load(os.path.join(d, "images.npy"))
    assert got.shape == src.shape and got.dtype == np.uint8 and not np.array_equal(got, src)
    la, lb = np.load(tmp_path / "test_x" / "labels.npz"), np.load(os.path.join(d, "labels.npz"))
    assert sorted(la.files) == sorted(lb.files) and all(np.array_equal(la[k], lb[k]) for k in la.files)
    meta = json.load(open(os.path.join(d, "meta.json")))
    assert meta["corruption"] == {"kind": "jpeg", "seed": 7, "source": "test_x"}
    # The split loads as training and evaluation read any other.
    assert T.Split(str(tmp_path), "test_x_c_jpeg").n == 6
    # Deterministic: the same call writes the same bytes.
    again = np.load(corrupt.make(str(tmp_path), "test_x", "jpeg", 7) + "/images.npy")
    assert np.array_equal(again, got)


def test_corrupt_refuses_bad_input(tmp_path):
    with pytest.raises(SystemExit, match="no images.npy"):
        corrupt.make(str(tmp_path), "missing", "jpeg", 0)
    with pytest.raises(SystemExit, match="unknown corruption 'fog'"):
        corrupt.main(["--data", str(tmp_path), "--src", "x", "--kinds", "fog"])
    d = tmp_path / "bad"
    write_split(str(tmp_path), "bad", 2, 0)
    np.save(d / "images.npy", np.zeros((2, 8, 8, 3), np.float32))
    with pytest.raises(SystemExit, match="expected uint8"):
        corrupt.make(str(tmp_path), "bad", "jpeg", 0)
