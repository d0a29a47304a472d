// Loads a GLB with three.js GLTFLoader in a real headless Chromium page (playwright-core driving
// the system Chromium; no browser download, no CDN: three.js is served from node_modules by a tiny
// HTTP server bound to 127.0.0.1). Prints a JSON report on stdout:
//   {"ok", "nodeNames", "meshCount", "meshes": [{name, vertices, triangles, maps}], "textures",
//    "cameraCount", "box": {min, max}}
// Exit status: 0 when the loader parsed the file and every mesh has geometry, 1 otherwise,
// 2 on usage / browser failure.
// Usage: node tests/js/three_load.mjs FILE.glb     (env CHROMIUM overrides /usr/bin/chromium)
import { readFile } from 'node:fs/promises';
import { chromium } from 'playwright-core';
import { serveThreePage } from './three_server.mjs';

const TIMEOUT_MS = 60_000;

const PAGE = `<!doctype html>
<html><head><meta charset="utf-8"><title>three_load</title>
<script type="importmap">
{"imports": {"three": "/three/build/three.module.js", "three/addons/": "/three/examples/jsm/"}}
</script></head>
<body><script type="module">
import * as THREE from 'three';
import { GLTFLoader } from 'three/addons/loaders/GLTFLoader.js';
const MAPS = ['map', 'metalnessMap', 'roughnessMap', 'normalMap'];
try {
  const bytes = await (await fetch('/model.glb')).arrayBuffer();
  const gltf = await new GLTFLoader().parseAsync(bytes, '/');
  const nodeNames = [];
  const meshes = [];
  const textures = {};
  gltf.scene.updateMatrixWorld(true);
  gltf.scene.traverse((o) => {
    if (o !== gltf.scene && o.name) nodeNames.push(o.name);
    if (!o.isMesh) return;
    const g = o.geometry;
    const maps = {};
    for (const k of MAPS) {
      const t = o.material[k];
      if (t && t.image) {
        maps[k] = [t.image.width, t.image.height];
        textures[t.uuid] = [t.image.width, t.image.height];
      }
    }
    meshes.push({
      name: o.name,
      vertices: g.attributes.position ? g.attributes.position.count : 0,
      triangles: g.index ? g.index.count / 3 : (g.attributes.position ? g.attributes.position.count / 3 : 0),
      attributes: Object.keys(g.attributes).sort(),
      material: o.material.type,
      colorSpace: o.material.map ? o.material.map.colorSpace : null,
      maps,
    });
  });
  const box = new THREE.Box3().setFromObject(gltf.scene);
  window.__result = {
    ok: true,
    nodeNames,
    meshCount: meshes.length,
    meshes,
    textureCount: Object.keys(textures).length,
    cameraCount: gltf.cameras.length,
    box: { min: box.min.toArray(), max: box.max.toArray() },
  };
} catch (e) {
  window.__result = { ok: false, error: String(e && e.stack ? e.stack : e) };
}
</script></body></html>`;


async function main() {
  const file = process.argv[2];
  if (!file) {
    console.error('usage: node three_load.mjs FILE.glb');
    return 2;
  }
  const glb = await readFile(file);
  const server = await serveThreePage(PAGE, glb);
  // playwright-core gives the browser its own temporary profile (--user-data-dir) and removes it.
  let browser;
  try {
    browser = await chromium.launch({
      executablePath: process.env.CHROMIUM || '/usr/bin/chromium',
      headless: true,
      args: [
        '--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run',
        '--disable-background-networking', '--disable-component-update', '--disable-sync',
      ],
      timeout: TIMEOUT_MS,
    });
    const page = await browser.newPage();
    const consoleLines = [];
    page.on('console', (m) => consoleLines.push(`${m.type()}: ${m.text()}`));
    page.on('pageerror', (e) => consoleLines.push(`pageerror: ${e.message}`));
    await page.goto(`http://127.0.0.1:${server.address().port}/`, { timeout: TIMEOUT_MS });
    await page.waitForFunction(() => window.__result !== undefined, null, { timeout: TIMEOUT_MS });
    const result = await page.evaluate(() => window.__result);
    result.file = file;
    result.console = consoleLines;
    console.log(JSON.stringify(result, null, 2));
    const ok = result.ok && result.meshCount > 0 && result.meshes.every((m) => m.vertices > 0 && m.triangles > 0);
    return ok ? 0 : 1;
  } finally {
    if (browser) await browser.close();
    server.close();
  }
}

main().then(
  (code) => process.exit(code),
  (err) => {
    console.error(`three_load.mjs: ${err && err.stack ? err.stack : err}`);
    process.exit(2);
  },
);
