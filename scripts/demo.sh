#!/usr/bin/env bash
# The main job: synthesise a small RGB-D grasp dataset, train GT on 30% of its labels
# (best checkpoint chosen on a validation part of the training scenes), evaluate it on
# held-out test scenes that never took part in the choice, and write runs/demo/REPORT.md
# with the accuracy and the pictures. About 1.5 minutes on 2 cores after the build.
# GT here is the `gt-small` preset (channels 32/64, one block per stage) at 128² input,
# so that it trains on a CPU in minutes; `--network gt --size 224` is the paper's.
set -euo pipefail
cd "$(dirname "$0")/.."
# libtorch's OpenMP threads sleep between parallel regions instead of spinning: the same numbers,
# 4-20% less wall clock on 2 cores (README, `OMP_WAIT_POLICY`).
export OMP_WAIT_POLICY=${OMP_WAIT_POLICY:-passive}
BIN=./target/release/gtpcl
OUT=runs/demo
mkdir -p "$OUT"
# Labels with 10 mm of finger clearance each side (the default is 5), and openings capped at the
# 2F-85's 85 mm when scored: the simulated trial holds on twice as many held-out scenes, on
# every seed (results/trial-vs-metric.md).
$BIN synth --out "$OUT/scenes" --scenes 400 --size 512 --seed 0 --label-clearance-mm 10 --force
$BIN train "$OUT/scenes" --out "$OUT/train" --force --network gt-small --size 128 \
  --label-ratio 0.3 --val-fraction 0.1 --epochs 15 --batch-size 8 --lr 1e-3 --seed 0
$BIN eval "$OUT/scenes" --checkpoint "$OUT/train/best.safetensors" --run-split --force \
  --max-opening-mm 85 --json "$OUT/eval.json" --cases "$OUT/cases.png" | tee "$OUT/eval.txt"
first=$(find "$OUT/scenes" -name '*_RGB.png' | sort | tail -1)
$BIN predict --checkpoint "$OUT/train/best.safetensors" --rgb "$first" --force \
  --depth "${first%_RGB.png}_perfect_depth.tiff" --json "$OUT/predict.json" --png "$OUT/predict.png" > /dev/null
# Zero-shot on real images, where they are here (../shared/data, or GTPCL_REAL_DATA=DIR in
# any supported layout): no real label was used in training.
REAL=${GTPCL_REAL_DATA:-${GTPCL_SHARED_DATA:-../shared/data}/jacquard-samples}
if [ -d "$REAL" ]; then
  $BIN eval "$REAL" --checkpoint "$OUT/train/best.safetensors" --force --json "$OUT/real-eval.json" \
    --cases "$OUT/real-cases.png" | tee "$OUT/real-eval.txt"
  real=$(find "$REAL" -name '*_RGB.png' | sort | head -1)
  if [ -n "$real" ]; then
    $BIN predict --checkpoint "$OUT/train/best.safetensors" --rgb "$real" --force \
      --depth "${real%_RGB.png}_perfect_depth.tiff" --png "$OUT/real-predict.png" > /dev/null
  fi
fi
{
  sed 's|(curves.png)|(train/curves.png)|' "$OUT/train/report.md"
  echo
  echo "## Evaluation of best.safetensors on the held-out test scenes (not the validation scenes that chose it)"
  echo
  echo "Openings capped at the gripper's 85 mm, as the robot would close them (the training report above scores"
  echo "them as predicted):"
  echo
  echo '```'
  cat "$OUT/eval.txt"
  echo '```'
  echo
  echo "Held-out scenes where the rectangle metric and the simulated trial disagree: top row right by the metric and"
  echo "failed by the trial, bottom row the reverse; each caption ends with the trial's verdict. Grey: labels, green:"
  echo "top-1 grasp right by the metric, red: wrong:"
  echo
  echo "![cases](cases.png)"
  echo
  echo "One scene through \`gtpcl predict\` (grasps, quality, angle, width):"
  echo
  echo "![predict](predict.png)"
  if [ -f "$OUT/real-eval.txt" ]; then
    echo
    echo "## Zero-shot on real images: $REAL (no real label in training)"
    echo
    echo '```'
    cat "$OUT/real-eval.txt"
    echo '```'
    echo
    echo "Worst and best real images, and one through \`gtpcl predict\`:"
    echo
    echo "![real cases](real-cases.png)"
    echo
    if [ -f "$OUT/real-predict.png" ]; then echo "![real predict](real-predict.png)"; fi
  fi
} > "$OUT/REPORT.md"
echo "wrote $OUT/REPORT.md"
