#!/usr/bin/env bash
# Sustained EVT 3.0 ingest over ROS 2 (docs/CAMERAS.md#rates): the load generator publishes
# IMX636 EventPackets at RATE events/s for SECONDS on a Zenoh endpoint, acquire subscribes,
# the framer fits 1280x720 to 240x180, the monitor records every stage's counters. Prints
# the rate reached, each stage's CPU (cores) while the generator ran, and the counters that
# are not zero at the end (any loss shows there).
#   bench/rate.sh 150e6 60        (release binaries in $CARGO_TARGET_DIR/release or target/release)
set -euo pipefail
rate=${1:?usage: bench/rate.sh RATE SECONDS}
seconds=${2:?usage: bench/rate.sh RATE SECONDS}
bin=${CARGO_TARGET_DIR:-$(dirname "$0")/../target}/release
prefix=rate$$
endpoint=tcp/127.0.0.1:$((20000 + $$ % 20000))
out=$(mktemp -d)
trap 'kill $acquire $framer $monitor 2>/dev/null || true; rm -rf "$out"' EXIT
"$bin/evgest-acquire" --format ros2 --zenoh-connect "$endpoint" --ipc-prefix "$prefix" 2>"$out/acquire.err" &
acquire=$!
"$bin/evgest-framer" --ipc-prefix "$prefix" 2>"$out/framer.err" &
framer=$!
"$bin/evgest-monitor" --json --ipc-prefix "$prefix" >"$out/monitor.json" 2>/dev/null &
monitor=$!
sleep 1
cpu() { awk '{print ($14 + $15) / 100}' "/proc/$1/stat"; }
"$bin/evgest-acquire" loadgen --ros2-listen "$endpoint" --sensor imx636 --rate "$rate" --duration-s "$seconds" 2>&1 | tail -1 &
generator=$!
sleep 1.5
a0=$(cpu $acquire) f0=$(cpu $framer) t0=$(date +%s.%N)
wait $generator
a1=$(cpu $acquire) f1=$(cpu $framer) t1=$(date +%s.%N)
awk -v a="$a0 $a1" -v f="$f0 $f1" -v t="$t0 $t1" 'BEGIN { split(a, A); split(f, F); split(t, T);
  printf "cores while it ran: acquire %.2f, framer %.2f\n", (A[2]-A[1])/(T[2]-T[1]), (F[2]-F[1])/(T[2]-T[1]) }'
sleep 3
kill -INT $acquire $framer $monitor
wait $acquire $framer $monitor 2>/dev/null || true
python3 - "$out/monitor.json" <<'PY'
import json, sys
last = {}
for line in open(sys.argv[1]):
    try:
        o = json.loads(line)
    except ValueError:
        continue
    if o.get("type") == "stats":
        last[o["stage"]] = o
for stage in ("acquire", "framer"):
    c = last.get(stage, {}).get("counters", {})
    print(stage, {k: v for k, v in c.items() if v})
PY
