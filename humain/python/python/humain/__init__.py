"""HumAIN-rs from Python: the streaming planner, the dataset reader, metrics, checkpoints.

The numbers are the Rust engine's (the native module ``humain._native``); this module
only turns NumPy arrays into bytes and back, and checks what it is given. See
docs/python.md.

Shape letters: T observed frames, P waypoints, M humans, J keypoints, H x W image size.

Errors: a file that cannot be read raises ``OSError`` (``FileNotFoundError``, ...);
every other refusal (a malformed file, a model of the wrong kind, an input of the wrong
shape, a non-finite value) raises ``HumainError``, a ``ValueError``; a sample index out
of range raises ``IndexError``. Each message is the one line the ``humain`` CLI prints.
"""

import json
import operator
import os

import numpy as np

from . import _native, metrics
from ._native import HumainError

__all__ = ["Planner", "Dataset", "HumainError", "load_state_dict", "metrics"]


def _array(raw):
    """(bytearray, shape, dtype) from the native module -> a writable NumPy array."""
    data, shape, dtype = raw
    return np.frombuffer(data, dtype=np.dtype(dtype)).reshape(shape)


def _is_path(x):
    return isinstance(x, (str, bytes, os.PathLike))


def _rgb(frame, what):
    """An H x W x 3 uint8 array as (bytes, width, height), refused otherwise (a float
    image cast to uint8 would be garbage, so nothing is cast)."""
    a = np.asarray(frame)
    if a.dtype != np.uint8 or a.ndim != 3 or a.shape[2] != 3:
        raise HumainError(
            f"the {what} must be an H x W x 3 uint8 RGB array (or an image file), "
            f"got shape {a.shape} {a.dtype}"
        )
    return np.ascontiguousarray(a).tobytes(), a.shape[1], a.shape[0]


def _floats(x, shape, what):
    """x as a list of float32 values of `shape` (None for a free dimension)."""
    a = np.asarray(x, dtype=np.float64)
    if a.ndim != len(shape) or any(s is not None and s != n for s, n in zip(shape, a.shape)):
        want = " x ".join("N" if s is None else str(s) for s in shape)
        raise HumainError(f"{what} must be {want}, got shape {a.shape}")
    # Through float32 as the CLI parses it; the native side takes these values exactly.
    return a.astype(np.float32).tolist()


class Planner:
    """The deployable planner: a student (or an image-goal baseline) fed one camera frame
    at a time, as ``humain::plan::Planner`` on a robot. Each new frame is encoded once and
    kept among the last T; ``plan`` runs only the fusion and head over them.

    Not for sharing between threads: give each thread its own Planner (they plan in
    parallel, the GIL is released while one encodes or plans).
    """

    def __init__(self, native):
        self._p = native

    @classmethod
    def load(cls, path):
        """A student, odometry student or baseline (GNM, ViNT, NoMaD) checkpoint. A
        teacher or HST checkpoint raises HumainError: they do not plan from frames."""
        return cls(_native.Planner.load(os.fspath(path)))

    @property
    def image_size(self):
        """The side S of the S x S frames the model takes."""
        return self._p.image_size

    @property
    def frames_needed(self):
        """T: the frames ``plan`` needs."""
        return self._p.frames_needed

    @property
    def ready(self):
        """True once T frames have been pushed (since loading or ``reset``)."""
        return self._p.ready

    @property
    def takes_odometry(self):
        """True for a student trained with the robot's odometry: ``plan`` needs it."""
        return self._p.takes_odometry

    @property
    def takes_goal_image(self):
        """True for a baseline, told its goal by an image rather than (x, y)."""
        return self._p.takes_goal_image

    def push_frame(self, frame):
        """Adds a camera frame: an S x S x 3 uint8 RGB array, or a PNG/JPEG file of S x S.
        After T frames the oldest drops out."""
        if _is_path(frame):
            self._p.push_file(os.fspath(frame))
        else:
            self._p.push_rgb(*_rgb(frame, "frame"))

    def reset(self):
        """Forgets the pushed frames (a new run)."""
        self._p.reset()

    def plan(self, goal, odometry=None):
        """The P waypoints as a P x 2 float32 array (x forward, y left, metres, in the
        robot frame of the last frame).

        goal: (x, y) in metres in the same frame, for a student; for a baseline, the goal
        image (an S x S x 3 uint8 array or an image file). odometry: for an odometry
        student only, the robot's T poses (x, y, yaw; metres, radians) at the frames'
        times, oldest first, in any fixed frame.
        """
        if self._p.takes_goal_image:
            if odometry is not None:
                raise HumainError(f"{self._p.path} plans from the frames and a goal image; it takes no odometry")
            if not _is_path(goal) and np.ndim(goal) != 3:
                raise HumainError(
                    f"{self._p.path} is a baseline told its goal by an image: give an "
                    "H x W x 3 uint8 array or an image file"
                )
            if _is_path(goal):
                w = self._p.plan_to_image_file(os.fspath(goal))
            else:
                w = self._p.plan_to_image_rgb(*_rgb(goal, "goal image"))
        else:
            if _is_path(goal):
                raise HumainError("this student is told its goal by coordinates: give (x, y) in metres")
            g = _floats(goal, (2,), "the goal")
            poses = None if odometry is None else _floats(odometry, (None, 3), "the odometry")
            w = self._p.plan(g, poses)
        return np.array(w, dtype=np.float32).reshape(-1, 2)


class Dataset:
    """A dataset directory (docs/dataset.md), validated on opening. ``ds[i]`` is sample i
    as a dict of NumPy arrays in the t0 robot frame:

    - ``images`` T x 3 x H x W float32 (ImageNet-normalised), ``goal_image`` 3 x H x W
    - ``goal`` 2, ``robot_history`` T x 4 (x, y, cos yaw, sin yaw), ``future`` P x 2,
      ``future_heading`` P x 2 (cos, sin)
    - ``human_keypoints`` T x M x J x 3, ``human_pos`` T x M x 2, ``human_facing``
      T x M x 2 (cos, sin), ``human_mask`` / ``human_visible`` T x M uint8,
      ``track_ids`` M int32 (-1 for an empty slot), ``human_future`` M x P x 2,
      ``human_future_mask`` M x P uint8
    - ``index``, ``episode``, ``t0``, ``goal_frame``: ints
    """

    def __init__(self, path):
        self._d = _native.Dataset(os.fspath(path))
        self.manifest = json.loads(self._d.manifest_json())

    def __len__(self):
        return len(self._d)

    def _index(self, i):
        i = operator.index(i)
        n = len(self._d)
        if i < -n or i >= n:
            raise IndexError(f"sample {i} is out of range ({n} samples)")
        return i + n if i < 0 else i

    def __getitem__(self, i):
        s = self._d.sample(self._index(i))
        return {k: (_array(v) if isinstance(v, tuple) else v) for k, v in s.items()}

    def row(self, i):
        """(episode, t0, goal_frame) of sample i."""
        return self._d.row(self._index(i))

    def frame_rgb(self, episode, frame):
        """Frame ``frame`` of an episode as the camera gave it: H x W x 3 uint8."""
        return _array(self._d.frame_rgb(operator.index(episode), operator.index(frame)))

    def frame_path(self, episode, frame):
        """The PNG file of that frame."""
        return self._d.frame_path(operator.index(episode), operator.index(frame))

    def sample_frames(self, i):
        """The T observed frames of sample i (oldest first) as uint8 arrays, as a camera
        would give them to the Planner."""
        e, t0, _ = self.row(i)
        t = self.manifest["t_obs"]
        return [self.frame_rgb(e, f) for f in range(t0 + 1 - t, t0 + 1)]


def _metadata_value(text):
    """A metadata string as the JSON it holds (a configuration), else as it is."""
    try:
        return json.loads(text)
    except ValueError:
        return text


def load_state_dict(path):
    """(tensors, config) of a checkpoint: its tensors by their (PyTorch) names as NumPy
    arrays (f16 and bf16 widened exactly to float32), and its metadata as a dict (``model``
    the kind; ``config`` the shapes and sizes, parsed from JSON, as are the others that
    hold JSON). A BatchNorm's ``num_batches_tracked`` is int64, as PyTorch keeps it.
    Refuses a file that is not one of our checkpoints."""
    tensors, meta = _native.load_state_dict(os.fspath(path))
    return (
        {k: _array(v) for k, v in tensors.items()},
        {k: _metadata_value(v) for k, v in meta.items()},
    )
