"""ONNX Runtime's side of `humain bench infer --onnx-runtime PYTHON`: times the exported
student (whole, at --batch, 1 by default) and one streamed frame (the encoder on the new frame, then the
fusion and head on the last T tokens), on the same shapes as our figures, and prints JSON.

    PYTHON ort_peer.py --dir DIR --threads N --runs R --warmup W [--batch B]

DIR holds student.onnx, student.encoder.onnx and student.fusion.onnx (`humain export onnx`).
Inputs are random normal (the models are random-initialised too): speed, not accuracy.
"""
import argparse
import json
import os
import statistics
import sys
import time

import numpy as np
import onnxruntime as ort


def session(path, threads):
    o = ort.SessionOptions()
    o.intra_op_num_threads = threads
    o.inter_op_num_threads = 1
    o.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    return ort.InferenceSession(path, o, providers=["CPUExecutionProvider"])


def shape_of(arg, batch=1):
    # The dynamic axis (named "batch").
    return [d if isinstance(d, int) else batch for d in arg.shape]


def timed(fn, runs, warmup):
    for _ in range(warmup):
        fn()
    ms = []
    for _ in range(runs):
        t = time.perf_counter()
        fn()
        ms.append((time.perf_counter() - t) * 1e3)
    return ms


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--dir", required=True)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--runs", type=int, default=21)
    p.add_argument("--warmup", type=int, default=2)
    p.add_argument("--batch", type=int, default=1)
    a = p.parse_args()
    rng = np.random.default_rng(7)
    whole = session(os.path.join(a.dir, "student.onnx"), a.threads)
    feeds = {i.name: rng.standard_normal(shape_of(i, a.batch)).astype(np.float32) for i in whole.get_inputs()}
    whole_ms = timed(lambda: whole.run(None, feeds), a.runs, a.warmup)

    enc = session(os.path.join(a.dir, "student.encoder.onnx"), a.threads)
    fus = session(os.path.join(a.dir, "student.fusion.onnx"), a.threads)
    frame_shape = shape_of(enc.get_inputs()[0])
    fus_inputs = {i.name: shape_of(i) for i in fus.get_inputs()}
    t = fus_inputs["tokens"][1]
    # The ring of the last T tokens, as a deployment keeps it.
    ring = [enc.run(None, {"frame": rng.standard_normal(frame_shape).astype(np.float32)})[0] for _ in range(t)]
    rest = {k: rng.standard_normal(s).astype(np.float32) for k, s in fus_inputs.items() if k != "tokens"}
    frames = [rng.standard_normal(frame_shape).astype(np.float32) for _ in range(a.runs + a.warmup)]
    it = iter(frames)
    encoder_ms = []

    def stream():
        t0 = time.perf_counter()
        ring.append(enc.run(None, {"frame": next(it)})[0])
        encoder_ms.append((time.perf_counter() - t0) * 1e3)
        del ring[0]
        tokens = np.stack([r[0] for r in ring])[None]
        fus.run(None, dict(rest, tokens=tokens))

    stream_ms = timed(stream, a.runs, a.warmup)
    encoder_ms = encoder_ms[a.warmup :]
    plan_ms = [s - e for s, e in zip(stream_ms, encoder_ms)]
    json.dump(
        {
            "onnxruntime": ort.__version__,
            "python": sys.version.split()[0],
            "threads": a.threads,
            "batch": a.batch,
            "student_infer_b1_ms": statistics.median(whole_ms),
            "student_stream_frame_ms": statistics.median(stream_ms),
            "student_stream_encoder_ms": statistics.median(encoder_ms),
            "student_stream_plan_ms": statistics.median(plan_ms),
            "student_runs_ms": whole_ms,
            "stream_runs_ms": stream_ms,
            "stream_note": "encoder on the new frame (batch 1), then fusion and head on the last T tokens",
        },
        sys.stdout,
    )


if __name__ == "__main__":
    main()
