#!/usr/bin/env bash
# The accuracy cost of half-size checkpoints (issue 19, docs/edge.md): every model of a quick
# demo exported with `humain export --weights f16` and `--weights bf16`, evaluated beside the
# f32 original on the demo's test and OOD splits, as one markdown table.
#
#   humain demo --quick --out DEMO          # once, if there is no demo yet
#   tools/half_weights.sh DEMO OUT          # writes OUT/table.md (and prints it)
set -euo pipefail
demo=${1:?usage: tools/half_weights.sh DEMO_DIR OUT_DIR}
out=${2:?usage: tools/half_weights.sh DEMO_DIR OUT_DIR}
bin=${HUMAIN:-target/release/humain}
[ -x "$bin" ] || cargo build --release -p humain
models="teacher student student-nodistill student-odometry gnm vint nomad hst-mpc"
mkdir -p "$out"
for m in $models; do
  cp "$demo/$m.safetensors" "$out/$m.safetensors"
  for w in f16 bf16; do
    "$bin" export --model "$demo/$m.safetensors" --out "$out/$m.$w.safetensors" --weights $w \
      --force --json > "$out/$m.$w.export.json"
  done
done
list=()
for m in $models; do for w in "" .f16 .bf16; do list+=("$out/$m$w.safetensors"); done; done
for split in test ood; do
  "$bin" eval --data "$demo/data/$split" --model "${list[@]}" --no-baseline --json \
    --per-sample "$out/$split.csv" --force > "$out/$split.json"
done
python3 - "$out" $models <<'PY'
import csv, json, sys
out, models = sys.argv[1], sys.argv[2:]
def plans(split):
    p = {}
    with open(f"{out}/{split}.csv") as f:
        for row in csv.DictReader(f):
            xy = [float(v) for k, v in row.items() if k.startswith("pred_")]
            p[(row["method"], row["sample"])] = xy
    return p
ev = {s: json.load(open(f"{out}/{s}.json"))["methods"] for s in ("test", "ood")}
pl = {s: plans(s) for s in ("test", "ood")}
lines = ["| model | weights | model bytes | test ADE | change | OOD ADE | change | largest waypoint change (m) |",
         "|---|---|---|---|---|---|---|---|"]
for m in models:
    f32 = {s: ev[s][m]["ade"]["mean"] for s in ev}
    ex = json.load(open(f"{out}/{m}.f16.export.json"))
    lines.append(f"| {m} | f32 | {ex['model_bytes_f32']} | {f32['test']:.4f} | | {f32['ood']:.4f} | | |")
    for w in ("f16", "bf16"):
        ex = json.load(open(f"{out}/{m}.{w}.export.json"))
        name = f"{m}.{w}"
        worst = 0.0
        for s in pl:
            for (meth, i), xy in pl[s].items():
                if meth == name:
                    ref = pl[s][(m, i)]
                    worst = max(worst, max(abs(a - b) for a, b in zip(xy, ref)))
        a = {s: ev[s][name]["ade"]["mean"] for s in ev}
        lines.append(f"| {m} | {w} | {ex['model_bytes_out']} | {a['test']:.4f} | {a['test'] - f32['test']:+.4f} "
                     f"| {a['ood']:.4f} | {a['ood'] - f32['ood']:+.4f} | {worst:.4f} |")
table = "\n".join(lines) + "\n"
open(f"{out}/table.md", "w").write(table)
print(table)
PY
