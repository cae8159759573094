#!/usr/bin/env bash
# One command from recordings to an installed model:
#   train/make-model.sh RECORDINGS_DIR NAME [dataset options...]
# RECORDINGS_DIR has one sub-folder per class with <name>_events.npy, <name>.aedat or
# <name>.aedat4 recordings (EDAT24's layout; what `evgest-acquire record` and `label` write).
# Installs models/NAME/: NAME.onnx + NAME.json (the sidecar the classifier reads),
# MODEL_CARD.md, metrics.json, dataset-manifest.json, parity fixtures (and loro.json).
# The files are moved in one by one when training is done, so a classifier running
# --model models/NAME/NAME.onnx swaps to the new model on SIGHUP without stopping.
# Extra options go to `evgest-framer dataset` (e.g. --augment 20, --transitions 100, or
# --split windows --test-fraction 0.1 for the paper's split of the full EDAT24).
# Environment:
#   EPOCHS (25), SEED (7), DESCRIPTION, TRAIN_ARGS (more train.py options)
#   CALIBRATE=0  leave the temperature the online report fits out of the sidecar
#   INIT_FROM=models/evgest-default/evgest-default.onnx  fine-tune that model (learning
#            rate 3e-4 unless TRAIN_ARGS sets --lr)
#   LORO=1   first evaluate leave-one-recording-out: every recording once held out, a model
#            trained on the others (LORO_EPOCHS, default EPOCHS); needs 2+ recordings a class
#   MODELS_DIR (models): where NAME/ is installed; EVGEST_BIN: built binaries (skips cargo)
set -euo pipefail
[ $# -ge 2 ] || { sed -n '2,20p' "$0" >&2; exit 2; }
given_root=$1; root=$(realpath "$1"); name=$2; shift 2
models=$(realpath -m "${MODELS_DIR:-$(dirname "$0")/../models}")
[ -z "${INIT_FROM:-}" ] || INIT_FROM=$(realpath "$INIT_FROM")
cd "$(dirname "$0")/.."

case "$name" in
    */*|.*|"") echo "make-model.sh: NAME '$name': a plain name (models/NAME/ is written)" >&2; exit 2 ;;
esac
[ -d "$root" ] || { echo "make-model.sh: $root is not a folder of class folders" >&2; exit 2; }
bash train/setup.sh >/dev/null
if [ -n "${EVGEST_BIN:-}" ]; then
    bin=$EVGEST_BIN
else
    cargo build --release -p evgest-framer -p evgest-classifier --quiet
    bin="${CARGO_TARGET_DIR:-target}/release"
fi
py=train/.venv/bin/python
work=$(mktemp -d "${TMPDIR:-/tmp}/evgest-make-model.XXXXXX")
# Kept when something fails, so a long training is not lost with it.
trap 'rc=$?; if [ $rc = 0 ]; then rm -rf "$work"; else echo "make-model.sh: failed; its files are in $work" >&2; fi' EXIT
seed=${SEED:-7}
epochs=${EPOCHS:-25}
init_args=()
if [ -n "${INIT_FROM:-}" ]; then
    [ -f "$INIT_FROM" ] || { echo "make-model.sh: INIT_FROM=$INIT_FROM: no such model" >&2; exit 2; }
    init_args=(--init-from "$INIT_FROM")
    case " ${TRAIN_ARGS:-} " in *" --lr "*) ;; *) init_args+=(--lr 3e-4) ;; esac
fi
train() {  # DATASET OUT EPOCHS [more train.py options]
    local dataset=$1 out=$2 n=$3; shift 3
    # shellcheck disable=SC2086
    "$py" train/train.py "$dataset" --out "$out" --name "$name" --epochs "$n" --seed "$seed" \
        --parity 4 --verbose 0 "${init_args[@]}" ${TRAIN_ARGS:-} "$@"
}

if [ "${LORO:-0}" = 1 ]; then
    "$bin/evgest-framer" dataset "$root" --list > "$work/recordings.tsv"
    cut -f1 "$work/recordings.tsv" | sort | uniq -c | while read -r n class; do
        if [ "$n" -lt 2 ]; then
            echo "make-model.sh: LORO needs at least 2 recordings of every class; '$class' has $n" \
                 "(holding it out would leave the class untrained). Record more takes, or run without LORO=1." >&2
            exit 2
        fi
    done
    k=0
    while IFS=$'\t' read -r class path; do
        k=$((k + 1))
        echo "[make-model] LORO fold $k: holding out $path ($class)"
        log="$work/fold$k.log"
        { "$bin/evgest-framer" dataset "$root" --out "$work/fold$k" --seed "$seed" "$@" \
              --split recording --hold-out "$path" \
          && train "$work/fold$k" "$work/fold$k/model" "${LORO_EPOCHS:-$epochs}" --no-val; } > "$log" 2>&1 \
            || { cat "$log" >&2; echo "make-model.sh: LORO fold $k failed (above)" >&2; exit 1; }
        grep "test: accuracy" "$log" | sed "s|^|[make-model]   |"
        printf '%s\t%s\t%s\n' "$path" "$class" "$work/fold$k/model/metrics.json" >> "$work/folds.tsv"
        rm -f "$work/fold$k"/*_x.npy
    done < "$work/recordings.tsv"
    "$py" train/card.py loro "$work/folds.tsv" "${LORO_EPOCHS:-$epochs}" > "$work/loro.json"
fi

"$bin/evgest-framer" dataset "$root" --out "$work/dataset" --seed "$seed" "$@"
train "$work/dataset" "$work/model" "$epochs" \
    --description "${DESCRIPTION:-trained by train/make-model.sh on $root}"
cp "$work/dataset/manifest.json" "$work/model/dataset-manifest.json"
[ -f "$work/loro.json" ] && cp "$work/loro.json" "$work/model/loro.json"
# Frames made with --accumulate count|area: the sidecar says so, so the classifier frames
# recordings that way offline and drops other frames live. Time frames leave it untouched.
"$py" - "$work/dataset/manifest.json" "$work/model/$name.json" <<'PY'
import json, sys
acc = json.load(open(sys.argv[1])).get("accumulation", {"mode": "time"})
if acc.get("mode", "time") != "time":
    sidecar = json.load(open(sys.argv[2]))
    sidecar["accumulation"] = acc
    open(sys.argv[2], "w").write(json.dumps(sidecar, indent=2) + "\n")
PY
# The online report (continuous held-out streams: onset-to-decision time, false triggers,
# calibration) goes into the card; its fitted temperature into the sidecar, unless
# CALIBRATE=0. A split without held-out parts in time has nothing to stream.
online_args=(--calibrate)
[ "${CALIBRATE:-1}" = 0 ] || online_args+=(--write-calibration)
test_fraction=$("$py" -c "import json,sys; m = json.load(open(sys.argv[1])); print(m['test_fraction'] if m.get('split') == 'time' else '')" "$work/dataset/manifest.json")
if [ -n "$test_fraction" ]; then
    "$bin/evgest-classifier" online "$root" --model "$work/model/$name.onnx" "${online_args[@]}" \
        --test-fraction "$test_fraction" \
        --out "$work/online" > "$work/online.log" 2>&1 \
        || { cat "$work/online.log" >&2; echo "make-model.sh: the online report failed (above)" >&2; exit 1; }
    cp "$work/online/online.json" "$work/online/online.md" "$work/online/reliability.png" "$work/model/"
    sed "s|^|[make-model]   |" "$work/online/online.md"
fi
command="train/make-model.sh $given_root $name $*"
env_used=""
for v in EPOCHS SEED INIT_FROM LORO LORO_EPOCHS TRAIN_ARGS CALIBRATE; do
    if [ -n "${!v:-}" ]; then env_used+="$v=${!v} "; fi
done
"$py" train/card.py card "$work/model" "$name" "${env_used}${command}" > "$work/model/MODEL_CARD.md"
rm -f "$work/model/$name.keras"
# Install: file by file (rename is atomic), the ONNX last, so a reload sees a whole model.
mkdir -p "$models/$name"
for f in "$work/model"/*; do
    [ "$(basename "$f")" = "$name.onnx" ] && continue
    cp "$f" "$models/$name/.$(basename "$f").new" && mv "$models/$name/.$(basename "$f").new" "$models/$name/$(basename "$f")"
done
cp "$work/model/$name.onnx" "$models/$name/.$name.onnx.new" && mv "$models/$name/.$name.onnx.new" "$models/$name/$name.onnx"
echo "installed $models/$name/$name.onnx (card: $models/$name/MODEL_CARD.md)"
echo "run it:  evgest-classifier --model $models/$name/$name.onnx"
echo "swap a running classifier started with that --model to it:  pkill -HUP -x evgest-classifier"
