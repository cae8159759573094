#!/usr/bin/env python3
"""evgest trainer: C3D-style 3D CNN on Temporal Binary Representation windows.

Reproduces the classifier of Vico et al., ICARSC 2025 (online recognition of
human assembly gestures -- idle, pick, place, screw -- from an event camera):
TBR frames every 100 ms, windows of 15 frames, a 3D CNN trained with batch 16,
dropout 0.4, 25 epochs, Adam and categorical cross-entropy.

Input: a dataset directory written by evgest's Rust dataset builder::

    manifest.json   {"classes": [...], "window": 15, "stride": 1,
                     "channel_order": "BGR", "tbr": {"period_us": 100000, "bins": 8},
                     "seed": 7, ...}
    train_x.npy     float32 [n, 15, 64, 64, 3]  (NDHWC, values in [0, 1])
    train_y.npy     int64   [n]                 (class index into "classes")
    test_x.npy      float32 [m, 15, 64, 64, 3]  (m may be 0)
    test_y.npy      int64   [m]
    train_p.npy     float32 [n, classes]        (optional: target probabilities, e.g. for
                                                 windows that straddle two actions)

``--init-from MODEL.onnx`` starts from the weights of an evgest model (fine-tuning): the
network's widths, dense units, first pool and head are read from the ONNX graph, the
weights loaded into Keras and checked against onnxruntime before training starts.

Output (``--out DIR``, ``--name NAME``)::

    DIR/NAME.onnx                 input "frames" float32 [1,15,64,64,3] (NDHWC)
                                  -> output "probabilities" float32 [1,4]
    DIR/NAME.json                 sidecar, schema "evgest-model/1" (read by the Rust classifier)
    DIR/NAME.keras                the trained Keras model (for inspection / fine-tuning)
    DIR/metrics.json              test accuracy, per-class precision/recall/F1, confusion
                                  matrix, history per epoch, timings, hyper-parameters
    DIR/parity_windows.npy        float32 [k,15,64,64,3], k in 4..8, from test (or train)
    DIR/parity_keras_outputs.npy  float32 [k,4], Keras predictions for those windows

Network (defaults ``--widths 16,32,64 --dense 128 --pool1 2,2,2 --head flatten``)::

    Input [15,64,64,3]
    Conv3D(16, 3x3x3, same, relu)  -> [15,64,64,16]
    MaxPool3D(2,2,2)               -> [7,32,32,16]
    Conv3D(32, 3x3x3, same, relu)  -> [7,32,32,32]
    MaxPool3D(2,2,2)               -> [3,16,16,32]
    Conv3D(64, 3x3x3, same, relu)  -> [3,16,16,64]
    MaxPool3D(2,2,2)               -> [1,8,8,64]
    Flatten                        -> [4096]
    Dense(128, relu), Dropout(0.4), Dense(4, softmax)

About 222 M multiply-accumulates per window, ~3.3x fewer than the 32/64/128 +
Dense 256 reference that took 29 ms per window in tract on one core. The head is
Flatten rather than GlobalAveragePooling3D: after the third pool the map is only
1x8x8x64, so Flatten + Dense(128) costs 0.5 M MACs (0.2 % of the network) while
keeping where in the image the hands move, which GAP would throw away.

Usage::

    python train/train.py DATASET_DIR --out models/NAME --name NAME \\
        [--epochs 25] [--batch 16] [--widths 16,32,64] [--dense 128] [--seed 7] [--no-augment]
    python train/train.py --bench-steps 5      # time training steps on random data, no dataset
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

SCHEMA = "evgest-model/1"
WINDOW_SHAPE = (15, 64, 64, 3)
INPUT_NAME = "frames"
OUTPUT_NAME = "probabilities"


# ----------------------------------------------------------------------------- CLI


def parse_int_list(text: str, n: int | None = None) -> list[int]:
    try:
        values = [int(v) for v in text.split(",") if v.strip()]
    except ValueError as e:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from e
    if not values or any(v <= 0 for v in values):
        raise argparse.ArgumentTypeError(f"expected positive integers, got {text!r}")
    if n is not None and len(values) != n:
        raise argparse.ArgumentTypeError(f"expected {n} integers, got {text!r}")
    return values


def build_arg_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        description="Train the evgest C3D gesture classifier and export it to ONNX.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("dataset", nargs="?", help="dataset directory (manifest.json, train_x.npy, ...)")
    p.add_argument("--out", help="output directory (created)")
    p.add_argument("--name", help="model name: writes <out>/<name>.onnx and <out>/<name>.json")
    p.add_argument("--description", help="one-line description for the sidecar (default: generated)")
    p.add_argument("--epochs", type=int, default=25, help="training epochs (paper: 25)")
    p.add_argument("--batch", type=int, default=16, help="batch size (paper: 16)")
    p.add_argument("--lr", type=float, default=1e-3, help="Adam learning rate")
    p.add_argument("--dropout", type=float, default=0.4, help="dropout before the output layer (paper: 0.4)")
    p.add_argument("--widths", type=lambda s: parse_int_list(s, 3), default=[16, 32, 64],
                   help="filters of the three Conv3D layers")
    p.add_argument("--dense", type=int, default=128, help="units of the hidden Dense layer")
    p.add_argument("--pool1", type=lambda s: parse_int_list(s, 3), default=[2, 2, 2],
                   help="first MaxPool3D size (t,h,w): 2,2,2 or 1,2,2 (1,2,2 keeps time, ~2x the MACs)")
    p.add_argument("--head", choices=["flatten", "gap"], default="flatten",
                   help="Flatten or GlobalAveragePooling3D before the Dense layer")
    p.add_argument("--seed", type=int, default=7, help="random seed (weights, shuffling, augmentation)")
    p.add_argument("--no-augment", action="store_true",
                   help="disable the on-the-fly random spatial shift of whole windows")
    p.add_argument("--shift", type=int, default=4,
                   help="max spatial shift in pixels for augmentation (same shift for all 15 frames)")
    p.add_argument("--balanced", action="store_true",
                   help="weight the loss by inverse class frequency (not in the paper)")
    p.add_argument("--no-val", action="store_true",
                   help="do not evaluate the test split after every epoch (saves time; final test still runs)")
    p.add_argument("--stride", type=int, default=2,
                   help="runtime stride written to the sidecar: classify every STRIDE frames")
    p.add_argument("--opset", type=int, default=17, help="ONNX opset")
    p.add_argument("--parity", type=int, default=8, help="number of parity windows to write (4..8)")
    p.add_argument("--threads", type=int, default=0,
                   help="TensorFlow intra/inter-op threads (0 = TensorFlow's default)")
    p.add_argument("--verbose", type=int, default=2, choices=[0, 1, 2], help="Keras fit verbosity")
    p.add_argument("--init-from", metavar="MODEL.onnx",
                   help="start from this evgest model's weights (fine-tuning); its architecture "
                        "replaces --widths/--dense/--pool1/--head, its classes must be the dataset's")
    p.add_argument("--export-stream", metavar="MODEL.onnx",
                   help="only add the streaming parts (the network split at its pooling boundaries, "
                        "for reuse across overlapping windows) to a model this trainer exported, and exit")
    p.add_argument("--bench-steps", type=int, default=0,
                   help="only time N training steps of one batch on random data and exit")
    return p


# ----------------------------------------------------------------------------- TF setup


def setup_tensorflow(seed: int, threads: int):
    os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")
    os.environ.setdefault("KERAS_BACKEND", "tensorflow")
    import tensorflow as tf  # noqa: PLC0415
    import keras  # noqa: PLC0415

    if threads > 0:
        tf.config.threading.set_intra_op_parallelism_threads(threads)
        tf.config.threading.set_inter_op_parallelism_threads(threads)
    keras.utils.set_random_seed(seed)  # python, numpy and TF seeds
    try:
        tf.config.experimental.enable_op_determinism()
        deterministic = True
    except Exception:  # noqa: BLE001
        deterministic = False
    gpus = tf.config.list_physical_devices("GPU")
    device = f"GPU ({', '.join(g.name for g in gpus)})" if gpus else "CPU (TensorFlow sees no GPU)"
    print(f"[train] tensorflow {tf.__version__}, keras {keras.__version__}, backend {keras.backend.backend()}")
    print(f"[train] device: {device}; deterministic ops: {deterministic}; "
          f"threads: {threads if threads > 0 else 'default'}")
    return tf, keras, device, deterministic


# ----------------------------------------------------------------------------- model


def build_model(keras, n_classes: int, widths, dense: int, dropout: float, pool1, head: str):
    layers = keras.layers
    inp = keras.Input(shape=WINDOW_SHAPE, name=INPUT_NAME, dtype="float32")
    x = inp
    pools = [tuple(pool1), (2, 2, 2), (2, 2, 2)]
    for i, (w, pool) in enumerate(zip(widths, pools), start=1):
        x = layers.Conv3D(w, (3, 3, 3), padding="same", activation="relu", name=f"conv{i}")(x)
        x = layers.MaxPooling3D(pool_size=pool, strides=pool, padding="valid", name=f"pool{i}")(x)
    if head == "flatten":
        x = layers.Flatten(name="flatten")(x)
    else:
        x = layers.GlobalAveragePooling3D(name="gap")(x)
    x = layers.Dense(dense, activation="relu", name="fc")(x)
    x = layers.Dropout(dropout, name="dropout")(x)
    out = layers.Dense(n_classes, activation="softmax", name=OUTPUT_NAME)(x)
    return keras.Model(inp, out, name="evgest_c3d")


def read_onnx_weights(path: Path):
    """The architecture and weights of an evgest C3D exported by this trainer.

    Returns (widths, dense, pool1, head, n_classes, weights) where weights maps Keras layer
    names to [kernel, bias] in Keras's layout (Conv3D kernels DHWIO, Dense kernels [in, out]).
    """
    import onnx  # noqa: PLC0415
    from onnx import numpy_helper  # noqa: PLC0415

    m = onnx.load(str(path))
    init = {i.name: numpy_helper.to_array(i) for i in m.graph.initializer}
    convs, denses, pool1, gap = [], [], None, False
    for n in m.graph.node:
        attrs = {a.name: onnx.helper.get_attribute_value(a) for a in n.attribute}
        if n.op_type == "Conv":
            w, b = init[n.input[1]], init[n.input[2]]
            convs.append([np.transpose(w, (2, 3, 4, 1, 0)), b])
        elif n.op_type == "MaxPool" and pool1 is None:
            pool1 = list(attrs["kernel_shape"])
        elif n.op_type == "Gemm":
            w, b = init[n.input[1]], init[n.input[2]]
            denses.append([w.T if attrs.get("transB", 0) else w, b])
        elif n.op_type in ("ReduceMean", "GlobalAveragePool"):
            gap = True
    if len(convs) != 3 or len(denses) != 2 or pool1 is None:
        sys.exit(f"[train] error: --init-from {path}: not a model this trainer exported "
                 f"(expected 3 Conv, 2 Gemm, MaxPool; found {len(convs)} Conv, {len(denses)} Gemm)")
    widths = [int(c[0].shape[-1]) for c in convs]
    weights = {f"conv{i}": c for i, c in enumerate(convs, start=1)}
    weights["fc"], weights[OUTPUT_NAME] = denses
    return widths, int(denses[0][0].shape[1]), pool1, "gap" if gap else "flatten", \
        int(denses[1][0].shape[1]), weights


def load_init_weights(model, path: Path, weights):
    """Sets the weights and checks Keras against onnxruntime on random windows."""
    for name, w in weights.items():
        model.get_layer(name).set_weights(w)
    # Sparse frames like real TBR ones (dense random input saturates the softmax).
    rng = np.random.default_rng(0)
    x = (rng.random((4, *WINDOW_SHAPE), dtype=np.float32)
         * (rng.random((4, *WINDOW_SHAPE)) < 0.02)).astype(np.float32)
    keras_out = np.asarray(model(x, training=False), np.float32)
    diff = check_onnxruntime(path, x, keras_out, "sparse random windows")
    if diff is not None and diff > 1e-4:
        sys.exit(f"[train] error: --init-from {path}: the loaded weights give other outputs "
                 f"than the ONNX file (max abs diff {diff:.3g}); it was not exported by this trainer")
    print(f"[train] initialised from {path}" + (f" (matches onnxruntime, max abs diff {diff:.2g})"
                                                if diff is not None else ""))
    return diff


def count_macs(model) -> tuple[int, list[tuple[str, str, int, int]]]:
    """Multiply-accumulates per window (batch 1) for Conv3D and Dense layers."""
    rows = []
    total = 0
    for layer in model.layers:
        kind = type(layer).__name__
        out_shape = tuple(layer.output.shape[1:])
        params = int(layer.count_params())
        macs = 0
        if kind == "Conv3D":
            kernel = layer.kernel.shape  # (kt, kh, kw, cin, cout)
            macs = int(np.prod(out_shape)) * int(np.prod(kernel[:-1]))
        elif kind == "Dense":
            kernel = layer.kernel.shape  # (in, out)
            macs = int(kernel[0]) * int(kernel[1])
        total += macs
        rows.append((f"{layer.name} ({kind})", str(out_shape), params, macs))
    return total, rows


def print_model_table(model, macs_total, rows):
    print("[train] network (per window, batch 1):")
    print(f"    {'layer':<28} {'output shape':<20} {'params':>10} {'MACs':>14}")
    for name, shape, params, macs in rows:
        print(f"    {name:<28} {shape:<20} {params:>10,} {macs:>14,}")
    print(f"    {'total':<28} {'':<20} {model.count_params():>10,} {macs_total:>14,}")
    print(f"[train] MACs per window: {macs_total:,} ({macs_total / 1e6:.1f} M); "
          f"parameters: {model.count_params():,}")


# ----------------------------------------------------------------------------- data


def load_dataset(path: Path):
    manifest_path = path / "manifest.json"
    if not manifest_path.is_file():
        sys.exit(f"[train] error: {manifest_path} not found")
    manifest = json.loads(manifest_path.read_text())
    classes = manifest.get("classes")
    if not classes:
        sys.exit("[train] error: manifest.json has no 'classes'")
    arrays = {}
    for split in ("train", "test"):
        xp, yp = path / f"{split}_x.npy", path / f"{split}_y.npy"
        if not xp.is_file() or not yp.is_file():
            if split == "test":
                x = np.zeros((0, *WINDOW_SHAPE), np.float32)
                y = np.zeros((0,), np.int64)
                print(f"[train] no {split} split files; treating test as empty")
                arrays[split] = (x, y)
                continue
            sys.exit(f"[train] error: {xp} or {yp} not found")
        # Memory-mapped: a dataset of 10k windows is 7.4 GB; batches are read on demand.
        x = np.load(xp, mmap_mode="r")
        y = np.load(yp).astype(np.int64)
        if x.ndim != 5 or tuple(x.shape[1:]) != WINDOW_SHAPE:
            sys.exit(f"[train] error: {xp} has shape {x.shape}, expected [n,{','.join(map(str, WINDOW_SHAPE))}]")
        if x.dtype != np.float32:
            sys.exit(f"[train] error: {xp} has dtype {x.dtype}, expected float32")
        if y.shape != (x.shape[0],):
            sys.exit(f"[train] error: {yp} has shape {y.shape}, expected [{x.shape[0]}]")
        if y.size and (y.min() < 0 or y.max() >= len(classes)):
            sys.exit(f"[train] error: {yp} has labels outside 0..{len(classes) - 1}")
        arrays[split] = (x, y)
    if arrays["train"][0].shape[0] == 0:
        sys.exit("[train] error: the train split is empty")
    soft = None
    pp = path / "train_p.npy"
    if pp.is_file():
        soft = np.load(pp).astype(np.float32)
        n = arrays["train"][0].shape[0]
        if soft.shape != (n, len(classes)):
            sys.exit(f"[train] error: {pp} has shape {soft.shape}, expected [{n},{len(classes)}]")
        if np.any(soft < 0) or np.any(np.abs(soft.sum(axis=1) - 1) > 1e-4):
            sys.exit(f"[train] error: {pp}: every row must be probabilities (>= 0, summing to 1)")
    arrays["train_p"] = soft
    window = manifest.get("window", WINDOW_SHAPE[0])
    if window != WINDOW_SHAPE[0]:
        sys.exit(f"[train] error: manifest window {window} != {WINDOW_SHAPE[0]}")
    return manifest, classes, arrays


def shift_windows(x: np.ndarray, rng: np.random.Generator, max_shift: int) -> np.ndarray:
    """Shifts each window (all its frames alike) by up to max_shift pixels, zero fill."""
    out = np.zeros_like(x)
    _, _, h, w, _ = x.shape
    for i in range(x.shape[0]):
        dy, dx = (int(v) for v in rng.integers(-max_shift, max_shift + 1, size=2))
        ys, yd = (slice(0, h - dy), slice(dy, h)) if dy >= 0 else (slice(-dy, h), slice(0, h + dy))
        xs, xd = (slice(0, w - dx), slice(dx, w)) if dx >= 0 else (slice(-dx, w), slice(0, w + dx))
        out[i, :, yd, xd, :] = x[i, :, ys, xs, :]
    return out


def make_sequence(keras, x, y, n_classes, batch, shuffle, augment, max_shift, seed, soft=None):
    class WindowSequence(keras.utils.PyDataset):
        """Batches from (memory-mapped) arrays; reshuffles per epoch with a seeded RNG."""

        def __init__(self):
            super().__init__(workers=1, use_multiprocessing=False)
            self.epoch = 0
            self.order = np.arange(x.shape[0])
            self._reshuffle()

        def _reshuffle(self):
            if shuffle:
                self.order = np.random.default_rng([seed, self.epoch]).permutation(x.shape[0])

        def __len__(self):
            return math.ceil(x.shape[0] / batch)

        def __getitem__(self, idx):
            ids = self.order[idx * batch:(idx + 1) * batch]
            xb = np.asarray(x[np.sort(ids)], dtype=np.float32)
            yb = y[np.sort(ids)]
            if augment and max_shift > 0:
                xb = shift_windows(xb, np.random.default_rng([seed, self.epoch, idx, 1]), max_shift)
            if soft is not None:
                return xb, soft[np.sort(ids)]
            return xb, np.eye(n_classes, dtype=np.float32)[yb]

        def on_epoch_end(self):
            self.epoch += 1
            self._reshuffle()

    return WindowSequence()


# ----------------------------------------------------------------------------- evaluation


def predict_windows(model, x, batch: int = 16) -> np.ndarray:
    out = []
    for i in range(0, x.shape[0], batch):
        xb = np.asarray(x[i:i + batch], dtype=np.float32)
        out.append(np.asarray(model(xb, training=False), dtype=np.float32))
    if not out:
        return np.zeros((0, model.output.shape[-1]), np.float32)
    return np.concatenate(out)


def classification_metrics(y_true, y_pred, classes):
    n = len(classes)
    cm = np.zeros((n, n), np.int64)
    for t, p in zip(y_true, y_pred):
        cm[int(t), int(p)] += 1
    per_class = {}
    f1s = []
    for i, c in enumerate(classes):
        tp = int(cm[i, i])
        support = int(cm[i].sum())
        predicted = int(cm[:, i].sum())
        precision = tp / predicted if predicted else None
        recall = tp / support if support else None
        f1 = (2 * precision * recall / (precision + recall)
              if precision is not None and recall is not None and precision + recall > 0 else
              (0.0 if support else None))
        if f1 is not None:
            f1s.append(f1)
        per_class[c] = {"support": support, "predicted": predicted, "correct": tp,
                        "precision": precision, "recall": recall, "f1": f1,
                        "accuracy": recall}
    total = int(cm.sum())
    return {
        "count": total,
        "correct": int(np.trace(cm)),
        "accuracy": float(np.trace(cm) / total) if total else None,
        "macro_f1": float(np.mean(f1s)) if f1s else None,
        "per_class": per_class,
        "confusion_matrix": {"rows": "true class", "cols": "predicted class",
                             "classes": list(classes), "matrix": cm.tolist()},
    }


def print_metrics(title, m, classes):
    if not m["count"]:
        print(f"[train] {title}: empty split, no metrics")
        return
    print(f"[train] {title}: accuracy {m['accuracy']:.4f} ({m['correct']}/{m['count']}), "
          f"macro F1 {m['macro_f1']:.4f}")

    def fmt(v):
        return "   -  " if v is None else f"{v:.4f}"

    print(f"    {'class':<8} {'support':>7} {'precision':>9} {'recall':>7} {'f1':>7}")
    for c in classes:
        pc = m["per_class"][c]
        print(f"    {c:<8} {pc['support']:>7} {fmt(pc['precision']):>9} {fmt(pc['recall']):>7} "
              f"{fmt(pc['f1']):>7}")
    print("    confusion matrix (rows: true class, columns: predicted class)")
    print(f"    {'':<8} " + " ".join(f"{c:>7}" for c in classes))
    for c, row in zip(classes, m["confusion_matrix"]["matrix"]):
        print(f"    {c:<8} " + " ".join(f"{v:>7}" for v in row))


# ----------------------------------------------------------------------------- export


def export_onnx(tf, tf2onnx, model, path: Path, opset: int, names=(INPUT_NAME, OUTPUT_NAME)):
    import onnx  # noqa: PLC0415

    in_name, out_name = names
    in_shape = tuple(int(d) for d in model.input.shape[1:])
    spec = (tf.TensorSpec((1, *in_shape), tf.float32, name=in_name),)
    try:
        proto, _ = tf2onnx.convert.from_keras(model, input_signature=spec, opset=opset)
        how = "tf2onnx.convert.from_keras"
    except Exception as e:  # noqa: BLE001 - Keras 3 support in tf2onnx has varied by version
        print(f"[train] from_keras failed ({type(e).__name__}: {e}); retrying with from_function")

        @tf.function(input_signature=spec)
        def infer(frames):
            return model(frames, training=False)

        proto, _ = tf2onnx.convert.from_function(infer, input_signature=spec, opset=opset)
        how = "tf2onnx.convert.from_function"

    # Give the graph's single input and output the names the Rust side expects.
    graph = proto.graph
    if len(graph.input) != 1 or len(graph.output) != 1:
        raise RuntimeError(f"expected 1 input and 1 output, got {len(graph.input)} and {len(graph.output)}")
    renames = {graph.input[0].name: in_name, graph.output[0].name: out_name}
    for old, new in list(renames.items()):
        if old == new:
            del renames[old]
    if renames:
        for node in graph.node:
            node.input[:] = [renames.get(n, n) for n in node.input]
            node.output[:] = [renames.get(n, n) for n in node.output]
        for vi in list(graph.input) + list(graph.output) + list(graph.value_info):
            vi.name = renames.get(vi.name, vi.name)
    # tf2onnx also declares the ai.onnx.ml domain; drop domains no node uses so strict
    # runtimes (tract) see only the default opset.
    used = {node.domain for node in graph.node}
    keep = [op for op in proto.opset_import if op.domain in used or op.domain in ("", "ai.onnx")]
    del proto.opset_import[:]
    proto.opset_import.extend(keep)
    onnx.checker.check_model(proto)
    onnx.save(proto, str(path))

    def dims(vi):
        return [d.dim_value if d.HasField("dim_value") else (d.dim_param or "?")
                for d in vi.type.tensor_type.shape.dim]

    in_dims, out_dims = dims(graph.input[0]), dims(graph.output[0])
    print(f"[train] ONNX ({how}, opset {opset}): input {graph.input[0].name!r} {in_dims} -> "
          f"output {graph.output[0].name!r} {out_dims}; {len(graph.node)} nodes; "
          f"{path.stat().st_size:,} bytes -> {path}")
    want_out = [1, *(int(d) for d in model.output.shape[1:])]
    if in_dims != [1, *in_shape]:
        raise RuntimeError(f"ONNX input shape {in_dims} != [1,{','.join(map(str, in_shape))}]")
    if out_dims != want_out:
        raise RuntimeError(f"ONNX output shape {out_dims} != {want_out}")
    return {"converter": how, "opset": opset, "input": {"name": graph.input[0].name, "shape": in_dims},
            "output": {"name": graph.output[0].name, "shape": out_dims}, "nodes": len(graph.node)}


def check_onnxruntime(path: Path, windows: np.ndarray, keras_out: np.ndarray, what: str = "parity windows"):
    try:
        import onnxruntime as ort  # noqa: PLC0415
    except ImportError:
        print("[train] onnxruntime not installed; skipping the ONNX-vs-Keras check")
        return None
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    sess = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
    outs = np.concatenate([sess.run([OUTPUT_NAME], {INPUT_NAME: windows[i:i + 1]})[0]
                           for i in range(windows.shape[0])])
    diff = float(np.max(np.abs(outs - keras_out)))
    print(f"[train] onnxruntime {ort.__version__} vs Keras on {windows.shape[0]} {what}: "
          f"max abs diff {diff:.3g}")
    return diff


# ----------------------------------------------------------------------------- streaming parts
#
# Consecutive windows share 13 of 15 frames (stride 2), so most of a window's convolutions
# were already computed for the previous one. The classifier reuses them when the model comes
# with its network split at the pooling boundaries: one part per convolution level, which
# maps three consecutive time steps to one (zero padding in space, none in time: the window's
# edges are zero frames the runtime supplies) followed by the level's spatial pooling, and a
# head from the last level's pooled steps to the output. Temporal pooling is a maximum over
# consecutive steps, which the runtime takes itself (max is exact, so pooling in time after
# pooling in space gives the MaxPool3D's values bit for bit). The parts reproduce the full
# network exactly: the same weights, the same operations in the same order for every output.

STREAM_INPUT = "steps"
STREAM_OUTPUT = "step"
STREAM_HEAD_OUTPUT = OUTPUT_NAME


def build_stream_parts(keras, model):
    """[(part, temporal pool)], head and the head's number of steps, sharing `model`'s weights."""
    layers = keras.layers
    steps, h, w, c = (int(d) for d in model.input.shape[1:])
    parts = []
    for i in range(1, 4):
        conv, pool = model.get_layer(f"conv{i}"), model.get_layer(f"pool{i}")
        pt, ph, pw = (int(v) for v in pool.pool_size)
        inp = keras.Input(shape=(3, h, w, c), name=STREAM_INPUT, dtype="float32")
        x = layers.ZeroPadding3D(padding=((0, 0), (1, 1), (1, 1)))(inp)
        x = layers.Conv3D(conv.filters, (3, 3, 3), padding="valid", activation="relu", name=f"conv{i}")(x)
        x = layers.MaxPooling3D(pool_size=(1, ph, pw), strides=(1, ph, pw), padding="valid")(x)
        part = keras.Model(inp, x, name=f"evgest_stream_conv{i}")
        part.get_layer(f"conv{i}").set_weights(conv.get_weights())
        parts.append((part, pt))
        steps, h, w, c = steps // pt, h // ph, w // pw, int(conv.filters)
    inp = keras.Input(shape=(steps, h, w, c), name=STREAM_INPUT, dtype="float32")
    x = layers.Flatten(name="flatten")(inp) if "flatten" in [l.name for l in model.layers] \
        else layers.GlobalAveragePooling3D(name="gap")(inp)
    fc, out = model.get_layer("fc"), model.get_layer(OUTPUT_NAME)
    x = layers.Dense(fc.units, activation="relu", name="fc")(x)
    y = layers.Dense(out.units, activation="softmax", name=OUTPUT_NAME)(x)
    head = keras.Model(inp, y, name="evgest_stream_head")
    head.get_layer("fc").set_weights(fc.get_weights())
    head.get_layer(OUTPUT_NAME).set_weights(out.get_weights())
    return parts, head, steps


def stream_forward(run_part, pools, run_head, window: np.ndarray) -> np.ndarray:
    """One window through the parts as the runtime composes them: at every level each step
    from its neighbours (zero steps beyond the window's edges), then the maximum over each
    `pool` consecutive steps (a last incomplete group dropped, as MaxPool3D's valid padding)."""
    seq = [window[t] for t in range(window.shape[0])]
    for level, pool in enumerate(pools):
        zero = np.zeros_like(seq[0])
        padded = [zero, *seq, zero]
        steps = [run_part(level, np.stack(padded[t:t + 3])[None])[0, 0] for t in range(len(seq))]
        seq = [np.max(np.stack(steps[pool * q:pool * q + pool]), axis=0) for q in range(len(steps) // pool)]
    return run_head(np.stack(seq)[None])[0]


def export_stream_parts(tf, tf2onnx, model, out: Path, name: str, opset: int,
                        windows: np.ndarray, keras_out: np.ndarray) -> dict:
    """Exports the streaming parts next to NAME.onnx and checks, in onnxruntime, that they
    compose to what Keras gives on `windows` (max abs diff <= 1e-4, else the export fails).
    Returns the sidecar's "stream" section."""
    keras = tf.keras
    parts, head, head_steps = build_stream_parts(keras, model)
    levels = []
    for i, (part, pool) in enumerate(parts, start=1):
        file = f"{name}.stream-conv{i}.onnx"
        export_onnx(tf, tf2onnx, part, out / file, opset, (STREAM_INPUT, STREAM_OUTPUT))
        levels.append({"model": file, "temporal_pool": pool})
    head_file = f"{name}.stream-head.onnx"
    export_onnx(tf, tf2onnx, head, out / head_file, opset, (STREAM_INPUT, STREAM_HEAD_OUTPUT))
    section = {"levels": levels, "head": head_file, "head_steps": head_steps}
    try:
        import onnxruntime as ort  # noqa: PLC0415
    except ImportError:
        sys.exit("[train] error: the streaming parts need onnxruntime to be checked (train/setup.sh installs it)")
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    sessions = [ort.InferenceSession(str(out / lv["model"]), opts, providers=["CPUExecutionProvider"])
                for lv in levels]
    head_sess = ort.InferenceSession(str(out / head_file), opts, providers=["CPUExecutionProvider"])
    got = np.stack([
        stream_forward(lambda lv, x: sessions[lv].run([STREAM_OUTPUT], {STREAM_INPUT: x})[0],
                       [lv["temporal_pool"] for lv in levels],
                       lambda x: head_sess.run([STREAM_HEAD_OUTPUT], {STREAM_INPUT: x})[0], w)
        for w in windows])
    diff = float(np.max(np.abs(got - keras_out)))
    print(f"[train] streaming parts (onnxruntime) vs the Keras network on {windows.shape[0]} windows: "
          f"max abs diff {diff:.3g}")
    if not diff <= 1e-4:
        sys.exit(f"[train] error: the streaming parts do not compose to the network (max abs diff {diff:.3g})")
    section["max_abs_diff_vs_keras"] = diff
    return section


def export_stream_for(path: Path, opset: int, threads: int, seed: int) -> int:
    """`--export-stream MODEL.onnx`: adds the streaming parts to a model this trainer
    exported, without training: the weights are read from the ONNX file and checked against
    onnxruntime, the parts against the Keras network on the model's parity windows (or
    sparse random ones), and the sidecar gains its "stream" section."""
    sidecar_path = path.with_suffix(".json")
    if not path.is_file() or not sidecar_path.is_file():
        sys.exit(f"[train] error: --export-stream {path}: needs the model and its sidecar {sidecar_path}")
    tf, keras, _, _ = setup_tensorflow(seed, threads)
    import tf2onnx  # noqa: PLC0415
    widths, dense, pool1, head, n_classes, weights = read_onnx_weights(path)
    model = build_model(keras, n_classes, widths, dense, 0.0, pool1, head)
    load_init_weights(model, path, weights)
    parity = path.parent / "parity_windows.npy"
    if parity.is_file():
        windows = np.load(parity).astype(np.float32)
    else:
        rng = np.random.default_rng(0)
        windows = (rng.random((4, *WINDOW_SHAPE), dtype=np.float32)
                   * (rng.random((4, *WINDOW_SHAPE)) < 0.02)).astype(np.float32)
    keras_out = np.concatenate([np.asarray(model(windows[i:i + 1], training=False), np.float32)
                                for i in range(windows.shape[0])])
    stored = path.parent / "parity_keras_outputs.npy"
    if parity.is_file() and stored.is_file():
        diff = float(np.max(np.abs(keras_out - np.load(stored))))
        print(f"[train] Keras with the ONNX weights vs the stored Keras outputs: max abs diff {diff:.3g}")
        if not diff <= 1e-4:
            sys.exit(f"[train] error: {stored} does not match the model's weights (max abs diff {diff:.3g})")
    sidecar = json.loads(sidecar_path.read_text())
    name = path.stem
    sidecar["stream"] = export_stream_parts(tf, tf2onnx, model, path.parent, name, opset, windows, keras_out)
    sidecar_path.write_text(json.dumps(sidecar, indent=2) + "\n")
    print(f"[train] wrote the streaming parts of {path} and updated {sidecar_path}")
    return 0


def pick_parity_windows(arrays, n_classes, k):
    """k windows, round-robin over classes, from test (topped up from train)."""
    k = max(4, min(8, k))
    chosen = []
    for split in ("test", "train"):
        x, y = arrays[split]
        if not x.shape[0]:
            continue
        by_class = [list(np.flatnonzero(y == c)) for c in range(n_classes)]
        while len(chosen) < k and any(by_class):
            for ids in by_class:
                if ids and len(chosen) < k:
                    chosen.append(np.asarray(x[ids.pop(0)], dtype=np.float32))
        if len(chosen) >= k:
            break
    return np.stack(chosen).astype(np.float32)


# ----------------------------------------------------------------------------- main


def bench(args):
    tf, keras, device, _ = setup_tensorflow(args.seed, args.threads)
    model = build_model(keras, 4, args.widths, args.dense, args.dropout, args.pool1, args.head)
    macs, rows = count_macs(model)
    print_model_table(model, macs, rows)
    model.compile(optimizer=keras.optimizers.Adam(args.lr), loss="categorical_crossentropy")
    rng = np.random.default_rng(args.seed)
    xb = (rng.random((args.batch, *WINDOW_SHAPE)) < 0.1).astype(np.float32)
    yb = np.eye(4, dtype=np.float32)[rng.integers(0, 4, args.batch)]
    t0 = time.perf_counter()
    model.train_on_batch(xb, yb)
    print(f"[bench] first step (includes tracing): {time.perf_counter() - t0:.3f} s")
    times = []
    for _ in range(args.bench_steps):
        t0 = time.perf_counter()
        model.train_on_batch(xb, yb)
        times.append(time.perf_counter() - t0)
    print(f"[bench] {args.bench_steps} training steps, batch {args.batch}, {device}: "
          f"mean {np.mean(times):.3f} s, min {np.min(times):.3f} s, max {np.max(times):.3f} s")
    t0 = time.perf_counter()
    for _ in range(5):
        model(xb[:1], training=False)
    print(f"[bench] Keras inference, batch 1: {(time.perf_counter() - t0) / 5 * 1000:.1f} ms per window")


def main(argv=None):
    args = build_arg_parser().parse_args(argv)
    if args.bench_steps > 0:
        return bench(args)
    if args.export_stream:
        return export_stream_for(Path(args.export_stream), args.opset, args.threads, args.seed)
    if not args.dataset or not args.out or not args.name:
        build_arg_parser().error("DATASET_DIR, --out and --name are required (unless --bench-steps)")

    dataset = Path(args.dataset)
    out = Path(args.out)
    manifest, classes, arrays = load_dataset(dataset)
    n_classes = len(classes)
    (x_train, y_train), (x_test, y_test) = arrays["train"], arrays["test"]
    print(f"[train] dataset {dataset}: classes {classes}; train {x_train.shape[0]} windows "
          f"{np.bincount(y_train, minlength=n_classes).tolist()}, test {x_test.shape[0]} windows "
          f"{np.bincount(y_test, minlength=n_classes).tolist()}")

    tf, keras, device, deterministic = setup_tensorflow(args.seed, args.threads)
    import tf2onnx  # noqa: PLC0415 - imported after TF so its logging is quiet

    init = None
    if args.init_from:
        init_path = Path(args.init_from)
        widths, dense, pool1, head, init_classes, weights = read_onnx_weights(init_path)
        sidecar_path = init_path.with_suffix(".json")
        if sidecar_path.is_file():
            init_names = json.loads(sidecar_path.read_text()).get("classes")
            if init_names and list(init_names) != list(classes):
                sys.exit(f"[train] error: --init-from {init_path} has classes {init_names}, "
                         f"the dataset {classes}; fine-tuning keeps the classes and their order")
        if init_classes != n_classes:
            sys.exit(f"[train] error: --init-from {init_path} has {init_classes} outputs, "
                     f"the dataset {n_classes} classes")
        args.widths, args.dense, args.pool1, args.head = widths, dense, pool1, head
    model = build_model(keras, n_classes, args.widths, args.dense, args.dropout, args.pool1, args.head)
    if args.init_from:
        init = {"model": str(init_path),
                "onnxruntime_max_abs_diff": load_init_weights(model, init_path, weights)}
    macs, rows = count_macs(model)
    print_model_table(model, macs, rows)
    model.compile(optimizer=keras.optimizers.Adam(learning_rate=args.lr),
                  loss="categorical_crossentropy", metrics=["accuracy"])

    augment = not args.no_augment
    soft = arrays.get("train_p")
    if soft is not None:
        mixed = int(np.sum(soft.max(axis=1) < 1.0))
        print(f"[train] targets from train_p.npy: {mixed} windows straddle two actions")
    train_seq = make_sequence(keras, x_train, y_train, n_classes, args.batch, True, augment, args.shift,
                              args.seed, soft)
    val_seq = None
    if x_test.shape[0] and not args.no_val:
        val_seq = make_sequence(keras, x_test, y_test, n_classes, args.batch, False, False, 0, args.seed)
    class_weight = None
    if args.balanced:
        counts = np.bincount(y_train, minlength=n_classes)
        class_weight = {i: float(len(y_train) / (n_classes * c)) if c else 0.0 for i, c in enumerate(counts)}
        print(f"[train] class weights: {class_weight}")

    print(f"[train] fitting: {args.epochs} epochs, batch {args.batch}, Adam lr {args.lr}, "
          f"augmentation {'shift +-%d px' % args.shift if augment else 'off'}")

    epoch_times = []

    class EpochTimer(keras.callbacks.Callback):
        def on_epoch_begin(self, epoch, logs=None):
            self.t0 = time.perf_counter()

        def on_epoch_end(self, epoch, logs=None):
            epoch_times.append(time.perf_counter() - self.t0)

    t0 = time.perf_counter()
    hist = model.fit(train_seq, validation_data=val_seq, epochs=args.epochs, class_weight=class_weight,
                     verbose=args.verbose, callbacks=[EpochTimer()])
    train_seconds = time.perf_counter() - t0
    print(f"[train] training took {train_seconds:.1f} s ({train_seconds / max(args.epochs, 1):.1f} s/epoch)")

    out.mkdir(parents=True, exist_ok=True)
    keras_path = out / f"{args.name}.keras"
    model.save(keras_path)

    # Evaluation on the test split.
    t0 = time.perf_counter()
    test_probs = predict_windows(model, x_test)
    test_metrics = classification_metrics(y_test, test_probs.argmax(axis=1) if len(test_probs) else [], classes)
    eval_seconds = time.perf_counter() - t0
    print_metrics("test", test_metrics, classes)

    # Parity fixtures: one window at a time, as the Rust runtime runs it.
    parity_x = pick_parity_windows(arrays, n_classes, args.parity)
    parity_y = np.concatenate([np.asarray(model(parity_x[i:i + 1], training=False), np.float32)
                               for i in range(parity_x.shape[0])])
    np.save(out / "parity_windows.npy", parity_x)
    np.save(out / "parity_keras_outputs.npy", parity_y.astype(np.float32))
    print(f"[train] parity fixtures: {parity_x.shape} windows, {parity_y.shape} outputs")

    onnx_path = out / f"{args.name}.onnx"
    onnx_info = export_onnx(tf, tf2onnx, model, onnx_path, args.opset)
    onnx_info["onnxruntime_max_abs_diff"] = check_onnxruntime(onnx_path, parity_x, parity_y)
    stream = export_stream_parts(tf, tf2onnx, model, out, args.name, args.opset, parity_x, parity_y)

    tbr = manifest.get("tbr", {"period_us": 100000, "bins": 8})
    acc = test_metrics["accuracy"]
    description = args.description or (
        f"C3D {'/'.join(map(str, args.widths))}+{args.dense} ({args.head}), "
        f"{args.epochs} epoch{'' if args.epochs == 1 else 's'} on "
        f"{dataset.name} ({x_train.shape[0]} train windows"
        + (f", test accuracy {acc:.3f})" if acc is not None else ", no test split)"))
    sidecar = {
        "schema": SCHEMA,
        "name": args.name,
        "description": description,
        "trained": True,
        "classes": list(classes),
        "channel_order": manifest.get("channel_order", "BGR"),
        "output": OUTPUT_NAME,
        "window": int(manifest.get("window", WINDOW_SHAPE[0])),
        "stride": int(args.stride),
        "tbr": {"period_us": int(tbr.get("period_us", 100000)), "bins": int(tbr.get("bins", 8))},
        "stream": stream,
    }
    # The TBR grid the windows were framed on (after the dataset builder's fit of its
    # camera); datasets built before it was recorded were all 240x180 (EDAT24).
    if "geometry" in manifest:
        g = manifest["geometry"]
        sidecar["geometry"] = {"width": int(g["width"]), "height": int(g["height"])}
    (out / f"{args.name}.json").write_text(json.dumps(sidecar, indent=2) + "\n")

    history = {k: [float(v) for v in vs] for k, vs in hist.history.items()}
    metrics = {
        "name": args.name,
        "dataset": str(dataset),
        "manifest": manifest,
        "classes": list(classes),
        "counts": {
            "train": int(x_train.shape[0]), "test": int(x_test.shape[0]),
            "train_per_class": dict(zip(classes, np.bincount(y_train, minlength=n_classes).tolist())),
            "test_per_class": dict(zip(classes, np.bincount(y_test, minlength=n_classes).tolist())),
        },
        "test": test_metrics,
        "epochs": args.epochs,
        "history": history,
        "epoch_seconds": epoch_times,
        "training_seconds": train_seconds,
        "evaluation_seconds": eval_seconds,
        "hyperparameters": {
            "batch": args.batch, "optimizer": "adam", "learning_rate": args.lr,
            "loss": "categorical_crossentropy", "dropout": args.dropout, "widths": args.widths,
            "dense": args.dense, "pool1": args.pool1, "head": args.head, "seed": args.seed,
            "augment": augment, "shift": args.shift if augment else 0, "balanced": args.balanced,
            "init_from": init, "soft_targets": soft is not None,
        },
        "model": {"macs_per_window": macs, "parameters": int(model.count_params()),
                  "layers": [{"layer": n, "output_shape": s, "params": p, "macs": m} for n, s, p, m in rows]},
        "onnx": onnx_info,
        "environment": {"device": device, "deterministic_ops": deterministic, "tensorflow": tf.__version__,
                        "keras": keras.__version__, "tf2onnx": tf2onnx.__version__,
                        "numpy": np.__version__, "python": sys.version.split()[0]},
    }
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    print(f"[train] wrote {onnx_path}, {out / (args.name + '.json')}, {keras_path}, {out / 'metrics.json'}, "
          f"{out / 'parity_windows.npy'}, {out / 'parity_keras_outputs.npy'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
