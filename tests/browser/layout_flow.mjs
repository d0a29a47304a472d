// In-browser GPU layout end to end (issues 4.1, 7.4) in headless Chromium with WebGPU on
// SwiftShader (the flags of app_flow.mjs):
// 1. `?selftest=layout`: the page runs the fixed synthetic problem of
//    shared/gpu/tests/compute_layout.rs on its GPU and with the wasm CPU reference and compares
//    them with the same tolerances; the verdict and numbers are read from <body>.
// 2. The YCB-Video frame is uploaded through the page; once the scene is shown, the first
//    foreground object is selected, framed and moved with the gizmo (the perturbation),
//    then the layout panel optimises it on the GPU from that pose ("quick" schedule); the loss
//    and the live poses are read from <body>, the longest animation frame during the run is
//    measured with requestAnimationFrame timestamps, and the scene is fetched again after the
//    PATCH. Prints one JSON line; tests/tests/browser_layout.rs makes the assertions.
//
//   node layout_flow.mjs URL OUT_DIR --photo=P --depth=D --depth-scale=S --intrinsics=fx,fy,cx,cy
//                        [--schedule=quick] [--timeout-ms=N]
import { parseOptions, launchWebGpuBrowser, body, settle, waitForApp, submitUpload, waitForScene, startFrameRecorder, stopFrameRecorder, drawnPixels, collectConsole } from "./common.mjs";
import { writeFile } from "node:fs/promises";
import path from "node:path";

const [url, outDir, ...rest] = process.argv.slice(2);
if (!url || !outDir) {
  console.error("usage: node layout_flow.mjs URL OUT_DIR --photo=P --depth=D --depth-scale=S --intrinsics=K");
  process.exit(2);
}
const opt = parseOptions(rest);
const timeoutMs = Number(opt["timeout-ms"] ?? 300000);

const result = { console: [] };


// Drags from the drawn pixels nearest the canvas centre until the selected asset's pose changes.
async function gizmoDrag(page, key, dx) {
  await page.keyboard.press(key);
  await page.keyboard.press("x");
  const box = await page.locator("#viewport").boundingBox();
  const [cx, cy] = [box.width / 2, box.height / 2];
  const hits = (await drawnPixels(page, { step: 5 })).hits.sort((a, b) => Math.hypot(a[0] - cx, a[1] - cy) - Math.hypot(b[0] - cx, b[1] - cy));
  const before = (await body(page)).selectedPose;
  for (const [x, y] of hits.slice(0, 40).filter((_, i) => i % 4 === 0)) {
    const [px, py] = [box.x + x, box.y + y];
    await page.mouse.move(px, py);
    await page.mouse.down();
    await page.mouse.move(px + dx, py, { steps: 5 });
    await page.mouse.up();
    await settle(page);
    const now = await body(page);
    if (now.selectedPose !== before) return now.selectedPose;
    // A click elsewhere may have changed the selection: restore it.
    if (now.selectedAsset !== result.object) {
      await page.click(`#outliner li[data-asset="${result.object}"] .asset-name`);
      await settle(page);
    }
  }
  throw new Error(`no gizmo drag (${key}) moved ${result.object}`);
}

const browser = await launchWebGpuBrowser();
try {
  const page = await browser.newPage({ viewport: { width: 1000, height: 700 }, deviceScaleFactor: 1 });
  collectConsole(page, result.console);

  // 1. The in-page GPU vs CPU self-test.
  const sep = url.includes("?") ? "&" : "?";
  await page.goto(`${url}${sep}selftest=layout`, { waitUntil: "load", timeout: 60000 });
  await page.waitForFunction(() => ["pass", "fail", "no-webgpu"].includes(document.body.dataset.selftestLayout), null, { timeout: 180000, polling: 200 });
  const st = await body(page);
  result.selftest = { verdict: st.selftestLayout, detail: JSON.parse(st.selftestDetail ?? "null"), adapter: st.adapter ?? null };

  // 2. Upload the YCB-V frame.
  await page.goto(url, { waitUntil: "load", timeout: 60000 });
  await waitForApp(page);
  await submitUpload(page, opt);
  let b = await waitForScene(page, timeoutMs);
  if (b.sceneState !== "loaded") throw new Error(`the scene did not load: ${b.sceneState} ${b.sceneError ?? ""}`);
  result.sceneId = b.sceneId;
  const getScene = () => page.evaluate(async (id) => (await fetch(`/api/scenes/${id}`)).json(), result.sceneId);
  const before = await getScene();
  const fg = (before.document?.scene?.assets ?? []).filter((a) => a.kind === "foreground" || a.kind === "Foreground" || String(a.id).startsWith("object-"));
  if (fg.length === 0) throw new Error("the server made no foreground asset");
  // --object=ID picks the object (default: the first foreground asset).
  const chosen = fg.find((a) => a.id === opt.object) ?? fg[0];
  result.object = chosen.id;
  result.serverPose = chosen.camera_from_object;

  // Select it, frame it, perturb it with the gizmo (a move along x).
  await page.click(`#outliner li[data-asset="${result.object}"] .asset-name`);
  await page.keyboard.press("f");
  await settle(page);
  result.poseSelected = (await body(page)).selectedPose;
  result.poseMoved = await gizmoDrag(page, "w", 60);
  result.posePerturbed = result.poseMoved;

  // 3. Optimise it on the GPU from the perturbed pose; measure frames while it runs.
  await page.selectOption("#layout-schedule", opt.schedule ?? "quick");
  await page.selectOption("#layout-start", "current");
  // Long frames are placed on the page clock: compare with data-layout-phases.
  await startFrameRecorder(page, "layoutState");
  const t0 = Date.now();
  await page.click("#layout-run-selected");
  await page.waitForFunction(() => ["saved", "failed", "no-webgpu"].includes(document.body.dataset.layoutState), null, { timeout: timeoutMs, polling: 100 });
  result.layoutMs = Date.now() - t0;
  result.frames = { ...(await stopFrameRecorder(page)), phases: JSON.parse((await body(page)).layoutPhases ?? "null") };
  b = await body(page);
  result.layout = {
    state: b.layoutState, error: b.layoutError ?? null, firstLoss: Number(b.layoutFirstLoss), lastLoss: Number(b.layoutLastLoss),
    snapshots: Number(b.layoutSnapshots ?? 0), iterations: b.layoutIterations ?? null, stopped: b.layoutStopped ?? null,
    saved: Number(b.layoutSaved ?? 0), longestChunkMs: Number(b.layoutLongestChunkMs ?? -1),
    result: JSON.parse(b.layoutResult || "null"), poseShown: b.selectedPose,
    curve: JSON.parse(b.layoutCurve || "[]"), start2d: Number(b.layoutStart_2d ?? b["layoutStart-2d"] ?? -1), curveShown: (await page.locator("#layout-curve polyline").count()) > 0,
  };
  await settle(page);
  await page.locator("#viewport").screenshot({ path: path.join(outDir, "after-layout.png") });
  const after = await getScene();
  result.savedPose = (after.document?.scene?.assets ?? []).find((a) => a.id === result.object)?.camera_from_object ?? null;

  // 4. Stop: start again with the paper schedule and stop it after the first snapshots.
  await page.selectOption("#layout-schedule", "paper");
  await page.click("#layout-run-selected");
  await page.waitForFunction(() => Number(document.body.dataset.layoutSnapshots ?? 0) >= 2 && document.body.dataset.layoutState === "running", null, { timeout: 120000, polling: 50 });
  await page.click("#layout-stop");
  await page.waitForFunction(() => ["saved", "failed"].includes(document.body.dataset.layoutState), null, { timeout: 120000, polling: 100 });
  b = await body(page);
  result.stop = { state: b.layoutState, stopped: b.layoutStopped, iterations: b.layoutIterations, error: b.layoutError ?? null, result: JSON.parse(b.layoutResult || "null") };
} catch (e) {
  result.error = String(e && e.message ? e.message : e);
} finally {
  await browser.close();
}
await writeFile(path.join(outDir, "layout_flow.json"), JSON.stringify(result, null, 1));
console.log(JSON.stringify(result));
// exitCode, not exit(): a long line to a pipe must be flushed first.
process.exitCode = result.error ? 1 : 0;
