// Texture editing in headless Chromium with WebGPU (SwiftShader; the flags of app_flow.mjs):
// upload a real photo, select an object, type a prompt, watch the view thumbnails arrive, wait
// for the page's own GPU back-projection preview, compare screenshots before and after, accept,
// download the scene GLB from the page and the server's, then revert. With --view-image the
// user's picture for view 0 (front) is picked first (after --bad-view-image, a file the panel
// must refuse), and the view-00 thumbnail's opaque pixels are measured. Prints one JSON line with what it saw; used by
// tests/tests/browser_texture.rs, which makes the assertions.
//
//   node texture_flow.mjs URL OUT_DIR --photo=P --depth=D --depth-scale=S --intrinsics=fx,fy,cx,cy
//                         --prompt=TEXT [--views=N] [--texture-size=N] [--timeout-ms=N]
//                         [--view-image=PNG] [--bad-view-image=FILE]
import { parseOptions, launchWebGpuBrowser, body, settle, waitForApp, submitUpload, waitForScene, startFrameRecorder, stopFrameRecorder } from "./common.mjs";
import { writeFile } from "node:fs/promises";
import path from "node:path";

const [url, outDir, ...rest] = process.argv.slice(2);
if (!url || !outDir) {
  console.error("usage: node texture_flow.mjs URL OUT_DIR --photo=P [--depth=D --depth-scale=S] [--intrinsics=K] --prompt=TEXT");
  process.exit(2);
}
const opt = parseOptions(rest);
const timeoutMs = Number(opt["timeout-ms"] ?? 240000);

const result = { console: [] };


async function waitState(page, states, ms) {
  const deadline = Date.now() + ms;
  for (;;) {
    const b = await body(page);
    if (states.includes(b.textureState)) return b;
    if (b.textureState === "failed") throw new Error(`texture edit failed: ${b.textureError}`);
    if (Date.now() > deadline) throw new Error(`texture state ${b.textureState} after ${ms} ms, waiting for ${states}`);
    await page.waitForTimeout(100);
  }
}

// Mean RGB of `after` and `before` over the pixels that differ between them by more than 24 in
// some channel (the asset whose texture changed), sampled every 2 px.
async function changedPixels(page, before, after) {
  return await page.evaluate(async ({ a, b }) => {
    const decode = async (b64) => {
      const img = new Image();
      img.src = "data:image/png;base64," + b64;
      await img.decode();
      const c = document.createElement("canvas");
      c.width = img.width;
      c.height = img.height;
      const g = c.getContext("2d");
      g.drawImage(img, 0, 0);
      return { w: c.width, h: c.height, d: g.getImageData(0, 0, c.width, c.height).data };
    };
    const [x, y] = [await decode(a), await decode(b)];
    let n = 0, total = 0;
    const sa = [0, 0, 0], sb = [0, 0, 0];
    for (let j = 0; j < Math.min(x.h, y.h); j += 2) {
      for (let i = 0; i < Math.min(x.w, y.w); i += 2) {
        total++;
        const k = 4 * (j * x.w + i);
        let diff = 0;
        for (let c = 0; c < 3; c++) diff = Math.max(diff, Math.abs(x.d[k + c] - y.d[k + c]));
        if (diff > 24) {
          n++;
          for (let c = 0; c < 3; c++) { sa[c] += x.d[k + c]; sb[c] += y.d[k + c]; }
        }
      }
    }
    return { changed: n, fraction: n / total, before: sa.map((v) => v / Math.max(n, 1)), after: sb.map((v) => v / Math.max(n, 1)) };
  }, { a: before.toString("base64"), b: after.toString("base64") });
}

const browser = await launchWebGpuBrowser();
try {
  const page = await browser.newPage({ viewport: { width: 1100, height: 760 }, deviceScaleFactor: 1, acceptDownloads: true });
  page.on("console", (m) => result.console.push(`${m.type()}: ${m.text()}`));
  page.on("pageerror", (e) => result.console.push(`pageerror: ${e.message}`));
  await page.goto(url, { waitUntil: "load", timeout: 60000 });
  await waitForApp(page);

  // 1. Upload the photo with its depth map and intrinsics; wait for the scene.
  await submitUpload(page, opt);
  let b = await waitForScene(page, timeoutMs);
  result.scene = { state: b.sceneState, error: b.sceneError ?? null, id: b.sceneId ?? null, assetCount: Number(b.assetCount ?? -1) };
  if (b.sceneState !== "loaded") throw new Error(`the scene did not load: ${b.sceneState} ${b.sceneError}`);

  // 2. Select the first object in the outliner and frame it.
  const objects = await page.$$eval("#outliner li[data-asset]", (lis) => lis.map((li) => li.dataset.asset).filter((id) => id.startsWith("object-")));
  if (objects.length === 0) throw new Error("the scene has no object to texture");
  result.object = opt.object ?? objects[0];
  await page.click(`#outliner li[data-asset="${result.object}"] .asset-name`);
  await page.waitForFunction((id) => document.body.dataset.selectedAsset === id, result.object, { timeout: 10000, polling: 100 });
  await page.keyboard.press("f");
  await settle(page);
  const before = await page.locator("#viewport").screenshot({ path: path.join(outDir, "before.png") });

  // 3. Prompt, generate; the thumbnails arrive while the edit runs.
  await page.fill("#texture-prompt", opt.prompt);
  await page.click("#texture-form details summary");
  if (opt.views) await page.fill("#texture-views", opt.views);
  if (opt["texture-size"]) await page.fill("#texture-size", opt["texture-size"]);
  await page.click("#texture-form details summary");
  if (opt["bad-view-image"]) {
    await page.setInputFiles("#texture-picture", opt["bad-view-image"]);
    await page.waitForFunction(() => (document.body.dataset.texturePictureError ?? "") !== "", null, { timeout: 10000, polling: 100 });
    b = await body(page);
    result.badPicture = { error: b.texturePictureError, shown: await page.textContent("#texture-picture-error").catch(() => null), pictures: b.texturePictures ?? "" };
  }
  if (opt["view-image"]) {
    await page.selectOption("#texture-picture-view", "0");
    await page.setInputFiles("#texture-picture", opt["view-image"]);
    await page.waitForFunction(() => document.body.dataset.texturePictures === "0", null, { timeout: 10000, polling: 100 });
    await page.waitForFunction(() => { const i = document.querySelector("#texture-pictures img"); return i && i.complete && i.naturalWidth > 0; }, null, { timeout: 10000, polling: 100 });
    b = await body(page);
    result.picture = { pictures: b.texturePictures, error: b.texturePictureError ?? "", thumbs: await page.$$eval("#texture-pictures figure", (fs) => fs.map((f) => f.dataset.view)) };
  }
  // Frames from the click to the preview (the views arriving, the page's back-projection).
  await startFrameRecorder(page, "textureState");
  const t0 = Date.now();
  await page.click("#texture-generate");
  result.thumbsWhileGenerating = 0;
  const deadline = Date.now() + timeoutMs;
  for (;;) {
    b = await body(page);
    if (b.textureState === "generating") result.thumbsWhileGenerating = Math.max(result.thumbsWhileGenerating, Number(b.textureViews ?? 0));
    result.sse = { events: Number(b.textureEvents ?? 0), state: b.textureSse ?? null };
    if (["preview", "server-only", "failed"].includes(b.textureState)) break;
    if (Date.now() > deadline) throw new Error(`no preview within ${timeoutMs} ms (state ${b.textureState})`);
    await page.waitForTimeout(100);
  }
  result.editMs = Date.now() - t0;
  result.framesDuringEdit = await stopFrameRecorder(page);
  result.preview = { state: b.textureState, error: b.textureError ?? null, edit: b.textureEdit ?? null, views: Number(b.textureViews ?? 0), psnr: b.texturePsnr ? Number(b.texturePsnr) : null, seen: b.textureSeen ? Number(b.textureSeen) : null, gpuMs: Number(b.textureGpuMs ?? -1) };
  if (b.textureState !== "preview") throw new Error(`no in-page preview: ${b.textureState} ${b.textureError ?? ""}`);
  result.thumbnails = await page.$$eval("#texture-thumbs img", (imgs) => imgs.map((i) => ({ file: i.dataset.file, loaded: i.complete && i.naturalWidth > 0 })));
  result.psnrText = await page.textContent("#texture-psnr").catch(() => null);
  // Mean colour of the view-00 thumbnail's opaque pixels (where the asset is seen).
  result.view0 = await page.$eval('#texture-thumbs img[data-file="view-00.png"]', async (img) => {
    if (!img.complete || img.naturalWidth === 0) await img.decode();
    const c = document.createElement("canvas");
    c.width = img.naturalWidth;
    c.height = img.naturalHeight;
    const g = c.getContext("2d");
    g.drawImage(img, 0, 0);
    const d = g.getImageData(0, 0, c.width, c.height).data;
    let n = 0, far = 0;
    const s = [0, 0, 0];
    for (let k = 0; k < d.length; k += 4) {
      if (d[k + 3] !== 255) continue;
      n++;
      for (let c2 = 0; c2 < 3; c2++) s[c2] += d[k + c2];
    }
    const mean = s.map((v) => v / Math.max(n, 1));
    for (let k = 0; k < d.length; k += 4) {
      if (d[k + 3] === 255 && Math.max(Math.abs(d[k] - mean[0]), Math.abs(d[k + 1] - mean[1]), Math.abs(d[k + 2] - mean[2])) > 8) far++;
    }
    return { width: c.width, opaque: n, mean, far };
  }).catch((e) => ({ error: String(e) }));
  await settle(page);
  const after = await page.locator("#viewport").screenshot({ path: path.join(outDir, "preview.png") });
  result.previewPixels = await changedPixels(page, before, after);
  await page.locator("#texture-panel").screenshot({ path: path.join(outDir, "panel.png") });

  // 4. Accept; the asset is reloaded from the server's updated scene; download the scene.
  await page.click("#texture-accept");
  await waitState(page, ["accepted"], 60000);
  await settle(page);
  const accepted = await page.locator("#viewport").screenshot({ path: path.join(outDir, "accepted.png") });
  result.acceptedPixels = await changedPixels(page, before, accepted);
  const [download] = await Promise.all([page.waitForEvent("download", { timeout: 20000 }), page.click("#download-scene")]);
  result.download = path.join(outDir, "textured-scene.glb");
  await download.saveAs(result.download);
  result.sceneId = (await body(page)).sceneId;
  const sceneGlb = async (file) => {
    const r = await fetch(new URL(`api/scenes/${result.sceneId}/scene.glb`, url));
    if (!r.ok) throw new Error(`GET scene.glb: HTTP ${r.status}`);
    await writeFile(file, Buffer.from(await r.arrayBuffer()));
    return file;
  };
  result.serverAccepted = await sceneGlb(path.join(outDir, "server-accepted.glb"));

  // 5. Revert the accepted edit: the server restores the material, the page reloads the asset.
  await page.click("#texture-revert");
  await waitState(page, ["reverted"], 60000);
  await settle(page);
  const reverted = await page.locator("#viewport").screenshot({ path: path.join(outDir, "reverted.png") });
  result.revertedPixels = await changedPixels(page, before, reverted);
  result.serverReverted = await sceneGlb(path.join(outDir, "server-reverted.glb"));
} catch (e) {
  result.error = String(e && e.message ? e.message : e);
} finally {
  await browser.close();
}
await writeFile(path.join(outDir, "texture_flow.json"), JSON.stringify(result, null, 1));
console.log(JSON.stringify(result));
process.exit(result.error ? 1 : 0);
