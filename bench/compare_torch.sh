#!/usr/bin/env bash
# Runs the PyTorch peer (shared/peers/torch_humain.py) and then our `humain bench
# train-step` and `humain bench infer`, each under /usr/bin/time -v, and prints both JSONs,
# the ratios ours / PyTorch and the peak RSS of each run. With ROUNDS > 1 the three runs
# are repeated, interleaved (peer, ours, peer, ours, ...), and the median of each round's
# ratio is printed beside every round's: on a shared machine one round's ratio moves by
# 10-30%, and interleaving lets both sides meet the same neighbours.
#
# Usage: bench/compare_torch.sh [PYTHON] [PEER_SCRIPT] [ROUNDS]
#   PYTHON       a Python with torch and numpy (default /tmp/peer/bin/python; set it up
#                outside the repo: python3 -m venv /tmp/peer && /tmp/peer/bin/pip install torch numpy)
#   PEER_SCRIPT  default ../shared/peers/torch_humain.py
#   ROUNDS       default 1
# Needs a release build: cargo build --release -p humain.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
py="${1:-/tmp/peer/bin/python}"
peer="${2:-$root/../shared/peers/torch_humain.py}"
rounds="${3:-1}"
bin="$root/target/release/humain"
[[ -x "$bin" ]] || { echo "no release binary at $bin: cargo build --release -p humain" >&2; exit 1; }
[[ "$rounds" =~ ^[1-9][0-9]*$ ]] || { echo "ROUNDS must be a positive integer, got '$rounds'" >&2; exit 1; }
out="$(mktemp -d)"
# The raw outputs are summarised below; keep them with KEEP_RAW=1.
[[ "${KEEP_RAW:-0}" != 0 ]] && echo "raw outputs in $out" || trap 'rm -rf "$out"' EXIT
for r in $(seq 1 "$rounds"); do
  echo "round $r: load average before: $(cut -d' ' -f1-3 /proc/loadavg)"
  /usr/bin/time -v "$py" "$peer" --threads 2 --json >"$out/torch.$r.json" 2>"$out/torch.$r.time"
  /usr/bin/time -v "$bin" bench train-step --json >"$out/train.$r.json" 2>"$out/train.$r.time"
  /usr/bin/time -v "$bin" bench infer --json >"$out/infer.$r.json" 2>"$out/infer.$r.time"
done
echo "load average after: $(cut -d' ' -f1-3 /proc/loadavg)"

python3 - "$out" "$rounds" <<'PY'
import json, re, statistics, sys
d, rounds = sys.argv[1], int(sys.argv[2])
keys = ["teacher_train_step_ms", "student_train_step_ms", "student_infer_b1_ms",
        "teacher_infer_b1_ms", "student_stream_frame_ms"]
def rss(name):
    m = re.search(r"Maximum resident set size \(kbytes\): (\d+)", open(f"{d}/{name}.time").read())
    return int(m.group(1)) / 1024 if m else float("nan")
torch, ours = [], []
for r in range(1, rounds + 1):
    torch.append(json.load(open(f"{d}/torch.{r}.json")))
    ours.append({**json.load(open(f"{d}/train.{r}.json")), **json.load(open(f"{d}/infer.{r}.json"))})
    print(f"round {r} pytorch:", json.dumps(torch[-1]))
    print(f"round {r} ours:", json.dumps({k: ours[-1][k] for k in keys}))
rounds_hdr = " ".join(f"{'r' + str(r):>6}" for r in range(1, rounds + 1))
print(f"{'key':<26} {'ours ms':>10} {'torch ms':>10} {'ours/torch':>10}  per round: {rounds_hdr}")
for k in keys:
    mine = statistics.median(o[k] for o in ours)
    theirs = [t.get(k) for t in torch]
    if all(theirs):
        ratios = [o[k] / t for o, t in zip(ours, theirs)]
        per = " ".join(f"{x:6.2f}" for x in ratios)
        print(f"{k:<26} {mine:10.2f} {statistics.median(theirs):10.2f} "
              f"{statistics.median(ratios):10.2f}  per round: {per}")
    else:
        per = " ".join(f"{o[k]:6.2f}" for o in ours)
        print(f"{k:<26} {mine:10.2f} {'-':>10} {'-':>10}  per round: {per}  (ours, ms)")
print("(ours ms and torch ms: medians over rounds; ours/torch: median of the rounds' ratios)")
def peak(name):
    return max(rss(f"{name}.{r}") for r in range(1, rounds + 1))
print(f"peak RSS MiB (largest round): torch (whole script) {peak('torch'):.0f}, "
      f"ours train-step {peak('train'):.0f}, ours infer {peak('infer'):.0f}")
PY
