#!/usr/bin/env bash
# One command from raw recordings to an installed model:
#   train/make-model.sh RECORDINGS_DIR NAME [dataset options...]
# RECORDINGS_DIR has one sub-folder per class with <name>_events.npy, <name>.aedat or
# <name>.aedat4 files
# (EDAT24's layout). Writes models/NAME/NAME.onnx + NAME.json (the sidecar the classifier
# reads) + metrics.json + parity fixtures. Extra options go to `evgest-framer dataset`
# (e.g. --split windows --test-fraction 0.1 --augment 0 for the paper's split of the full
# EDAT24). EPOCHS, SEED, DESCRIPTION and TRAIN_ARGS (extra train.py options) come from the
# environment.
set -euo pipefail
[ $# -ge 2 ] || { sed -n '2,9p' "$0" >&2; exit 2; }
cd "$(dirname "$0")/.."
root=$1; name=$2; shift 2
bash train/setup.sh
cargo build --release -p evgest-framer --quiet
bin="${CARGO_TARGET_DIR:-target}/release"
dataset=$(mktemp -d "${TMPDIR:-/tmp}/evgest-dataset.XXXXXX")
trap 'rm -rf "$dataset"' EXIT
"$bin/evgest-framer" dataset "$root" --out "$dataset" --seed "${SEED:-7}" "$@"
# shellcheck disable=SC2086
train/.venv/bin/python train/train.py "$dataset" --out "models/$name" --name "$name" \
    --epochs "${EPOCHS:-25}" --seed "${SEED:-7}" --parity 4 \
    --description "${DESCRIPTION:-trained by train/make-model.sh on $root}" ${TRAIN_ARGS:-}
cp "$dataset/manifest.json" "models/$name/dataset-manifest.json"
# Frames made with --accumulate count|area: the sidecar says so, so the classifier frames
# recordings that way offline and drops other frames live. Time frames leave it untouched.
train/.venv/bin/python - "$dataset/manifest.json" "models/$name/$name.json" <<'EOF'
import json, sys
acc = json.load(open(sys.argv[1])).get("accumulation", {"mode": "time"})
if acc.get("mode", "time") != "time":
    sidecar = json.load(open(sys.argv[2]))
    sidecar["accumulation"] = acc
    open(sys.argv[2], "w").write(json.dumps(sidecar, indent=2) + "\n")
EOF
rm -f "models/$name/$name.keras"
echo "installed models/$name/$name.onnx; run it with: evgest-classifier --model models/$name/$name.onnx"
