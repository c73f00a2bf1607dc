// Opens an MCAP with @mcap/core (the reader the Foxglove app uses): its channels, schemas
// and message count as one JSON line. node mcap_core_read.js FILE.mcap
const { McapIndexedReader } = require("@mcap/core");
const fs = require("fs");
async function main(path) {
  const fd = await fs.promises.open(path, "r");
  const readable = {
    size: async () => BigInt((await fd.stat()).size),
    read: async (offset, length) => {
      const buf = Buffer.alloc(Number(length));
      await fd.read(buf, 0, Number(length), Number(offset));
      return new Uint8Array(buf.buffer, buf.byteOffset, buf.byteLength);
    },
  };
  const reader = await McapIndexedReader.Initialize({ readable });
  const out = { channels: {}, messages: 0 };
  for (const ch of reader.channelsById.values()) {
    out.channels[ch.topic] = { encoding: ch.messageEncoding, schema: reader.schemasById.get(ch.schemaId)?.name };
  }
  for await (const m of reader.readMessages()) out.messages++;
  console.log(JSON.stringify(out));
  await fd.close();
}
main(process.argv[2]).catch((e) => { console.error(String(e)); process.exit(1); });
