// Small 3D Tiles 1.1 tilesets of kinds tessera-build does not write, made here for the viewer's tests:
// untextured glb contents (boxes, quads, points), binary .subtree files of implicit tiling, and
// tileset.json files that use them. Coordinates are the tileset's (z up); glb contents are written
// y up, as glTF is, and the viewer turns them back.
import { mkdirSync, writeFileSync } from 'node:fs';
import { dirname, join } from 'node:path';

const FLOAT = 5126, UNSIGNED_SHORT = 5123;
const ARRAY_BUFFER = 34962, ELEMENT_ARRAY_BUFFER = 34963;
const TRIANGLES = 4, POINTS = 0;

const pad = (length, to = 4) => Math.ceil(length / to) * to;

// A chunk padded to 4 bytes with `fill` (JSON: spaces, binary: zeros).
function padded(buffer, fill) {
  const out = Buffer.alloc(pad(buffer.length), fill);
  buffer.copy(out);
  return out;
}

// primitives: [{ positions: [x, y, z, ...] (z up), indices?: [..] (triangles; none: points),
// colour: [r, g, b] linear 0..1 }] → a glb Buffer, unlit so that the colours reach the screen as given.
export function glb(primitives) {
  const json = {
    asset: { version: '2.0', generator: 'tessera e2e tileset_writer' },
    extensionsUsed: ['KHR_materials_unlit'],
    scene: 0, scenes: [{ nodes: [0] }], nodes: [{ mesh: 0 }],
    meshes: [{ primitives: [] }], materials: [], accessors: [], bufferViews: [], buffers: [],
  };
  const chunks = [];
  let offset = 0;
  const addView = (bytes, target) => {
    json.bufferViews.push({ buffer: 0, byteOffset: offset, byteLength: bytes.length, target });
    chunks.push(padded(bytes, 0));
    offset += pad(bytes.length);
    return json.bufferViews.length - 1;
  };
  for (const { positions, indices, colour } of primitives) {
    const yUp = new Float32Array(positions.length);
    for (let i = 0; i < positions.length; i += 3) {
      yUp[i] = positions[i];
      yUp[i + 1] = positions[i + 2];
      yUp[i + 2] = -positions[i + 1];
    }
    const min = [0, 1, 2].map((axis) => Math.min(...yUp.filter((_, i) => i % 3 === axis)));
    const max = [0, 1, 2].map((axis) => Math.max(...yUp.filter((_, i) => i % 3 === axis)));
    json.accessors.push({
      bufferView: addView(Buffer.from(yUp.buffer), ARRAY_BUFFER), componentType: FLOAT,
      count: yUp.length / 3, type: 'VEC3', min, max,
    });
    const primitive = { attributes: { POSITION: json.accessors.length - 1 }, material: json.materials.length, mode: POINTS };
    if (indices) {
      json.accessors.push({
        bufferView: addView(Buffer.from(new Uint16Array(indices).buffer), ELEMENT_ARRAY_BUFFER),
        componentType: UNSIGNED_SHORT, count: indices.length, type: 'SCALAR',
      });
      primitive.indices = json.accessors.length - 1;
      primitive.mode = TRIANGLES;
    }
    json.materials.push({
      pbrMetallicRoughness: { baseColorFactor: [...colour, 1], metallicFactor: 0 },
      doubleSided: true, extensions: { KHR_materials_unlit: {} },
    });
    json.meshes[0].primitives.push(primitive);
  }
  const binary = Buffer.concat(chunks);
  json.buffers.push({ byteLength: binary.length });
  const jsonChunk = padded(Buffer.from(JSON.stringify(json)), 0x20);
  const header = Buffer.alloc(12);
  header.write('glTF', 0, 'latin1');
  header.writeUInt32LE(2, 4);
  header.writeUInt32LE(12 + 8 + jsonChunk.length + 8 + binary.length, 8);
  const chunkHeader = (length, type) => {
    const b = Buffer.alloc(8);
    b.writeUInt32LE(length, 0);
    b.write(type, 4, 'latin1');
    return b;
  };
  return Buffer.concat([header, chunkHeader(jsonChunk.length, 'JSON'), jsonChunk, chunkHeader(binary.length, 'BIN\0'), binary]);
}

// An axis-aligned box [min, max] (z up) as 12 triangles.
export function boxPrimitive(min, max, colour) {
  const positions = [];
  for (let i = 0; i < 8; i++) positions.push(i & 1 ? max[0] : min[0], i & 2 ? max[1] : min[1], i & 4 ? max[2] : min[2]);
  const faces = [[0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2], [1, 3, 7, 5]];
  const indices = faces.flatMap(([a, b, c, d]) => [a, b, c, a, c, d]);
  return { positions, indices, colour };
}

// A horizontal rectangle [x0, y0]–[x1, y1] at height z as two triangles.
export function quadPrimitive([x0, y0], [x1, y1], z, colour) {
  return { positions: [x0, y0, z, x1, y0, z, x1, y1, z, x0, y1, z], indices: [0, 1, 2, 0, 2, 3], colour };
}

// A grid of n × n points over the rectangle [x0, y0]–[x1, y1] at height z.
export function pointGridPrimitive([x0, y0], [x1, y1], z, n, colour) {
  const positions = [];
  for (let i = 0; i < n; i++) {
    for (let j = 0; j < n; j++) positions.push(x0 + ((x1 - x0) * i) / (n - 1), y0 + ((y1 - y0) * j) / (n - 1), z);
  }
  return { positions, colour };
}

// Bit i of a bitstream is bit (i % 8) of byte i / 8 (3D Tiles implicit tiling availability).
function bitstream(bits) {
  const bytes = Buffer.alloc(Math.ceil(bits.length / 8));
  bits.forEach((bit, i) => { if (bit) bytes[i >> 3] |= 1 << (i & 7); });
  return bytes;
}

// A binary .subtree: each availability is an array of 0/1 (in the subtree's level-then-Morton
// order) or a constant 0 or 1. The bitstreams go into the file's own binary chunk.
export function subtree({ tileAvailability, contentAvailability, childSubtreeAvailability }) {
  const json = { buffers: [], bufferViews: [] };
  const chunks = [];
  let offset = 0;
  const availability = (value) => {
    if (!Array.isArray(value)) return { constant: value };
    const bytes = bitstream(value);
    json.bufferViews.push({ buffer: 0, byteOffset: offset, byteLength: bytes.length });
    const aligned = Buffer.alloc(pad(bytes.length, 8));
    bytes.copy(aligned);
    chunks.push(aligned);
    offset += aligned.length;
    return { bitstream: json.bufferViews.length - 1, availableCount: value.filter(Boolean).length };
  };
  json.tileAvailability = availability(tileAvailability);
  json.contentAvailability = [availability(contentAvailability)];
  json.childSubtreeAvailability = availability(childSubtreeAvailability);
  const binary = Buffer.concat(chunks);
  if (binary.length) json.buffers.push({ byteLength: binary.length });
  else { delete json.buffers; delete json.bufferViews; }
  const text = Buffer.from(JSON.stringify(json));
  const jsonChunk = Buffer.alloc(pad(text.length, 8), 0x20);
  text.copy(jsonChunk);
  const header = Buffer.alloc(24);
  header.write('subt', 0, 'latin1');
  header.writeUInt32LE(1, 4);
  header.writeBigUInt64LE(BigInt(jsonChunk.length), 8);
  header.writeBigUInt64LE(BigInt(binary.length), 16);
  return Buffer.concat([header, jsonChunk, binary]);
}

// The Morton index of (x, y[, z]) at one level: x in bit 0, y in bit 1 (z in bit 2) of each triple.
export function morton(x, y, z = null) {
  const axes = z === null ? [x, y] : [x, y, z];
  let index = 0;
  for (let bit = 0; bit < 16; bit++) axes.forEach((value, axis) => { index |= ((value >> bit) & 1) << (bit * axes.length + axis); });
  return index;
}

export function writeFile(path, data) {
  mkdirSync(dirname(path), { recursive: true });
  writeFileSync(path, typeof data === 'string' || Buffer.isBuffer(data) ? data : JSON.stringify(data, null, 2));
}

// Writes tileset.json (an object) and its files ({ relative path: Buffer }) into dir.
export function writeTileset(dir, tileset, files = {}) {
  writeFile(join(dir, 'tileset.json'), tileset);
  for (const [path, data] of Object.entries(files)) writeFile(join(dir, path), data);
}
