#!/usr/bin/env bash
# Installs libtorch for the tensor crates: PyPI torch==2.11.0 (and safetensors, which the
# PyTorch reference uses to export weights for the parity tests; onnx and onnxruntime,
# which `gtpcl export` uses to write and check ONNX files) into the project-local
# virtual environment .venv, and links .venv/torch to the package so that
# .cargo/config.toml can point LIBTORCH at it. Idempotent.
set -euo pipefail
cd "$(dirname "$0")/.."
if [ ! -x .venv/bin/python ]; then
  python3 -m venv .venv
fi
if ! .venv/bin/python -c 'import torch, safetensors, numpy, sys; sys.exit(torch.__version__.split("+")[0] != "2.11.0")' 2>/dev/null; then
  .venv/bin/pip install --quiet --disable-pip-version-check torch==2.11.0 safetensors==0.8.0 numpy==2.4.6
fi
if ! .venv/bin/python -c 'import onnx, onnxruntime' 2>/dev/null; then
  .venv/bin/pip install --quiet --disable-pip-version-check onnx==1.23.2 onnxruntime==1.32.0
fi
site=$(.venv/bin/python -c 'import torch, pathlib; print(pathlib.Path(torch.__file__).parent)' 2>/dev/null)
ln -sfn "$site" .venv/torch
echo "libtorch: $site"
