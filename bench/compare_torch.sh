#!/usr/bin/env bash
# Runs the PyTorch peer (shared/peers/torch_humain.py) and then our `humain bench
# train-step` and `humain bench infer`, each under /usr/bin/time -v, and prints both JSONs,
# the ratios ours / PyTorch and the peak RSS of each run.
#
# Usage: bench/compare_torch.sh [PYTHON] [PEER_SCRIPT]
#   PYTHON       a Python with torch and numpy (default /tmp/peer/bin/python; set it up
#                outside the repo: python3 -m venv /tmp/peer && /tmp/peer/bin/pip install torch numpy)
#   PEER_SCRIPT  default ../shared/peers/torch_humain.py
# Needs a release build: cargo build --release -p humain.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
py="${1:-/tmp/peer/bin/python}"
peer="${2:-$root/../shared/peers/torch_humain.py}"
bin="$root/target/release/humain"
out="$(mktemp -d)"
echo "load average before: $(cut -d' ' -f1-3 /proc/loadavg)"

/usr/bin/time -v "$py" "$peer" --threads 2 --json >"$out/torch.json" 2>"$out/torch.time"
/usr/bin/time -v "$bin" bench train-step --json >"$out/train.json" 2>"$out/train.time"
/usr/bin/time -v "$bin" bench infer --json >"$out/infer.json" 2>"$out/infer.time"
echo "load average after: $(cut -d' ' -f1-3 /proc/loadavg)"

python3 - "$out" <<'PY'
import json, re, sys
d = sys.argv[1]
torch = json.load(open(f"{d}/torch.json"))
ours = {**json.load(open(f"{d}/train.json")), **json.load(open(f"{d}/infer.json"))}
def rss(name):
    m = re.search(r"Maximum resident set size \(kbytes\): (\d+)", open(f"{d}/{name}.time").read())
    return int(m.group(1)) / 1024 if m else float("nan")
print("pytorch:", json.dumps(torch))
keys = ["teacher_train_step_ms", "student_train_step_ms", "student_infer_b1_ms",
        "teacher_infer_b1_ms", "student_stream_frame_ms"]
print("ours:", json.dumps({k: ours[k] for k in keys}))
print(f"{'key':<26} {'ours ms':>10} {'torch ms':>10} {'ours/torch':>10}")
for k in keys:
    t = torch.get(k)
    r = f"{ours[k] / t:10.2f}" if t else f"{'-':>10}"
    print(f"{k:<26} {ours[k]:10.2f} {t if t else float('nan'):10.2f} {r}")
print(f"peak RSS MiB: torch (whole script) {rss('torch'):.0f}, "
      f"ours train-step {rss('train'):.0f}, ours infer {rss('infer'):.0f}")
PY
