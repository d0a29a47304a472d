// The tiny loopback HTTP server of the three.js page scripts (three_load.mjs, three_render.mjs):
// serves PAGE at /, the GLB at /model.glb and three.js from node_modules under /three/ (never a
// CDN). Resolves to the listening server (127.0.0.1, a free port).
import { createServer } from 'node:http';
import { readFile } from 'node:fs/promises';
import path from 'node:path';
import { fileURLToPath } from 'node:url';

const HERE = path.dirname(fileURLToPath(import.meta.url));
const THREE_ROOT = path.join(HERE, 'node_modules', 'three');

export function serveThreePage(PAGE, glb) {
  const server = createServer(async (req, res) => {
    const url = new URL(req.url, 'http://127.0.0.1');
    try {
      if (url.pathname === '/' || url.pathname === '/index.html') {
        res.writeHead(200, { 'content-type': 'text/html' }).end(PAGE);
      } else if (url.pathname === '/favicon.ico') {
        res.writeHead(204).end();
      } else if (url.pathname === '/model.glb') {
        res.writeHead(200, { 'content-type': 'model/gltf-binary' }).end(glb);
      } else if (url.pathname.startsWith('/three/')) {
        const file = path.resolve(THREE_ROOT, '.' + decodeURIComponent(url.pathname.slice('/three'.length)));
        if (!file.startsWith(THREE_ROOT + path.sep) || !file.endsWith('.js')) throw new Error('outside three');
        res.writeHead(200, { 'content-type': 'text/javascript' }).end(await readFile(file));
      } else {
        res.writeHead(404).end();
      }
    } catch {
      res.writeHead(404).end();
    }
  });
  return new Promise((resolve) => server.listen(0, '127.0.0.1', () => resolve(server)));
}
