#!/usr/bin/env python3
"""Peak memory and throughput of one training epoch against the dataset's size (issue 21,
docs/scale.md). It needs only the Python standard library.

For each dataset it runs `humain train teacher` for one epoch under `/usr/bin/time -v`, then
`humain train student` for one epoch, distilled from the first dataset's teacher. Each run
gets a fresh --out directory, so no cache is reused. From each run it reads the peak
resident set size, the wall time, and the epoch row of the loss log (samples per second,
the steps' share of the epoch, the loader's wait). It writes a JSON of the runs and an SVG
plot of the two curves.

    python3 tools/scale_curves.py --humain target/release/humain \
        --data D1k D10k D50k --out /tmp/scale [--config tiny] [--threads 2]
    python3 tools/scale_curves.py --merge A/scale.json B/scale.json --out /tmp/scale
        (the runs of several measurements in one JSON and one plot)

The CPU is named in the JSON: figures are for the machine they were measured on.
"""

import argparse
import csv
import json
import math
import os
import re
import subprocess
import sys
import time


def cpu_name():
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return "unknown"


def samples_of(data):
    with open(os.path.join(data, "manifest.json")) as f:
        return json.load(f)["counts"]["samples"]


def timed(cmd, log):
    """Runs cmd under /usr/bin/time -v; returns (peak RSS in MB, wall seconds)."""
    t = time.time()
    with open(log, "w") as out:
        r = subprocess.run(["/usr/bin/time", "-v"] + cmd, stdout=out, stderr=subprocess.STDOUT)
    wall = time.time() - t
    text = open(log).read()
    if r.returncode != 0:
        sys.exit(f"failed ({r.returncode}): {' '.join(cmd)}; see {log}")
    m = re.search(r"Maximum resident set size \(kbytes\): (\d+)", text)
    if not m:
        sys.exit(f"no peak RSS in {log}")
    return int(m.group(1)) / 1024.0, wall


def epoch_row(out):
    log = out[: -len(".safetensors")] + ".log.csv"
    with open(log) as f:
        rows = list(csv.DictReader(f))
    r = rows[-1]
    return {
        "epoch_s": float(r["seconds"]),
        "samples_per_s": float(r["samples_per_s"]),
        "step_share": float(r["step_share"]),
        "loader_wait_share": float(r["loader_wait_share"]),
    }


def svg(runs, path, title):
    """Two panels sharing a log x axis: peak RSS (MB) and samples/s, a line per task."""
    w, h, pad = 760, 300, 60
    tasks = sorted({r["task"] for r in runs})
    colours = {"teacher": "#1f77b4", "student": "#d62728"}
    xs = sorted({r["samples"] for r in runs})
    lx = [math.log10(x) for x in xs]
    x0, x1 = min(lx) - 0.1, max(lx) + 0.1

    def px(x, left):
        return left + (math.log10(x) - x0) / (x1 - x0) * (w / 2 - pad - 20)

    parts = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" font-family="sans-serif" font-size="12">',
             f'<rect width="{w}" height="{h}" fill="white"/>',
             f'<text x="{w / 2}" y="18" text-anchor="middle" font-size="14">{title}</text>']
    for panel, (key, label) in enumerate([("peak_rss_mb", "peak RSS (MB)"), ("samples_per_s", "training samples / s")]):
        left = pad + panel * (w / 2)
        top, bottom = 40, h - 45
        ymax = max(r[key] for r in runs) * 1.15
        def py(y):
            return bottom - y / ymax * (bottom - top)
        parts.append(f'<line x1="{left}" y1="{bottom}" x2="{left + w / 2 - pad - 20}" y2="{bottom}" stroke="black"/>')
        parts.append(f'<line x1="{left}" y1="{top}" x2="{left}" y2="{bottom}" stroke="black"/>')
        parts.append(f'<text x="{left - 45}" y="{(top + bottom) / 2}" transform="rotate(-90 {left - 45} {(top + bottom) / 2})" text-anchor="middle">{label}</text>')
        for k in range(5):
            y = ymax * k / 4
            parts.append(f'<text x="{left - 5}" y="{py(y) + 4}" text-anchor="end">{y:.0f}</text>')
            parts.append(f'<line x1="{left}" y1="{py(y)}" x2="{left + w / 2 - pad - 20}" y2="{py(y)}" stroke="#ddd"/>')
        for x in xs:
            parts.append(f'<text x="{px(x, left)}" y="{bottom + 16}" text-anchor="middle">{x:,}</text>')
        parts.append(f'<text x="{left + (w / 2 - pad - 20) / 2}" y="{bottom + 34}" text-anchor="middle">samples in the dataset</text>')
        for i, t in enumerate(tasks):
            pts = sorted((r["samples"], r[key]) for r in runs if r["task"] == t)
            c = colours.get(t, "black")
            parts.append('<polyline fill="none" stroke="%s" stroke-width="2" points="%s"/>' % (
                c, " ".join(f"{px(x, left):.1f},{py(y):.1f}" for x, y in pts)))
            for x, y in pts:
                parts.append(f'<circle cx="{px(x, left):.1f}" cy="{py(y):.1f}" r="3" fill="{c}"/>')
            if panel == 0:
                parts.append(f'<text x="{left + 10}" y="{top + 14 + 14 * i}" fill="{c}">{t}</text>')
    parts.append("</svg>")
    with open(path, "w") as f:
        f.write("\n".join(parts))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--humain")
    ap.add_argument("--data", nargs="+")
    ap.add_argument("--merge", nargs="+", help="scale.json files to join and plot, instead of measuring")
    ap.add_argument("--out", required=True)
    ap.add_argument("--config", default="tiny")
    ap.add_argument("--threads", default="2")
    ap.add_argument("--batch-size", default="32")
    ap.add_argument("--tasks", default="teacher,student", help="teacher,student (the default) or teacher alone (a student needs the first teacher)")
    ap.add_argument("--extra", default="", help="extra flags for the teacher, e.g. '--token-dtype f16'")
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    if a.merge:
        parts = [json.load(open(p)) for p in a.merge]
        result = dict(parts[0])
        result["runs"] = sorted((r for p in parts for r in p["runs"]), key=lambda r: (r["task"], r["samples"]))
        result["merged_from"] = a.merge
        with open(os.path.join(a.out, "scale.json"), "w") as f:
            json.dump(result, f, indent=1)
        svg(result["runs"], os.path.join(a.out, "scale.svg"),
            f"one epoch, {result['config']} config, {result['threads']} threads ({result['cpu']})")
        print(f"wrote {a.out}/scale.json and scale.svg")
        return
    if not (a.humain and a.data):
        sys.exit("give --humain and --data (or --merge)")
    runs = []
    teacher = None
    for data in a.data:
        n = samples_of(data)
        d = os.path.join(a.out, f"n{n}")
        os.makedirs(d, exist_ok=True)
        common = ["--data", data, "--epochs", "1", "--threads", a.threads, "--batch-size", a.batch_size, "--force"]
        tasks = a.tasks.split(",")
        out = os.path.join(d, "teacher.safetensors")
        if "teacher" not in tasks:
            continue
        rss, wall = timed([a.humain, "train", "teacher", "--config", a.config, "--out", out] + common + a.extra.split(),
                          os.path.join(d, "teacher.time.log"))
        runs.append({"task": "teacher", "samples": n, "peak_rss_mb": rss, "wall_s": wall, **epoch_row(out)})
        print(json.dumps(runs[-1]), flush=True)
        teacher = teacher or out
        if "student" not in tasks:
            continue
        out = os.path.join(d, "student.safetensors")
        rss, wall = timed([a.humain, "train", "student", "--teacher", teacher, "--out", out] + common,
                          os.path.join(d, "student.time.log"))
        runs.append({"task": "student", "samples": n, "peak_rss_mb": rss, "wall_s": wall, **epoch_row(out)})
        print(json.dumps(runs[-1]), flush=True)
    result = {"cpu": cpu_name(), "config": a.config, "threads": a.threads, "batch_size": a.batch_size,
              "extra": a.extra, "runs": runs}
    with open(os.path.join(a.out, "scale.json"), "w") as f:
        json.dump(result, f, indent=1)
    svg(runs, os.path.join(a.out, "scale.svg"), f"one epoch, {a.config} config, {a.threads} threads ({result['cpu']})")
    print(f"wrote {a.out}/scale.json and scale.svg")


if __name__ == "__main__":
    main()
