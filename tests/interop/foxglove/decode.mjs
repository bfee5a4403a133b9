// Decodes every message of an MCAP flight with Foxglove's own libraries, as the Foxglove app
// does: @mcap/core's indexed reader (zstd chunks through fzstd), each channel's ros2msg schema
// parsed by @foxglove/rosmsg, CDR read by @foxglove/rosmsg2-serialization. Prints one JSON
// object: message counts by topic, and every message of the topics asked for (--dump TOPIC).
//
//     node decode.mjs FLIGHT.mcap [--dump TOPIC]...
import { open } from "node:fs/promises";
import { McapIndexedReader } from "@mcap/core";
import { parse } from "@foxglove/rosmsg";
import { MessageReader } from "@foxglove/rosmsg2-serialization";
import { decompress } from "fzstd";

const [path, ...rest] = process.argv.slice(2);
const dump = new Set();
for (let i = 0; i < rest.length; i++) {
  if (rest[i] === "--dump") dump.add(rest[++i]);
}
const handle = await open(path, "r");
const size = (await handle.stat()).size;
const readable = {
  size: async () => BigInt(size),
  read: async (offset, length) => {
    const buffer = new Uint8Array(Number(length));
    await handle.read(buffer, 0, Number(length), Number(offset));
    return buffer;
  },
};
const reader = await McapIndexedReader.Initialize({
  readable,
  decompressHandlers: { zstd: (data, decompressedSize) => decompress(data, new Uint8Array(Number(decompressedSize))) },
});
const readers = new Map();
for (const [id, channel] of reader.channelsById) {
  const schema = reader.schemasById.get(channel.schemaId);
  if (channel.messageEncoding !== "cdr" || schema?.encoding !== "ros2msg") {
    throw new Error(`${channel.topic}: ${channel.messageEncoding} / ${schema?.encoding}`);
  }
  const definitions = parse(new TextDecoder().decode(schema.data), { ros2: true });
  readers.set(id, { topic: channel.topic, schema: schema.name, reader: new MessageReader(definitions) });
}
const counts = {};
const schemas = {};
const messages = {};
const plain = (value) =>
  JSON.parse(JSON.stringify(value, (_k, v) => (typeof v === "bigint" ? Number(v) : v instanceof Uint8Array ? v.length : v)));
for await (const message of reader.readMessages()) {
  const r = readers.get(message.channelId);
  const decoded = r.reader.readMessage(message.data);
  counts[r.topic] = (counts[r.topic] ?? 0) + 1;
  schemas[r.topic] = r.schema;
  if (dump.has(r.topic)) (messages[r.topic] ??= []).push(plain(decoded));
}
await handle.close();
process.stdout.write(JSON.stringify({ counts, schemas, messages }));
