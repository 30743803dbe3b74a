// A MAVLink peer that alignd's code did not write: node-mavlink encodes and
// decodes, the C++ tests compare with what alignd's parser makes of it.
//
//   node peer.mjs send PORT OUT.tlog OUT.jsonl   telemetry to 127.0.0.1:PORT over UDP,
//                                               the same packets as a .tlog, and
//                                               node-mavlink's decoding of each
//   node peer.mjs decode IN.tlog OUT.jsonl       node-mavlink's decoding of a .tlog
//   node peer.mjs crc-extra                      its CRC_EXTRA of the seven messages
//
// Each JSON line: {sysid, compid, seq, msgid, version, signed, tlogMs, fields}; tlogMs
// is the record's time stamp as node-mavlink gives it (milliseconds, floored).
import { createReadStream, writeFileSync, openSync, writeSync, closeSync } from 'node:fs';
import { createSocket } from 'node:dgram';
import { createRequire } from 'node:module';

const require = createRequire(import.meta.url);
const mavlink = require('node-mavlink');
const { MavLinkProtocolV1, MavLinkProtocolV2, MavLinkPacketSignature, MavLinkPacketSplitter,
        MavLinkPacketParser, MavLinkTLogPacketSplitter, minimal, common } = mavlink;

const REGISTRY = { ...minimal.REGISTRY, ...common.REGISTRY };
const IDS = [0, 2, 30, 33, 132, 136, 141];

function plain(data) {
  const out = {};
  for (const [k, v] of Object.entries(data)) {
    if (typeof v === 'bigint') out[k] = Number(v);
    else if (Array.isArray(v)) out[k] = v.map(Number);
    else out[k] = v;
  }
  return out;
}

function record(packet, tlogMs) {
  const clazz = REGISTRY[packet.header.msgid];
  return {
    sysid: packet.header.sysid,
    compid: packet.header.compid,
    seq: packet.header.seq,
    msgid: packet.header.msgid,
    version: packet.header.magic === 0xFD ? 2 : 1,
    signed: packet.signature !== null,
    tlogMs,
    fields: plain(packet.protocol.data(packet.payload, clazz)),
  };
}

// Decodes buffers (one packet each) with node-mavlink's protocol classes, one
// by one, and counts what its stream splitter and parser make of them all.
async function decodePackets(buffers) {
  const out = buffers
    .map((buffer) => {
      const protocol = buffer[0] === 0xFD ? new MavLinkProtocolV2() : new MavLinkProtocolV1();
      const header = protocol.header(buffer);
      const signature = buffer[0] === 0xFD ? protocol.signature(buffer, header) : null;
      return { header, protocol, payload: protocol.payload(buffer), signature };
    })
    .filter((p) => IDS.includes(p.header.msgid))
    .map((p) => record(p, null));
  const splitter = new MavLinkPacketSplitter();
  const parser = new MavLinkPacketParser();
  let streamed = 0;
  splitter.pipe(parser);
  parser.on('data', (p) => { if (IDS.includes(p.header.msgid)) ++streamed; });
  for (const b of buffers) splitter.write(b);
  splitter.end();
  await new Promise((resolve) => parser.on('end', resolve));
  return { out, streamed };
}

function telemetry() {
  const key = MavLinkPacketSignature.key('alignd test');
  const packets = [];
  let seq = 0;
  const add = (msg, { version = 2, sysid = 1, sign = false } = {}) => {
    // node-mavlink's sign() appends the signature; the flag is the protocol's.
    const protocol = version === 1 ? new MavLinkProtocolV1(sysid, 1)
      : new MavLinkProtocolV2(sysid, 1, sign ? MavLinkProtocolV2.IFLAG_SIGNED : 0);
    let buffer = protocol.serialize(msg, seq++ & 0xFF);
    if (sign) buffer = protocol.sign(buffer, 1, key, 1700000000000);
    packets.push(buffer);
  };
  const heartbeat = (autopilot) => {
    const m = new minimal.Heartbeat();
    m.type = 2; m.autopilot = autopilot; m.baseMode = 81; m.customMode = 4;
    m.systemStatus = 4; m.mavlinkVersion = 3;
    return m;
  };
  add(heartbeat(8), { sysid: 255 });  // a ground station first: not followed
  add(heartbeat(3));                  // the autopilot (ArduPilot)
  for (let i = 0; i < 200; ++i) {
    const boot = 10000 + 20 * i;
    const version = i % 4 === 3 ? 1 : 2;
    const sign = version === 2 && i % 7 === 0;
    const p = new common.GlobalPositionInt();
    p.timeBootMs = boot; p.lat = 473977418 + 37 * i; p.lon = 85455939 - 21 * i;
    p.alt = 488000 + 15 * i; p.relativeAlt = 40000 + 15 * i;
    p.vx = 1500; p.vy = -250 + i; p.vz = i % 3 === 0 ? 0 : -75; p.hdg = i % 2 ? 9000 : 0;
    add(p, { version, sign });
    const a = new common.Attitude();
    a.timeBootMs = boot + 5; a.roll = 0.05 * Math.sin(i / 10); a.pitch = -0.02;
    a.yaw = -Math.PI + 0.0314 * i; a.rollspeed = 0; a.pitchspeed = 0; a.yawspeed = i % 5 ? 0.1 : 0;
    add(a, { version, sign });
    const d = new common.DistanceSensor();
    d.timeBootMs = boot + 7; d.minDistance = 20; d.maxDistance = 4000;
    d.currentDistance = 4000 + 3 * i; d.type = 0; d.id = 1;
    d.orientation = i % 5 === 4 ? 0 : 25; d.covariance = 255;
    d.horizontalFov = 0.1; d.verticalFov = 0.1; d.quaternion = [0, 0, 0, 0]; d.signalQuality = 100;
    if (d.currentDistance > 4000) d.maxDistance = 6000;
    add(d, { version: 2, sign });
    const alt = new common.Altitude();
    alt.timeUsec = BigInt(boot) * 1000n + 9000n; alt.altitudeMonotonic = 400 + 0.015 * i;
    alt.altitudeAmsl = 488 + 0.015 * i; alt.altitudeLocal = 40 + 0.015 * i;
    alt.altitudeRelative = 40 + 0.015 * i; alt.altitudeTerrain = 39.5 + 0.01 * i;
    alt.bottomClearance = 40.1 + 0.01 * i;
    add(alt, { version });
    if (i % 10 === 0) {
      const t = new common.TerrainReport();
      t.lat = 473977418 + 37 * i; t.lon = 85455939 - 21 * i; t.spacing = 100;
      t.terrainHeight = 448.5; t.currentHeight = 39.5 + 0.01 * i; t.pending = 0; t.loaded = 504;
      add(t, { version });
    }
    if (i % 25 === 0) {
      const s = new common.SystemTime();
      s.timeUnixUsec = 1700000015000000n + BigInt(20000 * i); s.timeBootMs = boot;
      add(s, { version });
      add(heartbeat(3));
    }
    if (i % 20 === 10) {
      // A second autopilot (another system id): counted, not followed.
      add(heartbeat(12), { sysid: 2 });
      const q = new common.GlobalPositionInt();
      q.timeBootMs = 77; q.lat = 1; q.lon = 2;
      add(q, { sysid: 2 });
    }
  }
  return packets;
}

function writeTlog(path, packets, firstUtcUs) {
  const fd = openSync(path, 'w');
  packets.forEach((p, i) => {
    const stamp = Buffer.alloc(8);
    stamp.writeBigUInt64BE(BigInt(firstUtcUs + 4000 * i));
    writeSync(fd, stamp);
    writeSync(fd, p);
  });
  closeSync(fd);
}

async function send(port, tlogPath, jsonPath) {
  const packets = telemetry();
  writeTlog(tlogPath, packets, 1700000000000000);
  const { out: decoded, streamed } = await decodePackets(packets);
  writeFileSync(jsonPath, decoded.map((r) => JSON.stringify(r)).join('\n') + '\n');
  const socket = createSocket('udp4');
  // Bursts of 8 datagrams, each a packet, as a radio link delivers them.
  for (let i = 0; i < packets.length; ++i) {
    await new Promise((resolve, reject) =>
      socket.send(packets[i], port, '127.0.0.1', (e) => (e ? reject(e) : resolve())));
    if (i % 8 === 7) await new Promise((r) => setTimeout(r, 2));
  }
  socket.close();
  console.log(`sent ${packets.length} packets, ${decoded.length} of the seven messages ` +
              `(node-mavlink's stream splitter passes on ${streamed} of them)`);
}

async function decode(tlogPath, jsonPath) {
  const splitter = new MavLinkTLogPacketSplitter();
  const parser = new MavLinkPacketParser();
  const out = [];
  const counts = {};
  createReadStream(tlogPath).pipe(splitter).pipe(parser);
  parser.on('data', (p) => {
    counts[p.header.msgid] = (counts[p.header.msgid] || 0) + 1;
    if (IDS.includes(p.header.msgid)) out.push(record(p, Number(p.header.timestamp)));
  });
  await new Promise((resolve) => parser.on('end', resolve));
  writeFileSync(jsonPath, out.map((r) => JSON.stringify(r)).join('\n') + '\n');
  console.log(JSON.stringify({ valid: splitter.validPackages, invalid: splitter.invalidPackages,
                               unknown: splitter.unknownPackagesCount, messages: out.length }));
}

function crcExtra() {
  const out = {};
  for (const id of IDS) out[id] = REGISTRY[id].MAGIC_NUMBER;
  console.log(JSON.stringify(out));
}

const [mode, ...args] = process.argv.slice(2);
if (mode === 'send') await send(Number(args[0]), args[1], args[2]);
else if (mode === 'decode') await decode(args[0], args[1]);
else if (mode === 'crc-extra') crcExtra();
else { console.error('usage: peer.mjs send PORT TLOG JSONL | decode TLOG JSONL | crc-extra'); process.exit(2); }
