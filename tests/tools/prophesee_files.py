"""Prophesee .raw files for evgest's tests, written and read by tools no one here wrote.

    prophesee_files.py write IN.npy OUT.raw evt2|evt3
        An EDAT24 recording (rows x, y, ts, pol; jAER's raw fields on a DAVIS240C) written
        by faery as EVT 2.0 or 3.0, in image coordinates (x = 239 - raw x, y = 179 - raw y,
        as jAER shows them), timestamps as they are (faery's zero_t0 keeps them in `% t0`).
    prophesee_files.py decode IN.raw OUT.npy
        The events of an EVT 3.0 file as the `evt3` package decodes them: an int64 array of
        shape (4, N), rows x, y, t, polarity.
"""
import sys

import numpy as np


def write(npy, raw, version):
    import faery

    rows = np.load(npy)
    events = np.zeros(rows.shape[1], dtype=faery.EVENTS_DTYPE)
    events["x"] = 239 - rows[0]
    events["y"] = 179 - rows[1]
    events["t"] = rows[2]
    events["on"] = rows[3] != 0
    faery.events_stream_from_array(events, dimensions=(240, 180)).to_file(raw, version=version)


def decode(raw, npy):
    import evt3

    e = evt3.decode_file(raw)
    out = np.stack([e.x.astype(np.int64), e.y.astype(np.int64), e.timestamp.astype(np.int64),
                    e.polarity.astype(np.int64)])
    np.save(npy, out)
    print(f"{e.sensor_width}x{e.sensor_height} {out.shape[1]}")


if __name__ == "__main__":
    {"write": write, "decode": decode}[sys.argv[1]](*sys.argv[2:])
