#!/usr/bin/env python3
"""Checks exported ONNX models against our engine's own outputs, with ONNX Runtime.

    python3 tools/onnx_check.py MODEL.onnx [MODEL.onnx ...] [--tolerance 1e-4] [--json]

Each MODEL.onnx needs the MODEL.reference.safetensors that `humain export onnx --reference
DATA` writes beside it: the inputs we fed (real dataset samples) and what we computed,
under the graph's input and output names. Every model is run on all N samples at once
(the dynamic batch) and on each sample alone (batch 1); the largest absolute difference
from our outputs must stay within the tolerance. With the `onnx` package installed the
model also goes through `onnx.checker` (full check, with shape inference), and must hold
no BatchNormalization node (the export folds them into the convolutions).

Needs numpy and onnxruntime (pip install numpy onnxruntime onnx). Exits 1 on any failure.
"""
import argparse
import json
import struct
import sys

import numpy as np


def read_safetensors(path):
    """{name: array} of a safetensors file (F32 and I64 tensors)."""
    with open(path, "rb") as f:
        (n,) = struct.unpack("<Q", f.read(8))
        header = json.loads(f.read(n))
        body = f.read()
    kinds = {"F32": np.float32, "I64": np.int64}
    out = {}
    for name, t in header.items():
        if name == "__metadata__":
            continue
        a, b = t["data_offsets"]
        out[name] = np.frombuffer(body[a:b], dtype=kinds[t["dtype"]]).reshape(t["shape"])
    return out


def structural_check(path):
    """onnx.checker and the folded BatchNorm; None when the onnx package is missing."""
    try:
        import onnx
    except ImportError:
        return None
    model = onnx.load(path)
    onnx.checker.check_model(model, full_check=True)
    ops = [n.op_type for n in model.graph.node]
    if "BatchNormalization" in ops:
        raise AssertionError(f"{path}: a BatchNormalization node is left (not folded)")
    return {"opset": model.opset_import[0].version, "nodes": len(ops)}


def worst_diff(got, want):
    """The largest |got - want|; infinite when either holds NaN or an infinity."""
    d = np.abs(got.astype(np.float64) - want.astype(np.float64))
    return float(d.max()) if np.isfinite(d).all() else float("inf")


def check(path, tolerance):
    import onnxruntime as ort

    ref = read_safetensors(path[: -len(".onnx")] + ".reference.safetensors")
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    sess = ort.InferenceSession(path, opts, providers=["CPUExecutionProvider"])
    inputs = [i.name for i in sess.get_inputs()]
    outputs = [o.name for o in sess.get_outputs()]
    missing = [n for n in inputs + outputs if n not in ref]
    if missing:
        raise AssertionError(f"{path}: the reference has no {missing}")
    n = ref[inputs[0]].shape[0]
    result = {"model": path, "inputs": inputs, "outputs": outputs, "samples": int(n)}
    result["structure"] = structural_check(path)
    worst = {}
    # The dynamic batch: every sample at once.
    got = sess.run(outputs, {k: ref[k] for k in inputs})
    worst["batch_n"] = max(worst_diff(g, ref[o]) for g, o in zip(got, outputs))
    # Batch 1: each sample alone.
    one = 0.0
    for i in range(n):
        got = sess.run(outputs, {k: ref[k][i : i + 1] for k in inputs})
        one = max(one, max(worst_diff(g, ref[o][i : i + 1]) for g, o in zip(got, outputs)))
    worst["batch_1"] = one
    scale = max(float(np.abs(ref[o]).max()) for o in outputs)
    result.update(max_abs_diff=worst, output_max_abs=scale, tolerance=tolerance)
    result["ok"] = all(v <= tolerance for v in worst.values())
    return result


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("models", nargs="+")
    p.add_argument("--tolerance", type=float, default=1e-4)
    p.add_argument("--json", action="store_true")
    a = p.parse_args()
    results, ok = [], True
    for m in a.models:
        if not m.endswith(".onnx"):
            sys.exit(f"{m}: not an .onnx file")
        try:
            r = check(m, a.tolerance)
        except Exception as e:  # one clear line per failing model
            r = {"model": m, "ok": False, "error": f"{type(e).__name__}: {e}"}
        ok &= r["ok"]
        results.append(r)
        if not a.json:
            if "error" in r:
                print(f"FAIL {m}: {r['error']}")
            else:
                d = r["max_abs_diff"]
                print(
                    f"{'ok  ' if r['ok'] else 'FAIL'} {m}: {r['samples']} samples, max |ours - ORT| "
                    f"batch {r['samples']} {d['batch_n']:.2e}, batch 1 {d['batch_1']:.2e} "
                    f"(tolerance {a.tolerance:.0e}; outputs up to {r['output_max_abs']:.3f})"
                )
    if a.json:
        print(json.dumps(results, indent=2))
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()
