// A study's report.html in headless Chromium: it loads with no console error and no network
// request, holds the 3-D view (a canvas that is not blank), and a table sorts on a click of its
// header (ascending, then descending). Usage: node report_test.mjs REPORT.html SCREENSHOT_DIR
import puppeteer from "puppeteer-core";
import path from "node:path";
import fs from "node:fs";

const [file, shots] = process.argv.slice(2);
const fail = (why) => { console.error("report_test: " + why); process.exit(1); };
fs.mkdirSync(shots, { recursive: true });
const browser = await puppeteer.launch({
  executablePath: process.env.CHROMIUM || "/usr/bin/chromium",
  headless: "new",
  args: ["--no-sandbox", "--use-gl=swiftshader", "--enable-unsafe-swiftshader"],
});
try {
  const page = await browser.newPage();
  await page.setViewport({ width: 1200, height: 900 });
  const errors = [], requests = [];
  page.on("console", (m) => { if (m.type() === "error") errors.push(m.text()); });
  page.on("pageerror", (e) => errors.push(String(e)));
  page.on("request", (r) => { if (!/^(file|data|blob):/.test(r.url())) requests.push(r.url()); });
  await page.goto("file://" + path.resolve(file), { waitUntil: "load" });
  await page.waitForFunction(() => window.photochargeView !== undefined, { timeout: 20000 });
  if (errors.length) fail("console errors: " + errors.join(" | "));
  if (requests.length) fail("network requests: " + requests.join(" "));
  // The 3-D view, scrolled to: its canvas holds more than the white background.
  const coloured = await page.evaluate(() => {
    document.getElementById("photocharge-view").scrollIntoView();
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
  if (!(coloured > 0.05)) fail("the 3-D view is blank (" + coloured + " of its pixels coloured)");
  await page.screenshot({ path: path.join(shots, "report-view.png") });
  const images = await page.$$eval("img", (l) => l.filter((i) => i.complete && i.naturalWidth > 0).length);
  // The first table whose second column is numeric in every row: sort it by that column.
  const sorted = await page.evaluate(() => {
    const num = (t) => parseFloat(t.replace("−", "-"));
    for (const [k, table] of Array.from(document.querySelectorAll("table.sortable")).entries()) {
      const rows = Array.from(table.tBodies[0].rows);
      if (rows.length < 3 || rows.some((r) => !r.cells[1] || isNaN(num(r.cells[1].textContent)))) continue;
      const col = () => Array.from(table.tBodies[0].rows).map((r) => num(r.cells[1].textContent));
      const th = table.querySelectorAll("th")[1];
      th.scrollIntoView();
      return { k, before: col() };
    }
    return null;
  });
  if (!sorted) fail("no table with a numeric column to sort");
  const header = (await page.$$("table.sortable"))[sorted.k];
  const th = (await header.$$("th"))[1];
  const column = () => page.evaluate((k) => {
    const t = document.querySelectorAll("table.sortable")[k];
    return Array.from(t.tBodies[0].rows).map((r) => parseFloat(r.cells[1].textContent.replace("−", "-")));
  }, sorted.k);
  await th.click();
  const up = await column();
  await th.click();
  const down = await column();
  const ascending = (a) => a.every((v, i) => i === 0 || a[i - 1] <= v);
  if (!ascending(up)) fail("one click did not sort ascending: " + up.join(", "));
  if (!ascending([...down].reverse())) fail("a second click did not sort descending: " + down.join(", "));
  await page.screenshot({ path: path.join(shots, "report.png"), fullPage: false });
  if (errors.length) fail("console errors: " + errors.join(" | "));
  console.log("report_test: ok: " + images + " figures, table " + sorted.k + " sorted (" + up.length + " rows)");
} finally {
  await browser.close();
}
