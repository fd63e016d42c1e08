// Reads an MCAP file with Foxglove's TypeScript library and prints what it saw as JSON:
// schemas (id, name, encoding, data as UTF-8), channels (id, topic, encodings, schema id),
// message counts per channel, how many message payloads parse as JSON, and metadata and
// attachment names.
//
//   node read_mcap.mjs FILE.mcap            indexed reader (rejects a truncated file)
//   node read_mcap.mjs --stream FILE.mcap   stream reader (reads up to where a file is cut)
//
// Used by tests/test_mcap_js.py to check our files against a reader we did not write.
import { open, readFile } from "node:fs/promises";
import { McapIndexedReader, McapStreamReader } from "@mcap/core";
import { FileHandleReadable } from "@mcap/nodejs";
import { loadDecompressHandlers } from "@mcap/support";

const decoder = new TextDecoder();

function schemaOut(s) {
  return { id: s.id, name: s.name, encoding: s.encoding, data: decoder.decode(s.data) };
}

function channelOut(c) {
  return {
    id: c.id,
    topic: c.topic,
    messageEncoding: c.messageEncoding,
    schemaId: c.schemaId,
  };
}

function countMessage(counts, message) {
  const id = String(message.channelId);
  counts.messages[id] = (counts.messages[id] ?? 0) + 1;
  try {
    JSON.parse(decoder.decode(message.data));
    counts.json += 1;
  } catch {
    counts.notJson += 1;
  }
}

async function indexed(path, decompressHandlers) {
  const handle = await open(path, "r");
  try {
    const reader = await McapIndexedReader.Initialize({
      readable: new FileHandleReadable(handle),
      decompressHandlers,
    });
    const counts = { messages: {}, json: 0, notJson: 0 };
    for await (const message of reader.readMessages()) {
      countMessage(counts, message);
    }
    const metadata = [];
    for await (const m of reader.readMetadata()) {
      metadata.push(m.name);
    }
    const attachments = [];
    for await (const a of reader.readAttachments()) {
      attachments.push(a.name);
    }
    return {
      reader: "indexed",
      profile: reader.header.profile,
      library: reader.header.library,
      schemas: [...reader.schemasById.values()].map(schemaOut),
      channels: [...reader.channelsById.values()].map(channelOut),
      statisticsMessageCount: Number(reader.statistics?.messageCount ?? -1n),
      ...counts,
      metadata,
      attachments,
    };
  } finally {
    await handle.close();
  }
}

async function stream(path, decompressHandlers) {
  const reader = new McapStreamReader({ decompressHandlers, validateCrcs: true });
  reader.append(await readFile(path));
  const schemas = new Map();
  const channels = new Map();
  const counts = { messages: {}, json: 0, notJson: 0 };
  let error = null;
  try {
    for (let record; (record = reader.nextRecord()); ) {
      if (record.type === "Schema") schemas.set(record.id, schemaOut(record));
      else if (record.type === "Channel") channels.set(record.id, channelOut(record));
      else if (record.type === "Message") countMessage(counts, record);
    }
  } catch (e) {
    error = String(e?.message ?? e);
  }
  return {
    reader: "stream",
    done: reader.done(),
    error,
    schemas: [...schemas.values()],
    channels: [...channels.values()],
    ...counts,
  };
}

const args = process.argv.slice(2);
const useStream = args[0] === "--stream";
const path = useStream ? args[1] : args[0];
if (!path) {
  console.error("usage: node read_mcap.mjs [--stream] FILE.mcap");
  process.exit(2);
}
const decompressHandlers = await loadDecompressHandlers();
try {
  const result = useStream
    ? await stream(path, decompressHandlers)
    : await indexed(path, decompressHandlers);
  process.stdout.write(JSON.stringify(result) + "\n");
} catch (e) {
  console.error(`read_mcap: ${path}: ${e?.message ?? e}`);
  process.exit(1);
}
