import assert from 'node:assert/strict';
import { before, describe, test } from 'node:test';
import { annotationPath, tilesetName } from '../src/api.js';

describe('URLs of the annotation API', () => {
  before(() => { globalThis.location = { href: 'http://127.0.0.1:8080/viewer/' }; });

  test('a tileset tessera-serve serves is named by its folder; others have no name', () => {
    assert.equal(tilesetName('/tilesets/cave%2013/tileset.json'), 'cave 13');
    assert.equal(tilesetName('http://127.0.0.1:8080/tilesets/yungang/tileset.json'), 'yungang');
    assert.equal(tilesetName('/tilesets/yungang/sub/tileset.json'), null);
    assert.equal(tilesetName('https://example.org/3dtiles/tileset.json'), null);
  });

  test('an annotation id, a URL or a bare id, becomes its API path', () => {
    assert.equal(annotationPath('http://127.0.0.1:8080/api/annotations/42'), '/api/annotations/42');
    assert.equal(annotationPath('a b'), '/api/annotations/a%20b');
  });
});
