#!/usr/bin/env python3
"""Smoke test of train/train.py on a tiny synthetic dataset.

Builds a dataset directory like the one evgest's Rust builder writes (manifest.json,
train_x/train_y/test_x/test_y .npy) with 16 + 8 random sparse windows over 4 classes,
trains for 1 epoch with tiny widths, and checks the ONNX file, the sidecar, metrics.json
and the parity fixtures. A second run checks an empty test split (parity from train).

Run either way:
    train/.venv/bin/python train/test_smoke.py
    train/.venv/bin/python -m pytest train/test_smoke.py
Without TensorFlow it prints "SKIPPED: tensorflow not installed (run train/setup.sh)"
and exits 0 (under pytest: skipped).
"""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
TRAIN = HERE / "train.py"
SKIP_LINE = "SKIPPED: tensorflow not installed (run train/setup.sh)"
CLASSES = ["idle", "pick", "place", "screw"]
SHAPE = (15, 64, 64, 3)


def have_tensorflow() -> bool:
    return importlib.util.find_spec("tensorflow") is not None and importlib.util.find_spec("tf2onnx") is not None


def make_dataset(root: Path, n_train: int = 16, n_test: int = 8) -> Path:
    import numpy as np  # noqa: PLC0415 - lazy, so the skip path needs nothing installed

    rng = np.random.default_rng(0)
    root.mkdir(parents=True, exist_ok=True)
    manifest = {
        "classes": CLASSES, "window": 15, "stride": 1, "channel_order": "BGR",
        "tbr": {"period_us": 100000, "bins": 8}, "seed": 7, "note": "synthetic smoke-test data",
    }
    (root / "manifest.json").write_text(json.dumps(manifest))
    for split, n in (("train", n_train), ("test", n_test)):
        y = np.arange(n, dtype=np.int64) % len(CLASSES)
        # TBR-like: sparse values in {0, 1/255 .. 1}; class-dependent density so it is learnable.
        density = 0.02 + 0.03 * y[:, None, None, None, None]
        x = (rng.random((n, *SHAPE)) < density).astype(np.float32) * rng.integers(
            1, 256, (n, *SHAPE)).astype(np.float32) / 255.0
        np.save(root / f"{split}_x.npy", x.astype(np.float32))
        np.save(root / f"{split}_y.npy", y)
    return root


def run_train(dataset: Path, out: Path, name: str, *extra: str, expect_fail: bool = False) -> str:
    cmd = [sys.executable, str(TRAIN), str(dataset), "--out", str(out), "--name", name,
           "--epochs", "1", "--batch", "4", "--widths", "2,2,4", "--dense", "8", "--seed", "7",
           "--threads", "1", "--verbose", "0", *extra]
    env = dict(os.environ, TF_CPP_MIN_LOG_LEVEL="2")
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600)
    print(proc.stdout)
    if expect_fail:
        assert proc.returncode != 0, "train.py should have refused"
        return proc.stdout + proc.stderr
    if proc.returncode != 0:
        print(proc.stderr[-5000:], file=sys.stderr)
        raise AssertionError(f"train.py exited {proc.returncode}")
    return proc.stdout


def check_outputs(out: Path, name: str, expect_test: bool):
    import numpy as np  # noqa: PLC0415
    import onnx  # noqa: PLC0415

    onnx_path = out / f"{name}.onnx"
    assert onnx_path.is_file(), onnx_path
    model = onnx.load(str(onnx_path))
    onnx.checker.check_model(model)

    def dims(vi):
        return [d.dim_value for d in vi.type.tensor_type.shape.dim]

    assert [i.name for i in model.graph.input] == ["frames"], model.graph.input
    assert [o.name for o in model.graph.output] == ["probabilities"], model.graph.output
    assert dims(model.graph.input[0]) == [1, 15, 64, 64, 3], dims(model.graph.input[0])
    assert dims(model.graph.output[0]) == [1, 4], dims(model.graph.output[0])
    assert model.graph.input[0].type.tensor_type.elem_type == onnx.TensorProto.FLOAT
    print(f"ONNX graph: input {model.graph.input[0].name} {dims(model.graph.input[0])} -> "
          f"output {model.graph.output[0].name} {dims(model.graph.output[0])}")

    sidecar = json.loads((out / f"{name}.json").read_text())
    stream = sidecar.get("stream")
    assert sidecar == {
        "schema": "evgest-model/1", "name": name, "description": sidecar["description"], "trained": True,
        "classes": CLASSES, "channel_order": "BGR", "output": "probabilities", "window": 15, "stride": 2,
        "tbr": {"period_us": 100000, "bins": 8}, "stream": stream,
    }, sidecar
    # The streaming parts: one per convolution level, three steps in, one out, then the head;
    # composed as the runtime composes them they gave what Keras gave (checked at export).
    assert [lv["temporal_pool"] for lv in stream["levels"]] == [2, 2, 2], stream
    assert stream["head_steps"] == 1 and stream["max_abs_diff_vs_keras"] <= 1e-4, stream
    widths = [2, 2, 4]
    shapes = [[1, 3, 64, 64, 3], [1, 3, 32, 32, 2], [1, 3, 16, 16, 2]]
    for lv, want_in, w in zip(stream["levels"], shapes, widths):
        part = onnx.load(str(out / lv["model"]))
        got_in, got_out = dims(part.graph.input[0]), dims(part.graph.output[0])
        assert got_in == want_in and got_out == [1, 1, want_in[2] // 2, want_in[3] // 2, w], (lv, got_in, got_out)
    head = onnx.load(str(out / stream["head"]))
    assert dims(head.graph.input[0]) == [1, 1, 8, 8, 4] and dims(head.graph.output[0]) == [1, 4]
    assert isinstance(sidecar["description"], str) and "\n" not in sidecar["description"]

    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["epochs"] == 1
    assert len(metrics["history"]["loss"]) == 1 and len(metrics["history"]["accuracy"]) == 1
    cm = np.array(metrics["test"]["confusion_matrix"]["matrix"])
    assert cm.shape == (4, 4)
    assert metrics["test"]["count"] == (8 if expect_test else 0) == int(cm.sum())
    assert set(metrics["test"]["per_class"]) == set(CLASSES)
    assert metrics["model"]["macs_per_window"] > 0

    px = np.load(out / "parity_windows.npy")
    py = np.load(out / "parity_keras_outputs.npy")
    assert px.dtype == np.float32 and py.dtype == np.float32
    assert px.ndim == 5 and px.shape[1:] == SHAPE and 4 <= px.shape[0] <= 8, px.shape
    assert py.shape == (px.shape[0], 4), py.shape
    assert np.allclose(py.sum(axis=1), 1.0, atol=1e-5)

    diff = metrics["onnx"].get("onnxruntime_max_abs_diff")
    if diff is not None:
        assert diff <= 1e-4, f"ONNX vs Keras max abs diff {diff}"
        print(f"onnxruntime vs Keras max abs diff: {diff:.3g}")


def smoke():
    with tempfile.TemporaryDirectory(prefix="evgest-train-smoke-") as tmp:
        tmp = Path(tmp)
        ds = make_dataset(tmp / "dataset")
        run_train(ds, tmp / "out", "smoke")
        check_outputs(tmp / "out", "smoke", expect_test=True)

        ds_empty = make_dataset(tmp / "dataset_notest", n_train=16, n_test=0)
        run_train(ds_empty, tmp / "out_notest", "smoke_notest")
        check_outputs(tmp / "out_notest", "smoke_notest", expect_test=False)

        # Soft targets (windows across a change) and fine-tuning from the first model.
        import numpy as np  # noqa: PLC0415
        y = np.load(ds / "train_y.npy")
        p = np.eye(4, dtype=np.float32)[y]
        p[0] = [0.6, 0.4, 0.0, 0.0]
        np.save(ds / "train_p.npy", p)
        text = run_train(ds, tmp / "out_ft", "smoke_ft", "--init-from", str(tmp / "out" / "smoke.onnx"),
                         "--widths", "8,8,8")
        assert "1 windows straddle two actions" in text, text
        assert "initialised from" in text and "matches onnxruntime" in text, text
        m = json.loads((tmp / "out_ft" / "metrics.json").read_text())
        assert m["hyperparameters"]["widths"] == [2, 2, 4], "the architecture comes from the ONNX file"
        assert m["hyperparameters"]["init_from"]["onnxruntime_max_abs_diff"] <= 1e-4
        assert m["hyperparameters"]["soft_targets"] is True
        check_outputs(tmp / "out_ft", "smoke_ft", expect_test=True)
        np.save(ds / "train_p.npy", p[:3])
        err = run_train(ds, tmp / "out_bad", "bad", expect_fail=True)
        assert "train_p.npy has shape" in err, err
        (ds / "train_p.npy").unlink()
        other = json.loads((tmp / "out" / "smoke.json").read_text())
        other["classes"] = ["a", "b", "c", "d"]
        (tmp / "out" / "smoke.json").write_text(json.dumps(other))
        err = run_train(ds, tmp / "out_bad", "bad", "--init-from", str(tmp / "out" / "smoke.onnx"), expect_fail=True)
        assert "fine-tuning keeps the classes" in err, err


def test_smoke():
    if not have_tensorflow():
        import pytest  # noqa: PLC0415

        pytest.skip(SKIP_LINE)
    smoke()


if __name__ == "__main__":
    if not have_tensorflow():
        if os.environ.get("CI"):
            sys.exit(f"{SKIP_LINE}, but CI is set: CI must install the trainer (bash train/setup.sh)")
        print(SKIP_LINE)
        sys.exit(0)
    smoke()
    print("1 passed, 0 failed")
