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
