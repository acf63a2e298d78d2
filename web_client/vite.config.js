import { defineConfig } from 'vite';

// Static files for `deformd serve --web-root web_client/dist` (served at /). Relative asset
// paths, so the editor also works under a proxy's sub-path.
export default defineConfig({
  base: './',
  build: {
    outDir: 'dist',
    emptyOutDir: true,
    chunkSizeWarningLimit: 1000,
  },
  server: {
    // `npm run dev`: the page from Vite, the API and WebSocket from a running deformd.
    proxy: {
      '/api': process.env.DEFORMD_URL ?? 'http://127.0.0.1:8080',
      '/ws': { target: process.env.DEFORMD_URL ?? 'http://127.0.0.1:8080', ws: true },
    },
  },
});
