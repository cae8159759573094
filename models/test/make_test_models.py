#!/usr/bin/env python3
"""Build the UNTRAINED, random-weight ONNX test models in models/test/.

Why this exists: evgest's classifier loads an ONNX gesture model and its JSON
sidecar. No trained model exists yet, so its tests need small stand-ins that
have the real input/output contract. These models have RANDOM WEIGHTS and
their predictions mean nothing. They are for tests only.

Network (opset 13, IR version 7 so older runtimes load it too):
    frames [1,15,64,64,3] (NDHWC, like a Keras export)
      -> Transpose(perm=[0,4,1,2,3])           [1,3,15,64,64]
      -> Conv 3D, 3->4 channels, kernel 3x3x3, pads 1  [1,4,15,64,64]
      -> Relu -> MaxPool(kernel=stride=[3,4,4]) [1,4,5,16,16]
      -> Flatten [1,5120] -> Gemm (->4) -> Softmax  -> probabilities [1,4]
untrained-ncdhw.onnx is the same network with the same weights, taking
[1,3,15,64,64] (NCDHW, like a PyTorch export) and no Transpose.
bad-window-10.onnx takes [1,10,64,64,3]. Its MaxPool depth is 2 instead of 3,
so the same weights fit. It exists for negative tests of the window contract.

Deterministic: weights come from numpy.random.default_rng(SEED).

Made with (Python 3.11):
    pip install numpy==2.4.6 onnx==1.23.2 onnxruntime==1.32.0
Regenerate (from the repository root):
    python3 models/test/make_test_models.py
"""

import json
import os

import numpy as np
import onnx
import onnxruntime as ort
from onnx import TensorProto, helper, numpy_helper

SEED = 20240612
OUT_DIR = os.path.dirname(os.path.abspath(__file__))
OPSET = 13
IR_VERSION = 7
CLASSES = ["idle", "pick", "place", "screw"]
H = W = 64
C = 3
CONV_OUT = 4
# Logit scale: chosen so the probabilities differ visibly from window to window
# (checked below), instead of all sitting near 0.25.
GEMM_STD = 0.05


def make_weights():
    rng = np.random.default_rng(SEED)
    conv_w = (rng.standard_normal((CONV_OUT, C, 3, 3, 3)) / np.sqrt(C * 27)).astype(np.float32)
    conv_b = (0.1 * rng.standard_normal(CONV_OUT)).astype(np.float32)
    feat = CONV_OUT * 5 * (H // 4) * (W // 4)  # 4*5*16*16 = 5120
    gemm_w = (GEMM_STD * rng.standard_normal((len(CLASSES), feat))).astype(np.float32)
    gemm_b = (0.1 * rng.standard_normal(len(CLASSES))).astype(np.float32)
    return conv_w, conv_b, gemm_w, gemm_b


def build(name, window, layout, weights):
    """layout 'ndhwc' adds the Transpose; 'ncdhw' feeds Conv directly."""
    conv_w, conv_b, gemm_w, gemm_b = weights
    pool_d = window // 5  # 15 -> 3, 10 -> 2: depth after pooling is always 5
    assert window == pool_d * 5
    if layout == "ndhwc":
        in_shape = [1, window, H, W, C]
    else:
        in_shape = [1, C, window, H, W]
    inputs = [helper.make_tensor_value_info("frames", TensorProto.FLOAT, in_shape)]
    outputs = [helper.make_tensor_value_info("probabilities", TensorProto.FLOAT, [1, len(CLASSES)])]
    inits = [
        numpy_helper.from_array(conv_w, "conv_w"),
        numpy_helper.from_array(conv_b, "conv_b"),
        numpy_helper.from_array(gemm_w, "gemm_w"),
        numpy_helper.from_array(gemm_b, "gemm_b"),
    ]
    nodes = []
    x = "frames"
    if layout == "ndhwc":
        nodes.append(helper.make_node("Transpose", [x], ["ncdhw"], perm=[0, 4, 1, 2, 3], name="to_ncdhw"))
        x = "ncdhw"
    nodes += [
        helper.make_node("Conv", [x, "conv_w", "conv_b"], ["conv"], name="conv3d",
                         kernel_shape=[3, 3, 3], pads=[1, 1, 1, 1, 1, 1], strides=[1, 1, 1]),
        helper.make_node("Relu", ["conv"], ["relu"], name="relu"),
        helper.make_node("MaxPool", ["relu"], ["pool"], name="maxpool",
                         kernel_shape=[pool_d, 4, 4], strides=[pool_d, 4, 4]),
        helper.make_node("Flatten", ["pool"], ["flat"], name="flatten", axis=1),
        helper.make_node("Gemm", ["flat", "gemm_w", "gemm_b"], ["logits"], name="dense", transB=1),
        helper.make_node("Softmax", ["logits"], ["probabilities"], name="softmax", axis=1),
    ]
    graph = helper.make_graph(nodes, name.replace("-", "_"), inputs, outputs, inits)
    model = helper.make_model(
        graph,
        opset_imports=[helper.make_opsetid("", OPSET)],
        producer_name="evgest make_test_models.py",
        doc_string=f"{name}: UNTRAINED random-weight model for tests only; its predictions mean nothing",
    )
    model.ir_version = IR_VERSION
    onnx.checker.check_model(model, full_check=True)
    return model


def sidecar(name, window):
    return {
        "schema": "evgest-model/1",
        "name": name,
        "description": "UNTRAINED random-weight model for tests only; its predictions mean nothing",
        "trained": False,
        "classes": CLASSES,
        "channel_order": "BGR",
        "output": "probabilities",
        "window": window,
        "stride": 2,
        "tbr": {"period_us": 100000, "bins": 8},
    }


def sidecar_text(d):
    """One key per line, nested lists/objects kept on one line."""
    lines = [f"  {json.dumps(k)}: {json.dumps(v)}" for k, v in d.items()]
    text = "{\n" + ",\n".join(lines) + "\n}\n"
    assert json.loads(text) == d
    return text


def run(path, x):
    sess = ort.InferenceSession(path, providers=["CPUExecutionProvider"])
    return sess.run(["probabilities"], {"frames": x})[0]


def main():
    print(f"numpy {np.__version__}, onnx {onnx.__version__}, onnxruntime {ort.__version__}")
    weights = make_weights()
    specs = [("untrained-ndhwc", 15, "ndhwc"), ("untrained-ncdhw", 15, "ncdhw"),
             ("bad-window-10", 10, "ndhwc")]
    paths = {}
    for name, window, layout in specs:
        model = build(name, window, layout, weights)
        paths[name] = os.path.join(OUT_DIR, name + ".onnx")
        onnx.save(model, paths[name])
        with open(os.path.join(OUT_DIR, name + ".json"), "w") as f:
            f.write(sidecar_text(sidecar(name, window)))
        size = os.path.getsize(paths[name])
        assert size < 200_000, (name, size)
        print(f"wrote {name}.onnx ({size} bytes) and {name}.json")

    rng = np.random.default_rng(SEED + 1)
    window = rng.uniform(0.0, 1.0, size=(15, H, W, C)).astype(np.float32)
    p = run(paths["untrained-ndhwc"], window[None])[0].astype(np.float32)
    p_nc = run(paths["untrained-ncdhw"], np.ascontiguousarray(window.transpose(3, 0, 1, 2))[None])[0]
    assert p.shape == (4,) and abs(float(p.sum()) - 1.0) < 1e-5
    assert np.max(np.abs(p - p_nc)) <= 1e-6, (p, p_nc)
    np.save(os.path.join(OUT_DIR, "reference_window.npy"), window)
    np.save(os.path.join(OUT_DIR, "reference_probabilities.npy"), p)
    print(f"reference probabilities {p}  (ncdhw max |diff| {float(np.max(np.abs(p - p_nc))):.2e})")

    # The outputs must move visibly between windows, or tests could not tell
    # windows apart. Try random, all-zero and Jet-background-like windows.
    probes = {
        "reference": window,
        "random-2": rng.uniform(0.0, 1.0, size=(15, H, W, C)).astype(np.float32),
        "zeros": np.zeros((15, H, W, C), np.float32),
        "ones": np.ones((15, H, W, C), np.float32),
    }
    bg = np.zeros((15, H, W, C), np.float32)
    bg[..., 0] = 128.0 / 255.0  # Jet colour of 0 (BGR 128,0,0), scaled as the framer does
    probes["jet-background"] = bg
    sparse = bg.copy()
    mask = rng.random((15, H, W)) < 0.05
    sparse[mask] = rng.uniform(0.0, 1.0, size=(int(mask.sum()), C)).astype(np.float32)
    probes["jet-sparse"] = sparse
    outs = {}
    for k, v in probes.items():
        outs[k] = run(paths["untrained-ndhwc"], v[None])[0]
        print(f"  {k:15s} {np.array2string(outs[k], precision=3)}")
    spread = np.ptp(np.stack(list(outs.values())), axis=0).max()
    assert spread > 0.2, f"probabilities barely vary between windows (spread {spread:.3f})"
    assert max(float(o.max()) for o in outs.values()) < 0.99, "saturated softmax"
    two_random = float(np.max(np.abs(outs["reference"] - outs["random-2"])))
    assert two_random > 0.05, f"two random windows give nearly equal outputs ({two_random:.3f})"
    print(f"  largest spread of one class's probability across probes: {spread:.3f}")

    bad = run(paths["bad-window-10"], window[None, :10])[0]
    print(f"bad-window-10 on the first 10 frames: {np.array2string(bad, precision=3)}")


if __name__ == "__main__":
    main()
