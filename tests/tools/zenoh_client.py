"""A robot controller or an intruder, written with eclipse-zenoh (any 1.x), for the bridge's
security tests (tests/tests/zenoh_security.rs).

    zenoh_client.py subscribe ENDPOINT KEY SECONDS [--ca F --cert F --key F] [--user U --password P]
        prints `connected`, then one JSON line per sample (key, payload, and the source
        timestamp the test put in the payload, to time delivery); `refused: ...` and exit 3
        when the session cannot be opened.
    zenoh_client.py forge ENDPOINT KEY SECONDS [same options]
        puts a forged evgest-action/1 sample on KEY ten times a second; prints `put N` or
        `refused: ...` and exit 3.
    zenoh_client.py version
"""

import json
import sys
import time

import zenoh


def config(endpoint, opts):
    c = zenoh.Config()
    for key, value in [
        ("mode", "client"),
        ("connect/endpoints", [endpoint]),
        ("scouting/multicast/enabled", False),
        # Fail fast rather than retry for ever: the test wants to see a refusal.
        ("connect/timeout_ms", 3000),
    ]:
        c.insert_json5(key, json.dumps(value))
    if "ca" in opts:
        c.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(opts["ca"]))
    if "cert" in opts:
        c.insert_json5("transport/link/tls/connect_certificate", json.dumps(opts["cert"]))
        c.insert_json5("transport/link/tls/connect_private_key", json.dumps(opts["key"]))
        # A Zenoh client presents its certificate only with mTLS on in its own config.
        c.insert_json5("transport/link/tls/enable_mtls", "true")
    if "user" in opts:
        c.insert_json5("transport/auth/usrpwd/user", json.dumps(opts["user"]))
        c.insert_json5("transport/auth/usrpwd/password", json.dumps(opts["password"]))
    return c


def open_session(endpoint, opts):
    try:
        return zenoh.open(config(endpoint, opts))
    except Exception as e:  # zenoh.ZError; its name moved between releases
        print(f"refused: {e}", flush=True)
        sys.exit(3)


def main():
    if sys.argv[1] == "version":
        print(zenoh.__version__ if hasattr(zenoh, "__version__") else "unknown")
        return
    cmd, endpoint, key, seconds = sys.argv[1], sys.argv[2], sys.argv[3], float(sys.argv[4])
    rest = sys.argv[5:]
    opts = {rest[i].lstrip("-"): rest[i + 1] for i in range(0, len(rest), 2)}
    session = open_session(endpoint, opts)
    print("connected", flush=True)
    if cmd == "subscribe":

        def got(sample):
            now = time.time_ns()
            payload = sample.payload.to_bytes().decode()
            print(json.dumps({"key": str(sample.key_expr), "payload": payload, "received_ns": now}), flush=True)

        sub = session.declare_subscriber(key, got)
        time.sleep(seconds)
        sub.undeclare()
    elif cmd == "forge":
        forged = json.dumps({"schema": "evgest-action/1", "cell": "cell1", "action": "screw", "forged": True})
        n = 0
        end = time.time() + seconds
        while time.time() < end:
            session.put(key, forged)
            n += 1
            time.sleep(0.1)
        print(f"put {n}", flush=True)
    session.close()


if __name__ == "__main__":
    main()
