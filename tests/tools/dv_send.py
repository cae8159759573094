"""Sends EDAT24 recordings through dv-processing's NetworkWriter, as DV's TCP output would.

    dv_send.py PORT IN.npy

A NetworkWriter (a 240x180 event stream) on 127.0.0.1:PORT waits for one client, sends the
recording's events in packets of 1000 (image coordinates, as DV gives them: x = 239 - raw
x, y = 179 - raw y), waits until every packet is out, prints `sent N` and ends the process
at once, so the server goes away as a DV that is stopped does (os._exit: the writer's own
destructor waits for ever while a client is connected, in dv-processing 2.0.4 from Python).
"""
import os
import sys
import time

import dv_processing as dv
import numpy as np


def send(port, npy):
    rows = np.load(npy)
    stream = dv.io.Stream.EventStream(0, "events", "DAVIS240C_evgest_test", (240, 180))
    writer = dv.io.NetworkWriter("127.0.0.1", port, stream)
    deadline = time.time() + 30
    while writer.getClientCount() < 1:
        if time.time() > deadline:
            sys.exit("no client connected within 30 s")
        time.sleep(0.01)
    n = rows.shape[1]
    for start in range(0, n, 1000):
        store = dv.EventStore()
        for i in range(start, min(n, start + 1000)):
            store.push_back(int(rows[2, i]), int(239 - rows[0, i]), int(179 - rows[1, i]),
                            bool(rows[3, i]))
        writer.writeEvents(store)
    while writer.getQueuedPacketCount() > 0:
        time.sleep(0.01)
    time.sleep(0.2)
    print(f"sent {n}", flush=True)
    os._exit(0)


if __name__ == "__main__":
    send(int(sys.argv[1]), sys.argv[2])
