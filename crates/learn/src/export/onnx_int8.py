"""gtpcl export --int8, the Python half: an fp32 gtpcl graph -> an int8 graph by ONNX
Runtime's static quantisation (QDQ: weights int8 per channel, activations uint8), its
ranges calibrated on the views gtpcl made of synthetic scenes, then both graphs run by
ONNX Runtime on those views and their maps compared (the random check input of the fp32
export lies outside every calibrated range, so it says nothing of int8). Run by
`gtpcl export`; not meant to be called by hand.

    python onnx_int8.py FP32.onnx CALIBRATION.safetensors OUT.onnx

Prints one JSON line: {"max_abs_diff": {...}, "mean_abs_diff": {...},
"calibration_images": N, "nodes": {op: count}}.
"""
import json
import os
import sys
import warnings

import numpy as np
from safetensors.numpy import load_file

fp32_path, calib_path, out_path = sys.argv[1:4]
try:
    import onnx
    import onnxruntime as ort
    from onnxruntime.quantization import (CalibrationDataReader, CalibrationMethod, QuantFormat, QuantType,
                                          quantize_static)
    from onnxruntime.quantization.shape_inference import quant_pre_process
except ImportError as e:
    sys.exit(f"gtpcl export --int8 needs the onnx and onnxruntime packages ({e}); run scripts/setup.sh")

calib = load_file(calib_path)["calibration"]


class Views(CalibrationDataReader):
    def __init__(self):
        self.items = iter([{"input": calib[i:i + 1]} for i in range(calib.shape[0])])

    def get_next(self):
        return next(self.items, None)


pre = out_path + ".pre.tmp"
tmp = out_path + ".tmp"
with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    try:
        quant_pre_process(fp32_path, pre, skip_symbolic_shape=True)
        src = pre
    except Exception:  # shape inference is an optimisation of the quantiser, not needed
        src = fp32_path
    quantize_static(src, tmp, Views(), quant_format=QuantFormat.QDQ, per_channel=True,
                    activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8,
                    calibrate_method=CalibrationMethod.MinMax)
if os.path.exists(pre):
    os.remove(pre)
model = onnx.load(tmp)
props = {p.key: p.value for p in onnx.load(fp32_path).metadata_props}
props["gtpcl.precision"] = "int8 (ONNX Runtime static quantisation, QDQ, calibrated on synthetic scenes)"
onnx.helper.set_model_props(model, props)
onnx.save(model, tmp)
names = ["quality", "cos", "sin", "width"]
int8 = ort.InferenceSession(tmp, providers=["CPUExecutionProvider"])
fp32 = ort.InferenceSession(fp32_path, providers=["CPUExecutionProvider"])
worst = {n: 0.0 for n in names}
total = {n: 0.0 for n in names}
for i in range(calib.shape[0]):
    x = {"input": calib[i:i + 1]}
    for n, a, b in zip(names, int8.run(names, x), fp32.run(names, x)):
        d = np.abs(a - b)
        worst[n] = max(worst[n], float(d.max()))
        total[n] += float(d.mean()) / calib.shape[0]
nodes = {}
for n in model.graph.node:
    nodes[n.op_type] = nodes.get(n.op_type, 0) + 1
os.replace(tmp, out_path)
print(json.dumps({"max_abs_diff": worst, "mean_abs_diff": total, "calibration_images": int(calib.shape[0]), "nodes": nodes}))
