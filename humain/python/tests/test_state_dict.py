"""humain.load_state_dict against the file itself (its safetensors header and f16 data read
with the standard library and NumPy), and its refusals with the CLI's messages."""

import json
import struct

import numpy as np
import pytest

import humain
from conftest import EDGE_FRAMES, EDGE_STUDENT


def test_the_tensors_and_configuration_are_the_file_s():
    tensors, config = humain.load_state_dict(EDGE_STUDENT)
    b = EDGE_STUDENT.read_bytes()
    (n,) = struct.unpack("<Q", b[:8])
    header = json.loads(b[8 : 8 + n])
    meta = header.pop("__metadata__")
    assert sorted(tensors) == sorted(header)
    # The weights in f16 (widened exactly to float32), BatchNorm's counters in I64.
    types = {"F16": ("<f2", np.float32), "I64": ("<i8", np.int64)}
    assert {info["dtype"] for info in header.values()} == set(types)
    for name, info in header.items():
        stored, given = types[info["dtype"]]
        lo, hi = info["data_offsets"]
        want = np.frombuffer(b[8 + n + lo : 8 + n + hi], stored).reshape(info["shape"]).astype(given)
        assert tensors[name].dtype == given and np.array_equal(tensors[name], want), name
    assert tensors["cnn.bn1.num_batches_tracked"] > 0
    assert config["model"] == "student"
    assert config["config"] == json.loads(meta["config"])
    assert config["config"]["image_size"] == 64 and config["config"]["t_obs"] == 6


def test_a_file_that_is_not_a_checkpoint_is_refused_as_the_cli_refuses_it(cli, tiny):
    for path in (EDGE_FRAMES[0], tiny["data"] / "episodes/e000000.safetensors"):
        cli_says = cli.error("infer", "--model", path, "--frames", EDGE_FRAMES[0], "--goal", "1,1")
        with pytest.raises(humain.HumainError) as e:
            humain.load_state_dict(path)
        assert str(e.value) == cli_says
    with pytest.raises(FileNotFoundError):
        humain.load_state_dict(EDGE_STUDENT.with_name("missing.safetensors"))
