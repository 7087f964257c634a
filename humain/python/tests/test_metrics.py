"""humain.metrics against hand-computed values and against `humain eval` on the same
plans: the student planned from each sample's frames, scored in Python, must give the
means `humain eval --json` reports."""

import json
import math

import numpy as np
import pytest

import humain
from conftest import EDGE_STUDENT


def test_by_hand():
    truth = [[1.0, 0.0], [2.0, 0.0], [3.0, 0.0]]
    pred = np.array([[1.0, 1.0], [2.0, 0.0], [3.0, 3.0]])
    assert humain.metrics.ade(pred, truth) == pytest.approx(4.0 / 3.0, abs=1e-12)
    assert humain.metrics.fde(pred, truth) == pytest.approx(3.0, abs=1e-12)
    # 45 degrees, a truth within 5 cm of the origin (skipped), 90 degrees.
    aoe = humain.metrics.aoe([[1.0, 1.0], [5.0, 5.0], [0.0, 3.0]], [[1.0, 0.0], [0.0, 0.01], [2.0, 0.0]])
    assert aoe == pytest.approx((math.pi / 4 + math.pi / 2) / 2, abs=1e-12)
    assert humain.metrics.aoe([[0.0, 0.0]], [[1.0, 0.0]]) is None
    assert humain.metrics.aoe([[-1.0, 0.0]], [[1.0, 0.0]]) == pytest.approx(math.pi, abs=1e-12)


def test_bad_trajectories_are_refused():
    good = np.zeros((12, 2))
    for pred, truth, message in [
        (np.zeros((12, 3)), good, r"pred must be P x 2 waypoints, got shape \(12, 3\)"),
        (good, np.zeros(24), r"truth must be P x 2"),
        (np.zeros((11, 2)), good, "got 11 and 12 waypoints"),
        (np.zeros((0, 2)), np.zeros((0, 2)), "P >= 1"),
        (np.full((12, 2), np.nan), good, "pred waypoint 0 .* is not finite"),
    ]:
        for f in (humain.metrics.ade, humain.metrics.fde, humain.metrics.aoe):
            with pytest.raises(humain.HumainError, match=message):
                f(pred, truth)


def test_plans_scored_in_python_give_humain_eval_s_means(cli, tiny):
    code, out, err = cli.run("eval", "--data", tiny["data"], "--model", EDGE_STUDENT, "--json", "--no-baseline")
    assert code == 0, err
    want = json.loads(out)["methods"]["student.f16"]
    ds = humain.Dataset(tiny["data"])
    p = humain.Planner.load(EDGE_STUDENT)
    scores = {"ade": [], "fde": [], "aoe": []}
    for i in range(len(ds)):
        s = ds[i]
        p.reset()
        for frame in ds.sample_frames(i):
            p.push_frame(frame)
        pred = p.plan(s["goal"])
        for name in scores:
            scores[name].append(getattr(humain.metrics, name)(pred, s["future"]))
    assert want["samples"] == len(ds) and want["aoe_excluded"] == 0
    # `humain eval` plans a batch at once (not streamed): its waypoints may differ from the
    # streamed ones in the last bits, so the means agree to 1e-5, not to the bit.
    for name, values in scores.items():
        got = float(np.mean(values))
        print(f"{name}: python {got:.9f}, humain eval {want[name]['mean']:.9f}")
        assert got == pytest.approx(want[name]["mean"], abs=1e-5), name
        assert float(np.std(values)) == pytest.approx(want[name]["std"], abs=1e-5), name
