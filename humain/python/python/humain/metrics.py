"""Trajectory metrics of shared/spec/metrics.md, computed by the Rust evaluation's own
functions (``humain::eval::metrics``): the same numbers as ``humain eval``.

``pred`` and ``truth`` are P x 2 waypoints (x, y) in the t0 robot frame, metres, as
arrays or nested sequences; they are read as float64. A shape that is not P x 2, two
different P or a non-finite waypoint raises ``humain.HumainError``.
"""

import numpy as np

from . import _native
from ._native import HumainError

__all__ = ["ade", "fde", "aoe"]


def _waypoints(x, name):
    a = np.asarray(x, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 2:
        raise HumainError(f"{name} must be P x 2 waypoints, got shape {a.shape}")
    return a.tolist()


def ade(pred, truth):
    """Average displacement error (m): the mean over the P steps of the distance."""
    return _native.ade(_waypoints(pred, "pred"), _waypoints(truth, "truth"))


def fde(pred, truth):
    """Final displacement error (m): the distance at the last step."""
    return _native.fde(_waypoints(pred, "pred"), _waypoints(truth, "truth"))


def aoe(pred, truth):
    """Average orientation error (rad): the mean angle between predicted and true
    waypoint vectors seen from the origin, over the steps where both are at least 5 cm
    from it; None when no step is (such a sample is left out of an evaluation's AOE)."""
    return _native.aoe(_waypoints(pred, "pred"), _waypoints(truth, "truth"))
