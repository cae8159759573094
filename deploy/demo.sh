#!/usr/bin/env bash
# The live pipeline on the bundled real EDAT24 recordings, each stage in its own process:
#   evgest-acquire (UDP :PORT) → evgest-framer → evgest-classifier → evgest-monitor,
# fed by `evgest-acquire replay`, which plays idle, pick, place and screw back to back
# over UDP exactly as jAER would. Stops everything on Ctrl-C (or q in the terminal view)
# or when the replay ends, and prints a summary.
#
# evgest-bridge publishes the raw, validated and next-step streams on Zenoh
# (deploy/robot/evgest.toml) for a robot controller to subscribe to.
#
# Options (environment): EVGEST_MODEL (ONNX model, sidecar beside it), EVGEST_PORT (8991),
# EVGEST_SPEED (1 = real time), EVGEST_STRIDE (sidecar's), EVGEST_LOOP=1 (replay forever),
# EVGEST_MONITOR_ARGS (e.g. --plain or --json), EVGEST_ZENOH (tcp/127.0.0.1:7447; "off"
# runs no bridge).
set -euo pipefail
cd "$(dirname "$0")/.."

model=${EVGEST_MODEL:-models/evgest-default/evgest-default.onnx}
port=${EVGEST_PORT:-8991}
speed=${EVGEST_SPEED:-1}
prefix="evgest-demo-$$"
logs=$(mktemp -d "${TMPDIR:-/tmp}/evgest-demo.XXXXXX")

echo "building (cargo build --release) ..." >&2
cargo build --release --workspace --bins --examples --quiet
bin="${CARGO_TARGET_DIR:-target}/release"

pids=()
cleanup() {
    trap - EXIT INT TERM
    for p in "${pids[@]}"; do kill -TERM "$p" 2>/dev/null || true; done
    for p in "${pids[@]}"; do wait "$p" 2>/dev/null || true; done
    echo "logs of each stage: $logs" >&2
}
trap cleanup EXIT INT TERM

# Starts a stage in the background and waits until it prints its ready line.
start() {
    local name=$1; shift
    "$bin/$name" "$@" --ipc-prefix "$prefix" 2>"$logs/$name.log" &
    pids+=($!)
    for _ in $(seq 100); do
        grep -q ': ready' "$logs/$name.log" 2>/dev/null && { sed -n '/: ready/p' "$logs/$name.log" >&2; return 0; }
        kill -0 "$!" 2>/dev/null || { cat "$logs/$name.log" >&2; echo "$name failed to start" >&2; exit 2; }
        sleep 0.1
    done
    echo "$name did not become ready; see $logs/$name.log" >&2
    exit 2
}

stride_args=()
[ -n "${EVGEST_STRIDE:-}" ] && stride_args=(--stride "$EVGEST_STRIDE")
start evgest-acquire --bind "127.0.0.1:$port"
start evgest-framer
start evgest-classifier --model "$model" "${stride_args[@]}"
grep -h 'warning' "$logs/evgest-classifier.log" >&2 || true
zenoh=${EVGEST_ZENOH:-tcp/127.0.0.1:7447}
if [ "$zenoh" != off ]; then
    # The validation parameters count classifications: pick the file for the stride.
    config=deploy/robot/evgest-stride2.toml
    [ "${EVGEST_STRIDE:-2}" = 1 ] && config=deploy/robot/evgest.toml
    start evgest-bridge --config "$config" --listen "$zenoh"
    echo "robot side: $bin/examples/robot_subscriber --connect $zenoh --key 'evgest/cell1/**'" >&2
fi

# shellcheck disable=SC2086
"$bin/evgest-monitor" --ipc-prefix "$prefix" ${EVGEST_MONITOR_ARGS:-} &
monitor=$!
pids+=("$monitor")

loop_args=()
[ "${EVGEST_LOOP:-0}" = 1 ] && loop_args=(--loop)
(
    "$bin/evgest-acquire" replay data/edat24/{idle,pick,place,screw}/*_events.npy \
        --to "127.0.0.1:$port" --speed "$speed" "${loop_args[@]}" 2>"$logs/replay.log"
    sleep 1.5  # the last frames close on the wall clock; let their classifications arrive
    kill -TERM "$monitor" 2>/dev/null || true
) &
pids+=($!)

wait "$monitor" || true
