"""Writes published-style GG-CNN checkpoints for import_parity.rs: the GG-CNN authors'
layer table (Morrison et al. 2018: three strided convs, three transposed convs padded
for 300x300 inputs, four 2x2 heads; random weights, seed 0) saved the ways people ship
it -- a whole pickled module in torch.save's zip and legacy formats, a bare state dict,
a training checkpoint dict holding one -- plus the module's four maps on a fixed
input, and a pickle that would run a shell command if it were unpickled.

    python import_formats.py OUT_DIR
"""
import os
import pickle
import sys

import torch
import torch.nn as nn
import torch.nn.functional as F
from safetensors.torch import save_file


class GGCNN(nn.Module):
    def __init__(self, input_channels=1):
        super().__init__()
        self.conv1 = nn.Conv2d(input_channels, 32, 9, stride=3, padding=3)
        self.conv2 = nn.Conv2d(32, 16, 5, stride=2, padding=2)
        self.conv3 = nn.Conv2d(16, 8, 3, stride=2, padding=1)
        self.convt1 = nn.ConvTranspose2d(8, 8, 3, stride=2, padding=1, output_padding=1)
        self.convt2 = nn.ConvTranspose2d(8, 16, 5, stride=2, padding=2, output_padding=1)
        self.convt3 = nn.ConvTranspose2d(16, 32, 9, stride=3, padding=3, output_padding=1)
        self.pos_output = nn.Conv2d(32, 1, kernel_size=2)
        self.cos_output = nn.Conv2d(32, 1, kernel_size=2)
        self.sin_output = nn.Conv2d(32, 1, kernel_size=2)
        self.width_output = nn.Conv2d(32, 1, kernel_size=2)

    def forward(self, x):
        for c in (self.conv1, self.conv2, self.conv3, self.convt1, self.convt2, self.convt3):
            x = F.relu(c(x))
        return self.pos_output(x), self.cos_output(x), self.sin_output(x), self.width_output(x)


class Shell:
    def __reduce__(self):
        return (os.system, ("touch " + os.path.join(out, "MARKER"),))


out = sys.argv[1]
torch.manual_seed(0)
net = GGCNN(1).eval()
x = torch.randn(1, 1, 300, 300)
with torch.no_grad():
    q, c, s, w = net(x)
save_file({"input": x, "quality": q, "cos": c, "sin": s, "width": w}, os.path.join(out, "ggcnn.outputs.safetensors"))
torch.save(net, os.path.join(out, "ggcnn-module-zip.pt"))
torch.save(net, os.path.join(out, "ggcnn-module-legacy.pt"), _use_new_zipfile_serialization=False)
torch.save(net.state_dict(), os.path.join(out, "ggcnn-state-dict.pth"))
torch.save({"epoch": 30, "model_state_dict": net.state_dict()}, os.path.join(out, "ggcnn-training.pt"))
with open(os.path.join(out, "shell.pt"), "wb") as f:
    pickle.dump(Shell(), f, protocol=2)
