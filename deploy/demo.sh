#!/usr/bin/env bash
# The live pipeline on the bundled real EDAT24 recordings: the demo cell (deploy/cells/
# demo.toml) run by `evgest up`, each stage in its own process:
#   evgest-acquire (UDP) → evgest-framer → evgest-classifier → evgest-bridge, evgest-monitor,
# fed by `evgest-acquire replay`, which plays idle, pick, place and screw back to back over
# UDP exactly as jAER would. Stops everything on Ctrl-C (or q in the terminal view) or when
# the replay ends, and prints the monitor's summary.
#
# evgest-bridge publishes the raw, validated and next-step streams on Zenoh for a robot
# controller to subscribe to.
#
# Options (environment): EVGEST_CELL (another cell file), EVGEST_MODEL (ONNX model, sidecar
# beside it), EVGEST_PORT (acquire's UDP port), EVGEST_SPEED (1 = real time), EVGEST_STRIDE
# (the sidecar's), EVGEST_LOOP=1 (replay forever), EVGEST_MONITOR_ARGS (e.g. --plain or
# --json), EVGEST_ZENOH (where the bridge listens; "off" runs no bridge). Each becomes an
# `evgest up --set STAGE.KEY=VALUE` (a command-line override of the cell file).
set -euo pipefail
cd "$(dirname "$0")/.."

# The validation parameters count classifications: stride 1 has a cell file of its own.
default_cell=deploy/cells/demo.toml
[ "${EVGEST_STRIDE:-2}" = 1 ] && default_cell=deploy/cells/demo-stride1.toml
cell=${EVGEST_CELL:-$default_cell}
speed=${EVGEST_SPEED:-1}
name=$(basename "$cell" .toml) # as `evgest up` names it: the file name without .toml
run=$(mktemp -d "${TMPDIR:-/tmp}/evgest-demo.XXXXXX")

echo "building (cargo build --release) ..." >&2
cargo build --release --workspace --bins --examples --quiet
bin="${CARGO_TARGET_DIR:-target}/release"

set_args=()
[ -n "${EVGEST_MODEL:-}" ] && set_args+=(--set "classifier.model=$(realpath "$EVGEST_MODEL")")
[ -n "${EVGEST_STRIDE:-}" ] && set_args+=(--set "classifier.stride=$EVGEST_STRIDE")
[ -n "${EVGEST_PORT:-}" ] && set_args+=(--set "acquire.bind=127.0.0.1:$EVGEST_PORT")
case "${EVGEST_ZENOH:-}" in
    "") ;;
    off) set_args+=(--skip bridge) ;;
    *) set_args+=(--set "bridge.listen=$EVGEST_ZENOH") ;;
esac
# EVGEST_MONITOR_ARGS="--plain --record trace.csv" → --set monitor.plain=true --set monitor.record=…
read -r -a monitor_words <<<"${EVGEST_MONITOR_ARGS:-}"
for ((i = 0; i < ${#monitor_words[@]}; i++)); do
    key=${monitor_words[i]#--}
    next=${monitor_words[i + 1]:-}
    if [ -n "$next" ] && [ "${next#--}" = "$next" ]; then
        [ "$key" = record ] && next=$(realpath -m "$next")
        set_args+=(--set "monitor.${key//-/_}=$next")
        i=$((i + 1))
    else
        set_args+=(--set "monitor.${key//-/_}=true")
    fi
done
# Where acquire listens, as the cell file says (or EVGEST_PORT).
to=$("$bin/evgest-acquire" --config "$cell" --check-config | sed -n 's/^bind = "\(.*\)".*/\1/p')
[ -n "${EVGEST_PORT:-}" ] && to=127.0.0.1:$EVGEST_PORT

root_args=()
[ "$(id -u)" = 0 ] && root_args=(--allow-root)
loop_args=()
[ "${EVGEST_LOOP:-0}" = 1 ] && loop_args=(--loop)
(
    if ! "$bin/evgest" status "$name" --run-dir "$run" --wait 120 >/dev/null 2>"$run/status.log"; then
        # Stopped before it was up (Ctrl-C), or not up in 120 s: say which, replay nothing.
        [ -s "$run/status.log" ] && echo "demo: the cell did not come up: $(cat "$run/status.log")" >&2
        exit 0
    fi
    [ -x "$bin/examples/robot_subscriber" ] && [ "${EVGEST_ZENOH:-}" != off ] &&
        echo "robot side: $bin/examples/robot_subscriber --connect ${EVGEST_ZENOH:-tcp/127.0.0.1:7447} --key 'evgest/cell1/**'" >&2
    "$bin/evgest-acquire" replay data/edat24/{idle,pick,place,screw}/*_events.npy \
        --to "$to" --speed "$speed" "${loop_args[@]}" 2>"$run/replay.log"
    sleep 1.5 # the last frames close on the wall clock; let their classifications arrive
    "$bin/evgest" down "$name" --run-dir "$run" >/dev/null
) &
feeder=$!
"$bin/evgest" up "$cell" --run-dir "$run" "${root_args[@]}" "${set_args[@]}" || status=$?
# The cell is down (or never came up): the feeder has nothing left to wait for.
kill "$feeder" 2>/dev/null
wait
echo "logs of each stage: $run/$name" >&2
exit "${status:-0}"
