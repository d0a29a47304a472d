// Benchmark of the in-page GPU layout (issues 4 and 7) in headless Chromium with WebGPU on
// SwiftShader (the flags of app_flow.mjs): opens `URL?bench=layout&...`, where the page runs the
// problem of shared/gpu/examples/bench_gpu.rs (5 instances, 2,048 model / 4,096 target points,
// the paper's 20 epochs x 2,000 iterations unless --epochs/--iterations shorten it) paced by
// animation frames exactly as the layout panel runs it, and records every animation frame with
// requestAnimationFrame timestamps from the page's first frame on. Prints one JSON line: the
// page's numbers (seconds, chunks, longest chunk, losses, phase times) and frame statistics
// (count, median, p99, longest, frames over 100 ms and where they lie) for each of the page's
// bench states: `running` (the optimisation), `warming` (waiting for the kernels compiled ahead
// of time, overlapping the page's start-up here), `building` (the problem), and all frames.
//
//   node layout_bench.mjs URL [--epochs=E] [--iterations=N] [--instances=K]
//                             [--model-points=M] [--target-points=T] [--timeout-ms=N]
// URL is a running `zeroscene serve` (or any static server of target/web).
import { parseOptions, launchWebGpuBrowser, collectConsole } from "./common.mjs";

const [url, ...rest] = process.argv.slice(2);
if (!url) {
  console.error("usage: node layout_bench.mjs URL [--epochs=E] [--iterations=N] ...");
  process.exit(2);
}
const opt = parseOptions(rest);
const timeoutMs = Number(opt["timeout-ms"] ?? 1800000);
const query = ["epochs", "iterations", "instances", "model-points", "target-points"].filter((k) => opt[k]).map((k) => `&${k}=${opt[k]}`).join("");
const result = { console: [] };
const browser = await launchWebGpuBrowser();
try {
  const page = await browser.newPage({ viewport: { width: 1000, height: 700 }, deviceScaleFactor: 1 });
  collectConsole(page, result.console);
  // Record frames from the first script on: the run starts as soon as WebGPU is up.
  await page.addInitScript(() => {
    // Every frame interval since the page's first frame, tagged with the bench state at its end
    // (`building`/`warming`/`running`, or none before the page mode starts).
    window.__frames = { all: [], last: null, on: true };
    const tick = (t) => {
      const f = window.__frames;
      if (f.last !== null && f.all.length < 200000) f.all.push({ fromMs: f.last, ms: t - f.last, state: document.body?.dataset.benchLayout ?? "page" });
      f.last = t;
      if (f.on) requestAnimationFrame(tick);
    };
    requestAnimationFrame(tick);
  });
  const sep = url.includes("?") ? "&" : "?";
  await page.goto(`${url}${sep}bench=layout${query}`, { waitUntil: "load", timeout: 60000 });
  await page.waitForFunction(() => ["done", "failed", "no-webgpu"].includes(document.body.dataset.benchLayout), null, { timeout: timeoutMs, polling: 500 });
  const b = await page.evaluate(() => ({ ...document.body.dataset }));
  result.state = b.benchLayout;
  result.page = JSON.parse(b.benchDetail ?? "null");
  result.frames = await page.evaluate(() => {
    window.__frames.on = false;
    const stats = (list) => {
      const d = list.map((x) => x.ms);
      const sorted = [...d].sort((a, b) => a - b);
      return {
        count: d.length,
        longestMs: sorted.length ? sorted[sorted.length - 1] : null,
        over100Ms: d.filter((x) => x > 100).length,
        medianMs: sorted.length ? sorted[Math.floor(sorted.length / 2)] : null,
        p99Ms: sorted.length ? sorted[Math.floor(0.99 * (sorted.length - 1))] : null,
        // Where the long frames lie on the page clock (compare with the page's phases_ms).
        long: list.filter((x) => x.ms > 100).slice(0, 20).map((x) => ({ fromMs: Math.round(x.fromMs), ms: Math.round(x.ms) })),
      };
    };
    const all = window.__frames.all;
    // `running` is the optimisation itself: issue 7's "no frame longer than 100 ms".
    return {
      running: stats(all.filter((x) => x.state === "running")),
      warming: stats(all.filter((x) => x.state === "warming")),
      building: stats(all.filter((x) => x.state === "building")),
      sincePageStart: stats(all),
    };
  });
} catch (e) {
  result.error = String(e && e.message ? e.message : e);
} finally {
  await browser.close();
}
console.log(JSON.stringify(result));
// exitCode, not exit(): a long line to a pipe must be flushed first.
process.exitCode = result.error || result.state !== "done" ? 1 : 0;
