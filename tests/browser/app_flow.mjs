// Drives the whole app in headless Chromium with WebGPU (SwiftShader; the flags of
// check_render.mjs): a refused upload, a real upload with live progress, editing the uploaded
// scene with the server (click-select by GPU picking, a gizmo move saved with PATCH, a box drawn
// on the photo to add a missed instance, download, a delete and its undo restored on the
// server), then editing an opened scene GLB (click-select, gizmo drag, undo/redo) and
// downloading the edited GLB. Prints one JSON line with what it saw; used by
// tests/tests/browser_app.rs, which makes the assertions.
//
//   node app_flow.mjs URL OUT_DIR --photo=P --depth=D --depth-scale=S --intrinsics=fx,fy,cx,cy
//                     --glb=SCENE.glb [--add-box=x0,y0,x1,y1] [--server-edits=0|1] [--timeout-ms=N]
//
// --add-box: photo pixels of a box to draw on the photo overlay (add a missed instance);
// --server-edits=0 skips the server-edit part (when the server lacks the edit routes).
import { parseOptions, launchWebGpuBrowser, body, settle, waitForApp, submitUpload, drawnPixels } from "./common.mjs";
import { writeFile } from "node:fs/promises";
import path from "node:path";

const [url, outDir, ...rest] = process.argv.slice(2);
if (!url || !outDir) {
  console.error("usage: node app_flow.mjs URL OUT_DIR --photo=P [--depth=D --depth-scale=S] [--intrinsics=K] --glb=G");
  process.exit(2);
}
const opt = parseOptions(rest);
const timeoutMs = Number(opt["timeout-ms"] ?? 150000);

const result = { console: [] };

// The sampled hit nearest the canvas centre whose four neighbours on the sampling grid are hits
// too (inside an asset, not on an edge, so that every picking method agrees).
function interiorHitNearCentre(shot, box) {
  const key = (p) => `${Math.round(p[0])},${Math.round(p[1])}`;
  const set = new Set(shot.hits.map(key));
  const step = 6 * box.width / shot.width;
  const inside = shot.hits.filter(([x, y]) => [[step, 0], [-step, 0], [0, step], [0, -step]].every(([dx, dy]) => set.has(key([x + dx, y + dy]))));
  const [cx, cy] = [box.width / 2, box.height / 2];
  return (inside.length ? inside : shot.hits).sort((a, b) => Math.hypot(a[0] - cx, a[1] - cy) - Math.hypot(b[0] - cx, b[1] - cy))[0];
}

// Waits until the frame counter stops changing (frames are drawn on demand).

const browser = await launchWebGpuBrowser();
try {
  const page = await browser.newPage({ viewport: { width: 1000, height: 700 }, deviceScaleFactor: 1, acceptDownloads: true });
  page.on("console", (m) => result.console.push(`${m.type()}: ${m.text()}`));
  page.on("pageerror", (e) => result.console.push(`pageerror: ${e.message}`));
  await page.goto(url, { waitUntil: "load", timeout: 60000 });
  await waitForApp(page);

  // 1. A file that is not an image is refused in the page, before any upload.
  await page.setInputFiles("#photo-input", { name: "notes.txt", mimeType: "text/plain", buffer: Buffer.from("hello") });
  await page.click("#upload-button");
  await page.waitForSelector("#upload-error", { timeout: 10000 });
  result.clientError = await page.textContent("#upload-error");
  result.stateAfterClientError = (await body(page)).sceneState;

  // 1b. A file that claims to be a PNG but is not one passes the page's checks; the server
  // refuses it and the page shows the server's {error, code}.
  await page.setInputFiles("#photo-input", { name: "fake.png", mimeType: "image/png", buffer: Buffer.from("this is not a PNG file at all") });
  await page.click("#upload-button");
  await page.waitForFunction(() => document.body.dataset.sceneState === "failed", null, { timeout: 20000, polling: 100 });
  result.serverError = { bodyError: (await body(page)).sceneError, shown: await page.textContent("#job-error") };

  result.cameraAfterBadFile = (await body(page)).cameraSegments ?? null;

  // 1c. The chosen photo's camera before upload (issue 15): its segments and horizon drawn over
  // it in the form's popover, the focal length and gravity the lines give.
  await page.setInputFiles("#photo-input", opt.photo);
  await page.waitForFunction(() => /^[0-9]+$/.test(document.body.dataset.cameraSegments ?? ""), null, { timeout: 30000, polling: 100 });
  await page.click("#upload-form details summary");
  const cam = await body(page);
  result.cameraPreview = {
    segments: Number(cam.cameraSegments),
    focal: cam.cameraFocal ?? null,
    focalUsed: cam.cameraFocalUsed ?? null,
    pitch: cam.cameraPitch ?? null,
    gravityUsed: cam.cameraGravityUsed ?? null,
    horizon: cam.cameraHorizon ?? null,
    lines: await page.$$eval("#camera-preview svg line", (ls) => ls.length),
    horizonDrawn: (await page.$("#camera-horizon")) !== null,
    caption: await page.textContent("#camera-preview figcaption"),
  };
  // A known length: two clicks on the photo, a length in metres.
  const svgBox = await page.locator("#camera-preview svg").boundingBox();
  await page.mouse.click(svgBox.x + svgBox.width * 0.3, svgBox.y + svgBox.height * 0.6);
  await page.mouse.click(svgBox.x + svgBox.width * 0.7, svgBox.y + svgBox.height * 0.6);
  await page.fill("#known-length", "0.25");
  result.knownLength = {
    points: (await body(page)).knownPoints ?? null,
    line: await page.$eval("#known-line", (l) => [l.x1.baseVal.value, l.y1.baseVal.value, l.x2.baseVal.value, l.y2.baseVal.value]).catch(() => null),
  };
  // The objects' volume: from each silhouette by default, the flat slab on request.
  result.objectShape = await page.$eval("#object-shape", (s) => ({ value: s.value, options: [...s.options].map((o) => o.value) }));
  await page.screenshot({ path: path.join(outDir, "camera-preview.png") });
  await page.fill("#known-length", "");
  await page.click("#upload-form details summary");

  // 2. The real upload through the page's inputs; progress arrives over SSE.
  const t0 = Date.now();
  await submitUpload(page, opt);
  const seenStates = new Set();
  const deadline = Date.now() + timeoutMs;
  for (;;) {
    const s = (await body(page)).sceneState;
    seenStates.add(s);
    if (["loaded", "failed", "cancelled"].includes(s)) break;
    if (Date.now() > deadline) throw new Error(`the scene did not finish within ${timeoutMs} ms (state ${s})`);
    await page.waitForTimeout(100);
  }
  result.uploadMs = Date.now() - t0;
  result.seenStates = [...seenStates];
  const afterUpload = await body(page);
  result.upload = { state: afterUpload.sceneState, error: afterUpload.sceneError ?? null, sceneId: afterUpload.sceneId ?? null, assetCount: Number(afterUpload.assetCount ?? -1) };
  result.stages = await page.$$eval("#progress li[data-stage]", (lis) => lis.map((li) => ({ stage: li.dataset.stage, implementation: li.querySelector(".impl")?.textContent ?? null, message: li.querySelector(".msg")?.textContent ?? "" })));
  result.outlinerRows = await page.$$eval("#outliner li[data-asset]", (lis) => lis.map((li) => li.dataset.asset));
  // The server's asset count right after the upload (later steps edit the scene).
  if (afterUpload.sceneId) {
    result.upload.serverAssetCount = await page.evaluate(async (id) => ((await (await fetch(`/api/scenes/${id}`)).json()).document?.scene?.assets ?? []).length, afterUpload.sceneId);
  }
  await settle(page);
  result.uploadPixels = await drawnPixels(page, { file: path.join(outDir, "upload.png") });
  delete result.uploadPixels.hits;
  // Camera view: the viewer looks through the input camera, the photo lies over the canvas.
  if (await page.isEnabled("#camera-view")) {
    await page.click("#camera-view");
    await settle(page);
    await page.waitForSelector("#photo-overlay", { timeout: 5000 });
    const ov = await page.locator("#photo-overlay").boundingBox();
    const cv = await page.locator("#viewport").boundingBox();
    result.cameraView = { state: (await body(page)).cameraView, overlay: ov, canvas: cv };
    await page.locator(".viewport-wrap").screenshot({ path: path.join(outDir, "camera-view.png") });
    await page.click("#camera-view");
    await settle(page);
  }

  // 2b. Editing the uploaded scene with the server: select by clicking (GPU picking), move it
  // with the gizmo (saved with PATCH), draw a box on the photo to add a missed instance (an
  // edit job; the scene reloads), download the scene GLB.
  if (opt["server-edits"] !== "0" && result.upload.state === "loaded" && result.upload.assetCount > 0) {
    const server = (result.server = {});
    const shot = await drawnPixels(page, { file: path.join(outDir, "server-scene.png") });
    const box = await page.locator("#viewport").boundingBox();
    const t = interiorHitNearCentre(shot, box);
    if (!t) throw new Error("the uploaded scene shows no pixels to click");
    const [sx, sy] = [box.x + t[0], box.y + t[1]];
    await page.mouse.click(sx, sy);
    await page.waitForFunction(() => (document.body.dataset.selectedAsset ?? "") !== "", null, { timeout: 10000, polling: 100 });
    let sb = await body(page);
    Object.assign(server, { selected: sb.selectedAsset, pickMethod: sb.pickMethod ?? null, poseBefore: sb.selectedPose });
    await settle(page);
    await page.locator("#viewport").screenshot({ path: path.join(outDir, "server-selected.png") });
    await page.keyboard.press("w");
    await page.keyboard.press("x");
    await page.mouse.move(sx, sy);
    await page.mouse.down();
    await page.mouse.move(sx + 60, sy, { steps: 6 });
    await page.mouse.up();
    await settle(page);
    await page.waitForFunction(() => ["saved", "failed"].includes(document.body.dataset.syncState) && Number(document.body.dataset.syncCount ?? 0) + (document.body.dataset.syncState === "failed" ? 1 : 0) >= 1, null, { timeout: 20000, polling: 100 });
    sb = await body(page);
    Object.assign(server, { poseAfterDrag: sb.selectedPose, syncState: sb.syncState, syncCount: Number(sb.syncCount ?? 0), syncError: sb.syncError ?? "" });
    // The server's copy of an asset, read by the page (same origin).
    const serverAsset = (id) => page.evaluate(async ({ scene, id }) => {
      const doc = await (await fetch(`/api/scenes/${scene}`)).json();
      const a = (doc.document?.scene?.assets ?? []).find((a) => a.id === id);
      return a ? { id: a.id, camera_from_object: a.camera_from_object } : null;
    }, { scene: result.upload.sceneId, id });
    const waitSaved = (n) => page.waitForFunction((n) => document.body.dataset.syncState === "failed" || (document.body.dataset.syncState === "saved" && Number(document.body.dataset.syncCount ?? 0) >= n), n, { timeout: 20000, polling: 100 });
    // Undo is saved too (a PATCH back to the old pose); redo moves it again.
    await page.keyboard.press("Control+z");
    await waitSaved(server.syncCount + 1);
    server.afterUndo = { pose: (await body(page)).selectedPose, syncState: (await body(page)).syncState, server: await serverAsset(server.selected) };
    await page.keyboard.press("Control+Shift+z");
    await waitSaved(server.syncCount + 2);
    server.afterRedo = { pose: (await body(page)).selectedPose, syncState: (await body(page)).syncState, server: await serverAsset(server.selected) };
    if (opt["add-box"]) {
      const [x0, y0, x1, y1] = opt["add-box"].split(",").map(Number);
      server.rowsBefore = await page.$$eval("#outliner li[data-asset]", (lis) => lis.map((li) => li.dataset.asset));
      await page.click("#add-instance");
      await page.waitForSelector("#edit-overlay", { timeout: 10000 });
      // Photo pixels -> page pixels: the overlay's SVG has the photo's view box, fitted like the photo.
      const fit = await page.evaluate(() => {
        const r = document.getElementById("edit-overlay").getBoundingClientRect();
        const [, , w, h] = document.querySelector("#edit-overlay svg").getAttribute("viewBox").split(" ").map(Number);
        const s = Math.min(r.width / w, r.height / h);
        return { left: r.left + (r.width - w * s) / 2, top: r.top + (r.height - h * s) / 2, s };
      });
      const at = (x, y) => [fit.left + x * fit.s, fit.top + y * fit.s];
      await page.mouse.move(...at(x0, y0));
      await page.mouse.down();
      await page.mouse.move(...at((x0 + x1) / 2, (y0 + y1) / 2), { steps: 4 });
      await page.mouse.move(...at(x1, y1), { steps: 4 });
      await page.locator(".viewport-wrap").screenshot({ path: path.join(outDir, "add-box.png") });
      await page.mouse.up();
      const states = new Set();
      const until = Date.now() + timeoutMs;
      for (;;) {
        const s = (await body(page)).editState ?? "";
        states.add(s);
        if (["done", "failed", "cancelled"].includes(s)) break;
        if (Date.now() > until) throw new Error(`the add-instance edit did not finish within ${timeoutMs} ms (state ${s})`);
        await page.waitForTimeout(200);
      }
      sb = await body(page);
      server.addEdit = { state: sb.editState, kind: sb.editKind, id: sb.editId, error: sb.editError ?? "", seen: [...states], shownProgress: await page.textContent("#edit-progress").catch(() => null) };
      server.rowsAfter = await page.$$eval("#outliner li[data-asset]", (lis) => lis.map((li) => li.dataset.asset));
      server.assetCountAfterAdd = Number(sb.assetCount ?? -1);
      // Merge: select a foreground object in the outliner, pick another in "merge with".
      // (Neither the moved asset nor the added one, which later steps check.)
      const fg = (await page.$$eval("#outliner li[data-asset]", (lis) => lis.filter((li) => li.querySelector(".kind")?.textContent === "foreground").map((li) => li.dataset.asset)))
        .filter((id) => id !== server.selected && server.rowsBefore.includes(id));
      if (fg.length >= 2) {
        await page.click(`#outliner li[data-asset="${fg[0]}"] .asset-name`);
        await page.waitForFunction((v) => document.body.dataset.selectedAsset === v, fg[0], { timeout: 10000, polling: 50 });
        await page.selectOption("#merge-with", fg[1]);
        const doneBefore = Number((await body(page)).editsDone ?? 0);
        await page.click("#merge-instances");
        await page.waitForFunction((n) => ["failed", "cancelled"].includes(document.body.dataset.editState) || (document.body.dataset.editState === "done" && Number(document.body.dataset.editsDone ?? 0) > n), doneBefore, { timeout: timeoutMs, polling: 200 });
        sb = await body(page);
        server.merge = { objects: [fg[0], fg[1]], state: sb.editState, kind: sb.editKind, error: sb.editError ?? "", rowsAfter: await page.$$eval("#outliner li[data-asset]", (lis) => lis.map((li) => li.dataset.asset)) };
      }
      await settle(page);
      await page.locator("#viewport").screenshot({ path: path.join(outDir, "after-add.png") });
    }
    const [download] = await Promise.all([page.waitForEvent("download", { timeout: 20000 }), page.click("#download-scene")]);
    server.download = path.join(outDir, "server-scene.glb");
    await download.saveAs(server.download);
    // Delete (after the download): the server removes the asset too.
    const victim = (server.rowsAfter ?? []).find((r) => !(server.rowsBefore ?? []).includes(r));
    if (victim) {
      const before = Number((await body(page)).syncCount ?? 0);
      server.beforeDelete = await serverAsset(victim);
      await page.click(`#outliner li[data-asset="${victim}"] .asset-name`);
      await page.waitForFunction((v) => document.body.dataset.selectedAsset === v, victim, { timeout: 10000, polling: 50 });
      await page.keyboard.press("Delete");
      await waitSaved(before + 1);
      server.afterDelete = { deleted: victim, syncState: (await body(page)).syncState, assetCount: Number((await body(page)).assetCount), server: await serverAsset(victim) };
      // Undo of the delete: the server restores the object (POST .../restore), as it was.
      await page.keyboard.press("Control+z");
      await waitSaved(before + 2);
      const ub = await body(page);
      server.afterUndoDelete = { syncState: ub.syncState, syncError: ub.syncError ?? "", assetCount: Number(ub.assetCount), server: await serverAsset(victim) };
    }
    if ((await body(page)).cameraView === "1") {
      await page.click("#camera-view");
      await settle(page);
    }
  }

  // 3. Editing an opened scene GLB: click an asset, drag it along x, undo, redo, download.
  await page.setInputFiles("#glb-input", opt.glb);
  await page.waitForFunction(() => document.body.dataset.sceneState === "loaded" && Number(document.body.dataset.assetCount) > 0, null, { timeout: 30000, polling: 100 });
  await settle(page);
  const opened = await drawnPixels(page, { file: path.join(outDir, "opened.png") });
  result.opened = { assetCount: Number((await body(page)).assetCount), fraction: opened.fraction };
  const box = await page.locator("#viewport").boundingBox();
  // The drawn pixel nearest the canvas centre.
  const [cx, cy] = [box.width / 2, box.height / 2];
  const target = opened.hits.sort((a, b) => Math.hypot(a[0] - cx, a[1] - cy) - Math.hypot(b[0] - cx, b[1] - cy))[0];
  if (!target) throw new Error("the opened scene shows no pixels to click");
  const [px, py] = [box.x + target[0], box.y + target[1]];
  await page.mouse.click(px, py);
  await page.waitForFunction(() => (document.body.dataset.selectedAsset ?? "") !== "", null, { timeout: 10000, polling: 100 });
  let b = await body(page);
  result.selected = b.selectedAsset;
  result.poseBefore = b.selectedPose;
  result.outlinerSelected = await page.$$eval("#outliner li[data-selected=true]", (lis) => lis.map((li) => li.dataset.asset));
  await settle(page);
  await page.locator("#viewport").screenshot({ path: path.join(outDir, "selected.png") });
  // A click on empty canvas (a corner) clears the selection; then select again.
  await page.mouse.click(box.x + 3, box.y + 3);
  await page.waitForFunction(() => (document.body.dataset.selectedAsset ?? "") === "", null, { timeout: 10000, polling: 100 });
  await page.mouse.click(px, py);
  await page.waitForFunction(() => (document.body.dataset.selectedAsset ?? "") !== "", null, { timeout: 10000, polling: 100 });
  // Move mode, x axis, drag 60 px right.
  await page.keyboard.press("w");
  await page.keyboard.press("x");
  await page.mouse.move(px, py);
  await page.mouse.down();
  await page.mouse.move(px + 60, py, { steps: 6 });
  await page.mouse.up();
  await settle(page);
  result.poseAfterDrag = (await body(page)).selectedPose;
  await page.keyboard.press("Control+z");
  await settle(page);
  result.poseAfterUndo = (await body(page)).selectedPose;
  await page.keyboard.press("Control+Shift+z");
  await settle(page);
  result.poseAfterRedo = (await body(page)).selectedPose;
  // Rotate mode drag, then undo it (the history holds both edits).
  await page.keyboard.press("e");
  result.modeAfterE = (await body(page)).gizmoMode;
  await page.keyboard.press("w");

  const [download] = await Promise.all([page.waitForEvent("download", { timeout: 20000 }), page.click("#download-scene")]);
  result.downloadName = download.suggestedFilename();
  result.download = path.join(outDir, "downloaded-scene.glb");
  await download.saveAs(result.download);
  const [assetDownload] = await Promise.all([page.waitForEvent("download", { timeout: 20000 }), page.click("#download-asset")]);
  result.assetDownloadName = assetDownload.suggestedFilename();
  result.assetDownload = path.join(outDir, "downloaded-asset.glb");
  await assetDownload.saveAs(result.assetDownload);

  // Delete removes the asset; undo brings it back.
  await page.keyboard.press("Delete");
  await settle(page);
  result.countAfterDelete = Number((await body(page)).assetCount);
  await page.keyboard.press("Control+z");
  await settle(page);
  result.countAfterUndoDelete = Number((await body(page)).assetCount);

  // 5. Cancel: a second upload, cancelled while it runs.
  await page.setInputFiles("#photo-input", opt.photo);
  await page.click("#upload-button");
  await page.waitForSelector("#cancel-button", { timeout: 30000 });
  await page.waitForFunction(() => ["queued", "running"].includes(document.body.dataset.sceneState), null, { timeout: 30000, polling: 50 });
  await page.click("#cancel-button");
  await page.waitForFunction(() => ["cancelled", "loaded", "failed"].includes(document.body.dataset.sceneState), null, { timeout: 60000, polling: 100 });
  result.afterCancel = { state: (await body(page)).sceneState, message: await page.textContent("#job-error").catch(() => null) };
} catch (e) {
  result.error = String(e && e.message ? e.message : e);
} finally {
  await browser.close();
}
await writeFile(path.join(outDir, "app_flow.json"), JSON.stringify(result, null, 1));
console.log(JSON.stringify(result));
process.exit(result.error ? 1 : 0);
