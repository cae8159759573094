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


def plain(decoded):
    if isinstance(decoded, dict):
        return decoded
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
                t["events"] = t.get("events", 0) + len(decoded.events)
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
