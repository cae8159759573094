"""ROS 2 event packets for evgest's tests, made by tools no one here wrote: payloads by
faery (EVT 3.0) or numpy (mono, libcaer), each `event_camera_msgs/msg/EventPacket`
serialised by rosbags' CDR serialiser with the message's definition registered, and put on
Zenoh (eclipse-zenoh) with rmw_zenoh's key, as metavision_driver or libcaer_driver would.

    ros2_events.py hash
        rosbags' REP 2011 hash of event_camera_msgs/msg/EventPacket.
    ros2_events.py publish LISTEN IN.npy ENCODING [TOPIC] [GAP_AT]
        Listens on the Zenoh endpoint LISTEN (peer), waits for a subscriber, and publishes
        the EDAT24 recording (DAVIS240C raw fields; sent in image coordinates, x = 239 - raw
        x, y = 179 - raw y) as packets of about 1000 events on TOPIC (default
        /event_camera/events, domain 0) in ENCODING (evt3, mono or libcaer). With GAP_AT=k,
        packet k is left out (its seq is skipped), as a lost message. Prints `sent N
        packets, M events` (M without the left-out packet's events).
    ros2_events.py subscribe CONNECT TOPIC SECONDS OUT.npy
        Connects to the Zenoh endpoint CONNECT and records for SECONDS every EventPacket on
        TOPIC, decoding evt3 payloads with the evt3 package: saves an int64 array (4, N) of
        x, y, t, polarity, and prints `got P packets, N events, WxH, encoding E`.
"""
import os
import sys
import tempfile
import time

import numpy as np
from rosbags.typesys import Stores, get_typestore, get_types_from_msg

NAME = "event_camera_msgs/msg/EventPacket"
DEFINITION = """std_msgs/Header header
uint32 height
uint32 width
uint64 seq
uint64 time_base
string encoding
bool is_bigendian
uint8[] events
"""


def typestore():
    ts = get_typestore(Stores.ROS2_JAZZY)
    ts.register(get_types_from_msg(DEFINITION, NAME))
    return ts


def key(topic, ts):
    return f"0/{topic.strip('/')}/event_camera_msgs::msg::dds_::EventPacket_/{ts.hash_rihs01(NAME)}"


def image_events(npy):
    rows = np.load(npy)
    return (239 - rows[0]).astype(np.int64), (179 - rows[1]).astype(np.int64), \
        rows[2].astype(np.int64), (rows[3] != 0).astype(np.int64)


def evt3_packets(npy):
    """faery's EVT 3.0 words for the recording, cut into packets of 2000 bytes."""
    import faery

    x, y, t, p = image_events(npy)
    ev = np.zeros(len(t), dtype=faery.EVENTS_DTYPE)
    ev["x"], ev["y"], ev["t"], ev["on"] = x, y, t, p.astype(bool)
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "r.raw")
        faery.events_stream_from_array(ev, dimensions=(240, 180)).to_file(
            path, version="evt3", zero_t0=False)
        data = open(path, "rb").read()
    start = 0
    while data[start:start + 1] == b"%":
        start = data.index(b"\n", start) + 1
    words = data[start:]
    return [(0, words[i:i + 2000], None) for i in range(0, len(words), 2000)]


def word_packets(npy, encoding):
    """mono or libcaer words, 1000 events a packet, with their time base (ns)."""
    x, y, t, p = image_events(npy)
    out = []
    for s in range(0, len(t), 1000):
        xs, ys, ts, ps = x[s:s + 1000], y[s:s + 1000], t[s:s + 1000], p[s:s + 1000]
        if encoding == "mono":
            base = int(ts[0]) * 1000
            w = ((ts * 1000 - base).astype(np.uint64) | (xs.astype(np.uint64) << 32)
                 | (ys.astype(np.uint64) << 48) | (ps.astype(np.uint64) << 63))
            out.append((base, w.astype("<u8").tobytes(), len(ts)))
        else:
            base = 0
            data = ((xs << 17) | (ys << 2) | (ps << 1) | 1).astype("<u4")
            stamp = ts.astype("<i4")
            out.append((base, np.stack([data.view("<i4"), stamp], axis=1).astype("<i4").tobytes(), len(ts)))
    return out


def publish(listen, npy, encoding, topic="/event_camera/events", gap_at=None):
    import zenoh

    ts = typestore()
    Msg, Header, Time = ts.types[NAME], ts.types["std_msgs/msg/Header"], ts.types["builtin_interfaces/msg/Time"]
    packets = evt3_packets(npy) if encoding == "evt3" else word_packets(npy, encoding)
    gap_at = None if gap_at is None else int(gap_at)
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("listen/endpoints", f'["{listen}"]')
    conf.insert_json5("scouting/multicast/enabled", "false")
    session = zenoh.open(conf)
    pub = session.declare_publisher(key(topic, ts), congestion_control=zenoh.CongestionControl.BLOCK)
    deadline = time.time() + 30
    while not pub.matching_status.matching:
        if time.time() > deadline:
            sys.exit("no subscriber within 30 s")
        time.sleep(0.01)
    time.sleep(0.3)
    events = 0
    for seq, (base, payload, n) in enumerate(packets):
        if seq == gap_at:
            continue
        now = time.time_ns()
        msg = Msg(header=Header(stamp=Time(sec=now // 10**9, nanosec=now % 10**9), frame_id="evgest_test"),
                  height=180, width=240, seq=seq, time_base=base, encoding=encoding,
                  is_bigendian=False, events=np.frombuffer(payload, dtype=np.uint8))
        pub.put(bytes(ts.serialize_cdr(msg, NAME)))
        events += n if n is not None else 0
        time.sleep(0.002)
    time.sleep(0.5)
    print(f"sent {len(packets) - (gap_at is not None)} packets, {events} events", flush=True)
    session.close()


def subscribe(connect, topic, seconds, out):
    import evt3
    import zenoh

    ts = typestore()
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", f'["{connect}"]')
    conf.insert_json5("scouting/multicast/enabled", "false")
    session = zenoh.open(conf)
    got = []
    sub = session.declare_subscriber(key(topic, ts), lambda s: got.append(bytes(s.payload.to_bytes())))
    time.sleep(float(seconds))
    sub.undeclare()
    msgs = [ts.deserialize_cdr(b, NAME) for b in got]
    decoder = None
    cols = [[], [], [], []]
    for m in msgs:
        if m.encoding != "evt3":
            continue
        if decoder is None:
            decoder = evt3.Decoder(sensor_width=m.width, sensor_height=m.height)
        e = decoder.feed(bytes(m.events))
        for c, a in zip(cols, (e.x, e.y, e.timestamp, e.polarity)):
            c.append(np.asarray(a, dtype=np.int64))
    arr = np.stack([np.concatenate(c) if c else np.zeros(0, np.int64) for c in cols])
    np.save(out, arr)
    first = msgs[0] if msgs else None
    print(f"got {len(msgs)} packets, {arr.shape[1]} events, "
          f"{first.width if first else 0}x{first.height if first else 0}, "
          f"encoding {first.encoding if first else '-'}", flush=True)
    session.close()


if __name__ == "__main__":
    cmd = sys.argv[1]
    if cmd == "hash":
        print(typestore().hash_rihs01(NAME))
    elif cmd == "publish":
        publish(*sys.argv[2:])
    elif cmd == "subscribe":
        subscribe(*sys.argv[2:])
