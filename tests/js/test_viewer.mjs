// The live view (daemon/viewer.*) of the real nmpcd during a lockstep ps-obst
// run against the real fake robot, in headless Chromium (puppeteer-core):
//   - bad clients first: a wrong token is refused (401), garbage and a client
//     that hangs up mid-frame end only their own connection, a client that
//     never reads has its frames dropped and counted (state.viewer) while the
//     ticks go on;
//   - the page draws the robot, the plan (>= N points), the three obstacles,
//     and its tick counter advances; Stop and Resume go through the control
//     API's handler: state.operator_stop follows;
//   - a screenshot of ps-obst, and one of tt-obst mid-run (docs/live-view-tt-obst.png).
import assert from "node:assert/strict";
import fs from "node:fs";
import net from "node:net";
import path from "node:path";
import { binaryDir, control, dumpLogs, fakeRobotRun, freePort, requireJs, sanitized, sleep, tempDir, writeConfig } from "./run.mjs";

const puppeteer = requireJs("puppeteer-core");
const TOKEN = "s3cret+/=";  // characters a URL must escape
const shots = path.join(binaryDir, "js", "screenshots");
fs.mkdirSync(shots, { recursive: true });
const slow = sanitized ? 5 : 1;

// A raw WebSocket upgrade on a plain socket: resolves with the socket and the response head.
function upgrade(port, target, extraHeaders = "") {
  return new Promise((resolve, reject) => {
    const s = net.connect(port, "127.0.0.1");
    let head = "";
    s.on("connect", () => s.write(`GET ${target} HTTP/1.1\r\nHost: 127.0.0.1:${port}\r\n${extraHeaders}Upgrade: websocket\r\n` +
      "Connection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n"));
    const onData = (d) => {
      head += d.toString("latin1");
      if (head.includes("\r\n\r\n")) { s.off("data", onData); resolve({ socket: s, head }); }
    };
    s.on("data", onData);
    s.on("error", reject);
    s.setTimeout(10000, () => reject(new Error("no upgrade response")));
  });
}
function closedBy(socket, ms) {
  return new Promise((resolve) => {
    const t = setTimeout(() => resolve(false), ms);
    socket.on("close", () => { clearTimeout(t); resolve(true); });
    socket.resume();
  });
}
async function waitFor(what, ms, f) {
  const end = Date.now() + ms;
  for (;;) {
    const v = await f();
    if (v) return v;
    if (Date.now() > end) throw new Error(`timed out waiting for ${what}`);
    await sleep(50);
  }
}

async function start(scenario, dir, patch = {}) {
  const rp = await freePort(), cp = await freePort(), vp = await freePort();
  const { file, config } = writeConfig(dir, scenario, rp, cp, merge({ control: { token: TOKEN }, viewer: { port: vp } }, patch));
  const run = await fakeRobotRun(dir, file);
  const state = () => control(cp, { cmd: "state", token: TOKEN });
  await waitFor("nmpcd's first ticks", 30000 * slow, async () => { try { return (await state()).ticks > 0; } catch { return false; } });
  return { run, config, vp, state };
}
function merge(a, b) { for (const [k, v] of Object.entries(b)) a[k] = v && typeof v === "object" && !Array.isArray(v) ? merge(a[k] || {}, v) : v; return a; }

async function psObst(browser) {
  const dir = tempDir();
  const { run, config, vp, state } = await start("ps-obst", dir, { sim: { duration_s: 7200 } });
  try {
    // Bad clients. A wrong token: 401, no upgrade.
    const wrong = await upgrade(vp, "/ws?token=guess");
    assert.match(wrong.head, /^HTTP\/1\.1 401/, "a wrong token is refused");
    wrong.socket.destroy();
    const none = await upgrade(vp, "/ws");
    assert.match(none.head, /^HTTP\/1\.1 401/, "a missing token is refused");
    none.socket.destroy();
    // Another page open in a browser on this host (its Origin), with the right token: 403.
    const foreign = await upgrade(vp, "/ws?token=" + encodeURIComponent(TOKEN), "Origin: http://evil.example\r\n");
    assert.match(foreign.head, /^HTTP\/1\.1 403/, "a socket opened by another page's origin is refused");
    foreign.socket.destroy();
    // Garbage instead of HTTP: that connection ends.
    const junk = net.connect(vp, "127.0.0.1");
    junk.on("error", () => {});
    junk.write(Buffer.from([0, 255, 13, 10, 13, 10, 1, 2, 3]));
    assert.ok(await closedBy(junk, 15000 * slow), "garbage: nmpcd closes the connection");
    // A client that takes part of a frame and hangs up.
    const quitter = await upgrade(vp, "/ws?token=" + encodeURIComponent(TOKEN));
    assert.match(quitter.head, /^HTTP\/1\.1 101/, "the right token upgrades");
    await new Promise((r) => quitter.socket.once("data", r));
    quitter.socket.destroy();
    // A client that never reads (its socket paused: the kernel's buffers fill, then nmpcd's queue).
    const sleeper = await upgrade(vp, "/ws?token=" + encodeURIComponent(TOKEN));
    assert.match(sleeper.head, /^HTTP\/1\.1 101/);
    sleeper.socket.pause();
    const before = await state();
    const dropped = await waitFor("frames dropped for the client that never reads", 60000 * slow, async () => {
      const s = await state();
      return s.viewer.dropped_frames > 0 ? s : null;
    });
    assert.ok(dropped.ticks > before.ticks, "the ticks go on");
    console.log(`never-reading client: ${dropped.viewer.dropped_frames} frames dropped by tick ${dropped.ticks}, ` +
                `${dropped.viewer.clients} client(s)`);

    // The page.
    const page = await browser.newPage();
    await page.setViewport({ width: 1120, height: 700 });
    const errors = [];
    page.on("pageerror", (e) => errors.push(String(e)));
    await page.goto(`http://127.0.0.1:${vp}/?token=${encodeURIComponent(TOKEN)}`);
    await page.waitForFunction(() => document.getElementById("map").dataset.drawn === "true", { timeout: 30000 * slow });
    const seen = await page.evaluate(() => ({
      robot: document.getElementById("robot").dataset.drawn,
      footprint: document.getElementById("footprint").getAttribute("points").split(" ").length,
      plan: Number(document.getElementById("plan").dataset.points),
      obstacles: Number(document.getElementById("obstacles").dataset.count),
      circles: [...document.querySelectorAll("#obstacles circle.obstacle")].map((c) => Number(c.getAttribute("r"))),
      tick: Number(document.getElementById("tick").dataset.tick),
      outcome: document.getElementById("outcome").textContent,
    }));
    assert.equal(seen.robot, "true");
    assert.equal(seen.footprint, 4, "the footprint's four corners");
    assert.ok(seen.plan >= config.horizon.steps, `plan drawn with ${seen.plan} points`);
    assert.equal(seen.obstacles, 3);
    assert.equal(seen.circles.length, 3, "three obstacle discs");
    for (const r of seen.circles) assert.ok(r > 0);
    assert.ok(seen.outcome.length > 10, `outcome in words: ${seen.outcome}`);
    await page.waitForFunction((t) => Number(document.getElementById("tick").dataset.tick) > t, { timeout: 20000 * slow }, seen.tick);
    await page.screenshot({ path: path.join(shots, "ps-obst.png") });
    // The live view takes state, stop and resume only: a set_task over its socket is refused, the task stays.
    const taskBefore = JSON.stringify((await state()).task);
    const refusedTask = await page.evaluate((token) => new Promise((resolve) => {
      const w = new WebSocket(`ws://${location.host}/ws?token=${encodeURIComponent(token)}`);
      w.onmessage = (e) => { const m = JSON.parse(e.data); if (m.reply) { resolve(m.reply); w.close(); } };
      w.onopen = () => w.send(JSON.stringify({ cmd: "set_task", token, task: { type: "point", goal: [0, 0, 0] } }));
    }), TOKEN);
    assert.equal(refusedTask.ok, false, "set_task over the live view's socket is refused");
    assert.match(refusedTask.error, /state.*stop.*resume/);
    assert.equal(JSON.stringify((await state()).task), taskBefore, "the task is unchanged");
    // Stop and resume through the page: the control API's state follows.
    await page.click("#stop");
    await waitFor("state.operator_stop after Stop", 10000 * slow, async () => (await state()).operator_stop === true);
    await page.waitForFunction(() => document.getElementById("stopped").dataset.stopped === "true", { timeout: 10000 * slow });
    const stopped = await state();
    assert.match(stopped.last_sent, /^STOP operator/, "the robot gets STOP operator");
    await page.click("#resume");
    await waitFor("state.operator_stop false after Resume", 10000 * slow, async () => (await state()).operator_stop === false);
    const end = await state();
    assert.ok(end.viewer.frames > 0);
    assert.deepEqual(errors, [], "no errors in the page");
    assert.ok(run.nmpcd.child.exitCode === null, "nmpcd still running");
    console.log(`ps-obst: page drew ${seen.plan} plan points, ${seen.obstacles} obstacles at tick ${seen.tick}; ` +
                `stop/resume through the page; viewer frames ${end.viewer.frames}, dropped ${end.viewer.dropped_frames}`);
    // A clean exit with the page open and the client that never reads still connected.
    run.nmpcd.kill("SIGTERM");
    assert.equal(await run.nmpcd.wait(10000 * slow), 0, "nmpcd exits 0 on SIGTERM with viewers connected");
    sleeper.socket.destroy();
    await page.close();
  } catch (e) {
    dumpLogs(dir);
    throw e;
  } finally {
    run.nmpcd.kill("SIGTERM");
    run.robot.kill("SIGKILL");
    await run.nmpcd.wait(10000);
  }
  fs.rmSync(dir, { recursive: true, force: true });
}

// tt-obst mid-run, for the README (the circle, its obstacle, the plan bending round it).
async function ttObst(browser) {
  const dir = tempDir();
  const { run, vp } = await start("tt-obst", dir, { sim: { duration_s: 7200 } });
  try {
    const page = await browser.newPage();
    await page.setViewport({ width: 1120, height: 720 });
    await page.goto(`http://127.0.0.1:${vp}/?token=${encodeURIComponent(TOKEN)}`);
    await page.waitForFunction(() => Number(document.getElementById("tick").dataset.tick) >= 150, { timeout: 60000 * slow });
    await page.screenshot({ path: path.join(shots, "tt-obst.png") });
    await page.close();
  } finally {
    run.nmpcd.kill("SIGTERM");
    run.robot.kill("SIGKILL");
    await run.nmpcd.wait(10000);
  }
  fs.rmSync(dir, { recursive: true, force: true });
}

const t0 = Date.now();
const browser = await puppeteer.launch({
  executablePath: process.env.NMPC_CHROMIUM || "/usr/bin/chromium",
  headless: true,
  args: ["--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage"],
});
try {
  await psObst(browser);
  await ttObst(browser);
} finally {
  await browser.close();
}
console.log(`ok (${((Date.now() - t0) / 1000).toFixed(1)} s); screenshots in ${shots}`);
