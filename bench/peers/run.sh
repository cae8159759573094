#!/usr/bin/env bash
# The peer benchmark: evgest's criterion benches and the peers a user could pick instead
# (ONNX Runtime, OpenCV, numpy, and the evt3 and faery EVT 3.0 decoders) on the same inputs, in one run, and the ratios.
#   bench/peers/run.sh [--quick]      (prints a Markdown table; bench-peers.json beside it)
# The peers live in their own pinned venv (bench/peers/requirements.txt, about 80 MB),
# $EVGEST_PEERS_VENV or ~/.cache/evgest/peers-venv.
set -euo pipefail
cd "$(dirname "$0")/../.."
venv="${EVGEST_PEERS_VENV:-$HOME/.cache/evgest/peers-venv}"
req=bench/peers/requirements.txt
[ -x "$venv/bin/python" ] || python3 -m venv "$venv"
want=$(sha256sum "$req" | cut -d' ' -f1)
if [ "$(cat "$venv/.requirements.sha256" 2>/dev/null)" != "$want" ]; then
    "$venv/bin/python" -m pip install --disable-pip-version-check -q -r "$req"
    echo "$want" > "$venv/.requirements.sha256"
fi
[ "${1:-}" = --quick ] && export EVGEST_BENCH_QUICK=1
target="${CARGO_TARGET_DIR:-target}"
cargo bench -p evgest-pipeline -p evgest-classifier -- \
    'datagram_decode/full|tbr_accumulation/push|frame_processing/process|classify/evgest-default|evt3_decode/file' \
    > "$target/peers-criterion.log" 2>&1 || { tail -30 "$target/peers-criterion.log" >&2; exit 1; }
"$venv/bin/python" bench/peers/peers.py --criterion "$target/criterion" --json "$target/bench-peers.json"
echo "(evgest: criterion medians, $target/criterion; peers: medians of repeated runs; the same machine, one after the other)"
