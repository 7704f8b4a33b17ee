"""gtpcl export, the Python half: TorchScript (traced by gtpcl from its own network) ->
ONNX through PyTorch's TorchScript exporter, then a check with ONNX Runtime against the
maps gtpcl computed on the same input. Run by `gtpcl export`; not meant to be called by
hand.

    python onnx_export.py TORCHSCRIPT CHECK.safetensors OUT.onnx OPSET MODEL_CARD.json

Prints one JSON line: {"max_abs_diff": {...}, "opset": N, "inputs": [...], "outputs": [...]}.
"""
import json
import os
import sys
import warnings

import numpy as np
import torch
from safetensors.numpy import load_file

ts_path, check_path, out_path, opset, card_path = sys.argv[1:6]
try:
    import onnx
    import onnx.numpy_helper
    import onnxruntime as ort
except ImportError as e:
    sys.exit(f"gtpcl export needs the onnx and onnxruntime packages ({e}); run scripts/setup.sh")

module = torch.jit.load(ts_path).eval()
check = load_file(check_path)
x = torch.from_numpy(check["input"])
names = ["quality", "cos", "sin", "width"]
tmp = out_path + ".tmp"
with warnings.catch_warnings():
    warnings.simplefilter("ignore")  # the TorchScript exporter's deprecation notice
    torch.onnx.export(module, (x,), tmp, dynamo=False, opset_version=int(opset), input_names=["input"],
                      output_names=["maps"])
model = onnx.load(tmp)
# The traced module returns the maps stacked as channels (1, 4, S, S); split them into
# four named outputs, as gtpcl's forward gives them.
g = model.graph
size = [d.dim_value for d in g.output[0].type.tensor_type.shape.dim]
g.initializer.append(onnx.numpy_helper.from_array(np.ones(4, dtype=np.int64), "split_sizes"))
g.node.append(onnx.helper.make_node("Split", ["maps", "split_sizes"], names, axis=1))
del g.output[:]
g.output.extend(onnx.helper.make_tensor_value_info(n, onnx.TensorProto.FLOAT, [size[0], 1, size[2], size[3]])
                for n in names)
with open(card_path) as f:
    card = f.read()
onnx.helper.set_model_props(model, {"gtpcl.model_card": card, "producer": "gtpcl export"})
onnx.checker.check_model(model)
onnx.save(model, tmp)
session = ort.InferenceSession(tmp, providers=["CPUExecutionProvider"])
got = session.run(names, {"input": check["input"]})
diff = {n: float(np.abs(g - check[n]).max()) for n, g in zip(names, got)}
os.replace(tmp, out_path)
print(json.dumps({
    "max_abs_diff": diff,
    "opset": int(opset),
    "inputs": [[i.name, i.shape] for i in session.get_inputs()],
    "outputs": [[o.name, o.shape] for o in session.get_outputs()],
    "onnxruntime": ort.__version__,
}))
