#!/usr/bin/env node
// An independent client of the Foxglove WebSocket protocol, for the tests and the benchmark.
//
//   node client.mjs --url ws://127.0.0.1:8765 --topics /quad/odom,/nnmpc/scene --duration 5
//        [--max-messages N] [--connect-timeout 30] [--first-message-timeout 30] [--summary] [--garbage]
//
// Normal mode: connects with @foxglove/ws-protocol's FoxgloveClient over `ws` (retrying until
// --connect-timeout), subscribes to each requested topic once it is advertised, decodes every message
// with its channel's schema (cdr + ros2msg through @foxglove/rosmsg and @foxglove/rosmsg2-serialization,
// json as JSON, anything else counted and left undecoded) and prints one JSON line per message on stdout:
//   {"topic", "log_time_ns", "receive_ns", "receive_unix_ns", "msg"}                            (default)
//   {"topic", "log_time_ns", "receive_ns", "receive_unix_ns", "stamp"?, "position"?, "markers"?} (--summary)
// log_time_ns: the server's timestamp of the message; receive_ns: process.hrtime.bigint() (monotonic);
// receive_unix_ns: wall clock at receipt; all three ns as decimal strings.
// (an undecoded message has "encoding" and "undecoded": true instead of "msg"), then one final line
//   {"done": true, "counts", "decoded", "advertised", "errors", "subprotocol", "server_info", ...}.
// Stops --duration s after the first message, after --max-messages, on SIGINT/SIGTERM, when the server
// closes the connection, or when no message came --first-message-timeout s after connecting.
// Exit 0 when every requested topic got at least one message, else 1 (missing topics named on stderr);
// 2 on a usage error.
//
// --garbage: the misbehaving client of the bad-input tests (raw `ws` and `net`, no FoxgloveClient); one
// JSON line per step {"garbage_step", "ok", "detail"}; exit 0 when every step ran.

import crypto from "node:crypto";
import net from "node:net";
import process from "node:process";

import { parse as parseRosmsg } from "@foxglove/rosmsg";
import { MessageReader } from "@foxglove/rosmsg2-serialization";
import wsProtocol from "@foxglove/ws-protocol";
import WebSocket from "ws";

const { FoxgloveClient } = wsProtocol;
// FoxgloveClient.SUPPORTED_SUBPROTOCOL is "foxglove.websocket.v1" (ws-protocol 0.8.0); the Python SDK's
// server (foxglove-sdk 0.30.3) accepts only "foxglove.sdk.v1" (and "foxglove.sdk.v1.1"). Offer both; the
// server picks the one it speaks and `ws` checks that the pick is one of ours.
const SUBPROTOCOLS = [FoxgloveClient.SUPPORTED_SUBPROTOCOL, "foxglove.sdk.v1"];
const MAX_ERRORS = 50;

function usage(message) {
  process.stderr.write(`client.mjs: ${message}\n`);
  process.stderr.write(
    "usage: node client.mjs --url ws://HOST:PORT --topics T1,T2 [--duration S] [--max-messages N]\n" +
      "       [--connect-timeout S] [--first-message-timeout S] [--summary] [--garbage]\n",
  );
  process.exit(2);
}

function parseArgs(argv) {
  const opts = {
    url: "ws://127.0.0.1:8765",
    topics: [],
    duration: 5,
    maxMessages: Infinity,
    connectTimeout: 30,
    firstMessageTimeout: 30,
    summary: false,
    garbage: false,
  };
  const number = (name, value) => {
    const v = Number(value);
    if (value === undefined || !Number.isFinite(v) || v < 0) usage(`${name} needs a non-negative number`);
    return v;
  };
  for (let i = 0; i < argv.length; i++) {
    const arg = argv[i];
    const [flag, inline] = arg.startsWith("--") && arg.includes("=") ? arg.split(/=(.*)/s, 2) : [arg, undefined];
    const value = () => (inline !== undefined ? inline : argv[++i]);
    switch (flag) {
      case "--url":
        opts.url = value();
        break;
      case "--topics":
        opts.topics = (value() ?? "").split(",").map((t) => t.trim()).filter(Boolean);
        break;
      case "--duration":
        opts.duration = number(flag, value());
        break;
      case "--max-messages":
        opts.maxMessages = number(flag, value());
        break;
      case "--connect-timeout":
        opts.connectTimeout = number(flag, value());
        break;
      case "--first-message-timeout":
        opts.firstMessageTimeout = number(flag, value());
        break;
      case "--summary":
        opts.summary = true;
        break;
      case "--garbage":
        opts.garbage = true;
        break;
      case "-h":
      case "--help":
        usage("help");
        break;
      default:
        usage(`unknown argument ${JSON.stringify(arg)}`);
    }
  }
  if (!/^wss?:\/\//.test(opts.url ?? "")) usage("--url must be ws://HOST:PORT");
  if (!opts.garbage && opts.topics.length === 0) usage("--topics needs at least one topic");
  return opts;
}

// Wall-clock receive time (ns since the Unix epoch, as a string; sub-microsecond resolution, as exact as the
// system clock), to compare with a log time the server took from its own wall clock.
const unixNsNow = () => {
  const ms = performance.timeOrigin + performance.now();
  return (BigInt(Math.floor(ms)) * 1000000n + BigInt(Math.round((ms % 1) * 1e6))).toString();
};
const sleep = (ms) => new Promise((resolve) => setTimeout(resolve, ms));
const emit = (obj) => process.stdout.write(JSON.stringify(obj) + "\n");

// Decoded messages to plain JSON: bigint -> number when exact, else string; typed arrays -> arrays;
// DataView/ArrayBuffer -> byte arrays. (Non-finite floats become null, as JSON.stringify does.)
function toJson(value) {
  if (typeof value === "bigint") {
    return value >= BigInt(Number.MIN_SAFE_INTEGER) && value <= BigInt(Number.MAX_SAFE_INTEGER)
      ? Number(value)
      : value.toString();
  }
  if (value === null || typeof value !== "object") return value;
  if (ArrayBuffer.isView(value)) {
    if (value instanceof DataView) return Array.from(new Uint8Array(value.buffer, value.byteOffset, value.byteLength));
    return Array.from(value, toJson);
  }
  if (value instanceof ArrayBuffer) return Array.from(new Uint8Array(value));
  if (Array.isArray(value)) return value.map(toJson);
  const out = {};
  for (const [k, v] of Object.entries(value)) out[k] = toJson(v);
  return out;
}

function summarize(msg) {
  const out = {};
  if (msg === null || typeof msg !== "object") return out;
  if (msg.header?.stamp !== undefined) out.stamp = toJson(msg.header.stamp);
  if (msg.pose?.pose?.position !== undefined) out.position = toJson(msg.pose.pose.position);
  if (Array.isArray(msg.markers)) {
    out.markers = msg.markers.map((m) => {
      const points = m.points ?? [];
      return {
        ns: m.ns,
        id: m.id,
        type: m.type,
        frame_id: m.header?.frame_id,
        frame_locked: m.frame_locked,
        points_count: points.length,
        last_point: points.length > 0 ? toJson(points[points.length - 1]) : null,
      };
    });
  }
  return out;
}

// One decoder per channel, built on first use: a function of the message bytes (a DataView).
function makeDecoder(channel) {
  const { encoding, schemaEncoding, schemaName, schema } = channel;
  if (encoding === "cdr" && (schemaEncoding === "ros2msg" || schemaEncoding === undefined)) {
    const definitions = parseRosmsg(schema, { ros2: true });
    const reader = new MessageReader(definitions);
    return (view) => reader.readMessage(view);
  }
  if (encoding === "json") {
    const decoder = new TextDecoder();
    return (view) => JSON.parse(decoder.decode(view));
  }
  const why = `encoding ${JSON.stringify(encoding)} (schema ${JSON.stringify(schemaName)}, ${JSON.stringify(schemaEncoding)})`;
  return Object.assign(() => undefined, { undecodable: why });
}

// ---------------------------------------------------------------------------------------------------------
// Normal mode

async function runClient(opts) {
  const wanted = new Set(opts.topics);
  const counts = Object.fromEntries(opts.topics.map((t) => [t, 0]));
  const decoded = Object.fromEntries(opts.topics.map((t) => [t, 0]));
  const undecoded = {}; // topic -> encoding
  const advertised = {};
  const errors = [];
  const serverStatus = [];
  let serverInfo = null;
  let subprotocol = null;
  let total = 0;
  let firstMessageAt = null;
  let closedByServer = null;
  let stopReason = null;
  let connectAttempts = 0;

  const addError = (text) => {
    if (errors.length < MAX_ERRORS) errors.push(String(text));
  };

  let finish;
  const finished = new Promise((resolve) => (finish = resolve));
  const stop = (reason) => {
    if (stopReason === null) {
      stopReason = reason;
      finish();
    }
  };
  process.once("SIGINT", () => stop("SIGINT"));
  process.once("SIGTERM", () => stop("SIGTERM"));

  const channels = new Map(); // channel id -> channel
  const subscriptions = new Map(); // subscription id -> {channel, decode}
  const subscribedChannels = new Set();
  let ws = null;
  let client = null;
  let lastConnectError = null;

  // Every handler is attached when the FoxgloveClient is made, before the socket opens: the server sends
  // serverInfo and advertise right after the 101, often in the same read, so a listener attached after
  // awaiting "open" would miss them.
  function attach(fc, attempt) {
    fc.on("open", () => {
      ws = attempt;
      client = fc;
      subprotocol = attempt.protocol;
    });
    fc.on("error", (e) => {
      if (client === fc) addError(`client error: ${e?.message ?? e}`);
      else lastConnectError = e?.message ?? String(e?.code ?? e);
    });
    fc.on("close", (ev) => {
      if (client !== fc) {
        if (lastConnectError === null) lastConnectError = `closed ${ev?.code ?? ""} ${ev?.reason ?? ""}`.trim();
        return;
      }
      closedByServer = { code: ev?.code, reason: ev?.reason ?? "" };
      stop("server-closed");
    });
    fc.on("serverInfo", (info) => {
      serverInfo = {
        name: info.name,
        capabilities: info.capabilities,
        supportedEncodings: info.supportedEncodings,
        metadata: info.metadata,
        sessionId: info.sessionId,
      };
    });
    fc.on("status", (s) => {
      if (serverStatus.length < MAX_ERRORS) serverStatus.push({ level: s.level, message: s.message });
    });
    fc.on("advertise", (list) => {
      for (const ch of list) {
        channels.set(ch.id, ch);
        advertised[ch.topic] = {
          schemaName: ch.schemaName,
          schemaEncoding: ch.schemaEncoding ?? null,
          encoding: ch.encoding,
        };
        if (wanted.has(ch.topic) && !subscribedChannels.has(ch.id)) {
          let decode;
          try {
            decode = makeDecoder(ch);
          } catch (e) {
            addError(`${ch.topic}: cannot build a decoder for ${ch.schemaName} (${ch.schemaEncoding}): ${e?.message ?? e}`);
            decode = Object.assign(() => undefined, { undecodable: `schema parse error: ${e?.message ?? e}` });
          }
          const subId = fc.subscribe(ch.id);
          subscriptions.set(subId, { channel: ch, decode });
          subscribedChannels.add(ch.id);
        }
      }
    });
    fc.on("unadvertise", (ids) => {
      for (const id of ids) {
        channels.delete(id);
        subscribedChannels.delete(id);
        for (const [subId, sub] of subscriptions) {
          if (sub.channel.id === id) subscriptions.delete(subId);
        }
      }
    });
    fc.on("message", ({ subscriptionId, timestamp, data }) => {
      const receiveNs = process.hrtime.bigint();
      const receiveUnixNs = unixNsNow();
      if (stopReason !== null) return;
      const sub = subscriptions.get(subscriptionId);
      if (sub === undefined) return; // an unsubscribed or unadvertised channel's straggler
      const topic = sub.channel.topic;
      counts[topic] = (counts[topic] ?? 0) + 1;
      total++;
      const line = {
        topic,
        log_time_ns: timestamp.toString(),
        receive_ns: receiveNs.toString(),
        receive_unix_ns: receiveUnixNs,
      };
      if (sub.decode.undecodable !== undefined) {
        undecoded[topic] = sub.decode.undecodable;
        line.encoding = sub.channel.encoding;
        line.undecoded = true;
        line.bytes = data.byteLength;
      } else {
        try {
          const msg = sub.decode(data);
          decoded[topic] = (decoded[topic] ?? 0) + 1;
          if (opts.summary) Object.assign(line, summarize(msg));
          else line.msg = toJson(msg);
        } catch (e) {
          addError(`${topic}: decode error at log_time ${timestamp}: ${e?.message ?? e}`);
          line.decode_error = String(e?.message ?? e);
        }
      }
      emit(line);
      if (firstMessageAt === null) {
        firstMessageAt = Date.now();
        setTimeout(() => stop("duration"), opts.duration * 1000);
      }
      if (total >= opts.maxMessages) stop("max-messages");
    });
  }

  // Connect, retrying until --connect-timeout (the server may start after us).
  const deadline = Date.now() + opts.connectTimeout * 1000;
  while (stopReason === null) {
    connectAttempts++;
    lastConnectError = null;
    const attempt = new WebSocket(opts.url, SUBPROTOCOLS, { handshakeTimeout: 5000 });
    const fc = new FoxgloveClient({ ws: attempt });
    attach(fc, attempt);
    const opened = await new Promise((resolve) => {
      fc.on("open", () => resolve(true));
      fc.on("close", () => resolve(false));
      finished.then(() => resolve(false)); // SIGINT/SIGTERM while connecting
    });
    if (opened) break;
    attempt.terminate();
    if (Date.now() >= deadline) break;
    await sleep(Math.min(250, Math.max(0, deadline - Date.now())));
  }
  if (client === null) {
    if (stopReason === null) {
      stopReason = "connect-timeout";
      addError(
        `could not connect to ${opts.url} within ${opts.connectTimeout} s (${connectAttempts} attempts): ${lastConnectError}`,
      );
    }
    return report();
  }

  const firstTimer = setTimeout(() => {
    if (firstMessageAt === null) {
      addError(`no message within ${opts.firstMessageTimeout} s of connecting`);
      stop("first-message-timeout");
    }
  }, opts.firstMessageTimeout * 1000);
  await finished;
  clearTimeout(firstTimer);
  return report();

  function report() {
    const missing = opts.topics.filter((t) => (counts[t] ?? 0) === 0);
    for (const t of missing) {
      if (!(t in advertised)) addError(`${t}: never advertised`);
    }
    emit({
      done: true,
      counts,
      decoded,
      undecoded,
      advertised,
      errors,
      missing,
      stop_reason: stopReason,
      subprotocol,
      server_info: serverInfo,
      server_status: serverStatus,
      closed_by_server: closedByServer,
      connect_attempts: connectAttempts,
    });
    if (missing.length > 0) process.stderr.write(`client.mjs: no message on ${missing.join(", ")}\n`);
    try {
      client?.close();
    } catch {
      // already closed
    }
    return missing.length === 0 ? 0 : 1;
  }
}

// ---------------------------------------------------------------------------------------------------------
// Garbage mode

// Opens a raw `ws` WebSocket (retrying until the deadline), collecting what the server sends and how it closes.
async function openRaw(url, deadline) {
  let lastError = null;
  for (;;) {
    const ws = new WebSocket(url, SUBPROTOCOLS, { handshakeTimeout: 5000 });
    const state = { ws, texts: [], binaries: 0, closed: null, errors: [] };
    ws.on("message", (data, isBinary) => {
      if (isBinary) state.binaries++;
      else state.texts.push(data.toString());
    });
    ws.on("close", (code, reason) => (state.closed = { code, reason: reason.toString() }));
    ws.on("error", (e) => state.errors.push(e.message));
    const ok = await new Promise((resolve) => {
      ws.once("open", () => resolve(true));
      ws.once("close", () => resolve(false));
      ws.once("error", (e) => {
        lastError = e.message;
        resolve(false);
      });
    });
    if (ok) return state;
    ws.terminate();
    if (Date.now() >= deadline) throw new Error(`could not connect to ${url}: ${lastError}`);
    await sleep(250);
  }
}

function serverOps(state) {
  const ops = {};
  const status = [];
  for (const t of state.texts) {
    try {
      const m = JSON.parse(t);
      ops[m.op] = (ops[m.op] ?? 0) + 1;
      if (m.op === "status") status.push({ level: m.level, message: m.message });
    } catch {
      ops["<unparsable>"] = (ops["<unparsable>"] ?? 0) + 1;
    }
  }
  return { ops, status: status.slice(0, 10), binary_frames: state.binaries };
}

const sendAsync = (ws, data, options = {}) =>
  new Promise((resolve) => ws.send(data, options, (err) => resolve(err ? err.message : null)));

async function waitClosed(state, ms) {
  const end = Date.now() + ms;
  while (state.closed === null && Date.now() < end) await sleep(20);
}

function randomText(n) {
  const alphabet = "abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789{}[]\":,. \\";
  const bytes = crypto.randomBytes(n);
  let s = "";
  for (let i = 0; i < n; i++) s += alphabet[bytes[i] % alphabet.length];
  return s;
}

// Sends frames on one connection, waits for the server's reaction, closes; reports what happened.
async function garbageFrames(url, deadline, frames) {
  const state = await openRaw(url, deadline);
  await sleep(50); // serverInfo and advertise come with the 101; a moment for them
  const sent = [];
  for (const [label, data, binary] of frames) {
    if (state.ws.readyState !== WebSocket.OPEN) {
      sent.push({ frame: label, sent: false, why: "socket no longer open" });
      continue;
    }
    const err = await sendAsync(state.ws, data, { binary });
    sent.push(err === null ? { frame: label, sent: true } : { frame: label, sent: false, why: err });
  }
  await waitClosed(state, 250); // the server's reaction: a status message, or closing the connection
  const closedByServer = state.closed;
  if (state.ws.readyState === WebSocket.OPEN) state.ws.close(1000, "garbage done");
  await waitClosed(state, 1000);
  if (state.closed === null) state.ws.terminate();
  return {
    ok: true,
    detail: {
      subprotocol: state.ws.protocol,
      frames: sent,
      server_closed_connection: closedByServer,
      close: state.closed,
      socket_errors: state.errors,
      ...serverOps(state),
    },
  };
}

// A raw TCP WebSocket handshake with `net`; resolves with the socket and the 101 response head.
function rawHandshake(url, timeoutMs) {
  const u = new URL(url);
  const port = Number(u.port || 80);
  const key = crypto.randomBytes(16).toString("base64");
  const accept = crypto.createHash("sha1").update(key + "258EAFA5-E914-47DA-95CA-C5AB0DC85B11").digest("base64");
  return new Promise((resolve, reject) => {
    const sock = net.connect({ host: u.hostname, port });
    let buf = Buffer.alloc(0);
    const timer = setTimeout(() => {
      sock.destroy();
      reject(new Error("handshake timed out"));
    }, timeoutMs);
    sock.on("error", (e) => {
      clearTimeout(timer);
      reject(e);
    });
    sock.on("connect", () => {
      sock.write(
        `GET ${u.pathname || "/"}${u.search} HTTP/1.1\r\n` +
          `Host: ${u.host}\r\n` +
          "Upgrade: websocket\r\n" +
          "Connection: Upgrade\r\n" +
          `Sec-WebSocket-Key: ${key}\r\n` +
          "Sec-WebSocket-Version: 13\r\n" +
          `Sec-WebSocket-Protocol: ${SUBPROTOCOLS.join(", ")}\r\n` +
          "\r\n",
      );
    });
    const onData = (chunk) => {
      buf = Buffer.concat([buf, chunk]);
      const end = buf.indexOf("\r\n\r\n");
      if (end < 0) return;
      clearTimeout(timer);
      sock.off("data", onData);
      const head = buf.subarray(0, end).toString("latin1");
      const lines = head.split("\r\n");
      const headers = {};
      for (const l of lines.slice(1)) {
        const i = l.indexOf(":");
        if (i > 0) headers[l.slice(0, i).trim().toLowerCase()] = l.slice(i + 1).trim();
      }
      const status = lines[0];
      if (!/^HTTP\/1\.1 101/.test(status)) {
        sock.destroy();
        reject(new Error(`no 101: ${status}`));
        return;
      }
      resolve({
        sock,
        status,
        accept_ok: headers["sec-websocket-accept"] === accept,
        subprotocol: headers["sec-websocket-protocol"] ?? null,
        bytes_after_head: buf.length - end - 4,
      });
    };
    sock.on("data", onData);
  });
}

// (b): after the 101, part of a masked client frame announcing a 64 kB payload, then destroy the socket.
async function rawTruncatedFrame(url, deadline, part) {
  let hs;
  for (;;) {
    try {
      hs = await rawHandshake(url, 5000);
      break;
    } catch (e) {
      if (Date.now() >= deadline) throw e;
      await sleep(250);
    }
  }
  const { sock } = hs;
  let serverBytes = hs.bytes_after_head;
  let serverEnded = false;
  sock.on("data", (c) => (serverBytes += c.length));
  sock.on("end", () => (serverEnded = true));
  sock.on("error", () => {});
  await sleep(100);
  // FIN + binary; MASK + 127 (64-bit extended length) = 65536; 4-byte mask key.
  const header = Buffer.alloc(14);
  header[0] = 0x82;
  header[1] = 0x80 | 127;
  header.writeBigUInt64BE(65536n, 2);
  crypto.randomBytes(4).copy(header, 10);
  const written =
    part === "half-header" ? header.subarray(0, 7) : Buffer.concat([header, crypto.randomBytes(16)]);
  await new Promise((resolve) => sock.write(written, resolve));
  await sleep(150);
  const endedBeforeDestroy = serverEnded;
  sock.destroy();
  return {
    ok: true,
    detail: {
      status: hs.status,
      accept_ok: hs.accept_ok,
      subprotocol: hs.subprotocol,
      sent_bytes: written.length,
      announced_payload: 65536,
      server_bytes_received: serverBytes,
      server_ended_before_destroy: endedBeforeDestroy,
    },
  };
}

// (c): subscribe-like garbage (and a real subscription), then ws.terminate() at once.
async function subscribeThenTerminate(url, deadline, real) {
  const state = await openRaw(url, deadline);
  let channelIds = [];
  if (real) {
    const end = Date.now() + 2000;
    while (Date.now() < end) {
      for (const t of state.texts) {
        try {
          const m = JSON.parse(t);
          if (m.op === "advertise") channelIds = channelIds.concat(m.channels.map((c) => c.id));
        } catch {
          // not JSON
        }
      }
      if (channelIds.length > 0) break;
      await sleep(20);
    }
    const subscriptions = channelIds.map((channelId, i) => ({ id: i + 1, channelId }));
    state.ws.send(JSON.stringify({ op: "subscribe", subscriptions }));
  } else {
    state.ws.send(JSON.stringify({ op: "subscribe", subscriptions: [{ id: 1, channelId: 4294967295 }] }));
    state.ws.send(JSON.stringify({ op: "subscribe", subscriptions: [{ id: "x", channelId: null }, { id: 1 }] }));
    state.ws.send(JSON.stringify({ op: "unsubscribe", subscriptionIds: [12345] }));
  }
  state.ws.terminate();
  return { ok: true, detail: { subscribed_channels: channelIds.length, ...serverOps(state) } };
}

// The last step: does the server still accept a connection and send serverInfo and advertise?
async function probeStillServing(url, deadline) {
  const state = await openRaw(url, deadline);
  const end = Date.now() + 2000;
  let ops = {};
  while (Date.now() < end) {
    ops = serverOps(state).ops;
    if (ops.serverInfo && ops.advertise) break;
    await sleep(20);
  }
  state.ws.close(1000, "probe done");
  await waitClosed(state, 500);
  if (state.closed === null) state.ws.terminate();
  return { ok: true, detail: { served: Boolean(ops.serverInfo), advertised: Boolean(ops.advertise), ops } };
}

async function runGarbage(opts) {
  const deadline = Date.now() + opts.connectTimeout * 1000;
  const url = opts.url;
  const truncatedBinary = Buffer.from([0x01, 0x02, 0x00]); // client MESSAGE_DATA opcode, channel id cut short
  const text = [
    ["text: not json", "not json", false],
    ["text: subscribe without subscriptions", '{"op":"subscribe"}', false],
    ["text: unknown op", '{"op":"nonsense"}', false],
    ["text: 100 kB random", randomText(100 * 1024), false],
  ];
  const binary = [
    ["binary: 1 kB random", crypto.randomBytes(1024), true],
    ["binary: opcode 0x01 + truncated body", truncatedBinary, true],
  ];
  const steps = [
    ...[...text, ...binary].map((frame) => [`a_frame ${frame[0]}`, () => garbageFrames(url, deadline, [frame])]),
    ["a_all_frames_one_connection", () => garbageFrames(url, deadline, [...text, ...binary])],
    ["b_raw_tcp_half_header_then_destroy", () => rawTruncatedFrame(url, deadline, "half-header")],
    ["b_raw_tcp_64kB_frame_truncated_then_destroy", () => rawTruncatedFrame(url, deadline, "truncated-payload")],
    ["c_subscribe_garbage_then_terminate", () => subscribeThenTerminate(url, deadline, false)],
    ["c_subscribe_all_then_terminate", () => subscribeThenTerminate(url, deadline, true)],
    ["z_server_still_serving", () => probeStillServing(url, deadline)],
  ];
  let allRan = true;
  for (const [name, fn] of steps) {
    try {
      const { ok, detail } = await fn();
      emit({ garbage_step: name, ok, detail });
    } catch (e) {
      allRan = false;
      emit({ garbage_step: name, ok: false, detail: String(e?.message ?? e) });
    }
  }
  return allRan ? 0 : 1;
}

const opts = parseArgs(process.argv.slice(2));
const code = await (opts.garbage ? runGarbage(opts) : runClient(opts));
process.exit(code);
