import assert from 'node:assert/strict';
import { describe, test } from 'node:test';
import { FirstFrameWatch, undrawableMessage } from '../src/first_frame.js';

const frame = (fields) => ({ now: 0, rootLoaded: true, loading: false, drawnPrimitives: 0, contentVisible: false, ...fields });

describe('FirstFrameWatch', () => {
  test('a frame that draws visible content is the first frame, textured or not, once', () => {
    const watch = new FirstFrameWatch({ idleMs: 100 });
    assert.equal(watch.update(frame({ now: 0, loading: true })), null);
    assert.equal(watch.update(frame({ now: 10, loading: true, contentVisible: true })), null, 'nothing drawn yet');
    assert.equal(watch.update(frame({ now: 20, loading: true, contentVisible: true, drawnPrimitives: 12 })), 'drawn');
    assert.equal(watch.update(frame({ now: 30, contentVisible: true, drawnPrimitives: 12 })), null);
  });

  test('points alone count as drawn', () => {
    const watch = new FirstFrameWatch({ idleMs: 100 });
    assert.equal(watch.update(frame({ contentVisible: true, drawnPrimitives: 1 })), 'drawn');
  });

  test('undrawable once the renderer stays idle with nothing drawn, and loading restarts the wait', () => {
    const watch = new FirstFrameWatch({ idleMs: 100 });
    assert.equal(watch.update(frame({ now: 0, rootLoaded: false })), null, 'the root tileset has not loaded');
    assert.equal(watch.update(frame({ now: 500 })), null, 'idle starts');
    assert.equal(watch.update(frame({ now: 590 })), null);
    assert.equal(watch.update(frame({ now: 595, loading: true })), null, 'a tile started loading');
    assert.equal(watch.update(frame({ now: 600 })), null, 'idle again from here');
    assert.equal(watch.update(frame({ now: 699 })), null);
    assert.equal(watch.update(frame({ now: 700 })), 'undrawable');
    assert.equal(watch.update(frame({ now: 800, contentVisible: true, drawnPrimitives: 3 })), null, 'the verdict is given once');
  });
});

describe('undrawableMessage', () => {
  test('names the tileset and the first failed tile, counting the others', () => {
    assert.equal(undrawableMessage('/t/tileset.json', []), 'The tileset /t/tileset.json loaded, but it has no content this viewer can draw.');
    const failures = [{ url: '/t/a.bin', message: 'Content type "bin" not supported.' }, { url: '/t/b.bin', message: 'x' }];
    assert.equal(undrawableMessage('/t/tileset.json', failures),
      'The tileset /t/tileset.json loaded, but none of its tiles could be drawn: /t/a.bin: Content type "bin" not supported (and 1 more).');
  });
});
