// Independent MAVLink decoder (node-mavlink) used to cross-check bytes sent by
// the pymavlink-based driver. Reads raw MAVLink v1/v2 bytes on stdin, prints one
// JSON object per packet, then {"summary": {...}}.
import {
  MavLinkPacketSplitter, MavLinkPacketParser, x25crc, minimal, standard, common,
} from 'node-mavlink';

// common.REGISTRY lacks the messages of the dialects it includes, so merge them.
const REGISTRY = { ...minimal.REGISTRY, ...standard.REGISTRY, ...common.REGISTRY };
// CRC_EXTRA per msgid taken from the same classes we decode with; msgids not in
// this table are dropped by the splitter (counted as "unknown").
const MAGIC = Object.fromEntries(
  Object.entries(REGISTRY).map(([id, cls]) => [id, cls.MAGIC_NUMBER]));

// The splitter silently drops packets whose CRC fails; re-inject them into the
// same stream (keeps order) so they are printed with crc_ok false.
const splitter = new MavLinkPacketSplitter({}, {
  magicNumbers: MAGIC,
  onCrcError: (buffer) => splitter.push({ buffer, timestamp: null }),
});

// BigInt (u)int64 -> exact JSON integer (Number() would lose precision > 2^53).
const toJson = (obj) => JSON.stringify(obj, (_, v) =>
  typeof v === 'bigint' ? `__big__${v}` : v).replace(/"__big__(-?\d+)"/g, '$1');

// The splitter has no flush: a false STX in garbage near EOF would leave it
// waiting for bytes that never come, silently dropping the packets after it.
// At EOF feed zeros (no STX; 280 = longest signed v2 packet) so every pending
// candidate gets resolved (a real truncated tail then shows as bad CRC).
process.stdin.on('end', () => splitter.end(Buffer.alloc(280)));
const parser = process.stdin.pipe(splitter, { end: false }).pipe(new MavLinkPacketParser());

let packets = 0, badCrc = 0;
for await (const packet of parser) {
  const { header, buffer, protocol } = packet;
  const cls = REGISTRY[header.msgid];
  // Recompute X.25 CRC over header+payload (excl. STX) plus CRC_EXTRA, as the
  // splitter does; trim the CRC and, for signed v2 packets, the 13-byte signature.
  const trim = 2 + (packet.signature ? 13 : 0);
  const crcOk = x25crc(buffer, 1, trim, cls.MAGIC_NUMBER) === packet.crc;
  // protocol.data() zero-pads a truncated v2 payload, so trailing zero fields
  // decode as 0. Field names: f.source is the XML snake_case name (f.name is camelCase).
  const data = protocol.data(packet.payload, cls);
  const fields = Object.fromEntries(cls.FIELDS.map((f) => [f.source, data[f.name]]));
  packets++;
  if (!crcOk) badCrc++;
  console.log(toJson({
    msgid: header.msgid, name: cls.MSG_NAME, sysid: header.sysid, compid: header.compid,
    seq: header.seq, version: buffer[0] === 0xFE ? 1 : 2, crc_ok: crcOk, fields,
  }));
}
console.log(toJson({ summary: {
  packets, bad_crc: badCrc, unknown: splitter.unknownPackagesCount,
} }));
