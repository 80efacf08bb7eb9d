// When the viewer's first frame counts as drawn (tile content on screen, textured or not), and when a
// tileset that loaded has turned out to draw nothing, so that the page says so instead of staying empty.

// The renderer may look idle for a frame between a tile's parse and its children's processing.
export const IDLE_BEFORE_UNDRAWABLE_MS = 1500;

export class FirstFrameWatch {
  constructor({ idleMs = IDLE_BEFORE_UNDRAWABLE_MS } = {}) {
    this.idleMs = idleMs;
    this.idleSince = null;
    this.verdict = null;
  }

  // One call per frame: `loading` while the renderer has tiles queued, downloading, parsing or
  // being processed; `drawnPrimitives` the triangles, lines and points of the frame; `contentVisible`
  // whether a visible tile has loaded content. Returns 'drawn' or 'undrawable' once, then null.
  update({ now, rootLoaded, loading, drawnPrimitives, contentVisible }) {
    if (this.verdict) return null;
    if (contentVisible && drawnPrimitives > 0) return (this.verdict = 'drawn');
    if (!rootLoaded || loading) {
      this.idleSince = null;
      return null;
    }
    this.idleSince ??= now;
    return now - this.idleSince >= this.idleMs ? (this.verdict = 'undrawable') : null;
  }
}

// failures: [{ url, message }] of the tiles that failed to load, in order.
export function undrawableMessage(tilesetUrl, failures) {
  if (failures.length === 0) return `The tileset ${tilesetUrl} loaded, but it has no content this viewer can draw.`;
  const [first] = failures;
  const more = failures.length > 1 ? ` (and ${failures.length - 1} more)` : '';
  return `The tileset ${tilesetUrl} loaded, but none of its tiles could be drawn: ${first.url}: ${first.message.replace(/\.$/, '')}${more}.`;
}
