// Opens a run's report.html in headless Chromium (Debian's /usr/bin/chromium, driven by
// playwright-core) and checks it against the run folder's own files:
//   - no console error, no uncaught exception, no request other than file: and data:;
//   - the trial picker lists every trial of recordings.json;
//   - moving the time slider puts the drawn recorded arm at the recorded joint angles of that
//     knot: the shoulder→elbow and elbow→wrist directions read back from the SVG circles
//     (cx, cy in mm, cy = −z) give q1 and q1 + q2 of recordings.json (planar arm);
//   - Play advances the animation;
//   - a phone-width viewport (390 px) has no horizontal overflow;
// and saves screenshots. Usage: node report.test.mjs RUN_DIR OUT_DIR
import { chromium } from "playwright-core";
import fs from "node:fs";
import os from "node:os";
import path from "node:path";
import { pathToFileURL } from "node:url";

const [runDir, outDir] = process.argv.slice(2);
if (!runDir || !outDir) {
  console.error("usage: node report.test.mjs RUN_DIR OUT_DIR");
  process.exit(2);
}
const report = path.resolve(runDir, "report.html");
const recordings = JSON.parse(fs.readFileSync(path.join(runDir, "recordings.json"), "utf8")).trials;
fs.mkdirSync(outDir, { recursive: true });
const failures = [];
const check = (ok, what) => {
  if (!ok) failures.push(what);
  console.log((ok ? "ok   " : "FAIL ") + what);
};

const profile = fs.mkdtempSync(path.join(os.tmpdir(), "moirl-chromium-"));
// a fresh profile (--user-data-dir) per run
const browser = await chromium.launchPersistentContext(profile, {
  executablePath: process.env.CHROMIUM || "/usr/bin/chromium",
  headless: true,
  viewport: { width: 1280, height: 900 },
  args: [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
  ],
});
try {
  const page = browser.pages()[0] || (await browser.newPage());
  const errors = [];
  const requests = [];
  page.on("console", (m) => { if (m.type() === "error") errors.push("console: " + m.text()); });
  page.on("pageerror", (e) => errors.push("exception: " + e.message));
  page.on("request", (r) => { if (!/^(file|data):/.test(r.url())) requests.push(r.url()); });
  await page.goto(pathToFileURL(report).href);
  try {
    await page.waitForSelector("body[data-ready='1']", { timeout: 20000 });
  } catch (e) {
    throw new Error("the page did not finish drawing (" + e.message.split("\n")[0] + "): " + errors.join(" | "));
  }

  // the picker lists every trial
  const listed = await page.$$eval("#trial option", (os) => os.map((o) => o.dataset.id));
  const ids = recordings.map((t) => t.id);
  check(listed.length === ids.length && ids.every((id) => listed.includes(id)),
    `trial picker lists every trial (${listed.length} options, ${ids.length} trials)`);

  // pick a trial in the middle of the list, move the slider, read the arm back
  const pick = ids[Math.floor(ids.length / 2)];
  const rec = recordings.find((t) => t.id === pick);
  await page.selectOption("#trial", { index: listed.indexOf(pick) });
  const max = Number(await page.getAttribute("#slider", "max"));
  const read = () => page.evaluate(() => {
    const at = (n) => {
      const c = document.querySelector(`#arm circle.pt[data-track='recorded'][data-point='${n}']`);
      return c ? [Number(c.getAttribute("cx")), Number(c.getAttribute("cy"))] : null;
    };
    return { knot: Number(document.getElementById("arm").dataset.knot), s: at("shoulder"), e: at("elbow"), w: at("wrist") };
  });
  let previous = null;
  let worst = 0;
  for (const f of [0, Math.floor(max / 3), Math.floor((2 * max) / 3), max]) {
    await page.evaluate((v) => {
      const s = document.getElementById("slider");
      s.value = String(v);
      s.dispatchEvent(new Event("input", { bubbles: true }));
    }, f);
    const r = await read();
    if (!(r.s && r.e && r.w)) { check(false, "recorded arm has shoulder, elbow and wrist circles"); break; }
    const q = rec.q[r.knot];
    // SVG y is −z: the upper arm hangs along −z at q1 = 0, q1 > 0 forwards (+x)
    const q1 = Math.atan2(r.e[0] - r.s[0], r.e[1] - r.s[1]);
    const q12 = Math.atan2(r.w[0] - r.e[0], r.w[1] - r.e[1]);
    const err = Math.max(Math.abs(q1 - q[0]), Math.abs(q12 - (q[0] + q[1])));
    worst = Math.max(worst, err);
    check(err < 2e-3, `slider ${f}/${max} → knot ${r.knot}: drawn q1 ${q1.toFixed(4)}, q1+q2 ${q12.toFixed(4)} rad against recorded ${q[0].toFixed(4)}, ${(q[0] + q[1]).toFixed(4)}`);
    if (previous) check(previous.knot !== r.knot && (previous.e[0] !== r.e[0] || previous.e[1] !== r.e[1]), `the arm moved between knots ${previous.knot} and ${r.knot}`);
    previous = r;
  }
  check(previous && previous.knot === rec.q.length - 1, "the slider's end is the recording's last knot");
  console.log(`largest angle error ${worst.toExponential(2)} rad`);

  // play advances the frame
  await page.evaluate(() => { const s = document.getElementById("slider"); s.value = "0"; s.dispatchEvent(new Event("input")); });
  await page.click("#play");
  await page.waitForTimeout(400);
  const frame = Number(await page.getAttribute("#arm", "data-frame"));
  check(frame > 0, `Play advances the animation (frame ${frame} after 0.4 s)`);
  await page.click("#play");

  // a sortable table sorts
  const before = await page.$$eval("#table-protocols tbody tr td:first-child", (c) => c.map((x) => x.textContent));
  await page.click("#table-protocols th:nth-child(7)");
  const after = await page.$$eval("#table-protocols tbody tr td:nth-child(7)", (c) => c.map((x) => Number(x.textContent)));
  check(after.every((v, i) => i === 0 || !(v < after[i - 1])) && before.length === after.length, "clicking a header sorts the protocols table");

  await page.locator("#trial-section").screenshot({ path: path.join(outDir, "report-trial.png") });
  await page.screenshot({ path: path.join(outDir, "report.png"), fullPage: false });

  // phone width: nothing wider than the screen
  await page.setViewportSize({ width: 390, height: 844 });
  await page.waitForTimeout(100);
  const overflow = await page.evaluate(() => ({ doc: document.documentElement.scrollWidth, view: window.innerWidth }));
  check(overflow.doc <= overflow.view, `no horizontal overflow at 390 px (document ${overflow.doc} px wide)`);
  await page.screenshot({ path: path.join(outDir, "report-phone.png"), fullPage: false });

  check(errors.length === 0, "no console errors" + (errors.length ? ": " + errors.join(" | ") : ""));
  check(requests.length === 0, "no network requests" + (requests.length ? ": " + requests.join(" ") : ""));
} finally {
  await browser.close();
  fs.rmSync(profile, { recursive: true, force: true });
}
if (failures.length) {
  console.error(`${failures.length} check(s) failed`);
  process.exit(1);
}
console.log("report page: all checks passed");
