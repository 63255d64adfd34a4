// Reads an MCAP recording with Foxglove's own TypeScript libraries and prints what it holds as
// JSON, so rig's end-to-end tests can compare it with rig's reader (tests/e2e/foxglove.rs).
//
//   node tests/foxglove/read.mjs FILE [--stream] [--all TOPIC]...
//
// A finished file (one with a summary) is read with McapIndexedReader, as Foxglove opens a local
// file; a file without a usable summary (a killed recorder) with McapStreamReader, record by
// record up to where it stops. `--stream` reads a finished file with the stream reader too.
// zstd chunks are decompressed by @mcap/support's handlers (@foxglove/wasm-zstd, the WebAssembly
// build shipped in the package: nothing is fetched at run time). CDR messages are decoded from
// their ros2msg schema text by @foxglove/rosmsg + @foxglove/rosmsg2-serialization, JSON messages
// by JSON.parse.
//
// Output: {reader, indexed_error?, end, topics: {TOPIC: {count, stats?, schema_name,
// schema_encoding, message_encoding, metadata, trailing_bytes, first, last, all?}}, metadata:
// {NAME: {key: value}}, attachments: [{name, media_type, length}]}. 64-bit integers are written
// as exact JSON numbers.

import { open, readFile } from "node:fs/promises";

import { parse } from "@foxglove/rosmsg";
import { MessageReader } from "@foxglove/rosmsg2-serialization";
import { McapIndexedReader, McapStreamReader } from "@mcap/core";
import { FileHandleReadable } from "@mcap/nodejs";
import { loadDecompressHandlers } from "@mcap/support";

function usage(why) {
  process.stderr.write(`read.mjs: ${why}\nusage: node read.mjs FILE [--stream] [--all TOPIC]...\n`);
  process.exit(2);
}

const args = process.argv.slice(2);
let file;
let forceStream = false;
const all = new Set();
for (let i = 0; i < args.length; i++) {
  if (args[i] === "--stream") {
    forceStream = true;
  } else if (args[i] === "--all") {
    if (i + 1 >= args.length) usage("--all needs a topic");
    all.add(args[++i]);
  } else if (file === undefined) {
    file = args[i];
  } else {
    usage(`unexpected argument ${args[i]}`);
  }
}
if (file === undefined) usage("no file");

const text = new TextDecoder();
const decompressHandlers = await loadDecompressHandlers();

// Per channel id: its topic's entry in the output and how to decode its messages.
const channels = new Map();
const topics = {};
const metadata = {};
const attachments = [];

function addChannel(channel, schema) {
  const entry = (topics[channel.topic] ??= {
    count: 0,
    schema_name: schema?.name ?? null,
    schema_encoding: schema?.encoding ?? null,
    message_encoding: channel.messageEncoding,
    metadata: Object.fromEntries(channel.metadata),
    trailing_bytes: 0,
    first: null,
    last: null,
  });
  if (all.has(channel.topic)) entry.all ??= [];
  let decode;
  if (channel.messageEncoding === "cdr" && schema?.encoding === "ros2msg") {
    const reader = new MessageReader(parse(text.decode(schema.data), { ros2: true }));
    decode = (data) => {
      const m = reader.readMessage(data);
      // CDR ignores trailing bytes, so a layout that disagrees with the schema could go unseen.
      if (reader.lastReadHadTrailingBytes()) entry.trailing_bytes += 1;
      return m;
    };
  } else if (channel.messageEncoding === "json") {
    decode = (data) => JSON.parse(text.decode(data));
  } else {
    decode = () => null;
  }
  channels.set(channel.id, { entry, decode });
}

function addMessage(message) {
  const channel = channels.get(message.channelId);
  if (channel === undefined) throw new Error(`message on unknown channel ${message.channelId}`);
  const { entry, decode } = channel;
  const decoded = decode(message.data);
  entry.count += 1;
  entry.first ??= decoded;
  entry.last = decoded;
  entry.all?.push(decoded);
}

async function readIndexed(reader) {
  for (const channel of reader.channelsById.values()) {
    addChannel(channel, reader.schemasById.get(channel.schemaId));
  }
  for (const [id, n] of reader.statistics?.channelMessageCounts ?? []) {
    const channel = channels.get(id);
    if (channel !== undefined) channel.entry.stats = n;
  }
  for await (const message of reader.readMessages()) addMessage(message);
  for await (const m of reader.readMetadata()) metadata[m.name] = Object.fromEntries(m.metadata);
  for await (const a of reader.readAttachments()) {
    attachments.push({ name: a.name, media_type: a.mediaType, length: a.data.byteLength });
  }
  return { finished: true };
}

async function readStream() {
  const schemas = new Map();
  const reader = new McapStreamReader({ decompressHandlers });
  // Fed in pieces, as a stream arrives: a record cut off at the end is simply never returned.
  const bytes = await readFile(file);
  const piece = 1 << 16;
  for (let at = 0; at < bytes.byteLength; at += piece) {
    reader.append(bytes.subarray(at, Math.min(at + piece, bytes.byteLength)));
    for (let r; (r = reader.nextRecord()); ) {
      switch (r.type) {
        case "Schema":
          schemas.set(r.id, r);
          break;
        case "Channel":
          if (!channels.has(r.id)) addChannel(r, schemas.get(r.schemaId));
          break;
        case "Message":
          addMessage(r);
          break;
        case "Metadata":
          metadata[r.name] = Object.fromEntries(r.metadata);
          break;
        case "Attachment":
          attachments.push({ name: r.name, media_type: r.mediaType, length: r.data.byteLength });
          break;
        default:
          break;
      }
    }
  }
  return { finished: reader.done(), bytes_left: reader.bytesRemaining() };
}

const out = {};
let end;
if (forceStream) {
  out.reader = "stream";
  end = await readStream();
} else {
  const handle = await open(file, "r");
  try {
    let indexed;
    try {
      indexed = await McapIndexedReader.Initialize({
        readable: new FileHandleReadable(handle),
        decompressHandlers,
      });
    } catch (e) {
      // No footer or summary to seek by: read what is there front to back. (An error past
      // this point, in a file that has a summary, is an error.)
      out.indexed_error = String(e?.message ?? e);
    }
    if (indexed !== undefined) {
      out.reader = "indexed";
      end = await readIndexed(indexed);
    } else {
      out.reader = "stream";
      end = await readStream();
    }
  } finally {
    await handle.close();
  }
}
out.end = end;
out.topics = topics;
out.metadata = metadata;
out.attachments = attachments;

// JSON has no 64-bit integers of its own: write a BigInt's digits as a bare number.
const mark = "\u0000bigint:";
const json = JSON.stringify(out, (_, v) => (typeof v === "bigint" ? mark + v.toString() : v));
process.stdout.write(json.replace(/"\\u0000bigint:(-?\d+)"/g, "$1") + "\n");
