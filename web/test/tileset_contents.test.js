import assert from 'node:assert/strict';
import { describe, test } from 'node:test';
import {
  isGltfUri, splitContents, tileContents, unsupportedRequiredExtensions, uriExtension,
} from '../src/tileset_contents.js';

describe('tileContents', () => {
  test('reads 3D Tiles 1.1 contents, the 1.0 extension (both drafts) and a single content', () => {
    const a = { uri: 'a.glb' }, b = { uri: 'b.glb' };
    assert.deepEqual(tileContents({ contents: [a, b] }), [a, b]);
    assert.deepEqual(tileContents({ extensions: { '3DTILES_multiple_contents': { contents: [a, b] } } }), [a, b]);
    assert.deepEqual(tileContents({ extensions: { '3DTILES_multiple_contents': { content: [b] } } }), [b]);
    assert.deepEqual(tileContents({ content: a }), [a]);
    assert.deepEqual(tileContents({}), []);
  });
});

describe('uriExtension and isGltfUri', () => {
  test('take the path\'s extension, without query or fragment, in lower case', () => {
    assert.equal(uriExtension('content/1/0/0.GLB?v=2#x'), 'glb');
    assert.equal(uriExtension('sub.dir/tileset.json'), 'json');
    assert.equal(uriExtension('sub.dir/tile'), '');
    assert.ok(isGltfUri('a.gltf') && isGltfUri('b.glb'));
    assert.ok(!isGltfUri('c.b3dm') && !isGltfUri('d.glb.json'));
  });
});

describe('splitContents', () => {
  test('loads the first glTF content and adds the others to it', () => {
    const b3dm = { uri: 'x.b3dm' }, first = { uri: 'a.glb' }, second = { uri: 'b.glb' };
    assert.deepEqual(splitContents([b3dm, first, second]), { primary: first, others: [b3dm, second] });
  });

  test('takes the first content when none is glTF, and gives null for none', () => {
    const p = { uri: 'p.pnts' }, q = { uri: 'q.b3dm' };
    assert.deepEqual(splitContents([p, q]), { primary: p, others: [q] });
    assert.equal(splitContents([]), null);
  });
});

describe('unsupportedRequiredExtensions', () => {
  test('lists the required extensions the viewer lacks, in order', () => {
    const tileset = { extensionsRequired: ['3DTILES_content_gltf', 'B_ext', 'A_ext'] };
    assert.deepEqual(unsupportedRequiredExtensions(tileset), ['B_ext', 'A_ext']);
    assert.deepEqual(unsupportedRequiredExtensions(tileset, ['A_ext', 'B_ext', '3DTILES_content_gltf']), []);
    assert.deepEqual(unsupportedRequiredExtensions({ extensionsUsed: ['X'] }), []);
    assert.deepEqual(unsupportedRequiredExtensions(null), []);
  });
});
