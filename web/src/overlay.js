// The statistics panel and the streaming settings (screen-space error, cache memory).
const CACHE_CHOICES_MB = [64, 128, 256, 512, 1024, 2048];

function formatBytes(bytes) {
  if (bytes < 1024) return `${bytes} B`;
  if (bytes < 1024 ** 2) return `${(bytes / 1024).toFixed(1)} KiB`;
  if (bytes < 1024 ** 3) return `${(bytes / 1024 ** 2).toFixed(1)} MiB`;
  return `${(bytes / 1024 ** 3).toFixed(2)} GiB`;
}

export class Overlay {
  constructor(element, { tiles, navigation }) {
    this.element = element;
    this.tiles = tiles;
    element.innerHTML = `
      <dl>
        <dt>tiles loaded</dt><dd data-stat="loaded">0</dd>
        <dt>tiles visible</dt><dd data-stat="visible">0</dd>
        <dt>tiles failed</dt><dd data-stat="failed">0</dd>
        <dt>triangles drawn</dt><dd data-stat="triangles">0</dd>
        <dt>downloaded</dt><dd data-stat="bytes">0 B</dd>
        <dt>cache</dt><dd data-stat="cached">0 B</dd>
        <dt>GPU memory</dt><dd data-stat="gpu">0 B</dd>
        <dt>frames / s</dt><dd data-stat="fps">0</dd>
      </dl>
      <label for="error-target">screen-space error: <span data-value="error-target"></span> px</label>
      <input id="error-target" type="range" min="1" max="64" step="1">
      <label for="cache-limit">memory limit (tiles + JS heap)</label>
      <select id="cache-limit">${CACHE_CHOICES_MB.map((mb) => `<option value="${mb}">${mb} MiB</option>`).join('')}</select>
      <div class="buttons"><button id="home" type="button">Home (H)</button><button id="mode" type="button"></button></div>
      <div class="help">Walk: W A S D / arrows, Q E down/up, Shift faster, mouse to look (click to capture).</div>`;

    const errorTarget = element.querySelector('#error-target');
    const errorValue = element.querySelector('[data-value="error-target"]');
    errorTarget.value = tiles.errorTarget;
    errorValue.textContent = tiles.errorTarget;
    errorTarget.addEventListener('input', () => {
      tiles.errorTarget = Number(errorTarget.value);
      errorValue.textContent = errorTarget.value;
    });

    const cacheLimit = element.querySelector('#cache-limit');
    cacheLimit.value = '512';
    const applyCacheLimit = () => {
      this.memoryLimit = Number(cacheLimit.value) * 1024 ** 2;
      this.budgetTiles(this.heapBytes ?? 0);
    };
    cacheLimit.addEventListener('change', applyCacheLimit);
    applyCacheLimit();

    const modeButton = element.querySelector('#mode');
    const showMode = (mode) => { modeButton.textContent = mode === 'orbit' ? 'Walk (F)' : 'Orbit (F)'; };
    showMode(navigation.mode);
    navigation.onModeChange = showMode;
    modeButton.addEventListener('click', () => navigation.setMode(navigation.mode === 'orbit' ? 'walk' : 'orbit'));
    element.querySelector('#home').addEventListener('click', () => navigation.goHome());

    this.cells = Object.fromEntries([...element.querySelectorAll('[data-stat]')].map((cell) => [cell.dataset.stat, cell]));
  }

  // The memory limit bounds the tiles' GPU bytes plus the page's JavaScript heap: the tile cache gets
  // what the heap leaves (at least a quarter of the limit), and evicts unused tiles beyond that.
  budgetTiles(heapBytes) {
    this.heapBytes = heapBytes;
    const bytes = Math.max(this.memoryLimit - heapBytes, this.memoryLimit / 4);
    this.tiles.lruCache.maxBytesSize = bytes;
    this.tiles.lruCache.minBytesSize = bytes * 0.75;
  }

  show(stats) {
    this.cells.loaded.textContent = stats.tilesLoaded;
    this.cells.visible.textContent = stats.tilesVisible;
    this.cells.failed.textContent = stats.tilesFailed;   // the console says which, and why
    this.cells.triangles.textContent = stats.triangles.toLocaleString('en');
    this.cells.bytes.textContent = formatBytes(stats.bytesDownloaded);
    this.cells.cached.textContent = formatBytes(stats.cachedBytes);
    this.cells.gpu.textContent = formatBytes(stats.gpuBytes);
    this.cells.fps.textContent = stats.fps.toFixed(0);
  }
}
