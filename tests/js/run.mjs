// The JS tests' harness (as tests/integration/harness.cpp): free ports, a
// scenario's config with a patch, the real nmpc-fake-robot and nmpcd as child
// processes (logs in the scratch folder), and control API requests over TCP.
// Env: NMPC_BINARY_DIR, NMPC_SOURCE_DIR (set by tests/CMakeLists.txt).
import { spawn } from "node:child_process";
import { createRequire } from "node:module";
import fs from "node:fs";
import net from "node:net";
import os from "node:os";
import path from "node:path";

export const binaryDir = process.env.NMPC_BINARY_DIR;
export const sourceDir = process.env.NMPC_SOURCE_DIR;
// The packages of package.json, installed in the build tree (tests/js/npm_ci.sh).
export const requireJs = createRequire(path.resolve(process.env.NMPC_JS_DIR || ".", "node_modules", "_.js"));
export const sanitized = !!process.env.NMPC_SANITIZED;  // a sanitizer build: ~10x slower
export const sleep = (ms) => new Promise((r) => setTimeout(r, ms));

export function tempDir() {
  return fs.mkdtempSync(path.join(os.tmpdir(), "nmpc-js-"));
}

// Below Linux's ephemeral range, free when asked (as harness.cpp's free_port).
export async function freePort() {
  for (let i = 0; i < 200; ++i) {
    const port = 20000 + Math.floor(Math.random() * 12000);
    const ok = await new Promise((resolve) => {
      const s = net.createServer();
      s.once("error", () => resolve(false));
      s.listen(port, "127.0.0.1", () => s.close(() => resolve(true)));
    });
    if (ok) return port;
  }
  throw new Error("no free port");
}

function merge(a, b) {
  for (const [k, v] of Object.entries(b)) {
    if (v && typeof v === "object" && !Array.isArray(v) && a[k] && typeof a[k] === "object") merge(a[k], v);
    else a[k] = v;
  }
  return a;
}

export function writeConfig(dir, scenario, robotPort, controlPort, patch = {}) {
  const c = JSON.parse(fs.readFileSync(path.join(sourceDir, "config/scenarios", scenario + ".json"), "utf8"));
  c.robot.port = robotPort;
  c.control.port = controlPort;
  merge(c, patch);
  const file = path.join(dir, "config.json");
  fs.writeFileSync(file, JSON.stringify(c, null, 2));
  return { file, config: c };
}

export class Proc {
  constructor(argv, log) {
    const out = fs.openSync(log, "a");
    this.child = spawn(argv[0], argv.slice(1), { stdio: ["ignore", out, out] });
    this.exit = new Promise((resolve) => this.child.on("exit", (code, sig) => resolve(sig ? `signal ${sig}` : code)));
    this.log = log;
  }
  kill(sig) { try { this.child.kill(sig); } catch { /* gone */ } }
  // The exit code ("signal SIGKILL" when killed), or "timeout".
  async wait(ms) {
    let timer;
    const timeout = new Promise((r) => { timer = setTimeout(() => r("timeout"), ms); });
    try {
      return await Promise.race([this.exit, timeout]);
    } finally {
      clearTimeout(timer);
    }
  }
}

// The fake robot, then nmpcd 100 ms later (its first connect finds the robot listening).
export async function fakeRobotRun(dir, cfg, robotArgs = []) {
  const robot = new Proc([path.join(binaryDir, "nmpc-fake-robot"), "--config", cfg, ...robotArgs], path.join(dir, "robot.log"));
  await sleep(100);
  const nmpcd = new Proc([path.join(binaryDir, "nmpcd"), "--config", cfg], path.join(dir, "nmpcd.log"));
  return { robot, nmpcd };
}

// One request line, one reply line.
export function control(port, request) {
  return new Promise((resolve, reject) => {
    const s = net.connect(port, "127.0.0.1");
    let buf = "";
    s.setTimeout(10000, () => { s.destroy(); reject(new Error("control API: no reply")); });
    s.on("connect", () => s.write(JSON.stringify(request) + "\n"));
    s.on("data", (d) => {
      buf += d;
      const nl = buf.indexOf("\n");
      if (nl >= 0) { s.end(); resolve(JSON.parse(buf.slice(0, nl))); }
    });
    s.on("error", reject);
  });
}

// The telemetry CSV as objects (complete lines only: a killed writer may leave half a line).
export function readCsv(file) {
  const text = fs.readFileSync(file, "utf8");
  const lines = text.split("\n");
  if (!text.endsWith("\n")) lines.pop();
  const rows = lines.filter((l) => l.length > 0);
  const header = rows.shift().split(",");
  return rows.map((l) => Object.fromEntries(l.split(",").map((v, i) => [header[i], v])));
}

export function dumpLogs(dir) {
  for (const f of ["nmpcd.log", "robot.log"]) {
    const p = path.join(dir, f);
    if (fs.existsSync(p)) console.error(`--- ${f} (last lines)\n` + fs.readFileSync(p, "utf8").split("\n").slice(-15).join("\n"));
  }
}
