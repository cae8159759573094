#!/usr/bin/env bash
# Creates train/.venv and installs the pinned trainer requirements into it.
# Idempotent: an existing venv is reused and pip only installs what is missing.
# Usage: bash train/setup.sh        (PYTHON=python3.11 bash train/setup.sh to pick the interpreter)
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
venv="$here/.venv"
req="$here/requirements.txt"
python="${PYTHON:-python3}"

echo "[setup] interpreter: $("$python" --version 2>&1) ($(command -v "$python"))"
if [ -x "$venv/bin/python" ]; then
    echo "[setup] reusing existing venv $venv"
else
    echo "[setup] creating venv $venv"
    "$python" -m venv "$venv"
fi

stamp="$venv/.requirements.sha256"
want="$(sha256sum "$req" | cut -d' ' -f1)"
if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ] \
   && TF_CPP_MIN_LOG_LEVEL=2 "$venv/bin/python" -c "import tensorflow, keras, tf2onnx, onnx, numpy" 2>/dev/null; then
    echo "[setup] requirements already installed (requirements.txt unchanged); nothing to do"
else
    echo "[setup] upgrading pip"
    "$venv/bin/python" -m pip install --disable-pip-version-check -q --upgrade pip
    echo "[setup] installing $req (about 1.6 GB, a few minutes)"
    "$venv/bin/python" -m pip install --disable-pip-version-check -r "$req"
    echo "$want" > "$stamp"
fi

echo "[setup] installed:"
TF_CPP_MIN_LOG_LEVEL=2 "$venv/bin/python" - <<'PY'
import importlib
for mod in ("tensorflow", "keras", "tf2onnx", "onnx", "numpy", "onnxruntime"):
    try:
        m = importlib.import_module(mod)
        print(f"[setup]   {mod} {getattr(m, '__version__', '?')}")
    except Exception as e:  # noqa: BLE001
        print(f"[setup]   {mod} NOT importable: {e}")
PY
echo "[setup] done; run: train/.venv/bin/python train/train.py DATASET_DIR --out models/NAME --name NAME"
