// Settle in the page (issue 16.5) in headless Chromium with WebGPU on SwiftShader (the flags of
// app_flow.mjs): the YCB-Video frame is uploaded through the page; the outliner's "rests on" of
// every foreground object is read; one supported object is selected and lifted with the gizmo
// (move mode, the viewer's y axis: up); "Settle selected" runs the correction in the page,
// animates it and saves it with POST /api/scenes/{id}/settle; the panel's numbers, the page's
// settled poses and the server's document after the job are read; then "Revert". Prints one
// JSON line; tests/tests/browser_settle.rs makes the assertions.
//
//   node settle_flow.mjs URL OUT_DIR --photo=P --depth=D --depth-scale=S --intrinsics=fx,fy,cx,cy
//                        [--timeout-ms=N]
import { parseOptions, launchWebGpuBrowser, body, settle, waitForApp, submitUpload, waitForScene, drawnPixels, collectConsole } from "./common.mjs";
import { writeFile } from "node:fs/promises";
import path from "node:path";

const [url, outDir, ...rest] = process.argv.slice(2);
if (!url || !outDir) {
  console.error("usage: node settle_flow.mjs URL OUT_DIR --photo=P --depth=D --depth-scale=S --intrinsics=K");
  process.exit(2);
}
const opt = parseOptions(rest);
const timeoutMs = Number(opt["timeout-ms"] ?? 600000);
const result = { console: [] };

// Drags (axis `axisKey`, by dx, dy CSS pixels) from the drawn pixels nearest the canvas centre
// until the selected asset's pose changes.
async function gizmoDrag(page, axisKey, dx, dy) {
  await page.keyboard.press("w");
  await page.keyboard.press(axisKey);
  const box = await page.locator("#viewport").boundingBox();
  const [cx, cy] = [box.width / 2, box.height / 2];
  const hits = (await drawnPixels(page, { step: 5 })).hits.sort((a, b) => Math.hypot(a[0] - cx, a[1] - cy) - Math.hypot(b[0] - cx, b[1] - cy));
  const before = (await body(page)).selectedPose;
  for (const [x, y] of hits.slice(0, 40).filter((_, i) => i % 4 === 0)) {
    const [px, py] = [box.x + x, box.y + y];
    await page.mouse.move(px, py);
    await page.mouse.down();
    await page.mouse.move(px + dx, py + dy, { steps: 5 });
    await page.mouse.up();
    await settle(page);
    const now = await body(page);
    if (now.selectedPose !== before) return now.selectedPose;
    if (now.selectedAsset !== result.object) {
      await page.click(`#outliner li[data-asset="${result.object}"] .asset-name`);
      await settle(page);
    }
  }
  throw new Error(`no gizmo drag moved ${result.object}`);
}

const restsOn = (page) => page.evaluate(() => Object.fromEntries([...document.querySelectorAll("#outliner li[data-asset]")]
  .filter((li) => li.querySelector(".rests-on"))
  .map((li) => [li.dataset.asset, { text: li.querySelector(".rests-on").textContent, support: li.querySelector(".rests-on").dataset.restsOn, select: li.querySelector(".rests-on-select")?.value ?? null }])));

const browser = await launchWebGpuBrowser();
try {
  const page = await browser.newPage({ viewport: { width: 1000, height: 700 }, deviceScaleFactor: 1 });
  collectConsole(page, result.console);
  await page.goto(url, { waitUntil: "load", timeout: 60000 });
  await waitForApp(page);
  await submitUpload(page, opt);
  let b = await waitForScene(page, timeoutMs);
  if (b.sceneState !== "loaded") throw new Error(`the scene did not load: ${b.sceneState} ${b.sceneError ?? ""}`);
  result.sceneId = b.sceneId;
  const getScene = () => page.evaluate(async (id) => (await fetch(`/api/scenes/${id}`)).json(), result.sceneId);
  const doc0 = (await getScene()).document;
  result.physicsBefore = doc0.physics;
  await page.waitForFunction(() => document.querySelectorAll("#outliner .rests-on").length > 0, null, { timeout: 30000, polling: 100 });
  result.restsOnShown = await restsOn(page);

  // The first object that rests on something: select it, frame it, lift it.
  const supported = (doc0.physics?.objects ?? []).filter((o) => typeof o.rests_on === "string");
  if (supported.length === 0) throw new Error("no object rests on anything in the document's physics section");
  const chosen = supported.find((o) => o.id === opt.object) ?? supported[0];
  result.object = chosen.id;
  result.poseServer = doc0.scene.assets.find((a) => a.id === result.object).camera_from_object;
  await page.click(`#outliner li[data-asset="${result.object}"] .asset-name`);
  await page.keyboard.press("f");
  await settle(page);
  result.poseLifted = await gizmoDrag(page, "y", 0, -45);
  await page.waitForFunction(() => document.body.dataset.syncState === "saved", null, { timeout: 30000, polling: 100 });
  result.poseLiftedServer = (await getScene()).document.scene.assets.find((a) => a.id === result.object).camera_from_object;
  await page.locator("#viewport").screenshot({ path: path.join(outDir, "lifted.png") });

  // Settle it: in the page, animated, then on the server.
  const t0 = Date.now();
  await page.click("#settle");
  await page.waitForFunction(() => ["animating", "saving", "done", "failed"].includes(document.body.dataset.settleState), null, { timeout: 60000, polling: 20 });
  result.stateAfterClick = (await body(page)).settleState;
  await page.waitForFunction(() => ["done", "failed"].includes(document.body.dataset.settleState), null, { timeout: timeoutMs, polling: 100 });
  result.settleWallMs = Date.now() - t0;
  await settle(page);
  b = await body(page);
  const cell = (id) => page.locator(`#${id}`).textContent();
  result.settle = {
    state: b.settleState, error: b.settleError ?? null, ms: Number(b.settleMs), edit: b.settleEdit ?? null,
    before: JSON.parse(b.settleBefore || "null"), after: JSON.parse(b.settleAfter || "null"), server: JSON.parse(b.settleServer || "null"),
    moved: JSON.parse(b.settleMoved || "[]"), result: JSON.parse(b.settleResult || "[]"), pairs: JSON.parse(b.settlePairs || "[]"),
    tinted: b.tinted ?? "", count: Number(b.settleCount ?? 0), editState: b.editState ?? null,
    panel: {
      beforePenetration: await cell("settle-before-penetration"), beforeGap: await cell("settle-before-gap"),
      afterPenetration: await cell("settle-after-penetration"), afterGap: await cell("settle-after-gap"),
      serverPenetration: await cell("settle-server-penetration"), serverGap: await cell("settle-server-gap"),
    },
    pairsShown: await page.locator("#settle-pairs li").count(),
  };
  await page.locator("#viewport").screenshot({ path: path.join(outDir, "settled.png") });
  const doc1 = (await getScene()).document;
  result.physicsAfter = doc1.physics;
  result.poseSettledServer = doc1.scene.assets.find((a) => a.id === result.object).camera_from_object;
  result.restsOnAfter = await restsOn(page);

  // Revert.
  await page.click("#settle-revert");
  await page.waitForFunction(() => ["reverted", "failed"].includes(document.body.dataset.settleState), null, { timeout: 60000, polling: 100 });
  result.revert = { state: (await body(page)).settleState, error: (await body(page)).settleError ?? null };
  result.poseReverted = (await getScene()).document.scene.assets.find((a) => a.id === result.object).camera_from_object;
} catch (e) {
  result.error = String(e && e.message ? e.message : e);
} finally {
  await browser.close();
}
await writeFile(path.join(outDir, "settle_flow.json"), JSON.stringify(result, null, 1));
console.log(JSON.stringify(result));
process.exitCode = result.error ? 1 : 0;
