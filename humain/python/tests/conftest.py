"""Shared fixtures: the `humain` CLI the numbers are checked against, the committed edge
fixture (a trained student in f16 and six frames), and a tiny generated dataset with
models trained on it for one step (an odometry student, a GNM baseline, a teacher).

The CLI is `$HUMAIN_BIN`, else `target/debug/humain` of the repository (or of
`$CARGO_TARGET_DIR`): build it with `cargo build -p humain`. Without it the tests fail,
they do not skip: a suite that skipped its comparisons would pass without checking.
"""

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[3]
EDGE = REPO / "humain/app/tests/fixtures/edge"
EDGE_STUDENT = EDGE / "student.f16.safetensors"
EDGE_FRAMES = [EDGE / f"f{i}.png" for i in range(6)]
EDGE_GOAL = (2.5, 0.375)


def _find_bin():
    if os.environ.get("HUMAIN_BIN"):
        return Path(os.environ["HUMAIN_BIN"])
    targets = [Path(os.environ["CARGO_TARGET_DIR"])] if os.environ.get("CARGO_TARGET_DIR") else []
    for t in targets + [REPO / "target"]:
        if (t / "debug/humain").exists():
            return t / "debug/humain"
    return None


@pytest.fixture(scope="session")
def humain_bin():
    b = _find_bin()
    if b is None or not b.exists():
        pytest.fail("no humain CLI: build it (cargo build -p humain) or set HUMAIN_BIN")
    return b


class Cli:
    """The `humain` binary, run as a user would."""

    def __init__(self, path):
        self.path = path

    def run(self, *args):
        """(exit code, stdout, the error line without its "humain: error: " prefix)."""
        r = subprocess.run([str(self.path), *map(str, args)], capture_output=True, text=True)
        err = r.stderr.strip().splitlines()
        line = err[-1] if err else ""
        return r.returncode, r.stdout, line.removeprefix("humain: error: ")

    def infer(self, model, frames, goal=None, goal_image=None, odometry=None):
        """`humain infer --json` -> the P x 2 waypoints as float32 (the JSON holds each
        f32 exactly, as the shortest f64 that rounds back to it)."""
        args = ["infer", "--model", model, "--frames", ",".join(map(str, frames)), "--json"]
        if goal is not None:
            args += ["--goal", ",".join(repr(float(v)) for v in goal)]
        if goal_image is not None:
            args += ["--goal-image", goal_image]
        if odometry is not None:
            args += ["--odometry", ";".join(",".join(repr(float(v)) for v in p) for p in odometry)]
        code, out, err = self.run(*args)
        assert code == 0, f"humain infer failed: {err}"
        return np.array(json.loads(out)["waypoints"], dtype=np.float32)

    def error(self, *args):
        """The one-line error of a command that must fail."""
        code, _, err = self.run(*args)
        assert code != 0, f"humain {' '.join(map(str, args))} succeeded"
        return err


@pytest.fixture(scope="session")
def cli(humain_bin):
    return Cli(humain_bin)


@pytest.fixture(scope="session")
def tiny(cli, tmp_path_factory):
    """A dataset of 4 samples at 64 x 64 (the fixture student's size; about 3 s to make)
    and tiny models trained on it for one step: their numbers are arbitrary, but the
    binding must reproduce them."""
    root = tmp_path_factory.mktemp("tiny")
    config = root / "gen.json"
    config.write_text('{"camera": {"width": 64, "height": 64}}')
    data = root / "data"
    code, _, err = cli.run("gen", "--out", data, "--split", "test", "--samples", 4,
                           "--seed", 3, "--config", config)
    assert code == 0, err
    one_step = ["--data", data, "--epochs", 1, "--batch-size", 4]
    models = {
        "odometry": ["train", "student", "--lambda", 0, "--config", "tiny", "--odometry"],
        "gnm": ["train", "baseline", "--kind", "gnm", "--config", "tiny"],
        "teacher": ["train", "teacher", "--config", "tiny"],
    }
    paths = {}
    for name, args in models.items():
        paths[name] = root / f"{name}.safetensors"
        code, _, err = cli.run(*args, *one_step, "--out", paths[name])
        assert code == 0, f"{name}: {err}"
    return {"data": data, **paths}
