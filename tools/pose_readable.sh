#!/usr/bin/env bash
# Research probe (not part of the build): is the cue world's body language readable, and do
# the planners use it? In the cue world and its control (same paths, no pose lead), trains
# HST (which forecasts the people) and the tiny teachers (full, vision, hum) on 3,000
# samples, two seeds each, and evaluates them on 400 test samples. docs/paper.md reads the
# results ("Is the pose readable at all?").
#
#   cargo build --release -p humain
#   tools/pose_readable.sh OUT_DIR          # about 35 min on two cores
#   # then: OUT_DIR/{cue,control}/eval.json, the `humain eval --json` of every model
set -euo pipefail
out="${1:?usage: tools/pose_readable.sh OUT_DIR}"
H="${HUMAIN:-$(dirname "$0")/../target/release/humain}"
mkdir -p "$out"
# The quick demo's generator configuration: 64 px, one sample every 8 frames.
cat > "$out/gen.json" <<'JSON'
{"camera": {"width": 64, "height": 64}, "window_stride": 8}
JSON
for w in cue control; do
  ctrl=(); [ "$w" = control ] && ctrl=(--control)
  [ -d "$out/$w/train" ] || "$H" gen --out "$out/$w/train" --split train --samples 3000 --seed 1 --config "$out/gen.json" "${ctrl[@]}" --json > /dev/null
  [ -d "$out/$w/test" ] || "$H" gen --out "$out/$w/test" --split test --samples 400 --seed 1 --config "$out/gen.json" "${ctrl[@]}" --json > /dev/null
done
# Two trainings at a time, one thread each.
pair() { "$@" & }
for seed in 0 1; do
  for w in cue control; do
    pair "$H" train hst --data "$out/$w/train" --out "$out/$w/hst$seed.safetensors" --config tiny \
      --epochs 20 --lr 2e-3 --seed "$seed" --threads 1 > "$out/$w/hst$seed.out" 2>&1
  done
  wait
  for v in full vision hum; do
    for w in cue control; do
      pair "$H" train teacher --data "$out/$w/train" --out "$out/$w/teacher-$v$seed.safetensors" \
        --config tiny --variant "$v" --epochs 30 --lr 1e-3 --seed "$seed" --threads 1 > "$out/$w/teacher-$v$seed.out" 2>&1
    done
    wait
  done
done
for w in cue control; do
  models=()
  for seed in 0 1; do
    models+=("$out/$w/hst$seed.safetensors")
    for v in full vision hum; do models+=("$out/$w/teacher-$v$seed.safetensors"); done
  done
  "$H" eval --data "$out/$w/test" --model "${models[@]}" --json > "$out/$w/eval.json"
done
echo "pose_readable: $out/cue/eval.json and $out/control/eval.json"
