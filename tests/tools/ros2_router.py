"""A Zenoh router as ROS 2's rmw_zenohd runs one, and a reader of rmw_zenoh's publisher GIDs,
written with eclipse-zenoh and the PyPI xxhash package (tests/tests/ros2.rs).

    ros2_router.py router ENDPOINT [--ca F --cert F --key F]
        a router listening on ENDPOINT (rmw_zenohd's defaults otherwise) until killed; with
        the TLS options, as rmw_zenoh's zenoh_security_tools configures the router: TLS with
        client certificates (enable_mtls), the certificates of the ROS keystore's authority.
    ros2_router.py gid ENDPOINT TOPIC SECONDS [--ca F --cert F --key F]
        finds the publisher of TOPIC (a ROS name such as /evgest/cell1/classification) among
        the liveliness tokens, receives one of its samples and prints one JSON line: the
        token, its XXH3-128 as rmw_zenoh makes a GID (low 64 bits first, little-endian) and
        the GID in the sample's attachment.
"""

import json
import sys
import time

import xxhash
import zenoh


def conf(mode, key, endpoint, tls):
    c = zenoh.Config()
    c.insert_json5("mode", json.dumps(mode))
    c.insert_json5(key, json.dumps([endpoint]))
    c.insert_json5("scouting/multicast/enabled", "false")
    if tls:
        side = "listen" if mode == "router" else "connect"
        for k, v in [
            ("root_ca_certificate", tls["ca"]),
            (f"{side}_certificate", tls["cert"]),
            (f"{side}_private_key", tls["key"]),
            ("enable_mtls", True),
            # zenoh_security_tools turns name verification off (enclave certificates name
            # nodes, not hosts).
            ("verify_name_on_connect", False),
        ]:
            c.insert_json5(f"transport/link/tls/{k}", json.dumps(v))
    return c


def options(args):
    return {args[i].lstrip("-"): args[i + 1] for i in range(0, len(args), 2)}


def main():
    cmd, endpoint = sys.argv[1], sys.argv[2]
    if cmd == "router":
        session = zenoh.open(conf("router", "listen/endpoints", endpoint, options(sys.argv[3:])))
        print(f"ros2_router: ready (a Zenoh router on {endpoint})", file=sys.stderr, flush=True)
        while True:
            time.sleep(1)
    topic, seconds = sys.argv[3], float(sys.argv[4])
    session = zenoh.open(conf("client", "connect/endpoints", endpoint, options(sys.argv[5:])))
    mangled = topic.replace("/", "%")
    end = time.time() + seconds
    token = None
    while token is None and time.time() < end:
        for reply in session.liveliness().get("@ros2_lv/**", timeout=2.0):
            key = str(reply.ok.key_expr) if reply.ok is not None else ""
            if "/MP/" in key and f"/{mangled}/" in key:
                token = key
        time.sleep(0.2)
    if token is None:
        print(json.dumps({"error": f"no publisher of {topic} in the graph"}), flush=True)
        sys.exit(2)
    got = []
    sub = session.declare_subscriber(
        "*" + topic + "/**", lambda s: got.append(s.attachment.to_bytes() if s.attachment is not None else b"")
    )
    while not got and time.time() < end:
        time.sleep(0.05)
    sub.undeclare()
    h = xxhash.xxh3_128_intdigest(token.encode())
    print(json.dumps({
        "token": token,
        "xxh3_gid": h.to_bytes(16, "little").hex(),
        "attachment_gid": got[0][17:33].hex() if got else None,
        "attachment_len": len(got[0]) if got else 0,
    }), flush=True)
    session.close()


if __name__ == "__main__":
    main()
