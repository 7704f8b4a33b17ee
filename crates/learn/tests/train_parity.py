#!/usr/bin/env python3
"""The PyTorch half of the training-parity test (crates/learn/tests/train_parity.rs).

Reads a safetensors file written by the Rust test: the network's initial weights under
PyTorch names, batches `__x{i}__` and targets `__y{i}_{quality,cos,sin,width}__`, and
`__hyper__` = [lr, beta1, beta2, eps, steps]. Builds the same network from
`shared/bench/torch_reference.py`, trains it in train mode for `steps` steps (batch
i mod n), loss = sum over the four maps of the mean smooth-L1 (Huber, delta 1), with
`torch.optim.Adam`, and prints one JSON line: the loss of every step.

    python3 train_parity.py REFERENCE.py MODEL IN_CHANNELS FILE.safetensors
"""
import importlib.util
import json
import sys

import torch
import torch.nn.functional as F
from safetensors.torch import load_file


def main():
    ref_path, model, channels, path = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4]
    spec = importlib.util.spec_from_file_location("torch_reference", ref_path)
    ref = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(ref)
    torch.set_num_threads(2)
    t = load_file(path)
    lr, b1, b2, eps, steps = t.pop("__hyper__").double().tolist()
    xs, ys = [], []
    i = 0
    while f"__x{i}__" in t:
        xs.append(t.pop(f"__x{i}__"))
        ys.append([t.pop(f"__y{i}_{m}__") for m in ("quality", "cos", "sin", "width")])
        i += 1
    net = ref.MODELS[model](channels)
    missing, unexpected = net.load_state_dict(t, strict=False)
    missing = [k for k in missing if not k.endswith("num_batches_tracked")]
    if missing or unexpected:
        raise SystemExit(f"weights do not match the reference: missing {missing}, unexpected {unexpected}")
    net.train()
    opt = torch.optim.Adam(net.parameters(), lr=lr, betas=(b1, b2), eps=eps)
    losses = []
    for s in range(int(steps)):
        x, y = xs[s % len(xs)], ys[s % len(xs)]
        opt.zero_grad()
        loss = sum(F.smooth_l1_loss(o, yy, beta=1.0) for o, yy in zip(net(x), y))
        loss.backward()
        opt.step()
        losses.append(loss.item())
    print(json.dumps({"losses": losses}))


if __name__ == "__main__":
    main()
