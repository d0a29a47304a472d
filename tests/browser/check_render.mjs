// Drives the system Chromium through the DevTools protocol (playwright-core, never a downloaded
// browser), opens URL, waits in real time until the app reports its state in the DOM, then
// screenshots the canvas (or the page when the canvas is hidden) to OUT.png and prints one JSON
// line with what it saw. Used by tests/tests/browser_e2e.rs.
//
//   node check_render.mjs URL OUT.png [--gpu=swiftshader|none|insecure-origin] [--timeout-ms=N]
//                         [--action=orbit:DX,DY|pan:DX,DY|zoom:DELTA_Y]
//
// --action: after the first frame, drag with the left button (orbit), drag with Shift held
//   (pan) or turn the wheel (zoom) at the canvas centre, wait for a new frame, then screenshot.
//
// --gpu=swiftshader (default): WebGPU on SwiftShader.
// --gpu=none: the same headless browser without the WebGPU flags: navigator.gpu exists but no
//   adapter is offered (Chromium 156 has no switch that removes navigator.gpu).
// --gpu=insecure-origin: the WebGPU flags, but the page is opened as http://zeroscene.test:PORT
//   (mapped to 127.0.0.1 by --host-resolver-rules), a non-secure origin, where browsers do not
//   expose navigator.gpu at all.
import { chromium } from "playwright-core";

const [url, out, ...rest] = process.argv.slice(2);
if (!url || !out) {
  console.error("usage: node check_render.mjs URL OUT.png [--gpu=swiftshader|none|insecure-origin] [--timeout-ms=N]");
  process.exit(2);
}
const opt = Object.fromEntries(rest.map((a) => a.replace(/^--/, "").split("=")));
const gpu = opt.gpu ?? "swiftshader";
const timeoutMs = Number(opt["timeout-ms"] ?? 90000);
const executablePath = process.env.CHROMIUM_BIN ?? "/usr/bin/chromium";

// Playwright adds --headless, --no-sandbox (chromiumSandbox false), its own temporary
// --user-data-dir and --enable-features=CDPScreenshotNewSurface,SkipListAccountsWithoutGaiaCookies;
// our --enable-features repeats those two so that whichever copy Chromium keeps, all are on.
const common = ["--disable-quic", "--no-first-run", "--disable-background-networking", "--disable-component-update", "--disable-sync"];
const webgpu = [
  "--enable-unsafe-webgpu",
  "--enable-features=Vulkan,SkiaGraphite,CDPScreenshotNewSurface,SkipListAccountsWithoutGaiaCookies",
  "--use-vulkan=swiftshader",
  "--use-angle=vulkan",
  "--use-webgpu-adapter=swiftshader",
];
const INSECURE_HOST = "zeroscene.test";
let args;
let pageUrl = url;
if (gpu === "swiftshader") {
  args = [...common, ...webgpu];
} else if (gpu === "none") {
  args = common;
} else if (gpu === "insecure-origin") {
  const u = new URL(url);
  args = [...common, ...webgpu, `--host-resolver-rules=MAP ${INSECURE_HOST} ${u.hostname}`];
  u.hostname = INSECURE_HOST;
  pageUrl = u.toString();
} else {
  console.error(`unknown --gpu=${gpu}`);
  process.exit(2);
}

const browser = await chromium.launch({ executablePath, headless: true, args, timeout: 60000 });
const result = { url: pageUrl, gpu, state: null, frames: 0, adapter: null, message: null, navigatorGpu: null, console: [], screenshot: out };
try {
  const page = await browser.newPage({ viewport: { width: 800, height: 600 }, deviceScaleFactor: 1 });
  page.on("console", (m) => result.console.push(`${m.type()}: ${m.text()}`));
  page.on("pageerror", (e) => result.console.push(`pageerror: ${e.message}`));
  await page.goto(pageUrl, { waitUntil: "load", timeout: 60000 });
  await page.waitForFunction(
    () => {
      const b = document.body;
      const s = b && b.dataset.appState;
      return s === "no-webgpu" || s === "error" || (s === "ready" && Number(b.dataset.framesRendered ?? 0) >= 1);
    },
    null,
    { timeout: timeoutMs, polling: 100 },
  );
  if (opt.action) {
    const [kind, values] = opt.action.split(":");
    const [a, b] = values.split(",").map(Number);
    const framesBefore = await page.evaluate(() => Number(document.body.dataset.framesRendered ?? 0));
    result.framesBefore = framesBefore;
    const box = await page.locator("#viewport").boundingBox();
    const cx = Math.round(box.x + box.width / 2);
    const cy = Math.round(box.y + box.height / 2);
    await page.mouse.move(cx, cy);
    if (kind === "orbit" || kind === "pan") {
      if (kind === "pan") await page.keyboard.down("Shift");
      await page.mouse.down();
      await page.mouse.move(cx + a, cy + b, { steps: 6 });
      await page.mouse.up();
      if (kind === "pan") await page.keyboard.up("Shift");
    } else if (kind === "zoom") {
      await page.mouse.wheel(0, a);
    } else {
      throw new Error(`unknown action ${kind}`);
    }
    // Frames are drawn on demand: wait for a new one, then until the count stays the same for
    // 300 ms, i.e. the frame for the last input event has been drawn.
    await page.waitForFunction((n) => Number(document.body.dataset.framesRendered ?? 0) > n, framesBefore, { timeout: timeoutMs, polling: 100 });
    const frames = () => page.evaluate(() => Number(document.body.dataset.framesRendered ?? 0));
    const deadline = Date.now() + timeoutMs;
    for (let last = await frames(); ; ) {
      await page.waitForTimeout(300);
      const now = await frames();
      if (now === last) break;
      if (Date.now() > deadline) throw new Error("frames never settled after the input");
      last = now;
    }
  }
  // Let the presented frame reach the compositor before reading pixels.
  await page.evaluate(() => new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(r))));
  Object.assign(
    result,
    await page.evaluate(() => ({
      state: document.body.dataset.appState,
      frames: Number(document.body.dataset.framesRendered ?? 0),
      adapter: document.body.dataset.adapter ?? null,
      message: document.getElementById("status-message")?.textContent ?? null,
      navigatorGpu: typeof navigator.gpu,
      secureContext: window.isSecureContext,
    })),
  );
  const canvas = page.locator("#viewport");
  const canvasVisible = (await canvas.count()) > 0 && (await canvas.isVisible());
  result.canvasVisible = canvasVisible;
  if (canvasVisible) {
    await canvas.screenshot({ path: out });
  } else {
    await page.screenshot({ path: out });
  }
} catch (e) {
  result.error = String(e && e.message ? e.message : e);
} finally {
  await browser.close();
}
console.log(JSON.stringify(result));
process.exit(result.error ? 1 : 0);
