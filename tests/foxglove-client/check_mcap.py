"""Reads an MCAP file with the official `mcap` package and its protobuf and ROS 2 decoders, decodes
every message of every channel from the schema the file carries, and prints a summary as
JSON: per topic the schema, the message count and the decoded first and last messages.
Exit 1 if any message fails to decode.

    python check_mcap.py session.mcap
"""
import json
import sys

from mcap.decoder import DecoderFactory
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoderFactory
from mcap_ros2.decoder import DecoderFactory as Ros2DecoderFactory


class JsonDecoderFactory(DecoderFactory):
    def decoder_for(self, message_encoding, schema):
        if message_encoding != "json" or schema is None or schema.encoding != "jsonschema":
            return None
        json.loads(schema.data)  # the schema itself must be JSON
        return lambda data: json.loads(data)


def mono_events(decoded):
    """The events of an event_camera_msgs/msg/EventPacket in the mono encoding: 8-byte
    little-endian words, dt ns in bits 0-31, x 32-47, y 48-62, polarity 63."""
    data = bytes(decoded.events)
    words = [int.from_bytes(data[i:i + 8], "little") for i in range(0, len(data) - 7, 8)]
    return [((w >> 32) & 0xFFFF, (w >> 48) & 0x7FFF, (decoded.time_base + (w & 0xFFFFFFFF)) // 1000, w >> 63)
            for w in words]


def event_count(decoded):
    if hasattr(decoded, "time_base"):  # event_camera_msgs/msg/EventPacket
        assert decoded.encoding == "mono", decoded.encoding
        return len(decoded.events) // 8
    return len(decoded.events)  # dvs_msgs/msg/EventArray


def plain(decoded):
    if isinstance(decoded, dict):
        return decoded
    if hasattr(decoded, "time_base"):  # event_camera_msgs/msg/EventPacket (ROS 2 CDR)
        e = mono_events(decoded)
        return {
            "width": decoded.width,
            "height": decoded.height,
            "encoding": decoded.encoding,
            "seq": decoded.seq,
            "events": len(e),
            "first_event": list(e[0]) if e else None,
        }
    if hasattr(decoded, "events"):  # dvs_msgs/msg/EventArray (ROS 2 CDR)
        e = decoded.events
        return {
            "width": decoded.width,
            "height": decoded.height,
            "events": len(e),
            "first_event": [e[0].x, e[0].y, e[0].ts.sec * 10**6 + e[0].ts.nanosec // 1000, e[0].polarity] if e else None,
        }
    return {
        "width": decoded.width,
        "height": decoded.height,
        "encoding": decoded.encoding,
        "step": decoded.step,
        "data_len": len(decoded.data),
        "data_max": max(decoded.data) if decoded.data else 0,
        "timestamp_ns": decoded.timestamp.seconds * 10**9 + decoded.timestamp.nanos,
    }


def main(path):
    topics = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[ProtobufDecoderFactory(), JsonDecoderFactory(), Ros2DecoderFactory()])
        summary = reader.get_summary()
        for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False):
            t = topics.setdefault(channel.topic, {
                "schema": schema.name, "schema_encoding": schema.encoding,
                "message_encoding": channel.message_encoding, "count": 0, "log_times": [],
            })
            t["count"] += 1
            if hasattr(decoded, "events"):
                t["events"] = t.get("events", 0) + event_count(decoded)
            t["log_times"].append(message.log_time)
            t.setdefault("first", plain(decoded))
            t["last"] = plain(decoded)
    stats = summary.statistics
    for t in topics.values():
        lt = t.pop("log_times")
        t["log_time_first"], t["log_time_last"] = min(lt), max(lt)
    print(json.dumps({"message_count": stats.message_count, "topics": topics}))


if __name__ == "__main__":
    main(sys.argv[1])
