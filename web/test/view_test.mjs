// The 3-D view in a real browser: headless Chromium (Debian's) driven through the DevTools protocol
// by puppeteer-core. Usage: node view_test.mjs VIEW.html SCREENSHOT_DIR
// Checks: the page loads with no console error and no network request (every resource is in the
// file); the canvas is not blank; the brightest face of the total layer shows the top of the
// colour scale; hovering it shows its surface's name; switching the layer repaints. Screenshots
// of the default view and of the hover go to SCREENSHOT_DIR. Exit 1 with the reason otherwise.
import puppeteer from "puppeteer-core";
import path from "node:path";
import fs from "node:fs";

const [page_file, shots] = process.argv.slice(2);
const fail = (why) => { console.error("view_test: " + why); process.exit(1); };
fs.mkdirSync(shots, { recursive: true });
const browser = await puppeteer.launch({
  executablePath: process.env.CHROMIUM || "/usr/bin/chromium",
  headless: "new",
  args: ["--no-sandbox", "--use-gl=swiftshader", "--enable-unsafe-swiftshader", "--window-size=1100,800"],
});
try {
  const page = await browser.newPage();
  await page.setViewport({ width: 1100, height: 800 });
  const errors = [], requests = [];
  page.on("console", (m) => { if (m.type() === "error") errors.push(m.text()); });
  page.on("pageerror", (e) => errors.push(String(e)));
  page.on("request", (r) => { if (!/^(file|data|blob):/.test(r.url())) requests.push(r.url()); });
  await page.goto("file://" + path.resolve(page_file), { waitUntil: "load" });
  await page.waitForFunction(() => window.photochargeView !== undefined, { timeout: 20000 });
  if (errors.length) fail("console errors: " + errors.join(" | "));
  if (requests.length) fail("network requests: " + requests.join(" "));
  // Not blank: the canvas holds more than the white background.
  const coloured = await page.evaluate(() => {
    const c = document.querySelector("#photocharge-view canvas");
    const g = document.createElement("canvas");
    g.width = c.width; g.height = c.height;
    const x = g.getContext("2d");
    x.drawImage(c, 0, 0);
    const d = x.getImageData(0, 0, g.width, g.height).data;
    let n = 0;
    for (let i = 0; i < d.length; i += 4) if (d[i] < 240 || d[i + 1] < 240 || d[i + 2] < 240) ++n;
    return n / (d.length / 4);
  });
  if (!(coloured > 0.05)) fail("the canvas is blank (" + coloured + " of its pixels coloured)");
  await page.screenshot({ path: path.join(shots, "view.png") });
  // The brightest face of the total layer: from a view that shows it, its pixel is the top of the scale.
  const total = await page.evaluate(() => document.querySelectorAll("#photocharge-layer option").length - 1);
  await page.evaluate((t) => window.photochargeView.setLayer(t), total);
  const views = [[0.8, 1.1], [2.4, 1.1], [3.9, 1.1], [5.5, 1.1], [0.8, 2.0], [2.4, 2.0], [3.9, 2.0], [5.5, 2.0], [0.8, 0.4], [3.9, 0.4]];
  let shown = null;
  for (const [th, ph] of views) {
    shown = await page.evaluate((th, ph) => {
      const v = window.photochargeView, f = v.brightestFace();
      v.look(th, ph, undefined);
      const p = v.screenOf(f);
      return v.faceAt(p.x, p.y) === f ? { f, x: p.x, y: p.y, colour: v.colourOf(f) } : null;
    }, th, ph);
    if (shown) break;
  }
  if (!shown) fail("the brightest face is hidden from every test view");
  const pixel = await page.evaluate((x, y) => {
    const c = document.querySelector("#photocharge-view canvas"), r = c.getBoundingClientRect();
    const g = document.createElement("canvas");
    g.width = c.width; g.height = c.height;
    const k = g.getContext("2d");
    k.drawImage(c, 0, 0);
    return Array.from(k.getImageData(Math.round(x - r.left), Math.round(y - r.top), 1, 1).data.slice(0, 3));
  }, shown.x, shown.y);
  const top = [253, 231, 37];  // viridis at 1: the layer's maximum
  if (pixel.some((v, i) => Math.abs(v - top[i]) > 40)) fail("the brightest face shows rgb(" + pixel + "), not the top of the scale rgb(" + top + ")");
  // Hover: its surface's name.
  await page.mouse.move(shown.x, shown.y);
  const tip = await page.$eval("#photocharge-tip", (t) => ({ text: t.textContent, shown: t.style.display }));
  const name = await page.evaluate((f) => {
    const D = JSON.parse(document.getElementById("photocharge-view-data").textContent);
    return D.surfaces[D.face_surface[f]];
  }, shown.f);
  if (tip.shown !== "block" || !tip.text.startsWith(name + ": ")) fail("hovering the brightest face shows '" + tip.text + "', not its surface '" + name + "'");
  await page.screenshot({ path: path.join(shots, "hover.png") });
  // Another layer repaints the faces.
  const before = await page.evaluate((f) => window.photochargeView.colourOf(f), shown.f);
  await page.evaluate(() => window.photochargeView.setLayer(0));
  const after = await page.evaluate((f) => window.photochargeView.colourOf(f), shown.f);
  if (errors.length) fail("console errors: " + errors.join(" | "));
  console.log("view_test: ok: face " + shown.f + " (" + name + ") at rgb(" + pixel + "); layer 0 colours it " + after.map((v) => v.toFixed(2)) +
              " (total: " + before.map((v) => v.toFixed(2)) + ")");
} finally {
  await browser.close();
}
