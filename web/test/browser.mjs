// What the browser tests share: headless Chromium (Debian's) through puppeteer-core, a page that
// records its console errors and every request that is not to the file itself, and the share of
// the 3-D view's canvas that is not the white background.
import puppeteer from "puppeteer-core";
import path from "node:path";

export const fail = (test, why) => { console.error(test + ": " + why); process.exit(1); };

export async function open(file, width, height) {
  const browser = await puppeteer.launch({
    executablePath: process.env.CHROMIUM || "/usr/bin/chromium",
    headless: "new",
    args: ["--no-sandbox", "--use-gl=swiftshader", "--enable-unsafe-swiftshader", `--window-size=${width},${height}`],
  });
  const page = await browser.newPage();
  await page.setViewport({ width, height });
  const errors = [], requests = [];
  page.on("console", (m) => { if (m.type() === "error") errors.push(m.text()); });
  page.on("pageerror", (e) => errors.push(String(e)));
  page.on("request", (r) => { if (!/^(file|data|blob):/.test(r.url())) requests.push(r.url()); });
  await page.goto("file://" + path.resolve(file), { waitUntil: "load" });
  await page.waitForFunction(() => window.photochargeView !== undefined, { timeout: 20000 });
  return { browser, page, errors, requests };
}

/// The fraction of the view's canvas pixels that are not (near) white, after scrolling to it.
export function colouredFraction(page) {
  return page.evaluate(() => {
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
}
