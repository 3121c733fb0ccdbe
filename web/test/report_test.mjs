// A study's report.html in headless Chromium: it loads with no console error and no network
// request, holds the 3-D view (a canvas that is not blank), and a table sorts on a click of its
// header (ascending, then descending). Usage: node report_test.mjs REPORT.html SCREENSHOT_DIR
import path from "node:path";
import fs from "node:fs";
import { open, colouredFraction, fail as failed } from "./browser.mjs";

const [file, shots] = process.argv.slice(2);
const fail = (why) => failed("report_test", why);
fs.mkdirSync(shots, { recursive: true });
const { browser, page, errors, requests } = await open(file, 1200, 900);
try {
  if (errors.length) fail("console errors: " + errors.join(" | "));
  if (requests.length) fail("network requests: " + requests.join(" "));
  // The 3-D view, scrolled to: its canvas holds more than the white background.
  const coloured = await colouredFraction(page);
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
