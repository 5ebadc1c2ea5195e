#!/usr/bin/env node
// Independent validation of a minisim MCAP trace with Foxglove's own TypeScript MCAP reader.
//
//   node tests/node/validate.mjs FILE.mcap
//
// Prints one JSON line on stdout and exits 0 when the trace is fine, 1 when it is not (2 on bad
// usage). Checks, each of which can fail on its own:
//   * the file opens with McapIndexedReader (it has a summary: Foxglove and Lichtblick seek with it)
//     and has a Statistics record;
//   * every channel is `json` with a `jsonschema` schema; every schema parses, compiles with ajv,
//     and uses only what Foxglove/Lichtblick's JSON Schema parser accepts (no `$ref`, no `null`
//     type, no union `type` arrays, every property with an explicit `type`, `oneOf` only as
//     numeric `const`s with a `title`, arrays of typed items): a channel whose schema breaks these
//     is dropped by Lichtblick;
//   * every message (read in file order with McapStreamReader) is JSON (no NaN/Infinity) and
//     validates against its channel's schema, its channel appears before it in the file;
//   * log_time never decreases in file order within a channel (a trace's lanes fill chunks of
//     their own, which overlap in time), each message lies within its chunk's
//     [message_start_time, message_end_time], and every chunk agrees with its chunk index;
//   * readMessages() (the indexed path, log-time order) yields non-decreasing times and the same
//     number of messages per channel, which equals the Statistics record's counts, start and end;
//   * metadata and attachment records are readable through their indexes (attachment CRCs checked).

import { open } from "node:fs/promises";

import { McapIndexedReader, McapStreamReader } from "@mcap/core";
import { FileHandleReadable } from "@mcap/nodejs";
import { loadDecompressHandlers } from "@mcap/support";
import Ajv from "ajv";
import Ajv2019 from "ajv/dist/2019.js";
import Ajv2020 from "ajv/dist/2020.js";

const MAX_REPORTED_ERRORS = 20;
const READ_BLOCK = 4 * 1024 * 1024;

const errors = [];
let errorCount = 0;
function fail(message) {
  errorCount += 1;
  if (errors.length < MAX_REPORTED_ERRORS) {
    errors.push(message);
  }
}

// Per-kind cap so one systematic message problem cannot hide every other kind of error.
const perKind = new Map();
function failOnce(kind, message, cap = 5) {
  const seen = perKind.get(kind) ?? 0;
  perKind.set(kind, seen + 1);
  if (seen < cap) {
    fail(message);
  } else {
    errorCount += 1;
  }
}

// ---------------------------------------------------------------------------------------------
// Schemas: what Foxglove / Lichtblick's parseJsonSchema accepts (packages/mcap-support), stricter
// where older Lichtblick releases are (they ignore `oneOf`, so a `oneOf` property also needs a
// `type`).

const FIELD_TYPES = new Set(["boolean", "string", "number", "integer", "object", "array"]);
const ITEM_TYPES = new Set(["boolean", "string", "number", "integer", "object"]);

function findRefs(node, path, out) {
  if (Array.isArray(node)) {
    node.forEach((child, i) => findRefs(child, `${path}[${i}]`, out));
  } else if (node !== null && typeof node === "object") {
    for (const [key, value] of Object.entries(node)) {
      if (key === "$ref" || key === "$dynamicRef" || key === "$recursiveRef") {
        out.push(`${path}.${key}`);
      }
      findRefs(value, `${path}.${key}`, out);
    }
  }
}

function describeType(type) {
  return type === undefined ? "no type" : `type ${JSON.stringify(type)}`;
}

function lintObject(schema, where, problems) {
  if (schema === null || typeof schema !== "object" || Array.isArray(schema)) {
    problems.push(`${where}: is not a schema object`);
    return;
  }
  if (schema.type !== "object") {
    problems.push(`${where}: must have "type": "object", has ${describeType(schema.type)}`);
    return;
  }
  const props = schema.properties;
  if (props === null || typeof props !== "object" || Array.isArray(props)) {
    problems.push(`${where}: an object schema needs "properties"`);
    return;
  }
  for (const [name, field] of Object.entries(props)) {
    lintField(field, `${where}.${name}`, problems);
  }
}

function lintField(field, where, problems) {
  if (field === null || typeof field !== "object" || Array.isArray(field)) {
    problems.push(`${where}: is not a schema object`);
    return;
  }
  const type = field.type;
  if (Array.isArray(type)) {
    problems.push(`${where}: union type ${JSON.stringify(type)} is not supported`);
    return;
  }
  if (type === "null") {
    problems.push(`${where}: type "null" is not supported`);
    return;
  }
  if (type === undefined) {
    problems.push(
      Array.isArray(field.oneOf)
        ? `${where}: oneOf without an explicit "type" (add "type": "integer")`
        : `${where}: property without an explicit "type"`,
    );
    return;
  }
  if (!FIELD_TYPES.has(type)) {
    problems.push(`${where}: unsupported type ${JSON.stringify(type)}`);
    return;
  }
  for (const combinator of ["anyOf", "allOf", "not", "if"]) {
    if (field[combinator] !== undefined) {
      problems.push(`${where}: "${combinator}" is not understood by Foxglove/Lichtblick`);
    }
  }
  if (field.oneOf !== undefined) {
    const alternatives = field.oneOf;
    const ok =
      Array.isArray(alternatives) &&
      alternatives.length > 0 &&
      alternatives.every(
        (alt) =>
          alt !== null &&
          typeof alt === "object" &&
          typeof alt.const === "number" &&
          typeof alt.title === "string" &&
          alt.title.length > 0,
      );
    if (!ok) {
      problems.push(`${where}: oneOf alternatives must all be {"title": string, "const": number}`);
    } else if (type !== "integer" && type !== "number") {
      problems.push(`${where}: oneOf of numeric consts on a ${JSON.stringify(type)} property`);
    }
    return;
  }
  if (type === "string") {
    if (field.contentEncoding !== undefined && field.contentEncoding !== "base64") {
      problems.push(`${where}: unsupported contentEncoding ${JSON.stringify(field.contentEncoding)}`);
    }
  } else if (type === "object") {
    lintObject(field, where, problems);
  } else if (type === "array") {
    const items = field.items;
    if (items === null || typeof items !== "object" || Array.isArray(items)) {
      problems.push(`${where}: an array needs one "items" schema`);
      return;
    }
    if (Array.isArray(items.type) || items.type === undefined || !ITEM_TYPES.has(items.type)) {
      problems.push(`${where}[]: array items need one type of ${[...ITEM_TYPES].join("/")}, has ${describeType(items.type)}`);
      return;
    }
    if (items.type === "string" && items.contentEncoding !== undefined) {
      problems.push(`${where}[]: contentEncoding on array items is not supported`);
    } else if (items.type === "object") {
      lintObject(items, `${where}[]`, problems);
    }
  }
}

const ajvInstances = new Map();
function ajvFor(schema) {
  const dialect = typeof schema.$schema === "string" ? schema.$schema : "";
  let key = "draft-07";
  if (dialect.includes("2020-12")) {
    key = "2020-12";
  } else if (dialect.includes("2019-09")) {
    key = "2019-09";
  }
  let ajv = ajvInstances.get(key);
  if (!ajv) {
    const Klass = key === "2020-12" ? Ajv2020 : key === "2019-09" ? Ajv2019 : Ajv;
    // strict off: unknown keywords (e.g. "$comment", "title" on consts, "format") are fine.
    ajv = new Klass({ strict: false, allErrors: false, validateFormats: false, logger: false });
    ajvInstances.set(key, ajv);
  }
  return ajv;
}

// Returns a validate function or undefined (after reporting the problem).
function checkSchema(schemaRecord) {
  const label = `schema ${JSON.stringify(schemaRecord.name)} (id ${schemaRecord.id})`;
  if (schemaRecord.encoding !== "jsonschema") {
    fail(`${label}: encoding ${JSON.stringify(schemaRecord.encoding)}, expected "jsonschema"`);
    return undefined;
  }
  let schema;
  try {
    schema = JSON.parse(new TextDecoder("utf-8", { fatal: true }).decode(schemaRecord.data));
  } catch (err) {
    fail(`${label}: not valid JSON: ${err.message}`);
    return undefined;
  }
  const refs = [];
  findRefs(schema, "$", refs);
  for (const ref of refs) {
    fail(`${label}: uses ${ref}; Foxglove/Lichtblick do not resolve references`);
  }
  const problems = [];
  lintObject(schema, "$", problems);
  for (const problem of problems) {
    fail(`${label}: ${problem}`);
  }
  try {
    return ajvFor(schema).compile(schema);
  } catch (err) {
    fail(`${label}: does not compile with ajv: ${err.message}`);
    return undefined;
  }
}

// ---------------------------------------------------------------------------------------------

function bigintJson(value) {
  // JSON with bigints written as exact integer literals (ns timestamps exceed 2^53).
  const marker = "__bigint__";
  const text = JSON.stringify(value, (_key, v) => (typeof v === "bigint" ? `${marker}${v}` : v));
  return text.replace(new RegExp(`"${marker}(-?\\d+)"`, "g"), "$1");
}

async function main() {
  const path = process.argv[2];
  if (!path || process.argv.length > 3) {
    process.stderr.write("usage: node validate.mjs FILE.mcap\n");
    process.exit(2);
  }

  const result = {
    ok: false,
    file: path,
    messages: 0,
    topics: {},
    topic_schemas: {},
    schemas: [],
    errors,
    error_count: 0,
    metadata: [],
    metadata_keys: {},
    attachments: [],
    start_ns: null,
    end_ns: null,
    chunks: 0,
    compression: [],
  };

  const decompressHandlers = await loadDecompressHandlers();
  let handle;
  try {
    handle = await open(path, "r");
  } catch (err) {
    fail(`cannot open ${path}: ${err.message}`);
    return finish(result);
  }

  try {
    // --- Indexed view: summary, schemas, channels, statistics --------------------------------
    let reader;
    try {
      reader = await McapIndexedReader.Initialize({
        readable: new FileHandleReadable(handle),
        decompressHandlers,
      });
    } catch (err) {
      fail(`not a readable indexed MCAP file: ${err.message}`);
    }

    const validators = new Map(); // schema id -> validate fn | undefined
    const channelInfo = new Map(); // channel id -> {topic, schemaId}
    if (reader) {
      result.schemas = [...reader.schemasById.values()].map((s) => s.name);
      for (const schema of reader.schemasById.values()) {
        validators.set(schema.id, checkSchema(schema));
      }
      const topicsSeen = new Map();
      for (const channel of reader.channelsById.values()) {
        const label = `channel ${channel.id} ${JSON.stringify(channel.topic)}`;
        if (channel.messageEncoding !== "json") {
          fail(`${label}: messageEncoding ${JSON.stringify(channel.messageEncoding)}, expected "json"`);
        }
        if (channel.schemaId === 0) {
          fail(`${label}: has no schema`);
        } else if (!reader.schemasById.has(channel.schemaId)) {
          fail(`${label}: schema id ${channel.schemaId} is not in the summary`);
        }
        const other = topicsSeen.get(channel.topic);
        if (other !== undefined && other !== channel.schemaId) {
          fail(`${label}: topic is also on another channel with a different schema`);
        }
        topicsSeen.set(channel.topic, channel.schemaId);
        channelInfo.set(channel.id, { topic: channel.topic, schemaId: channel.schemaId });
        result.topics[channel.topic] ??= 0;
        result.topic_schemas[channel.topic] = reader.schemasById.get(channel.schemaId)?.name ?? null;
      }
      if (!reader.statistics) {
        fail("no Statistics record in the summary");
      }
      if (reader.chunkIndexes.length === 0 && (reader.statistics?.messageCount ?? 0n) > 0n) {
        fail("messages but no chunk indexes: the file cannot be read by seeking");
      }
      result.chunks = reader.chunkIndexes.length;
      result.compression = [...new Set(reader.chunkIndexes.map((c) => c.compression || "none"))];
      result.metadata = reader.metadataIndexes.map((m) => m.name);
      result.attachments = reader.attachmentIndexes.map((a) => a.name);
      for (const [i, index] of reader.chunkIndexes.entries()) {
        if (index.messageStartTime > index.messageEndTime) {
          fail(`chunk index ${i}: message_start_time > message_end_time`);
        }
      }
    }

    // --- File order: stream through every record ---------------------------------------------
    const chunkIndexesInFileOrder = reader
      ? [...reader.chunkIndexes].sort((a, b) => (a.chunkStartOffset < b.chunkStartOffset ? -1 : 1))
      : [];
    const streamCounts = new Map();
    const channelsInStream = new Map();
    const decoder = new TextDecoder("utf-8", { fatal: true });
    const previousLogTimes = new Map(); // by channel id
    let firstLogTime;
    let lastLogTime;
    let chunkNo = -1;
    let chunk; // {record, min, max, count}
    let streamMessages = 0;
    let footerSeen = false;

    const closeChunk = () => {
      if (!chunk) {
        return;
      }
      const { record, min, max, count } = chunk;
      if (count > 0 && (record.messageStartTime !== min || record.messageEndTime !== max)) {
        fail(
          `chunk ${chunkNo}: header says [${record.messageStartTime}, ${record.messageEndTime}], messages span [${min}, ${max}]`,
        );
      }
      const index = chunkIndexesInFileOrder[chunkNo];
      if (reader) {
        if (!index) {
          fail(`chunk ${chunkNo}: has no chunk index`);
        } else if (
          index.messageStartTime !== record.messageStartTime ||
          index.messageEndTime !== record.messageEndTime
        ) {
          fail(`chunk ${chunkNo}: its chunk index disagrees on its time range`);
        }
      }
      chunk = undefined;
    };

    const onMessage = (message) => {
      streamMessages += 1;
      const info = channelsInStream.get(message.channelId);
      const where = `message ${streamMessages} (channel ${message.channelId}, log_time ${message.logTime})`;
      const previousLogTime = previousLogTimes.get(message.channelId);
      if (previousLogTime !== undefined && message.logTime < previousLogTime) {
        failOnce(
          "order",
          `${where}: log_time decreases in file order on its channel (previous ${previousLogTime})`,
        );
      }
      previousLogTimes.set(message.channelId, message.logTime);
      if (firstLogTime === undefined || message.logTime < firstLogTime) firstLogTime = message.logTime;
      if (lastLogTime === undefined || message.logTime > lastLogTime) lastLogTime = message.logTime;
      if (chunk) {
        chunk.count += 1;
        if (chunk.min === undefined || message.logTime < chunk.min) chunk.min = message.logTime;
        if (chunk.max === undefined || message.logTime > chunk.max) chunk.max = message.logTime;
        if (
          message.logTime < chunk.record.messageStartTime ||
          message.logTime > chunk.record.messageEndTime
        ) {
          failOnce("chunkrange", `${where}: outside its chunk's time range`);
        }
      }
      if (!info) {
        failOnce("nochannel", `${where}: its channel is not defined before it in the file`);
        return;
      }
      streamCounts.set(message.channelId, (streamCounts.get(message.channelId) ?? 0) + 1);
      let value;
      try {
        value = JSON.parse(decoder.decode(message.data));
      } catch (err) {
        failOnce(`json:${info.topic}`, `${info.topic} ${where}: not valid JSON: ${err.message}`);
        return;
      }
      if (value === null || typeof value !== "object" || Array.isArray(value)) {
        failOnce(`root:${info.topic}`, `${info.topic} ${where}: message is not a JSON object`);
        return;
      }
      const validate = validators.get(info.schemaId);
      if (validate && !validate(value)) {
        const detail = validate.errors
          .map((e) => `${e.instancePath || "/"} ${e.message}`)
          .join("; ");
        failOnce(`schema:${info.topic}`, `${info.topic} ${where}: violates its schema: ${detail}`);
      }
    };

    try {
      const stream = new McapStreamReader({ includeChunks: true, decompressHandlers, validateCrcs: true });
      const size = (await handle.stat()).size;
      const buffer = Buffer.allocUnsafe(READ_BLOCK);
      let position = 0;
      outer: while (position < size) {
        const { bytesRead } = await handle.read(buffer, 0, READ_BLOCK, position);
        if (bytesRead === 0) break;
        position += bytesRead;
        stream.append(buffer.subarray(0, bytesRead));
        for (let record; (record = stream.nextRecord()); ) {
          switch (record.type) {
            case "Schema":
              if (!validators.has(record.id)) {
                // Only in the data section (no summary): check it here.
                validators.set(record.id, checkSchema(record));
                result.schemas.push(record.name);
              }
              break;
            case "Channel":
              channelsInStream.set(record.id, { topic: record.topic, schemaId: record.schemaId });
              if (!channelInfo.has(record.id)) {
                channelInfo.set(record.id, { topic: record.topic, schemaId: record.schemaId });
                result.topics[record.topic] ??= 0;
              }
              break;
            case "Chunk":
              closeChunk();
              chunkNo += 1;
              chunk = { record, min: undefined, max: undefined, count: 0 };
              break;
            case "Message":
              onMessage(record);
              break;
            case "MessageIndex":
            case "DataEnd":
              closeChunk();
              break;
            case "Footer":
              footerSeen = true;
              break outer;
            default:
              break;
          }
        }
      }
      closeChunk();
      if (!footerSeen) {
        fail("the file ends before its footer (truncated or still being written)");
      }
      if (reader && chunkNo + 1 !== chunkIndexesInFileOrder.length) {
        fail(`${chunkNo + 1} chunks in the data section but ${chunkIndexesInFileOrder.length} chunk indexes`);
      }
    } catch (err) {
      fail(`reading the data section in file order failed: ${err.message}`);
    }

    result.messages = streamMessages;
    result.start_ns = firstLogTime ?? null;
    result.end_ns = lastLogTime ?? null;
    for (const [channelId, count] of streamCounts) {
      const topic = channelInfo.get(channelId)?.topic ?? `#${channelId}`;
      result.topics[topic] = (result.topics[topic] ?? 0) + count;
    }

    // --- Indexed order: readMessages() in log-time order --------------------------------------
    if (reader) {
      const indexedCounts = new Map();
      let indexedTotal = 0;
      let previous;
      try {
        for await (const message of reader.readMessages({ validateCrcs: true })) {
          indexedTotal += 1;
          if (previous !== undefined && message.logTime < previous) {
            failOnce("indexedorder", `readMessages(): log_time ${message.logTime} after ${previous}`);
          }
          previous = message.logTime;
          indexedCounts.set(message.channelId, (indexedCounts.get(message.channelId) ?? 0) + 1);
        }
      } catch (err) {
        fail(`readMessages() failed: ${err.message}`);
      }
      if (indexedTotal !== streamMessages) {
        fail(`readMessages() yields ${indexedTotal} messages, the data section holds ${streamMessages}`);
      }
      for (const [channelId, count] of streamCounts) {
        if ((indexedCounts.get(channelId) ?? 0) !== count) {
          fail(`channel ${channelId}: ${indexedCounts.get(channelId) ?? 0} messages by index, ${count} in the file`);
        }
      }
      const stats = reader.statistics;
      if (stats) {
        if (stats.messageCount !== BigInt(streamMessages)) {
          fail(`Statistics message_count ${stats.messageCount}, the file holds ${streamMessages}`);
        }
        for (const [channelId, count] of stats.channelMessageCounts) {
          if (count !== BigInt(streamCounts.get(channelId) ?? 0)) {
            fail(`Statistics: channel ${channelId} count ${count}, the file holds ${streamCounts.get(channelId) ?? 0}`);
          }
        }
        for (const channelId of streamCounts.keys()) {
          if (!stats.channelMessageCounts.has(channelId)) {
            fail(`Statistics: no message count for channel ${channelId}`);
          }
        }
        if (streamMessages > 0) {
          // The minimum/maximum over the file, whatever its order.
          let min;
          let max;
          for (const index of reader.chunkIndexes) {
            if (min === undefined || index.messageStartTime < min) min = index.messageStartTime;
            if (max === undefined || index.messageEndTime > max) max = index.messageEndTime;
          }
          if (min !== undefined && (stats.messageStartTime !== min || stats.messageEndTime !== max)) {
            fail(`Statistics time range [${stats.messageStartTime}, ${stats.messageEndTime}] != chunks' [${min}, ${max}]`);
          }
        }
      }

      // --- Metadata and attachments through their indexes --------------------------------------
      try {
        for await (const record of reader.readMetadata()) {
          result.metadata_keys[record.name] = [...record.metadata.keys()];
        }
      } catch (err) {
        fail(`reading metadata failed: ${err.message}`);
      }
      try {
        let n = 0;
        for await (const _attachment of reader.readAttachments({ validateCrcs: true })) {
          n += 1;
        }
        if (n !== reader.attachmentIndexes.length) {
          fail(`${reader.attachmentIndexes.length} attachment indexes but ${n} attachments read`);
        }
      } catch (err) {
        fail(`reading attachments failed: ${err.message}`);
      }
    }
  } finally {
    await handle.close();
  }
  return finish(result);
}

function finish(result) {
  result.error_count = errorCount;
  result.ok = errorCount === 0;
  process.stdout.write(`${bigintJson(result)}\n`);
  process.exitCode = result.ok ? 0 : 1;
}

main().catch((err) => {
  process.stdout.write(
    `${JSON.stringify({ ok: false, messages: 0, topics: {}, schemas: [], errors: [`validator crashed: ${err.stack ?? err}`], metadata: [], attachments: [], start_ns: null, end_ns: null })}\n`,
  );
  process.exitCode = 1;
});
