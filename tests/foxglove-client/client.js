// A Foxglove live-view client made only of the official @foxglove/ws-protocol client, `ws`
// and protobufjs: it connects, prints the advertised channels, subscribes to all of them and
// prints every message decoded from the schema the server advertised (protobuf through the
// FileDescriptorSet, JSON as JSON), one JSON line each.
//
//   node client.js ws://127.0.0.1:8765 --count 20 --timeout-s 60
//   EVGEST_WS_CA=ca.pem EVGEST_WS_CERT=c.pem EVGEST_WS_KEY=c.key node client.js wss://HOST:PORT --until-ready
//
// Exit 0 after --count classification messages, 2 on timeout, 1 on an error.
"use strict";
const { FoxgloveClient } = require("@foxglove/ws-protocol");
const WebSocket = require("ws");
const protobuf = require("protobufjs");
const { FileDescriptorSet } = require("protobufjs/ext/descriptor");

const args = process.argv.slice(2);
const url = args[0];
const opt = (name, dflt) => {
  const i = args.indexOf(name);
  return i >= 0 ? Number(args[i + 1]) : dflt;
};
const count = opt("--count", 20);
// --stall: subscribe to everything, then stop reading from the socket (a slow viewer).
const stall = args.includes("--stall");
const timeoutS = opt("--timeout-s", 60);

// --until-ready: exit 0 once the server said who it is (a connection test).
const untilReady = args.includes("--until-ready");
// wss:// through the monitor's TLS gate: the authority to trust and a client certificate,
// from the environment (EVGEST_WS_CA, EVGEST_WS_CERT, EVGEST_WS_KEY, PEM files).
const fs = require("fs");
const tls = {};
for (const [k, v] of [["ca", "EVGEST_WS_CA"], ["cert", "EVGEST_WS_CERT"], ["key", "EVGEST_WS_KEY"]]) {
  if (process.env[v]) tls[k] = fs.readFileSync(process.env[v]);
}

// The Foxglove SDK's server speaks the "foxglove.sdk.v1" subprotocol.
const ws = new WebSocket(url, ["foxglove.sdk.v1"], tls);
const client = new FoxgloveClient({ ws });
const subs = new Map();
const td = new TextDecoder();
let classifications = 0;

setTimeout(() => {
  console.error(`foxglove client: timed out after ${classifications} classifications`);
  process.exit(2);
}, timeoutS * 1000);

client.on("serverInfo", (info) => {
  console.error(`foxglove client: ready (server ${info.name})`);
  if (untilReady) process.exit(0);
});
client.on("advertise", (channels) => {
  console.log(JSON.stringify({
    advertise: channels.map((c) => ({
      topic: c.topic, encoding: c.encoding, schemaName: c.schemaName, schemaEncoding: c.schemaEncoding,
    })),
  }));
  for (const ch of channels) {
    let decode;
    if (ch.encoding === "json") {
      decode = (d) => JSON.parse(td.decode(d));
    } else if (ch.encoding === "protobuf") {
      const root = protobuf.Root.fromDescriptor(FileDescriptorSet.decode(Buffer.from(ch.schema, "base64")));
      const type = root.lookupType(ch.schemaName);
      decode = (d) => {
        const m = type.toObject(type.decode(new Uint8Array(d.buffer, d.byteOffset, d.byteLength)), { longs: Number, defaults: true });
        if (m.data instanceof Uint8Array || Buffer.isBuffer(m.data)) {
          const bytes = m.data;
          m.data = { length: bytes.length, max: bytes.reduce((a, b) => Math.max(a, b), 0) };
        }
        return m;
      };
    } else {
      console.error(`foxglove client: cannot decode ${ch.topic} (${ch.encoding})`);
      process.exit(1);
    }
    subs.set(client.subscribe(ch.id), { topic: ch.topic, decode });
  }
  if (stall) {
    setTimeout(() => ws._socket && ws._socket.pause(), 200);
  }
});
client.on("message", ({ subscriptionId, timestamp, data }) => {
  const s = subs.get(subscriptionId);
  if (!s) return;
  console.log(JSON.stringify({ topic: s.topic, timestamp: Number(timestamp), received_ns: Date.now() * 1e6, msg: s.decode(data) }));
  if (s.topic === "/evgest/classification" && ++classifications >= count) {
    process.exit(0);
  }
});
client.on("error", (e) => {
  console.error(`foxglove client: ${e && e.message ? e.message : e}`);
  process.exit(1);
});
client.on("close", () => {
  console.error("foxglove client: the server closed the connection");
  process.exit(1);
});
