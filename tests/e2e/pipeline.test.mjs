// End to end: generate a cave, build it with tessera-build, serve it with tessera-serve, fetch
// tileset.json and every glb over real HTTP, validate each glb with the Khronos glTF validator and
// the tileset with the 3D Tiles structure checks.
import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import { spawnSync } from 'node:child_process';
import fs from 'node:fs';
import path from 'node:path';
import validator from 'gltf-validator';
import { startServer } from './lib/browser.mjs';

const BUILD = process.env.TESSERA_BUILD;
const SERVE = process.env.TESSERA_SERVE;
const WORK = path.join(process.env.TESSERA_WORK_DIR ?? '/tmp/tessera-e2e', 'pipeline');
const SHARED = path.resolve(process.env.TESSERA_SOURCE_DIR ?? '..', '..', 'shared', 'data', 'bali-mask');

function run(exe, args) {
  const r = spawnSync(exe, args, { encoding: 'utf8' });
  return { code: r.status, out: r.stdout, err: r.stderr };
}

function contentUris(tile, out = []) {
  if (tile.content?.uri) out.push(tile.content.uri);
  for (const c of tile.children ?? []) contentUris(c, out);
  return out;
}

function depth(tile) {
  return 1 + Math.max(0, ...(tile.children ?? []).map(depth));
}

let server;
const tilesets = path.join(WORK, 'tilesets');

before(() => {
  assert.ok(BUILD && fs.existsSync(BUILD), 'TESSERA_BUILD must name the built tessera-build');
  assert.ok(SERVE && fs.existsSync(SERVE), 'TESSERA_SERVE must name the built tessera-serve');
  fs.rmSync(WORK, { recursive: true, force: true });
  fs.mkdirSync(WORK, { recursive: true });
});

after(() => server?.child.kill());

test('a generated cave with several textures builds into a valid tileset of at least three levels', async () => {
  const cave = path.join(WORK, 'cave');
  let r = run(BUILD, ['sample', '--triangles', '120000', '--atlases', '3', '--texture-size', '1024', '--seed', '7', '-o', cave]);
  assert.equal(r.code, 0, r.err);
  const textures = fs.readdirSync(cave).filter((f) => f.endsWith('.jpg'));
  assert.equal(textures.length, 3);

  r = run(BUILD, [path.join(cave, 'cave.obj'), '-o', path.join(tilesets, 'cave'), '--tile-triangles', '8000', '--quiet']);
  assert.equal(r.code, 0, r.err);
  const tilesetFile = path.join(tilesets, 'cave', 'tileset.json');
  const tileset = JSON.parse(fs.readFileSync(tilesetFile, 'utf8'));
  assert.equal(tileset.asset.version, '1.1');
  assert.equal(tileset.root.refine, 'REPLACE');
  assert.ok(depth(tileset.root) >= 3, `expected at least 3 levels, got ${depth(tileset.root)}`);

  r = run(BUILD, ['check', '--tessera', tilesetFile]);
  assert.equal(r.code, 0, `3D Tiles structure check failed:\n${r.out}`);

  const report = JSON.parse(fs.readFileSync(path.join(tilesets, 'cave', 'build-report.json'), 'utf8'));
  assert.equal(report.input.triangles, report.levels.at(-1).triangles, 'leaves keep every input triangle');
  assert.ok(report.input.textures === 3);
  for (const level of report.levels.slice(0, -1)) {
    assert.ok(level.geometric_error_min > 0, `inner level ${level.depth} has a measured error`);
    assert.ok(level.triangles < report.input.triangles);
  }
  assert.ok(report.levels[0].triangles <= 8000 * 1.1, 'the root is small');
  for (const stage of report.stages) assert.ok(stage.wall_s >= 0 && stage.peak_rss_mb > 0);
});

test('the tileset streams through tessera-serve and every glb passes the Khronos validator', async () => {
  server = startServer(SERVE, ['--tilesets', tilesets, '--db', path.join(WORK, 'tessera.sqlite'), '--port', '0', '--quiet']);
  const base = `${await server.base}/tilesets/cave`;
  let res = await fetch(`${base}/tileset.json`);
  assert.equal(res.status, 200);
  assert.match(res.headers.get('content-type'), /application\/json/);
  const etag = res.headers.get('etag');
  assert.ok(etag);
  const tileset = await res.json();
  res = await fetch(`${base}/tileset.json`, { headers: { 'If-None-Match': etag } });
  assert.equal(res.status, 304);

  const uris = contentUris(tileset.root);
  assert.ok(uris.length >= 21);
  let errors = 0, warnings = 0;
  for (const uri of uris) {
    res = await fetch(`${base}/${uri}`);
    assert.equal(res.status, 200, uri);
    assert.equal(res.headers.get('content-type'), 'model/gltf-binary');
    const bytes = new Uint8Array(await res.arrayBuffer());
    const report = await validator.validateBytes(bytes, { uri, maxIssues: 50 });
    if (report.issues.numErrors) console.error(uri, JSON.stringify(report.issues.messages.slice(0, 5)));
    errors += report.issues.numErrors;
    warnings += report.issues.numWarnings;
    assert.ok(report.info.extensionsUsed.includes('KHR_draco_mesh_compression'));
    assert.ok(report.info.extensionsUsed.includes('KHR_materials_unlit'));
  }
  assert.equal(errors, 0, 'Khronos glTF validator errors');
  console.log(`validated ${uris.length} glb: ${errors} errors, ${warnings} warnings`);

  res = await fetch(`${base}/${uris[0]}`, { headers: { Range: 'bytes=0-3' } });
  assert.equal(res.status, 206);
  assert.equal(Buffer.from(await res.arrayBuffer()).toString('latin1'), 'glTF');
});

test('the same cave built out of core (buckets on disk) has the same levels and validates', async () => {
  const cave = path.join(WORK, 'cave');
  const out = path.join(tilesets, 'cave-buckets');
  const temp = path.join(WORK, 'temp');
  fs.mkdirSync(temp, { recursive: true });
  const r = run(BUILD, [path.join(cave, 'cave.obj'), '-o', out, '--tile-triangles', '8000', '--quiet',
    '--memory-limit', '16M', '--temp-dir', temp]);
  assert.equal(r.code, 0, r.err);
  assert.equal(run(BUILD, ['check', '--tessera', path.join(out, 'tileset.json')]).code, 0);
  const report = JSON.parse(fs.readFileSync(path.join(out, 'build-report.json'), 'utf8'));
  const single = JSON.parse(fs.readFileSync(path.join(tilesets, 'cave', 'build-report.json'), 'utf8'));
  assert.equal(report.out_of_core, true);
  const buckets = report.stages.find((s) => s.name === 'buckets').buckets;
  assert.ok(buckets.count >= 4, JSON.stringify(buckets));
  assert.deepEqual(fs.readdirSync(temp), [], 'bucket files are removed');
  assert.equal(report.levels.length, single.levels.length);
  assert.equal(report.levels.at(-1).triangles, single.input.triangles);
  for (const [i, level] of report.levels.entries()) {
    const ratio = level.triangles / single.levels[i].triangles;
    assert.ok(ratio > 0.95 && ratio < 1.05, `depth ${level.depth}: ${level.triangles} vs ${single.levels[i].triangles}`);
  }
  const tileset = JSON.parse(fs.readFileSync(path.join(out, 'tileset.json'), 'utf8'));
  let errors = 0;
  for (const uri of contentUris(tileset.root)) {
    const v = await validator.validateBytes(new Uint8Array(fs.readFileSync(path.join(out, uri))), { uri, maxIssues: 20 });
    if (v.issues.numErrors) console.error(uri, JSON.stringify(v.issues.messages.slice(0, 5)));
    errors += v.issues.numErrors;
  }
  assert.equal(errors, 0, 'Khronos glTF validator errors');
});

test('bad input gives a clear error and leaves no tileset behind', () => {
  const bad = path.join(WORK, 'bad');
  fs.mkdirSync(bad, { recursive: true });
  const cases = {
    'nan.obj': ['v 0 0 0\nv 1 0 0\nv nan 1 0\nf 1 2 3\n', /nan\.obj:3/],
    'range.obj': ['v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n', /range\.obj:4/],
    'missing.obj': [null, /missing\.obj/],
    'truncated.ply': ['ply\nformat binary_little_endian 1.0\nelement vertex 100\nproperty float x\nproperty float y\nproperty float z\nend_header\n\0\0\0\0', /truncated\.ply/],
  };
  for (const [name, [text, pattern]] of Object.entries(cases)) {
    if (text !== null) fs.writeFileSync(path.join(bad, name), text);
    const out = path.join(tilesets, `bad-${name}`);
    const r = run(BUILD, [path.join(bad, name), '-o', out, '--quiet']);
    assert.notEqual(r.code, 0, `${name} must fail`);
    assert.match(r.err, pattern, `${name}: ${r.err}`);
    assert.ok(!fs.existsSync(out), `${name}: no output folder`);
    assert.deepEqual(fs.readdirSync(tilesets).filter((f) => f.includes('partial')), []);
  }
});

test('tiny hostile files are input errors (exit 2) naming the file, within a second', () => {
  const bad = path.join(WORK, 'hostile');
  fs.mkdirSync(bad, { recursive: true });
  const quad = 'v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 0 1\n';
  // Each node lists the next twice, 40 levels deep: 2^40 paths to the mesh.
  const b64 = Buffer.concat([Buffer.from(new Float32Array([0, 0, 0, 1, 0, 0, 0, 1, 0]).buffer), Buffer.from(new Uint16Array([0, 1, 2, 0]).buffer)]).toString('base64');
  const twice = {
    asset: { version: '2.0' }, scene: 0, scenes: [{ nodes: [0] }],
    nodes: [...Array.from({ length: 40 }, (_, i) => ({ children: [i + 1, i + 1] })), { mesh: 0 }],
    meshes: [{ primitives: [{ attributes: { POSITION: 0 }, indices: 1 }] }],
    accessors: [{ bufferView: 0, componentType: 5126, count: 3, type: 'VEC3', min: [0, 0, 0], max: [1, 1, 0] },
      { bufferView: 1, componentType: 5123, count: 3, type: 'SCALAR' }],
    bufferViews: [{ buffer: 0, byteOffset: 0, byteLength: 36 }, { buffer: 0, byteOffset: 36, byteLength: 6 }],
    buffers: [{ byteLength: 44, uri: `data:application/octet-stream;base64,${b64}` }],
  };
  const cases = {
    'junk.ply': ['ply\nformat ascii 1.0\nelement junk 18446744073709551615\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n', /junk\.ply:10: element junk declares/],
    'twice.gltf': [JSON.stringify(twice), /twice\.gltf: node 1 is a child of node 0 and again of node 0/],
    'zero.obj': [`mtllib zero.mtl\n${quad}usemtl m\nf 1/1 2/2 3/3\n`, /zero\.mtl:2: texture '\/dev\/zero' not a regular file/],
    'random.obj': [`mtllib random.mtl\n${quad}usemtl m\nf 1/1 2/2 3/3\n`, /random\.mtl:2: texture '\/dev\/urandom' not a regular file/],
    'huge.obj': ['v 0 0 0\nv 1e300 0 0\nv 0 1 0\nf 1 2 3\n', /huge\.obj:2: coordinate 1e\+300 is beyond/],
    'flat.obj': ['v 0 0 0\nv 0 0 0\nv 1 0 0\nf 1 2 3\nf 1 1 3\n', /flat\.obj: all 2 faces are degenerate/],
  };
  fs.writeFileSync(path.join(bad, 'zero.mtl'), 'newmtl m\nmap_Kd /dev/zero\n');
  fs.writeFileSync(path.join(bad, 'random.mtl'), 'newmtl m\nmap_Kd /dev/urandom\n');
  for (const [name, [text, pattern]] of Object.entries(cases)) {
    fs.writeFileSync(path.join(bad, name), text);
    const out = path.join(tilesets, `hostile-${name}`);
    const start = Date.now();
    const r = spawnSync(BUILD, [path.join(bad, name), '-o', out, '--quiet'], { encoding: 'utf8', timeout: 10000 });
    const seconds = (Date.now() - start) / 1000;
    assert.equal(r.status, 2, `${name}: exit ${r.status} (${r.signal ?? ''}) after ${seconds} s: ${r.stderr}`);
    assert.match(r.stderr, pattern, name);
    assert.ok(seconds < 1, `${name}: ${seconds} s`);
    assert.ok(!fs.existsSync(out), `${name}: no output folder`);
  }
});

test('the real photogrammetry scan (glTF) builds and validates', { skip: !fs.existsSync(SHARED) && 'shared/data/bali-mask is absent' }, async () => {
  const gltf = fs.readdirSync(SHARED).find((f) => f.endsWith('.gltf'));
  const out = path.join(tilesets, 'mask');
  const r = run(BUILD, [path.join(SHARED, gltf), '-o', out, '--tile-triangles', '10000', '--quiet']);
  assert.equal(r.code, 0, r.err);
  assert.equal(run(BUILD, ['check', '--tessera', path.join(out, 'tileset.json')]).code, 0);
  const tileset = JSON.parse(fs.readFileSync(path.join(out, 'tileset.json'), 'utf8'));
  assert.ok(depth(tileset.root) >= 3);
  for (const uri of contentUris(tileset.root)) {
    const report = await validator.validateBytes(new Uint8Array(fs.readFileSync(path.join(out, uri))), { uri });
    assert.equal(report.issues.numErrors, 0, uri);
  }
});
