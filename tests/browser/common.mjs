// Shared by the browser flows and benchmarks: option parsing, the Chromium launch with WebGPU on
// SwiftShader (TOOLCHAIN.md section 3), and reading the page's state from <body> data attributes.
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
