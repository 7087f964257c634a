"""humain.Dataset on a tiny generated dataset: names, shapes and dtypes of docs/dataset.md,
Python's indexing rules, and values checked against the files themselves (episode arrays
read with a safetensors reader of the standard library, frames with a PNG reader of our
own), not against the package."""

import json
import struct

import numpy as np
import pytest

import humain
from png import read_png

MEAN = np.array([0.485, 0.456, 0.406], np.float32)
STD = np.array([0.229, 0.224, 0.225], np.float32)


def read_safetensors(path):
    """Every tensor of a safetensors file (F32, I32, U8), as docs/dataset.md reads them."""
    b = open(path, "rb").read()
    (n,) = struct.unpack("<Q", b[:8])
    header = json.loads(b[8 : 8 + n])
    kinds = {"F32": "<f4", "I32": "<i4", "U8": "u1"}
    return {
        name: np.frombuffer(b[8 + n + info["data_offsets"][0] : 8 + n + info["data_offsets"][1]],
                            kinds[info["dtype"]]).reshape(info["shape"])
        for name, info in header.items() if name != "__metadata__"
    }


def in_t0_frame(pose_t0, xy):
    """World points -> the robot frame at t0 (x forward, y left)."""
    x0, y0, yaw0 = (float(v) for v in pose_t0)
    d = np.asarray(xy, np.float64) - [x0, y0]
    c, s = np.cos(yaw0), np.sin(yaw0)
    return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], -1)


def test_samples_have_the_documented_names_shapes_and_dtypes(tiny):
    ds = humain.Dataset(tiny["data"])
    m = json.loads((tiny["data"] / "manifest.json").read_text())
    assert len(ds) == m["counts"]["samples"] == 4
    for k in ("t_obs", "t_pred", "max_humans", "image", "keypoints", "split", "index"):
        assert ds.manifest[k] == m[k], k
    T, P, M, J = m["t_obs"], m["t_pred"], m["max_humans"], len(m["keypoints"])
    H, W = m["image"]["height"], m["image"]["width"]
    want = {
        "images": ((T, 3, H, W), np.float32), "goal_image": ((3, H, W), np.float32),
        "goal": ((2,), np.float32), "robot_history": ((T, 4), np.float32),
        "future": ((P, 2), np.float32), "future_heading": ((P, 2), np.float32),
        "human_keypoints": ((T, M, J, 3), np.float32), "human_pos": ((T, M, 2), np.float32),
        "human_facing": ((T, M, 2), np.float32), "human_mask": ((T, M), np.uint8),
        "human_visible": ((T, M), np.uint8), "track_ids": ((M,), np.int32),
        "human_future": ((M, P, 2), np.float32), "human_future_mask": ((M, P), np.uint8),
    }
    s = ds[0]
    assert set(s) == set(want) | {"index", "episode", "t0", "goal_frame"}
    for name, (shape, dtype) in want.items():
        assert s[name].shape == shape and s[name].dtype == dtype, (name, s[name].shape, s[name].dtype)
    # Writable, as a training pipeline's augmentation expects.
    s["images"][0, 0, 0, 0] = 1.0
    assert s["human_mask"].any(), "the generator keeps samples with a human near the robot"


def test_indexing_follows_python_s_rules(tiny):
    ds = humain.Dataset(tiny["data"])
    n = len(ds)
    for i in range(n):
        a, b = ds[i], ds[i - n]
        assert a["index"] == b["index"] == i
        assert all(np.array_equal(a[k], b[k]) for k in a)
    assert ds[np.int64(1)]["index"] == 1
    for bad in (n, -n - 1, 10**12):
        with pytest.raises(IndexError, match="out of range"):
            ds[bad]
    with pytest.raises(TypeError):
        ds["0"]
    with pytest.raises(IndexError, match="episode 99"):
        ds.frame_rgb(99, 0)
    assert [s["index"] for s in ds] == list(range(n)), "iteration stops at IndexError"


def test_values_match_the_episode_files_and_the_pngs(tiny):
    root = tiny["data"]
    ds = humain.Dataset(root)
    m = ds.manifest
    index = json.loads((root / m["index"]).read_text())["samples"]
    T, P = m["t_obs"], m["t_pred"]
    for i, (e, t0, g) in enumerate(index):
        s = ds[i]
        assert (s["episode"], s["t0"], s["goal_frame"]) == (e, t0, g) == ds.row(i)
        ep = read_safetensors(root / m["episodes"][e]["file"])
        pose = ep["robot_pose"]
        np.testing.assert_allclose(s["future"], in_t0_frame(pose[t0], pose[t0 + 1 : t0 + 1 + P, :2]), atol=1e-5)
        np.testing.assert_allclose(s["goal"], in_t0_frame(pose[t0], pose[g, :2]), atol=1e-5)
        hist = pose[t0 + 1 - T : t0 + 1]
        dyaw = hist[:, 2] - pose[t0, 2]
        want = np.concatenate([in_t0_frame(pose[t0], hist[:, :2]), np.cos(dyaw)[:, None], np.sin(dyaw)[:, None]], 1)
        np.testing.assert_allclose(s["robot_history"], want, atol=1e-5)
        assert np.array_equal(s["robot_history"][-1], [0, 0, 1, 0])
        # Frames: the PNGs, ImageNet-normalised, channels first.
        images_dir = root / m["episodes"][e]["images"]
        frames = [read_png(images_dir / f"f{f:04d}.png") for f in range(t0 + 1 - T, t0 + 1)]
        for k, rgb in enumerate(frames):
            assert np.array_equal(ds.frame_rgb(e, t0 + 1 - T + k), rgb)
            want = ((rgb.astype(np.float32) / np.float32(255.0) - MEAN) / STD).transpose(2, 0, 1)
            np.testing.assert_allclose(s["images"][k], want, atol=1e-6)
        goal_rgb = read_png(images_dir / f"f{g:04d}.png")
        np.testing.assert_allclose(s["goal_image"], ((goal_rgb / np.float32(255.0) - MEAN) / STD).transpose(2, 0, 1), atol=1e-6)
        assert all(np.array_equal(a, b) for a, b in zip(ds.sample_frames(i), frames))
        # Humans: each filled slot is a person present at t0, its track id the file's.
        present_ids = set(ep["human_track_id"][ep["human_present"][t0] == 1].tolist())
        for slot, tid in enumerate(s["track_ids"]):
            assert (tid == -1) == (s["human_mask"][-1, slot] == 0)
            if tid != -1:
                assert tid in present_ids


def test_a_missing_or_broken_dataset_is_an_exception(tiny, tmp_path):
    with pytest.raises(FileNotFoundError, match="no such dataset directory"):
        humain.Dataset(tmp_path / "nothing")
    (tmp_path / "manifest.json").write_text("{not json")
    with pytest.raises(humain.HumainError, match="manifest.json"):
        humain.Dataset(tmp_path)


def test_the_docs_torch_style_loop_runs_without_torch(tiny):
    """The pattern of docs/python.md's torch.utils.data.Dataset, on plain NumPy."""
    ds = humain.Dataset(tiny["data"])
    batch = [ds[i] for i in range(len(ds))]
    images = np.stack([s["images"] for s in batch])
    assert images.shape[0] == len(ds) and np.isfinite(images).all()
