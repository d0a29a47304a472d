// Shared by the browser flows and benchmarks: option parsing, the Chromium launch with WebGPU on
// SwiftShader, and reading the page's state from <body> data attributes.
import { chromium } from "playwright-core";

// `--key=value` arguments as an object (the value may itself contain `=`).
export const parseOptions = (args) => Object.fromEntries(args.map((a) => a.replace(/^--/, "").split(/=(.*)/s).slice(0, 2)));

export const executablePath = process.env.CHROMIUM_BIN ?? "/usr/bin/chromium";

export const webgpuArgs = [
  "--disable-quic", "--no-first-run", "--disable-background-networking", "--disable-component-update", "--disable-sync",
  "--enable-unsafe-webgpu",
  "--enable-features=Vulkan,SkiaGraphite,CDPScreenshotNewSurface,SkipListAccountsWithoutGaiaCookies",
  "--use-vulkan=swiftshader", "--use-angle=vulkan", "--use-webgpu-adapter=swiftshader",
];

// Headless Chromium with WebGPU on SwiftShader.
export const launchWebGpuBrowser = () => chromium.launch({ executablePath, headless: true, args: webgpuArgs, timeout: 60000 });

// The page's <body> data attributes.
export const body = (page) => page.evaluate(() => ({ ...document.body.dataset }));

// Waits until the app stops rendering new frames (its `data-frames-rendered` counter holds for
// 300 ms), then two more animation frames.
export async function settle(page) {
  const frames = () => page.evaluate(() => Number(document.body.dataset.framesRendered ?? 0));
  const deadline = Date.now() + 30000;
  for (let last = await frames(); ; ) {
    await page.waitForTimeout(300);
    const now = await frames();
    if (now === last) break;
    if (Date.now() > deadline) throw new Error("frames never settled");
    last = now;
  }
  await page.evaluate(() => new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(r))));
}

// Waits until the app's viewport is up and has drawn a frame.
export async function waitForApp(page) {
  await page.waitForFunction(() => document.body.dataset.appState === "ready" && Number(document.body.dataset.framesRendered ?? 0) >= 1, null, { timeout: 90000, polling: 100 });
}

// Fills the upload form with opt.photo and, when given, opt.depth, opt["depth-scale"] and
// opt.intrinsics (behind the form's "more" popover, closed again: it lies over the canvas), and
// submits it.
export async function submitUpload(page, opt) {
  await page.setInputFiles("#photo-input", opt.photo);
  await page.click("#upload-form details summary");
  if (opt.depth) await page.setInputFiles("#depth-input", opt.depth);
  if (opt["depth-scale"]) await page.fill("#depth-scale", opt["depth-scale"]);
  if (opt.intrinsics) await page.fill("#intrinsics", opt.intrinsics);
  await page.click("#upload-form details summary");
  await page.click("#upload-button");
}

// Waits until the uploaded scene is loaded, failed or cancelled; returns the body attributes.
export async function waitForScene(page, timeoutMs) {
  await page.waitForFunction(() => ["loaded", "failed", "cancelled"].includes(document.body.dataset.sceneState), null, { timeout: timeoutMs, polling: 200 });
  return await body(page);
}

// Starts recording the page's animation frames: intervals, the longest, and the ones over
// 100 ms with where they lie on the page clock and the body attribute `stateKey` at their end.
export async function startFrameRecorder(page, stateKey) {
  await page.evaluate((key) => {
    window.__frames = { last: null, count: 0, longest: 0, long: [], on: true };
    const tick = (t) => {
      const f = window.__frames;
      if (f.last !== null) {
        f.count++;
        f.longest = Math.max(f.longest, t - f.last);
        if (t - f.last > 100 && f.long.length < 20) f.long.push({ fromMs: Math.round(f.last), ms: Math.round(t - f.last), state: document.body.dataset[key] ?? "" });
      }
      f.last = t;
      if (f.on) requestAnimationFrame(tick);
    };
    requestAnimationFrame(tick);
  }, stateKey);
}

// Stops the recorder; returns { count, longestMs, long }.
export async function stopFrameRecorder(page) {
  return await page.evaluate(() => { const f = window.__frames; f.on = false; return { count: f.count, longestMs: f.longest, long: f.long }; });
}

// Screenshot of the viewport canvas (written to `file` when given); returns the CSS-pixel
// positions (relative to the canvas) of pixels that differ from the corner (clear) colour by
// more than 24 in a channel, sampled every `step` pixels, and the fraction of the samples they are.
export async function drawnPixels(page, { file, step = 6 } = {}) {
  const canvas = page.locator("#viewport");
  const png = await canvas.screenshot(file ? { path: file } : {});
  const box = await canvas.boundingBox();
  // Decode through the page (no image library in node): draw the PNG into a 2D canvas.
  return await page.evaluate(async ({ b64, w, h, step }) => {
    const img = new Image();
    img.src = "data:image/png;base64," + b64;
    await img.decode();
    const c = document.createElement("canvas");
    c.width = img.width;
    c.height = img.height;
    const g = c.getContext("2d");
    g.drawImage(img, 0, 0);
    const d = g.getImageData(0, 0, c.width, c.height).data;
    const at = (x, y) => { const i = 4 * (y * c.width + x); return [d[i], d[i + 1], d[i + 2]]; };
    const clear = at(2, 2);
    const hits = [];
    let total = 0;
    for (let y = 4; y < c.height - 4; y += step) {
      for (let x = 4; x < c.width - 4; x += step) {
        total++;
        const p = at(x, y);
        if (Math.max(...p.map((v, k) => Math.abs(v - clear[k]))) > 24) hits.push([x * w / c.width, y * h / c.height]);
      }
    }
    return { clear, fraction: hits.length / total, hits, width: c.width };
  }, { b64: png.toString("base64"), w: box.width, h: box.height, step });
}

// Collects the page's console lines and uncaught errors into `lines`: the first `max` of them,
// each cut at 2,000 characters (a broken shader repeats its error once per submit).
export function collectConsole(page, lines, max = 40) {
  const log = (line) => { if (lines.length < max) lines.push(line.slice(0, 2000)); };
  page.on("console", (m) => log(`${m.type()}: ${m.text()}`));
  page.on("pageerror", (e) => log(`pageerror: ${e.message}`));
}
