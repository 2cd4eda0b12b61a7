// Drive `warpskin view`'s page in headless Chromium (playwright-core, Debian's chromium).
// Usage: node tests/js/view_page.mjs URL OUT_DIR FRAME_A FRAME_B
// Loads the page, waits for the model, shows FRAME_A then FRAME_B through the scrubber
// (<input type="range">, an input event as a user's drag sends) and screenshots each
// (OUT_DIR/frame_A.png, frame_B.png); toggles Play/Pause with Space; prints a JSON report.
import { chromium } from 'playwright-core';

const [url, outDir, frameA, frameB] = process.argv.slice(2);
const browser = await chromium.launch({
  executablePath: process.env.CHROMIUM || '/usr/bin/chromium',
  args: ['--headless', '--no-sandbox', '--disable-gpu', '--disable-background-networking',
    '--disable-component-update', '--disable-sync', '--no-first-run'],
});
const report = { console: [], pageErrors: [], requests: [], frames: {} };
try {
  const page = await browser.newPage({ viewport: { width: 640, height: 480 } });
  page.on('console', (m) => report.console.push({ type: m.type(), text: m.text() }));
  page.on('pageerror', (e) => report.pageErrors.push(String(e)));
  page.on('request', (r) => report.requests.push(r.url()));
  await page.goto(url);
  await page.waitForSelector('body[data-ready="1"]', { timeout: 120000 });
  const info = () => page.evaluate(() => ({
    frame: window.warpskinViewer.frame, frames: window.warpskinViewer.frames,
    fps: window.warpskinViewer.fps, playing: window.warpskinViewer.playing,
    slider: document.getElementById('time').value, label: document.getElementById('frame').value,
    fpsLabel: document.getElementById('fps').value,
  }));
  report.loaded = await info();
  for (const frame of [frameA, frameB]) {
    await page.$eval('#time', (el, value) => {
      el.value = value;
      el.dispatchEvent(new Event('input', { bubbles: true }));
    }, frame);
    await page.evaluate(() => new Promise((done) => requestAnimationFrame(() => requestAnimationFrame(done))));
    report.frames[frame] = await info();
    await page.locator('#view canvas').screenshot({ path: `${outDir}/frame_${frame}.png` });
  }
  await page.keyboard.press('Space');
  report.afterSpace = await info();
  await page.waitForTimeout(300);
  report.whilePlaying = await info();
  await page.keyboard.press('Space');
  report.afterSecondSpace = await info();
  await page.check('#wireframe');
  await page.check('#joints');
  await page.evaluate(() => new Promise((done) => requestAnimationFrame(() => requestAnimationFrame(done))));
  await page.locator('#view canvas').screenshot({ path: `${outDir}/toggles.png` });
  await page.screenshot({ path: `${outDir}/page.png` });
} finally {
  await browser.close();
}
process.stdout.write(JSON.stringify(report));
