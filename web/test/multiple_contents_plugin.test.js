import assert from 'node:assert/strict';
import { describe, test } from 'node:test';
import { MultipleContentsPlugin } from '../src/multiple_contents_plugin.js';

// A tile as the renderer leaves it before plugins run: without `content` it counts as empty.
const emptyTile = (fields) => ({
  ...fields, internal: { hasContent: false, hasRenderableContent: false, hasUnrenderableContent: false, depthFromRenderedParent: 0 },
});

function plugin() {
  const events = [];
  const instance = new MultipleContentsPlugin();
  instance.init({ dispatchEvent: (event) => events.push(event) });
  return { instance, events };
}

describe('MultipleContentsPlugin.preprocessNode', () => {
  test('a tile with contents loads its first glTF one, keeps the others and counts as rendered', () => {
    const { instance, events } = plugin();
    const tile = emptyTile({ contents: [{ uri: 'a.b3dm' }, { uri: 'b.glb' }, { uri: 'c.glb' }] });
    instance.preprocessNode(tile);
    assert.deepEqual(tile.content, { uri: 'b.glb' });
    assert.deepEqual(instance.others.get(tile), [{ uri: 'a.b3dm' }, { uri: 'c.glb' }]);
    assert.deepEqual(tile.internal, { hasContent: true, hasRenderableContent: true, hasUnrenderableContent: false, depthFromRenderedParent: 1 });
    assert.deepEqual(events, []);
  });

  test('a tile with a content is left alone', () => {
    const { instance } = plugin();
    const tile = emptyTile({ content: { uri: 'x.glb' }, contents: [{ uri: 'y.glb' }] });
    instance.preprocessNode(tile);
    assert.deepEqual(tile.content, { uri: 'x.glb' });
    assert.equal(tile.internal.hasContent, false);
  });

  test('an implicit root takes its single content template and leaves its flags to the implicit tiling plugin', () => {
    const { instance } = plugin();
    const tile = emptyTile({ implicitTiling: {}, contents: [{ uri: 'content/{level}/{x}/{y}.glb' }] });
    instance.preprocessNode(tile);
    assert.deepEqual(tile.content, { uri: 'content/{level}/{x}/{y}.glb' });
    assert.equal(tile.internal.hasContent, false);
  });

  test('what it cannot draw is reported as the tile\'s load error, and the tile stays empty', () => {
    for (const fields of [
      { implicitTiling: {}, contents: [{ uri: 'a/{level}.glb' }, { uri: 'b/{level}.glb' }] },
      { contents: [{ uri: 'a.glb' }, { uri: 'more/tileset.json' }] },
    ]) {
      const { instance, events } = plugin();
      const tile = emptyTile(fields);
      instance.preprocessNode(tile);
      assert.equal(events.length, 1);
      assert.equal(events[0].type, 'load-error');
      assert.equal(events[0].tile, tile);
      assert.match(events[0].error.message, /not support/);
      assert.equal(tile.content, undefined);
    }
  });
});
