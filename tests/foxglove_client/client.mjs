// A Foxglove WebSocket client built on the protocol's own npm packages (not gw-pointing's
// code): connects, subscribes to one topic, decodes each message with the schema the server
// advertised (ros2msg + CDR, or JSON) and prints one JSON line with what it got.
//   node client.mjs [HOST:]PORT TOPIC N [TIMEOUT_MS]   (HOST default 127.0.0.1)
import ws_protocol from "@foxglove/ws-protocol";      // CommonJS package: default import
import rosmsg from "@foxglove/rosmsg";
import serialization from "@foxglove/rosmsg2-serialization";
import WebSocket from "ws";

const { FoxgloveClient } = ws_protocol;
const { parse } = rosmsg;
const { MessageReader } = serialization;
const [port, topic, nArg, timeoutArg] = process.argv.slice(2);
const N = Number(nArg ?? 20);
const where = port.includes(":") ? port : `127.0.0.1:${port}`;
const ws = new WebSocket(`ws://${where}`, ["foxglove.sdk.v1"]);
const client = new FoxgloveClient({ ws });
const out = { topic, advertised: [], steps: [], log_time_ns: [], server_time_ns: null };
let subId = null, reader = null;
const done = (code) => { console.log(JSON.stringify(out)); client.close(); process.exit(code); };
setTimeout(() => { out.error = "timeout"; done(1); }, Number(timeoutArg ?? 60000));

client.on("serverInfo", (info) => { out.server = { name: info.name, capabilities: info.capabilities }; });
client.on("advertise", (channels) => {
  for (const ch of channels) {
    out.advertised.push(ch.topic);
    if (ch.topic === topic && subId === null) {
      out.schemaName = ch.schemaName; out.encoding = ch.encoding; out.schemaEncoding = ch.schemaEncoding;
      reader = ch.encoding === "json"
        ? { readMessage: (u8) => JSON.parse(new TextDecoder().decode(u8)) }
        : new MessageReader(parse(ch.schema, { ros2: true }));
      subId = client.subscribe(ch.id);
    }
  }
});
client.on("time", (t) => { out.server_time_ns = t.timestamp.toString(); });
client.on("message", ({ subscriptionId, timestamp, data }) => {
  if (subscriptionId !== subId) return;
  const msg = reader.readMessage(new Uint8Array(data.buffer, data.byteOffset, data.byteLength));
  // a foxglove.SceneUpdate (JSON) has its step in its entities' metadata
  const step = msg.entities ? msg.entities[0].metadata.find((m) => m.key === "step").value : msg.step;
  out.steps.push(Number(step));
  if (msg.entities) out.scene = msg;
  out.log_time_ns.push(timestamp.toString());
  if (out.steps.length === 1 && msg.header) out.first = { header_stamp_sec: msg.header.stamp.sec, valid: msg.valid };
  if (msg.estimation_error_rad) (out.errors ??= []).push(msg.estimation_error_rad);
  if (out.steps.length >= N) done(0);
});
client.on("error", (e) => { out.error = String(e); });
client.on("close", () => { out.closed = true; done(out.steps.length >= N ? 0 : 2); });
