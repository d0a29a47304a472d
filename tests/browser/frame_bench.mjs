// Frame-time benchmark of the viewer in headless Chromium with WebGPU on SwiftShader (the flags
// of check_render.mjs): opens a scene GLB in the app (the "open a scene GLB" input, no server
// work), then
//   1. orbit: holds the left button and moves the pointer 3 CSS px per animation frame for N frames,
//   2. gizmo: selects the asset nearest the canvas centre (GPU picking) and drags it in move
//      mode for N frames (live pose preview, handles drawn on top),
// and prints one JSON line with the frame interval (requestAnimationFrame timestamps while the
// app redraws every frame) per phase: median, p95, max in ms, and how many frames the app drew.
// A benchmark, not a test: it asserts nothing about speed.
//
//   node frame_bench.mjs URL SCENE.glb [--frames=N] [--width=W --height=H]
//   (serve the app first, e.g. `target/debug/zeroscene serve --static-dir target/web --port 8080`)
import { parseOptions, launchWebGpuBrowser } from "./common.mjs";

const [url, glb, ...rest] = process.argv.slice(2);
if (!url || !glb) {
  console.error("usage: node frame_bench.mjs URL SCENE.glb [--frames=N] [--width=W --height=H]");
  process.exit(2);
}
const opt = parseOptions(rest);
const frames = Number(opt.frames ?? 240);
const [width, height] = [Number(opt.width ?? 1000), Number(opt.height ?? 700)];

// In the page: synthetic pointer events on the canvas, one move per animation frame; returns the
// frame intervals and the app's frame counter before and after.
async function dragFrames(page, x0, y0, dx, dy, n) {
  return await page.evaluate(async ({ x0, y0, dx, dy, n }) => {
    const canvas = document.getElementById("viewport");
    const r = canvas.getBoundingClientRect();
    const ev = (type, x, y) => new PointerEvent(type, { clientX: r.left + x, clientY: r.top + y, button: 0, buttons: 1, pointerId: 1, bubbles: true });
    const counter = () => Number(document.body.dataset.framesRendered ?? 0);
    const before = counter();
    canvas.dispatchEvent(ev("pointerdown", x0, y0));
    const times = [];
    await new Promise((done) => {
      let i = 0;
      const step = (t) => {
        times.push(t);
        if (i >= n) return done();
        i++;
        canvas.dispatchEvent(ev("pointermove", x0 + dx * i, y0 + dy * i));
        requestAnimationFrame(step);
      };
      requestAnimationFrame(step);
    });
    canvas.dispatchEvent(ev("pointerup", x0 + dx * n, y0 + dy * n));
    await new Promise((r2) => requestAnimationFrame(() => requestAnimationFrame(r2)));
    const intervals = times.slice(1).map((t, k) => t - times[k]);
    return { intervals, drawn: counter() - before };
  }, { x0, y0, dx, dy, n });
}

function stats({ intervals, drawn }) {
  const s = [...intervals].sort((a, b) => a - b);
  const q = (p) => s[Math.min(s.length - 1, Math.floor(p * s.length))];
  const r = (v) => Math.round(v * 100) / 100;
  return { frames: s.length, drawn, median_ms: r(q(0.5)), p95_ms: r(q(0.95)), max_ms: r(s[s.length - 1]), mean_ms: r(s.reduce((a, b) => a + b, 0) / s.length) };
}

const result = { url, glb, frames, viewport: [width, height] };
const browser = await launchWebGpuBrowser();
try {
  const page = await browser.newPage({ viewport: { width, height }, deviceScaleFactor: 1 });
  await page.goto(url, { waitUntil: "load", timeout: 60000 });
  await page.waitForFunction(() => document.body.dataset.appState === "ready", null, { timeout: 90000, polling: 100 });
  result.adapter = await page.evaluate(() => document.body.dataset.adapter ?? null);
  await page.setInputFiles("#glb-input", glb);
  await page.waitForFunction(() => document.body.dataset.sceneState === "loaded", null, { timeout: 60000, polling: 100 });
  result.assets = await page.evaluate(() => Number(document.body.dataset.assetCount));
  await page.waitForTimeout(1000);
  const box = await page.locator("#viewport").boundingBox();
  result.canvas = [box.width, box.height];
  const [cx, cy] = [box.width / 2, box.height / 2];
  await dragFrames(page, cx, cy, 0, 0, 10); // warm-up (pipelines, buffers)
  await page.waitForTimeout(500);
  result.orbit = stats(await dragFrames(page, cx, cy, 3, 0, frames));
  // Select an asset by clicking (points spiralling out from the centre), then drag it.
  let at = null;
  for (let k = 0; k < 40 && !at; k++) {
    const [x, y] = [cx + 8 * k * Math.cos(k * 2.4), cy + 8 * k * Math.sin(k * 2.4)];
    await page.mouse.click(box.x + x, box.y + y);
    await page.waitForFunction(() => document.body.dataset.pickMethod, null, { timeout: 5000, polling: 20 }).catch(() => {});
    await page.waitForTimeout(150);
    if ((await page.evaluate(() => document.body.dataset.selectedAsset ?? "")) !== "") at = [x, y];
  }
  result.selected = await page.evaluate(() => document.body.dataset.selectedAsset ?? "");
  result.pickMethod = await page.evaluate(() => document.body.dataset.pickMethod ?? null);
  if (at) {
    await page.keyboard.press("w");
    result.gizmo = stats(await dragFrames(page, at[0], at[1], 1, 0, frames));
  }
} catch (e) {
  result.error = String(e && e.message ? e.message : e);
} finally {
  await browser.close();
}
console.log(JSON.stringify(result));
process.exit(result.error ? 1 : 0);
