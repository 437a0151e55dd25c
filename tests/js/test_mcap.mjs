// telemetry.mcap read back by an independent reader (npm's @mcap/core):
//   1. a whole lockstep ps-obst run: the indexed reader (summary, chunk indexes,
//      CRCs) finds the three schemas and channels, one message per channel for
//      every telemetry CSV row, log times increasing, the ticks equal to the
//      CSV's rows, and SceneUpdates with the plan's points, the robot and the
//      three obstacles where the CSV and the config put them;
//   2. nmpcd killed with SIGKILL mid-run: the streaming reader (CRCs checked)
//      reads the cut file up to its last closed chunk: every tick up to there,
//      equal to the CSV's rows, and at most the open chunk (1 s of ticks) lost.
import assert from "node:assert/strict";
import fs from "node:fs";
import path from "node:path";
import { control, dumpLogs, fakeRobotRun, freePort, readCsv, requireJs, sleep, tempDir, writeConfig } from "./run.mjs";

const { McapIndexedReader, McapStreamReader } = requireJs("@mcap/core");
const MAGIC = Buffer.from([0x89, 0x4d, 0x43, 0x41, 0x50, 0x30, 0x0d, 0x0a]);
const decoder = new TextDecoder();

function checkTick(msg, row, what) {
  const t = JSON.parse(decoder.decode(msg.data));
  assert.equal(t.t, Number(row.t), `${what}: t`);
  assert.equal(t.x, Number(row.x), `${what}: x`);
  assert.equal(t.sent, row.sent, `${what}: sent`);
  assert.equal(t.iterations, Number(row.iterations), `${what}: iterations`);
  assert.equal(msg.logTime, BigInt(Math.round(t.controller_t * 1e9)), `${what}: log time = controller time`);
}

async function wholeRun() {
  const dir = tempDir();
  const rp = await freePort(), cp = await freePort();
  const { file, config } = writeConfig(dir, "ps-obst", rp, cp, { telemetry: { csv: "telemetry.csv", mcap: "telemetry.mcap" } });
  const run = await fakeRobotRun(dir, file);
  try {
    assert.equal(await run.robot.wait(120000), 0, "the fake robot finishes ps-obst");
    run.nmpcd.kill("SIGTERM");
    assert.equal(await run.nmpcd.wait(10000), 0, "nmpcd exits 0 on SIGTERM");
  } catch (e) {
    dumpLogs(dir);
    throw e;
  }
  const rows = readCsv(path.join(dir, "telemetry.csv"));
  const bytes = fs.readFileSync(path.join(dir, "telemetry.mcap"));
  assert.ok(rows.length >= 400, `${rows.length} CSV rows`);
  assert.deepEqual(bytes.subarray(bytes.length - 8), MAGIC, "a finished file ends with the magic");
  const reader = await McapIndexedReader.Initialize({
    readable: {
      size: async () => BigInt(bytes.length),
      read: async (offset, length) => bytes.subarray(Number(offset), Number(offset + length)),
    },
  });
  const schemas = Object.fromEntries([...reader.schemasById.values()].map((s) => [s.name, s]));
  for (const name of ["foxglove.SceneUpdate", "foxglove.PoseInFrame", "nmpcd.Tick"]) {
    assert.ok(schemas[name], `schema ${name}`);
    assert.equal(schemas[name].encoding, "jsonschema");
    assert.equal(JSON.parse(decoder.decode(schemas[name].data)).title, name);
  }
  const topics = Object.fromEntries([...reader.channelsById.values()].map((c) => [c.topic, c]));
  const want = { "/nmpcd/scene": "foxglove.SceneUpdate", "/nmpcd/pose": "foxglove.PoseInFrame", "/nmpcd/tick": "nmpcd.Tick" };
  for (const [topic, schema] of Object.entries(want)) {
    assert.ok(topics[topic], `channel ${topic}`);
    assert.equal(topics[topic].messageEncoding, "json");
    assert.equal(reader.schemasById.get(topics[topic].schemaId).name, schema);
    assert.equal(reader.statistics.channelMessageCounts.get(topics[topic].id), BigInt(rows.length), `${topic}: statistics`);
  }
  assert.ok(reader.chunkIndexes.length >= 2, `${reader.chunkIndexes.length} chunks`);
  const byTopic = { "/nmpcd/scene": [], "/nmpcd/pose": [], "/nmpcd/tick": [] };
  for await (const m of reader.readMessages({ validateCrcs: true })) byTopic[reader.channelsById.get(m.channelId).topic].push(m);
  for (const [topic, msgs] of Object.entries(byTopic)) {
    assert.equal(msgs.length, rows.length, `${topic}: one message per CSV row`);
    for (let i = 1; i < msgs.length; ++i) assert.ok(msgs[i].logTime > msgs[i - 1].logTime, `${topic}: log time ${i} increases`);
  }
  byTopic["/nmpcd/tick"].forEach((m, i) => checkTick(m, rows[i], `tick ${i}`));
  // The scenes: the plan (N + 1 states from the measured pose), the robot, the three obstacles.
  const N = config.horizon.steps;
  let fresh = 0;
  byTopic["/nmpcd/scene"].forEach((m, i) => {
    const scene = JSON.parse(decoder.decode(m.data));
    const e = Object.fromEntries(scene.entities.map((x) => [x.id, x]));
    const row = rows[i];
    assert.equal(e.obstacles.cylinders.length, 3, `scene ${i}: three obstacles`);
    e.obstacles.cylinders.forEach((c, k) => {
      assert.ok(Math.abs(c.pose.position.x - config.obstacles[k].x) < 1e-9 && Math.abs(c.size.x - 2 * config.obstacles[k].r) < 1e-9);
    });
    const cube = e.robot.cubes[0];
    assert.ok(Math.hypot(cube.pose.position.x - Number(row.x), cube.pose.position.y - Number(row.y)) < 1e-6, `scene ${i}: robot at the CSV's pose`);
    const pts = e.plan.lines[0].points;
    if (row.sent === "cmd") {  // a fresh plan went out: it starts at this tick's measured pose
      assert.equal(pts.length, N + 1, `scene ${i}: plan points`);
      assert.ok(Math.hypot(pts[0].x - Number(row.x), pts[0].y - Number(row.y)) < 1e-4, `scene ${i}: plan starts at the pose (points to 0.1 mm)`);
      ++fresh;
    }
  });
  assert.ok(fresh > 0.9 * rows.length, `${fresh} scenes with a fresh plan`);
  // The streaming reader over the whole file: every CRC (chunks, data section) and the footer.
  const stream = new McapStreamReader({ validateCrcs: true });
  stream.append(bytes);
  const kinds = {};
  for (let r; (r = stream.nextRecord()) !== undefined;) kinds[r.type] = (kinds[r.type] || 0) + 1;
  assert.ok(stream.done(), "the streaming reader reads to the trailing magic");
  assert.equal(kinds.Message, 3 * rows.length);
  assert.equal(kinds.DataEnd, 1);
  assert.equal(kinds.Footer, 1);
  const minutes = rows.length * config.horizon.dt_s / 60;
  console.log(`whole run: ${rows.length} ticks, ${reader.chunkIndexes.length} chunks, ${bytes.length} bytes ` +
              `(${(bytes.length / minutes / 1e6).toFixed(2)} MB per minute of controller time)`);
  fs.rmSync(dir, { recursive: true, force: true });
}

async function cutRun() {
  const dir = tempDir();
  const rp = await freePort(), cp = await freePort();
  const { file } = writeConfig(dir, "ps-obst", rp, cp, {
    telemetry: { csv: "telemetry.csv", mcap: "telemetry.mcap" }, sim: { duration_s: 3600 } });
  const run = await fakeRobotRun(dir, file);
  const csv = path.join(dir, "telemetry.csv");
  try {
    for (let k = 0; k < 1200 && !(fs.existsSync(csv) && readCsv(csv).length >= 200); ++k) await sleep(50);
    assert.ok(readCsv(csv).length >= 200, "200 ticks within 60 s");
    run.nmpcd.kill("SIGKILL");
    assert.equal(await run.nmpcd.wait(5000), "signal SIGKILL");
  } catch (e) {
    dumpLogs(dir);
    throw e;
  } finally {
    run.robot.kill("SIGKILL");
  }
  const rows = readCsv(csv);
  const bytes = fs.readFileSync(path.join(dir, "telemetry.mcap"));
  assert.notDeepEqual(bytes.subarray(bytes.length - 8), MAGIC, "the killed recording has no footer");
  const reader = new McapStreamReader({ validateCrcs: true });
  reader.append(bytes);
  const ticks = [];
  const counts = {};
  const topics = new Map();
  for (let r; (r = reader.nextRecord()) !== undefined;) {
    if (r.type === "Channel") topics.set(r.id, r.topic);
    if (r.type === "Message") {
      const topic = topics.get(r.channelId);
      counts[topic] = (counts[topic] || 0) + 1;
      if (topic === "/nmpcd/tick") ticks.push(r);
    }
  }
  assert.equal(reader.done(), false, "the stream ends inside a record (cut)");
  ticks.forEach((m, i) => checkTick(m, rows[i], `cut file, tick ${i}`));
  assert.equal(counts["/nmpcd/scene"], ticks.length);
  assert.equal(counts["/nmpcd/pose"], ticks.length);
  // Lost: the open chunk (under 1 s of controller time: 4 ticks at 0.25 s) and a tick being written.
  assert.ok(ticks.length <= rows.length && ticks.length >= rows.length - 6,
            `${ticks.length} ticks read of ${rows.length} CSV rows`);
  console.log(`cut run: ${ticks.length} ticks read of ${rows.length} CSV rows, ${bytes.length} bytes`);
  fs.rmSync(dir, { recursive: true, force: true });
}

const t0 = Date.now();
await wholeRun();
await cutRun();
console.log(`ok (${((Date.now() - t0) / 1000).toFixed(1)} s)`);
