#!/usr/bin/env python3
"""What a user could pick instead of evgest, measured on the same inputs in the same run.

    peers.py --criterion DIR [--json OUT]

Times ONNX Runtime (one intra-op thread) on the default model and its stored windows,
OpenCV's applyColorMap + resize (INTER_LINEAR) + divide on the busiest TBR image of the
bench recording, numpy decoding jAER datagrams of 1000 and 7874 events built from that
recording, and numpy's vectorised TBR accumulation of the whole recording; then reads
evgest's numbers for the same steps from the criterion run just made (DIR/<group>/<bench>/
new/estimates.json, median) and prints one table of ratios. The numpy decoder is checked
against the recording (every coordinate and timestamp) before it is timed; evgest's frame
path is checked bit for bit against OpenCV by its own tests (crates/frames). And the evt3
package and faery decoding the EVT 3.0 file the criterion run wrote (evgest's decoding of
it equals the evt3 package's, tests/tests/prophesee.rs).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
RECORDING = ROOT / "data/edat24/place/place_example_events.npy"
MODEL = ROOT / "models/evgest-default/evgest-default.onnx"
WINDOWS = ROOT / "models/evgest-default/parity_windows.npy"
W, H, PERIOD_US, BINS = 240, 180, 100_000, 8
MAX_EVENTS = 7874


def median_time(fn, repeat: int, warmup: int = 3) -> float:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def events():
    a = np.load(RECORDING).astype(np.int64)
    return a[0], a[1], a[2], a[3]  # raw x, y (from the bottom), ts µs, pol


def tbr_numpy(x, y, t):
    """TBR of every 100 ms frame: bit i set where any event fell in bin i (MSB newest)."""
    frame = (t - t[0]) // PERIOD_US
    bit = ((t - t[0]) % PERIOD_US) * BINS // PERIOD_US
    img_x, img_y = (W - 1 - x), (H - 1 - y)  # jAER's display: x mirrored, y from the top
    n_frames = int(frame.max()) + 1
    out = np.zeros((n_frames, H, W), np.uint8)
    np.bitwise_or.at(out, (frame, img_y, img_x), (1 << bit).astype(np.uint8))
    return out, np.bincount(frame, minlength=n_frames)


def frame_opencv(cv2, img):
    jet = cv2.applyColorMap(img, cv2.COLORMAP_JET)
    small = cv2.resize(jet, (64, 64), interpolation=cv2.INTER_LINEAR)
    m = small.max()
    return small.astype(np.float32) / (m if m > 0 else 1)


def datagram(x, y, t, p, n):
    addr = (y[:n] << 22) | (x[:n] << 12) | (p[:n] << 11)
    words = np.empty(2 * n, ">i4")
    words[0::2], words[1::2] = addr, t[:n]
    return np.array([1], ">i4").tobytes() + words.tobytes()


def decode_numpy(buf):
    words = np.frombuffer(buf, ">i4", offset=4)
    addr, ts = words[0::2], words[1::2]
    dvs = (addr >> 31) & 1 == 0
    return ((addr >> 12) & 0x3FF)[dvs], ((addr >> 22) & 0x1FF)[dvs], ts[dvs], (addr >> 11) & 1


def criterion(dir_: Path, bench: str) -> float | None:
    p = dir_ / bench / "new" / "estimates.json"
    if not p.is_file():
        return None
    return json.loads(p.read_text())["median"]["point_estimate"] * 1e-9  # s


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--criterion", required=True, type=Path)
    ap.add_argument("--json", type=Path)
    ap.add_argument("--repeat", type=int, default=50)
    args = ap.parse_args()
    import cv2  # noqa: PLC0415
    import onnxruntime as ort  # noqa: PLC0415

    cv2.setNumThreads(1)
    x, y, t, p = events()
    rows = []

    # 1. One classification, default model, one thread.
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    opts.inter_op_num_threads = 1
    sess = ort.InferenceSession(str(MODEL), opts, providers=["CPUExecutionProvider"])
    windows = np.load(WINDOWS)
    one = windows[:1]
    ort_s = median_time(lambda: sess.run(["probabilities"], {"frames": one}), args.repeat)
    ort_who = f"ONNX Runtime {ort.__version__} (Python, 1 thread, the whole window)"
    rows.append(("one classification, default model, full window", "ms",
                 criterion(args.criterion, "classify_evgest-default"), ort_s, ort_who, "time"))
    # evgest's steady state in the live pipeline: each window reuses what the previous ones
    # computed (the peer has no such path: it runs every window whole).
    for stride in (2, 1):
        rows.append((f"one classification, default model, incremental, stride {stride}", "ms",
                     criterion(args.criterion, f"classify_evgest-default_incremental-stride{stride}"),
                     ort_s, ort_who, "time"))

    # 2. TBR accumulation of the whole recording.
    tbr, counts = tbr_numpy(x, y, t)
    tbr_s = median_time(lambda: tbr_numpy(x, y, t), max(5, args.repeat // 10))
    evg_tbr = criterion(args.criterion, f"tbr_accumulation/push/{len(t)}")
    rows.append(("TBR accumulation", "M events/s", None if evg_tbr is None else len(t) / evg_tbr / 1e6,
                 len(t) / tbr_s / 1e6, f"numpy {np.__version__} vectorised (bitwise_or.at)", "rate"))

    # 3. Jet + resize + normalise of the busiest frame.
    busiest = tbr[int(np.argmax(counts))]
    cv_s = median_time(lambda: frame_opencv(cv2, busiest), args.repeat * 20)
    rows.append(("Jet + resize + normalise, one 240x180 frame", "µs", criterion(args.criterion, "frame_processing/process"),
                 cv_s, f"OpenCV {cv2.__version__} applyColorMap + resize + divide", "time"))

    # 4. jAER datagram decode.
    for n in (1000, MAX_EVENTS):
        buf = datagram(x, y, t, p, n)
        dx, dy, dt, _ = decode_numpy(buf)
        assert (dx == x[:n]).all() and (dy == y[:n]).all() and (dt == t[:n]).all(), "numpy decodes the datagram"
        np_s = median_time(lambda: decode_numpy(buf), args.repeat * 20)
        evg = criterion(args.criterion, f"datagram_decode/full/{n}")
        rows.append((f"jAER datagram decode, {n} events", "M events/s", None if evg is None else n / evg / 1e6,
                     n / np_s / 1e6, f"numpy {np.__version__} frombuffer + shifts", "rate"))

    # 5. EVT 3.0 decode of a whole 1280x720 file (the bench recording as an IMX636 would see
    # it, written by evgest's EVT 3.0 writer in the criterion run), by the two Rust-backed
    # Python decoders a Prophesee user picks, on the same bytes.
    raw = Path(os.environ.get("EVGEST_EVT3_BENCH_FILE", Path(tempfile.gettempdir()) / "evgest-evt3-bench.raw"))
    if raw.is_file():
        import evt3  # noqa: PLC0415
        import faery  # noqa: PLC0415

        n = len(evt3.decode_file(str(raw)))
        assert len(faery.events_stream_from_file(raw).to_array()) == n, "faery and evt3 agree on the count"
        e3_s = median_time(lambda: evt3.decode_file(str(raw)), max(5, args.repeat // 5))
        fa_s = median_time(lambda: faery.events_stream_from_file(raw).to_array(), max(5, args.repeat // 5))
        (peer_s, who) = min((e3_s, f"evt3 {evt3.__version__} decode_file"), (fa_s, f"faery {faery.__version__}"))
        evg = criterion(args.criterion, f"evt3_decode/file/{n}")
        rows.append((f"EVT 3.0 file decode, 1280x720, {n} events", "M events/s",
                     None if evg is None else n / evg / 1e6, n / peer_s / 1e6,
                     f"{who} (the faster; evt3 {n / e3_s / 1e6:.0f}, faery {n / fa_s / 1e6:.0f} M events/s)", "rate"))

    scale = {"ms": 1e3, "µs": 1e6}
    print("| step | evgest | peer, same input, same run | peer | evgest's ratio |")
    print("|---|---:|---:|---|---|")
    out = []
    for name, unit, evg, peer, who, kind in rows:
        if kind == "time":
            e, q = (None if evg is None else evg * scale[unit]), peer * scale[unit]
            ratio = None if e is None else (q / e)
            verdict = "-" if ratio is None else (f"{ratio:.2f}x faster" if ratio >= 1 else f"{1 / ratio:.2f}x slower")
        else:
            e, q = evg, peer
            ratio = None if e is None else e / q
            verdict = "-" if ratio is None else (f"{ratio:.2f}x faster" if ratio >= 1 else f"{1 / ratio:.2f}x slower")
        fmt = (lambda v: "-" if v is None else f"{v:.3g} {unit}")
        print(f"| {name} | {fmt(e)} | {fmt(q)} | {who} | {verdict} |")
        out.append({"step": name, "unit": unit, "evgest": e, "peer": q, "peer_name": who, "speedup": ratio})
    if any(r["evgest"] is None for r in out):
        print("(a '-' is a bench that did not run: see run.sh)", file=sys.stderr)
    if args.json:
        args.json.write_text(json.dumps({"rows": out}, indent=2) + "\n")


if __name__ == "__main__":
    main()
