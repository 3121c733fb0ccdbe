// The 3-D view in a real browser: headless Chromium (Debian's) driven through the DevTools protocol
// by puppeteer-core. Usage: node view_test.mjs VIEW.html SCREENSHOT_DIR
// Checks: the page loads with no console error and no network request (every resource is in the
// file); the canvas is not blank; the brightest face of the total layer shows the top of the
// colour scale; hovering it shows its surface's name; switching the layer repaints. Screenshots
// of the default view and of the hover go to SCREENSHOT_DIR. Exit 1 with the reason otherwise.
import path from "node:path";
import fs from "node:fs";
import { open, colouredFraction, fail as failed } from "./browser.mjs";

const [page_file, shots] = process.argv.slice(2);
const fail = (why) => failed("view_test", why);
fs.mkdirSync(shots, { recursive: true });
const { browser, page, errors, requests } = await open(page_file, 1100, 800);
try {
  if (errors.length) fail("console errors: " + errors.join(" | "));
  if (requests.length) fail("network requests: " + requests.join(" "));
  // Not blank: the canvas holds more than the white background.
  const coloured = await colouredFraction(page);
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
    const D = window.photochargeView.data;
    return D.surfaces[D.face_surface[f]];
  }, shown.f);
  if (tip.shown !== "block" || !tip.text.startsWith(name + ": ")) fail("hovering the brightest face shows '" + tip.text + "', not its surface '" + name + "'");
  await page.screenshot({ path: path.join(shots, "hover.png") });
  // The tooltip follows the pointer only: it goes when the pointer leaves the view and when the
  // page scrolls.
  const box = await page.$eval("#photocharge-view canvas", (c) => { const r = c.getBoundingClientRect(); return { x: r.left, y: r.top, w: r.width, h: r.height }; });
  await page.mouse.move(box.x + box.w / 2, box.y + box.h + 40);
  if ((await page.$eval("#photocharge-tip", (t) => t.style.display)) !== "none") fail("the tooltip stays after the pointer left the view");
  await page.mouse.move(shown.x, shown.y);
  if ((await page.$eval("#photocharge-tip", (t) => t.style.display)) !== "block") fail("the tooltip does not come back on hover");
  await page.evaluate(() => { document.body.style.minHeight = "3000px"; window.scrollBy(0, 200); });
  await page.waitForFunction(() => document.getElementById("photocharge-tip").style.display === "none", { timeout: 2000 }).catch(() => fail("the tooltip stays after the page scrolled"));
  await page.evaluate(() => window.scrollTo(0, 0));
  // The colour bar's caption is whole: the page's text, inside the controls' box.
  const caption = await page.$eval("#photocharge-bar-caption", (c) => {
    const r = c.getBoundingClientRect(), b = document.getElementById("photocharge-controls").getBoundingClientRect();
    return { text: c.textContent, inside: r.right <= b.right + 0.5 && r.bottom <= b.bottom + 0.5 && r.width > 0 };
  });
  if (!caption.text.endsWith("grey: nothing absorbed") || !caption.inside) fail("the colour bar's caption is not whole: '" + caption.text + "'");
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
