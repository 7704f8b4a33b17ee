#!/usr/bin/env bash
# GPU check for a machine with an NVIDIA GPU (the device tool's H100/H200): build here
# with ./scripts/setup.sh (its torch 2.11.0 wheel carries CUDA 13), carry the binary and
# .venv/torch there, and run this one script. It prints the network figures on the GPU,
# then trains and evaluates a tiny run on cuda end to end.
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${BIN:-./target/release/gtpcl}
nvidia-smi --query-gpu=name,memory.total --format=csv || true
$BIN bench --only nets --device cuda --net-runs 20 --markdown "${OUT:-/tmp}/bench-nets-cuda.md"
DATA=$(mktemp -d)
$BIN synth --out "$DATA/scenes" --scenes 40 --size 512 --seed 1
$BIN train "$DATA/scenes" --out "$DATA/run" --network gt --size 224 --epochs 3 --device cuda
$BIN eval "$DATA/scenes" --checkpoint "$DATA/run/best.safetensors" --run-split --device cuda
