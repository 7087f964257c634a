"""humain.Planner against `humain infer` on the same frames: the same waypoints to the bit
(the same engine, inputs and thread count), for the student streamed from arrays or
files, the odometry student and the GNM baseline; and its refusals."""

import json
import threading

import numpy as np
import pytest

import humain
from conftest import EDGE, EDGE_FRAMES, EDGE_GOAL, EDGE_STUDENT
from png import read_png, write_png


def largest_difference(a, b):
    assert a.shape == b.shape, (a.shape, b.shape)
    return float(np.abs(a.astype(np.float64) - b.astype(np.float64)).max())


def test_the_student_plans_what_the_cli_plans_from_arrays_and_from_files(cli):
    want = cli.infer(EDGE_STUDENT, EDGE_FRAMES, goal=EDGE_GOAL)
    p = humain.Planner.load(EDGE_STUDENT)
    assert (p.image_size, p.frames_needed, p.takes_odometry, p.takes_goal_image) == (64, 6, False, False)
    for f in EDGE_FRAMES:
        assert not p.ready
        p.push_frame(read_png(f))
    assert p.ready
    from_arrays = p.plan(EDGE_GOAL)
    assert from_arrays.dtype == np.float32 and from_arrays.shape == (12, 2)
    print(f"student from arrays vs humain infer: largest difference {largest_difference(from_arrays, want):.1e} m")
    assert np.array_equal(from_arrays, want)
    p.reset()
    for f in EDGE_FRAMES:
        p.push_frame(str(f))
    assert np.array_equal(p.plan(list(EDGE_GOAL)), want)
    # The committed plan of the edge test (x86-64), which the CLI must also give.
    expected = np.array(json.loads((EDGE / "expected.json").read_text())["waypoints"], np.float32)
    assert largest_difference(want, expected) <= 1e-5


def test_streaming_keeps_the_last_t_frames_and_reset_forgets_them(cli):
    p = humain.Planner.load(EDGE_STUDENT)
    stream = EDGE_FRAMES + EDGE_FRAMES[:2]
    for f in stream:
        p.push_frame(read_png(f))
    got = p.plan((1.5, -0.5))
    assert np.array_equal(got, cli.infer(EDGE_STUDENT, stream[-6:], goal=(1.5, -0.5)))
    # Another goal on the same frames: only the head runs again, and it gives another plan.
    assert not np.array_equal(p.plan(EDGE_GOAL), got)
    p.reset()
    assert not p.ready
    with pytest.raises(humain.HumainError, match="has 0 of the 6 frames"):
        p.plan(EDGE_GOAL)


def test_dataset_frames_plan_as_the_cli_plans_from_their_files(cli, tiny):
    ds = humain.Dataset(tiny["data"])
    p = humain.Planner.load(EDGE_STUDENT)
    for i in range(len(ds)):
        e, t0, _ = ds.row(i)
        files = [ds.frame_path(e, f) for f in range(t0 - 5, t0 + 1)]
        p.reset()
        for frame in ds.sample_frames(i):
            p.push_frame(frame)
        goal = ds[i]["goal"]
        assert np.array_equal(p.plan(goal), cli.infer(EDGE_STUDENT, files, goal=goal))


def test_the_odometry_student_plans_what_the_cli_plans(cli, tiny):
    p = humain.Planner.load(tiny["odometry"])
    assert p.takes_odometry and not p.takes_goal_image
    for f in EDGE_FRAMES:
        p.push_frame(f)
    # Driving forward at 1 m/s while turning left a little, in the odometry's own frame.
    odometry = np.array([[3.0 + 0.25 * k, 1.0 + 0.02 * k * k, 0.3 + 0.05 * k] for k in range(6)], np.float32)
    got = p.plan(EDGE_GOAL, odometry=odometry)
    want = cli.infer(tiny["odometry"], EDGE_FRAMES, goal=EDGE_GOAL, odometry=odometry)
    print(f"odometry student vs humain infer: largest difference {largest_difference(got, want):.1e} m")
    assert np.array_equal(got, want)
    assert not np.array_equal(p.plan(EDGE_GOAL, odometry=np.zeros((6, 3))), got)
    with pytest.raises(humain.HumainError, match="also plans from the robot's odometry"):
        p.plan(EDGE_GOAL)
    with pytest.raises(humain.HumainError, match="needs the 6 poses"):
        p.plan(EDGE_GOAL, odometry=odometry[1:])
    with pytest.raises(humain.HumainError, match="not finite"):
        p.plan(EDGE_GOAL, odometry=np.full((6, 3), np.nan))


def test_the_gnm_baseline_plans_to_a_goal_image_as_the_cli_does(cli, tiny):
    p = humain.Planner.load(tiny["gnm"])
    assert p.takes_goal_image
    for f in EDGE_FRAMES:
        p.push_frame(read_png(f))
    goal_image = EDGE_FRAMES[0]
    want = cli.infer(tiny["gnm"], EDGE_FRAMES, goal_image=goal_image)
    got = p.plan(read_png(goal_image))
    print(f"GNM vs humain infer: largest difference {largest_difference(got, want):.1e} m")
    assert np.array_equal(got, want)
    assert np.array_equal(p.plan(goal_image), want)
    with pytest.raises(humain.HumainError, match="told its goal by an image"):
        p.plan(EDGE_GOAL)


def test_a_teacher_and_a_non_checkpoint_are_refused_with_the_cli_s_message(cli, tiny):
    for path in (tiny["teacher"], EDGE_FRAMES[0], tiny["data"] / "episodes/e000000.safetensors"):
        cli_says = cli.error("infer", "--model", path, "--frames", EDGE_FRAMES[0], "--goal", "1,1")
        with pytest.raises(humain.HumainError) as e:
            humain.Planner.load(path)
        assert str(e.value) == cli_says
    assert "is a teacher" in cli.error("infer", "--model", tiny["teacher"], "--frames", "x", "--goal", "1,1")
    with pytest.raises(FileNotFoundError, match="no-such.safetensors"):
        humain.Planner.load(EDGE / "no-such.safetensors")


def test_bad_frames_and_goals_are_refused_in_one_line(cli, tmp_path):
    p = humain.Planner.load(EDGE_STUDENT)
    refusals = [
        (np.zeros((32, 48, 3), np.uint8), "takes 64x64 frames, got 48x32"),
        (np.zeros((64, 64, 3), np.float32), r"uint8 RGB array .*float32"),
        (np.zeros((64, 64), np.uint8), r"got shape \(64, 64\)"),
        (np.zeros((64, 64, 4), np.uint8), r"got shape \(64, 64, 4\)"),
    ]
    for frame, message in refusals:
        with pytest.raises(humain.HumainError, match=message):
            p.push_frame(frame)
    # A file of another size: the CLI's message (less its --resize hint).
    small = tmp_path / "small.png"
    write_png(small, np.ascontiguousarray(read_png(EDGE_FRAMES[0])[:16, :32]))
    assert read_png(small).shape == (16, 32, 3)
    cli_says = cli.error("infer", "--model", EDGE_STUDENT, "--frames", ",".join([str(small)] * 6), "--goal", "1,1")
    with pytest.raises(humain.HumainError) as e:
        p.push_frame(small)
    assert cli_says.startswith(str(e.value)), (cli_says, str(e.value))
    with pytest.raises(FileNotFoundError):
        p.push_frame(tmp_path / "missing.png")
    assert not p.ready
    for f in EDGE_FRAMES:
        p.push_frame(f)
    for goal, message in [((float("nan"), 0.0), "not finite"), ((np.inf, 1.0), "not finite"),
                          ((1e6, 0.0), "within 100000 m"), ((1.0, 2.0, 3.0), r"goal must be 2"),
                          (EDGE_FRAMES[0], "told its goal by coordinates")]:
        with pytest.raises(humain.HumainError, match=message):
            p.plan(goal)
    with pytest.raises(humain.HumainError, match="takes no odometry"):
        p.plan(EDGE_GOAL, odometry=np.zeros((6, 3)))
    # Every refusal is a ValueError too.
    assert issubclass(humain.HumainError, ValueError)


def test_planners_on_several_threads_plan_what_one_plans_serially():
    """Four Python threads, each with its own Planner, stream the frames in another order
    and plan several goals; the GIL is released while they encode and plan. Their plans
    must equal those planned one after another on this thread."""
    frames = [read_png(f) for f in EDGE_FRAMES]
    orders = [[(k + s) % 6 for k in range(9)] for s in range(4)]
    goals = [(2.5, 0.375), (1.0, -1.0), (4.0, 2.0)]

    def run(order):
        p = humain.Planner.load(EDGE_STUDENT)
        plans = []
        for k in order:
            p.push_frame(frames[k])
            if p.ready:
                plans += [p.plan(g) for g in goals]
        return plans

    serial = [run(o) for o in orders]
    threaded = [None] * len(orders)
    errors = []

    def worker(i):
        try:
            threaded[i] = run(orders[i])
        except BaseException as e:  # a PanicException too, which is no Exception
            errors.append(e)

    threads = [threading.Thread(target=worker, args=(i,)) for i in range(len(orders))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors, errors
    for s, t in zip(serial, threaded):
        assert len(s) == len(t) == 4 * len(goals)
        assert all(np.array_equal(a, b) for a, b in zip(s, t))
    # The orders differ, so do their plans: the comparison above compares something.
    assert not np.array_equal(serial[0][0], serial[1][0])
