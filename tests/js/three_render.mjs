// Renders a ZeroScene GLB with three.js from its input camera, as a viewer would show the
// downloaded file: GLTFLoader in a real headless Chromium (WebGL on SwiftShader; playwright-core
// driving the system Chromium, three.js served from node_modules on 127.0.0.1), every material
// replaced by an unlit MeshBasicMaterial with the same base colour, texture, vertex colours and
// sidedness (textures sampled bilinearly without mipmaps, as the project's render does), the
// camera's projection taken from the `input_camera` node's
// `extras.zeroscene.projection_matrix` (glTF's own perspective camera has no principal point),
// the canvas at the camera's image size, magenta where nothing is drawn.
//
//   node tests/js/three_render.mjs FILE.glb OUT.png
//
// Prints one JSON line {ok, width, height, meshes, error?}; exit 0 on success, 1 on a page
// error, 2 on usage / browser failure.
import { readFile, writeFile } from 'node:fs/promises';
import { chromium } from 'playwright-core';
import { serveThreePage } from './three_server.mjs';

const TIMEOUT_MS = 90_000;

const PAGE = `<!doctype html>
<html><head><meta charset="utf-8"><title>three_render</title>
<script type="importmap">
{"imports": {"three": "/three/build/three.module.js", "three/addons/": "/three/examples/jsm/"}}
</script></head>
<body style="margin:0"><script type="module">
import * as THREE from 'three';
import { GLTFLoader } from 'three/addons/loaders/GLTFLoader.js';
try {
  const bytes = await (await fetch('/model.glb')).arrayBuffer();
  const gltf = await new GLTFLoader().parseAsync(bytes, '/');
  const camera = gltf.cameras[0];
  if (!camera) throw new Error('the GLB has no camera');
  const z = camera.userData && camera.userData.zeroscene;
  if (!z || !z.projection_matrix || !z.intrinsics) throw new Error('input_camera has no extras.zeroscene projection');
  const { width, height } = z.intrinsics;
  camera.projectionMatrix.fromArray(z.projection_matrix);
  camera.projectionMatrixInverse.copy(camera.projectionMatrix).invert();
  let meshes = 0;
  gltf.scene.traverse((o) => {
    if (!o.isMesh) return;
    meshes += 1;
    const m = o.material;
    // Bilinear, no mipmaps: the project's render samples the texture bilinearly too.
    if (m.map) {
      m.map.generateMipmaps = false;
      m.map.minFilter = THREE.LinearFilter;
      m.map.magFilter = THREE.LinearFilter;
      m.map.needsUpdate = true;
    }
    o.material = new THREE.MeshBasicMaterial({ color: m.color, map: m.map, vertexColors: m.vertexColors, side: m.side, transparent: false });
  });
  const renderer = new THREE.WebGLRenderer({ antialias: false, preserveDrawingBuffer: true });
  renderer.setPixelRatio(1);
  renderer.setSize(width, height, false);
  renderer.setClearColor(new THREE.Color().setRGB(1, 0, 1, THREE.SRGBColorSpace), 1);
  document.body.appendChild(renderer.domElement);
  gltf.scene.updateMatrixWorld(true);
  camera.updateMatrixWorld(true);
  renderer.render(gltf.scene, camera);
  window.__result = { ok: true, width, height, meshes, png: renderer.domElement.toDataURL('image/png') };
} catch (e) {
  window.__result = { ok: false, error: String(e && e.stack ? e.stack : e) };
}
</script></body></html>`;


async function main() {
  const [file, out] = process.argv.slice(2);
  if (!file || !out) {
    console.error('usage: node three_render.mjs FILE.glb OUT.png');
    return 2;
  }
  const server = await serveThreePage(PAGE, await readFile(file));
  let browser;
  try {
    browser = await chromium.launch({
      executablePath: process.env.CHROMIUM || '/usr/bin/chromium',
      headless: true,
      args: [
        '--no-sandbox', '--use-angle=swiftshader', '--enable-unsafe-swiftshader', '--ignore-gpu-blocklist',
        '--disable-quic', '--no-first-run', '--disable-background-networking', '--disable-component-update', '--disable-sync',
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
    if (result.ok) {
      await writeFile(out, Buffer.from(result.png.replace(/^data:image\/png;base64,/, ''), 'base64'));
    }
    delete result.png;
    result.console = consoleLines;
    console.log(JSON.stringify(result));
    return result.ok ? 0 : 1;
  } finally {
    if (browser) await browser.close();
    server.close();
  }
}

main().then(
  (code) => process.exit(code),
  (err) => {
    console.error(`three_render.mjs: ${err && err.stack ? err.stack : err}`);
    process.exit(2);
  },
);
