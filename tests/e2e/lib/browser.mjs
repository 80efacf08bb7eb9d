// Headless Chromium for browser tests: Debian's /usr/bin/chromium driven by playwright-core (no browser
// download), a dependency-free PNG decoder to look at what the page really drew, and the tessera-build /
// tessera-serve plumbing the viewer tests share.
import assert from 'node:assert/strict';
import { execFileSync, spawn } from 'node:child_process';
import { existsSync, mkdirSync, readdirSync, rmSync, statSync } from 'node:fs';
import { mkdtemp, rm } from 'node:fs/promises';
import { tmpdir } from 'node:os';
import { join } from 'node:path';
import { inflateSync } from 'node:zlib';
import { chromium } from 'playwright-core';

export const CHROMIUM_PATH = process.env.TESSERA_CHROMIUM || '/usr/bin/chromium';

// Without the background-networking flags Chromium keeps dialling out of a closed network; SwiftShader
// gives WebGL 2 without a GPU.
const CHROMIUM_ARGS = [
  '--no-sandbox', '--disable-gpu', '--disable-background-networking', '--disable-component-update',
  '--disable-sync', '--no-first-run', '--disable-quic', '--enable-unsafe-swiftshader',
  '--use-gl=angle', '--use-angle=swiftshader',
];

// Returns { context, openPage(), close }; a fresh user-data-dir per launch.
export async function launchBrowser({ width = 800, height = 600 } = {}) {
  const userDataDir = await mkdtemp(join(tmpdir(), 'tessera-chromium-'));
  const context = await chromium.launchPersistentContext(userDataDir, {
    executablePath: CHROMIUM_PATH,
    headless: true,
    args: CHROMIUM_ARGS,
    viewport: { width, height },
  });
  const close = async () => {
    await context.close();
    await rm(userDataDir, { recursive: true, force: true });
  };
  return { context, openPage: () => openPage(context), close };
}

// A new page whose console errors and uncaught exceptions are collected in `errors`
// (every console line, of any type, in `messages`).
export async function openPage(context) {
  const page = await context.newPage();
  const errors = [];
  const messages = [];
  page.on('console', (message) => {
    messages.push(`${message.type()}: ${message.text()}`);
    // A server without GET /api/me answers 404 there; the viewer then falls back to guessing the role.
    const fromMissingMe = /status of 404/.test(message.text()) && /\/api\/me$/.test(message.location()?.url ?? '');
    if (message.type() === 'error' && !fromMissingMe) errors.push(`console: ${message.text()}`);
  });
  page.on('pageerror', (error) => errors.push(`exception: ${error.message}`));
  return { page, errors, messages };
}

// Decodes an 8-bit, non-interlaced greyscale/RGB/RGBA PNG (what Chromium's screenshots are).
export function decodePng(buffer) {
  if (buffer.readUInt32BE(0) !== 0x89504e47) throw new Error('decodePng: not a PNG');
  let width = 0, height = 0, colourType = 0;
  const idat = [];
  for (let offset = 8; offset < buffer.length;) {
    const length = buffer.readUInt32BE(offset);
    const type = buffer.toString('latin1', offset + 4, offset + 8);
    const data = buffer.subarray(offset + 8, offset + 8 + length);
    if (type === 'IHDR') {
      width = data.readUInt32BE(0);
      height = data.readUInt32BE(4);
      colourType = data[9];
      if (data[8] !== 8 || data[12] !== 0) throw new Error('decodePng: only 8-bit non-interlaced PNGs');
    } else if (type === 'IDAT') idat.push(data);
    else if (type === 'IEND') break;
    offset += 12 + length;
  }
  const channels = { 0: 1, 2: 3, 4: 2, 6: 4 }[colourType];
  if (!channels) throw new Error(`decodePng: unsupported colour type ${colourType}`);
  const raw = inflateSync(Buffer.concat(idat));
  const stride = width * channels;
  const pixels = Buffer.alloc(stride * height);
  for (let y = 0; y < height; y++) {
    const filter = raw[y * (stride + 1)];
    const line = raw.subarray(y * (stride + 1) + 1, (y + 1) * (stride + 1));
    const out = pixels.subarray(y * stride, (y + 1) * stride);
    const prev = y > 0 ? pixels.subarray((y - 1) * stride, y * stride) : Buffer.alloc(stride);
    for (let i = 0; i < stride; i++) {
      const a = i >= channels ? out[i - channels] : 0;
      const b = prev[i];
      const c = i >= channels ? prev[i - channels] : 0;
      let predictor = 0;
      if (filter === 1) predictor = a;
      else if (filter === 2) predictor = b;
      else if (filter === 3) predictor = (a + b) >> 1;
      else if (filter === 4) {
        const p = a + b - c, pa = Math.abs(p - a), pb = Math.abs(p - b), pc = Math.abs(p - c);
        predictor = pa <= pb && pa <= pc ? a : pb <= pc ? b : c;
      }
      out[i] = (line[i] + predictor) & 0xff;
    }
  }
  return { width, height, channels, pixels };
}

// Colour statistics of an image over the pixels that differ from `background` [r,g,b] (all pixels
// without one): their share of the image, their distinct colours (5 bits per channel) and the
// standard deviation of their luminance. A flat-shaded or cleared frame has few colours.
export function colourStatistics({ width, height, channels, pixels }, background = null) {
  const colours = new Set();
  let foreground = 0, sum = 0, sumSquares = 0;
  for (let i = 0; i < width * height; i++) {
    const p = i * channels;
    const [r, g, b] = channels >= 3 ? [pixels[p], pixels[p + 1], pixels[p + 2]] : [pixels[p], pixels[p], pixels[p]];
    if (background && Math.abs(r - background[0]) + Math.abs(g - background[1]) + Math.abs(b - background[2]) <= 6) continue;
    colours.add(((r >> 3) << 10) | ((g >> 3) << 5) | (b >> 3));
    const luminance = 0.2126 * r + 0.7152 * g + 0.0722 * b;
    foreground++;
    sum += luminance;
    sumSquares += luminance * luminance;
  }
  const mean = foreground ? sum / foreground : 0;
  return {
    distinctColours: colours.size,
    foregroundFraction: foreground / (width * height),
    luminanceStdDev: foreground ? Math.sqrt(Math.max(0, sumSquares / foreground - mean * mean)) : 0,
  };
}

export const READY_TIMEOUT_MS = 240000;   // software WebGL on two cores is slow

export function requiredEnv(name) {
  const value = process.env[name];
  assert.ok(value, `${name} is not set: run this test through ctest (tests/CMakeLists.txt sets it)`);
  return value;
}

export function newestMtime(paths) {
  let newest = 0;
  for (const path of paths) {
    if (!existsSync(path)) continue;
    const info = statSync(path);
    newest = Math.max(newest, info.isDirectory()
      ? newestMtime(readdirSync(path).map((name) => join(path, name))) : info.mtimeMs);
  }
  return newest;
}

// web/dist is a build product: (re)build it when it is missing or older than its sources.
export function ensureViewerBuilt(webDir) {
  const built = join(webDir, 'dist', 'index.html');
  const sources = ['src', 'index.html', 'vite.config.js', 'package-lock.json'].map((p) => join(webDir, p));
  if (existsSync(built) && statSync(built).mtimeMs >= newestMtime(sources)) return;
  // node_modules older than the lock file (a dependency was added): install again, as scripts/setup.sh does.
  const installed = join(webDir, 'node_modules', '.package-lock.json');
  if (!existsSync(installed) || statSync(installed).mtimeMs < statSync(join(webDir, 'package-lock.json')).mtimeMs) {
    execFileSync('npm', ['ci', '--no-audit', '--no-fund'], { cwd: webDir, stdio: 'inherit' });
  }
  execFileSync('npm', ['run', 'build'], { cwd: webDir, stdio: 'inherit' });
}

export function run(program, args) {
  try {
    execFileSync(program, args, { stdio: ['ignore', 'pipe', 'pipe'], timeout: 300000 });
  } catch (error) {
    throw new Error(`${program} ${args.join(' ')} failed:\n${error.stdout}\n${error.stderr}`);
  }
}

// Starts tessera-serve on an ephemeral port; resolves with its base URL once it says it listens.
export function startServer(serve, args) {
  const child = spawn(serve, args, { stdio: ['ignore', 'pipe', 'pipe'] });
  let output = '';
  const base = new Promise((resolve, reject) => {
    const timer = setTimeout(() => reject(new Error(`tessera-serve did not start in 30 s:\n${output}`)), 30000);
    const onData = (chunk) => {
      output += chunk;
      const match = output.match(/tessera-serve listening on (http:\/\/\S+?)\/?(\s|$)/);
      if (match) {
        clearTimeout(timer);
        resolve(match[1].replace('0.0.0.0', '127.0.0.1'));
      }
    };
    child.stdout.on('data', onData);
    child.stderr.on('data', (chunk) => { output += chunk; });
    child.on('exit', (code) => { clearTimeout(timer); reject(new Error(`tessera-serve exited (${code}):\n${output}`)); });
  });
  return { child, base };
}

// The set-up the browser tests share: a generated cave of `triangles` built into
// <work>/tilesets/cave (`buildArgs` added), served with the viewer by a real tessera-serve, and a
// headless browser. `prepare(site)` runs before the server starts (more tilesets, token files) and
// returns extra server arguments. Resolves with { work, cave, tilesetDir, server, base, browser,
// close() }.
export async function startCaveSite({ name, triangles, buildArgs = [], prepare = () => [], viewport }) {
  const build = requiredEnv('TESSERA_BUILD');
  const serve = requiredEnv('TESSERA_SERVE');
  const webDir = join(requiredEnv('TESSERA_SOURCE_DIR'), 'web');
  assert.ok(existsSync(build), `tessera-build not found at ${build}`);
  assert.ok(existsSync(serve), `tessera-serve not found at ${serve}`);
  ensureViewerBuilt(webDir);
  const work = join(requiredEnv('TESSERA_WORK_DIR'), name);
  rmSync(work, { recursive: true, force: true });
  mkdirSync(work, { recursive: true });
  const cave = join(work, 'cave-source');
  const tilesetDir = join(work, 'tilesets', 'cave');
  run(build, ['sample', '--triangles', String(triangles), '-o', cave]);
  run(build, [join(cave, 'cave.obj'), ...buildArgs, '-o', tilesetDir]);
  assert.ok(existsSync(join(tilesetDir, 'tileset.json')), 'tessera-build wrote no tileset.json');
  const site = { build, serve, webDir, work, cave, tilesetDir };
  const extra = (await prepare(site)) ?? [];
  site.server = startServer(serve, ['--tilesets', join(work, 'tilesets'), '--db', join(work, 'annotations.db'),
    '--port', '0', '--web', join(webDir, 'dist'), ...extra]);
  site.base = await site.server.base;
  site.browser = await launchBrowser(viewport);
  site.close = async () => {
    if (site.browser) await site.browser.close();
    site.server.child.kill('SIGTERM');
  };
  return site;
}

export async function waitForReady(page, timeout = READY_TIMEOUT_MS) {
  return page.evaluate((ms) => Promise.race([
    window.tessera.ready,
    new Promise((_, reject) => setTimeout(() => reject(new Error(`no tile drawn in ${ms} ms`)), ms)),
  ]), timeout);
}

// Waits until the renderer has nothing queued, downloading or parsing (the view has refined).
export async function waitForIdle(page, timeout = 120000) {
  await page.waitForFunction(() => {
    const s = window.tessera.tiles.stats;
    return s.queued === 0 && s.downloading === 0 && s.parsing === 0;
  }, null, { timeout, polling: 250 });
  await page.waitForTimeout(500);   // a few more frames so the last tiles are drawn
}
