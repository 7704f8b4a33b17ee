#!/usr/bin/env bash
# #13's synthetic bridge at equal step budgets, for one dataset, seed and arm:
#   scripts/bridge.sh SEED ARM
# ARM: j (GT-PCL[J]: PCL on the synthetic scenes, then every weight trained), gt (GT, no PCL),
# gr (GR-ConvNet), gg (GG-CNN). Each arm: a supervised stage on every label of the synthetic
# scenes (SYNTH_STEPS), scored zero-shot on each fold's held-out part, then fine-tuned on the
# fold's sparse real labels (REAL_STEPS at lr 1e-4, `best` chosen on a validation part carved
# from the fold's training images among the starting weights and each epoch's) and scored once on
# the held-out part.
# Settings from the environment (defaults: the Jacquard table of the README):
#   DATA=../shared/data/jacquard-samples  OUT=runs/seeds  MODALITY=rgbd
#   FOLDS=loo (leave-one-object-out over LOO_FOLDS=6 objects: the samples' six) or a number of image-wise folds
#   SYNTH=runs/synth  SIZE=128  SYNTH_STEPS=485  REAL_STEPS=194  PCL_STEPS=300  B=./target/release/gtpcl
#   SYNTH_LOSS=all, FINE_LOSS=all (the --loss-pixels of the synthetic stage and of the fine-tuning:
#   all, or balanced; a synthetic stage of another loss needs an OUT of its own)
#   FINE=bridge (the fine-tuning folders' name: OUT/s<seed>/<FINE>-<arm>; name each variant of the
#   fine-tuning its own, and the PCL and synthetic stages are shared)
#   PCL_ON=synth (arm j's PCL: once per seed on the synthetic scenes) or fold (once per fold on that
#   fold's own training images of DATA, labels unused, its held-out images never: OUT/s<seed>/pcl-fold<k>)
#   PCL_ENCODER=PATH: arm j starts from this saved encoder (a `gtpcl pretrain` run's
#   encoder.safetensors, e.g. pre-trained once for every seed) and runs no PCL of its own; only
#   with PCL_ON=synth
#   SYNTH_STEPS=0: no synthetic stage and no zero-shot score; each fold trains from the PCL encoder (j)
#   or from scratch at REAL_LR (default 1e-3 without a synthetic stage, 1e-4 after one)
#   LABEL_RATIO=0.3 (the share r of each real training image's rectangles the fine-tuning keeps, SPEC
#   §"sparse annotations"; 1 keeps every label: name its FINE its own)
#   PRECISION=fp32 or bf16 (autocast for every stage's forward passes: PCL, synthetic stage,
#   fine-tuning; weights, losses and Adam stay fp32; a bf16 run needs an OUT of its own)
#   FOLD=K: only fold K's fine-tuning (default: every fold), e.g. to interleave two arms fold by fold so
#   that a run stopped early leaves them paired on the same folds
# Finished stages are skipped (their report.json, or the zero-shot JSON, exists), so a rerun goes on
# from the first unfinished stage; a stage that was killed half-way starts over (--force).
# scripts/bridge_table.py prints the table from $OUT.
set -euo pipefail
cd "$(dirname "$0")/.."
# libtorch's OpenMP threads sleep between parallel regions instead of spinning: the same numbers,
# 4-20% less wall clock on 2 cores (README, `OMP_WAIT_POLICY`).
export OMP_WAIT_POLICY=${OMP_WAIT_POLICY:-passive}
seed=${1:?seed}
arm=${2:?arm: j, gt, gr or gg}
B=${B:-./target/release/gtpcl}
DATA=${DATA:-../shared/data/jacquard-samples}
OUT=${OUT:-runs/seeds}
MODALITY=${MODALITY:-rgbd}
FOLDS=${FOLDS:-loo}
SYNTH=${SYNTH:-runs/synth}
SIZE=${SIZE:-128}
SYNTH_STEPS=${SYNTH_STEPS:-485}
REAL_STEPS=${REAL_STEPS:-194}
PCL_STEPS=${PCL_STEPS:-300}
SYNTH_LOSS=${SYNTH_LOSS:-all}
FINE_LOSS=${FINE_LOSS:-all}
FINE=${FINE:-bridge}
PCL_ON=${PCL_ON:-synth}
PRECISION=${PRECISION:-fp32}
PCL_ENCODER=${PCL_ENCODER:-}
LABEL_RATIO=${LABEL_RATIO:-0.3}
if [ "$SYNTH_STEPS" = 0 ]; then REAL_LR=${REAL_LR:-1e-3}; else REAL_LR=${REAL_LR:-1e-4}; fi
case $PCL_ON in
  synth) ;;
  fold) [ "$SYNTH_STEPS" = 0 ] || { echo "PCL_ON=fold needs SYNTH_STEPS=0 (a synthetic stage per fold is not supported)" >&2; exit 2; } ;;
  *) echo "unknown PCL_ON $PCL_ON (synth, fold)" >&2; exit 2 ;;
esac
if [ -n "$PCL_ENCODER" ]; then
  [ "$PCL_ON" = synth ] || { echo "PCL_ENCODER is arm j's start with PCL_ON=synth; PCL_ON=fold runs PCL per fold" >&2; exit 2; }
  [ -f "$PCL_ENCODER" ] || { echo "PCL_ENCODER $PCL_ENCODER: no such file" >&2; exit 2; }
fi
case $arm in
  j | gt) net=gt ;;
  gr) net=gr-conv-net ;;
  gg) net=gg-cnn ;;
  *) echo "unknown arm $arm (j, gt, gr, gg)" >&2; exit 2 ;;
esac
if [ "$FOLDS" = loo ]; then nfolds=${LOO_FOLDS:-6}; split=(--kind leave-one-object-out); else nfolds=$FOLDS; split=(--kind k-fold --folds "$FOLDS"); fi
FOLD=${FOLD:-}
if [ -n "$FOLD" ]; then
  [[ "$FOLD" =~ ^[0-9]+$ ]] && [ "$FOLD" -lt "$nfolds" ] || { echo "FOLD $FOLD: not a fold of 0..$((nfolds - 1))" >&2; exit 2; }
  FOLD=$((10#$FOLD))
fi
R=$OUT/s$seed
mkdir -p "$R" "$OUT/folds"
common=(--network "$net" --modality "$MODALITY" --size "$SIZE" --batch-size 8 --seed "$seed" --epochs 100000 --precision "$PRECISION")
pcl() { # pcl DIR OUT [ARGS...]: arm j's PCL run, skipped when finished
  [ -f "$2/report.json" ] || $B pretrain "$1" --out "$2" "${@:3}" --modality "$MODALITY" --size "$SIZE" \
    --max-steps "$PCL_STEPS" --epochs 100000 --batch-size 8 --lr 1e-3 --seed "$seed" --precision "$PRECISION" --force
}
start=()
if [ "$arm" = j ] && [ -n "$PCL_ENCODER" ]; then
  start=(--init-encoder "$PCL_ENCODER")
elif [ "$arm" = j ] && [ "$PCL_ON" = synth ]; then
  pcl "$SYNTH" "$R/pcl"
  start=(--init-encoder "$R/pcl/encoder.safetensors")
fi
if [ "$SYNTH_STEPS" != 0 ]; then
  [ -f "$R/synth-$arm/report.json" ] || $B train "$SYNTH" --out "$R/synth-$arm" "${common[@]}" --lr 1e-3 \
    --max-steps "$SYNTH_STEPS" --loss-pixels "$SYNTH_LOSS" "${start[@]}" --force
  start=(--init-from "$R/synth-$arm/last.safetensors")
fi
for ((k = 0; k < nfolds; k++)); do
  [ -z "$FOLD" ] || [ "$k" = "$FOLD" ] || continue
  f=$OUT/folds/fold$k.json
  [ -f "$f" ] || $B dataset split "$DATA" "${split[@]}" --fold "$k" --seed 0 -o "$f"
  if [ "$SYNTH_STEPS" != 0 ]; then
    [ -f "$R/zero-$arm$k.json" ] || $B eval "$DATA" --checkpoint "$R/synth-$arm/last.safetensors" --split "$f" \
      --json "$R/zero-$arm$k.json"
  fi
  if [ "$arm" = j ] && [ "$PCL_ON" = fold ]; then
    pcl "$DATA" "$R/pcl-fold$k" --split-file "$f"
    start=(--init-encoder "$R/pcl-fold$k/encoder.safetensors")
  fi
  [ -f "$R/$FINE-$arm/fold$k/report.json" ] || $B train "$DATA" --out "$R/$FINE-$arm/fold$k" "${common[@]}" \
    --split-file "$f" --val-fraction 0.2 --label-ratio "$LABEL_RATIO" --lr "$REAL_LR" --max-steps "$REAL_STEPS" --loss-pixels "$FINE_LOSS" \
    "${start[@]}" --force
done
