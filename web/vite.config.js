import { defineConfig } from 'vite';

// three's DRACOLoader names its decoder files with `new URL(..., import.meta.url)`, so Vite copies them
// into dist/assets and the viewer loads them from its own server, never from a CDN.
export default defineConfig({
  // Relative asset paths: tessera-serve may mount the viewer at / or under a prefix.
  base: './',
  build: { outDir: 'dist', emptyOutDir: true, chunkSizeWarningLimit: 2000 },
});
