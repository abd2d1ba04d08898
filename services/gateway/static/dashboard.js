// The FrankenBot dashboard: plain JavaScript over the gateway's HTTP API. It never polls: the task list and the
// robots come from GET /events, the selected task from GET /tasks/{id}/events (its record is fetched again when an
// event says it changed), the camera from GET /robots/{id}/camera, all Server-Sent Events.
"use strict";

const TERMINAL = new Set(["succeeded", "failed", "cancelled"]);
const SKILL_END = new Set(["succeeded", "failed", "cancelled"]);
const MAX_LISTED = 100;

const $ = (id) => document.getElementById(id);
const state = {
  robots: new Map(), // id -> what GET /robots says, with the live line of GET /events
  tasks: new Map(), // id -> {id, status, instruction}, in the order they came
  robot: null, // the robot the e-stop and the form act on
  selected: null,
  record: null,
  events: [], // the selected task's events, by their SSE id
  taskSource: null,
  cameraSource: null,
  cameraRobot: null,
  refetchTimer: null,
  shown: { program: null, vlm: null },
};

function el(tag, attrs = {}, ...children) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (v === undefined || v === null) continue;
    if (k === "class") e.className = v;
    else if (k.startsWith("data-")) e.setAttribute(k, String(v));
    else e[k] = v;
  }
  for (const c of children) if (c !== null && c !== undefined) e.append(c);
  return e;
}

function svg(tag, attrs = {}, text) {
  const e = document.createElementNS("http://www.w3.org/2000/svg", tag);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, String(v));
  if (text !== undefined) e.textContent = text;
  return e;
}

function notice(message) {
  const box = $("notice");
  box.textContent = message || "";
  box.hidden = !message;
}

async function api(method, path, body) {
  const headers = {};
  if (body !== undefined) headers["content-type"] = "application/json";
  const key = $("api-key").value.trim();
  if (key && method !== "GET") headers.authorization = `Bearer ${key}`;
  const resp = await fetch(path, { method, headers, body: body === undefined ? undefined : JSON.stringify(body) });
  let data = null;
  try {
    data = await resp.json();
  } catch {
    data = null;
  }
  if (!resp.ok) throw new Error((data && data.error) || `${method} ${path} answered HTTP ${resp.status}`);
  return data;
}

const secs = (t) => (typeof t === "number" ? `${t.toFixed(2)} s` : "");

// ------------------------------------------------------------------ robots, e-stop
async function refreshRobots() {
  try {
    for (const r of await api("GET", "/robots")) state.robots.set(r.id, { ...state.robots.get(r.id), ...r });
  } catch (e) {
    notice(`could not read the robots: ${e.message}`);
  }
  if (!state.robot || !state.robots.has(state.robot)) state.robot = state.robots.keys().next().value || null;
  renderRobots();
  fillForm();
}

function renderRobots() {
  const sel = $("robot");
  const ids = [...state.robots.keys()];
  if ([...sel.options].map((o) => o.value).join() !== ids.join()) {
    sel.replaceChildren(...ids.map((id) => el("option", { value: id, textContent: id })));
  }
  sel.value = state.robot || "";
  renderFleet();
  watchCamera(state.robot);
  const r = state.robots.get(state.robot);
  const box = $("robot-state");
  const engaged = Boolean(r && r.estop && r.estop.engaged);
  $("estop").classList.toggle("engaged", engaged);
  $("estop").disabled = !r;
  $("release").disabled = !r;
  if (!r) {
    box.textContent = "no robot announced yet";
    return;
  }
  const parts = [r.connected ? "● connected" : "○ not connected"];
  if (engaged) parts.push(`E-STOP ENGAGED${r.estop.reason ? `: ${r.estop.reason}` : ""}`);
  const skill = r.live ? r.live.skill : r.state && r.state.skill;
  if (skill) parts.push(`skill ${skill}`);
  if (r.task) parts.push(`task ${r.task}`);
  box.textContent = parts.join(" · ");
  box.dataset.estop = engaged ? "engaged" : "released";
}

// Every robot, a line each: its status, the task it runs, how many wait for it; a click shows its camera.
function renderFleet() {
  const items = [...state.robots.values()].map((r) => {
    const live = r.live || {};
    const status = live.status || r.status || (r.connected ? "idle" : "lost");
    const task = live.task !== undefined ? live.task : r.task;
    const queued = live.queued !== undefined ? live.queued : (r.queue || []).length;
    const bits = [task ? `task ${task}` : "no task"];
    if (queued) bits.push(`${queued} queued`);
    const li = el(
      "li",
      { class: r.id === state.robot ? "selected" : "", "data-robot": r.id },
      el("span", { class: "rid", textContent: r.id }),
      el("span", { class: status === "lost" ? "lost" : "muted", textContent: status }),
      el("span", { class: "muted", textContent: bits.join(", ") }),
    );
    li.addEventListener("click", () => {
      state.robot = r.id;
      renderRobots();
      fillForm();
    });
    return li;
  });
  $("fleet").replaceChildren(...items);
}

async function estop(engage) {
  if (!state.robot) return;
  const path = `/robots/${encodeURIComponent(state.robot)}/${engage ? "estop" : "release"}`;
  try {
    const view = await api("POST", path, { reason: engage ? "pressed on the dashboard" : "released on the dashboard" });
    state.robots.set(view.id, { ...state.robots.get(view.id), ...view });
    renderRobots();
    notice("");
  } catch (e) {
    notice(`${engage ? "e-stop" : "release"} failed: ${e.message}`);
  }
}

// ------------------------------------------------------------------ the form
function fillForm() {
  const r = state.robots.get(state.robot);
  const sim = r && r.simulator;
  const scene = $("scene");
  const scenes = sim ? sim.scenes : [];
  const want = ["", ...scenes];
  if ([...scene.options].map((o) => o.value).join() !== want.join()) {
    const keep = scene.value;
    scene.replaceChildren(el("option", { value: "", textContent: "(none)" }), ...scenes.map((s) => el("option", { value: s, textContent: s })));
    scene.value = scenes.includes(keep) ? keep : scenes.includes("block_picking") ? "block_picking" : scenes[0] || "";
  }
  $("inject").disabled = !sim;
  for (const row of $("inject-rows").children) fillInjectRow(row);
}

const EVENTS = [
  ["grasped", "when the gripper closes on an object"],
  ["lifted", "when the held object is lifted"],
  ["released", "when the gripper lets go"],
  ["motion_started", "when the arm starts to move"],
  ["motion_ended", "when the arm comes to rest"],
];

function fillInjectRow(row) {
  const r = state.robots.get(state.robot);
  const anomalies = (r && r.simulator && r.simulator.anomalies) || [];
  const type = row.querySelector(".type");
  const trigger = row.querySelector(".trigger");
  const keepType = type.value;
  const keepTrigger = trigger.value;
  type.replaceChildren(...anomalies.map((a) => el("option", { value: a, textContent: a })));
  type.value = anomalies.includes(keepType) ? keepType : anomalies[0] || "";
  // What the simulator sees of the robot (it does not know the brain's skills), or a simulated time.
  trigger.replaceChildren(
    ...EVENTS.map(([e, label]) => el("option", { value: `on:${e}`, textContent: label })),
    el("option", { value: "at", textContent: "at time (s)" }),
  );
  const values = [...trigger.options].map((o) => o.value);
  trigger.value = values.includes(keepTrigger) ? keepTrigger : "on:lifted";
  row.querySelector(".at").hidden = trigger.value !== "at";
}

function addInjectRow() {
  const row = el(
    "div",
    { class: "inject-row" },
    el("select", { class: "type", title: "anomaly type" }),
    el("select", { class: "trigger", title: "when to inject it" }),
    el("input", { class: "at", type: "number", min: "0", step: "0.1", value: "1", title: "simulated seconds", hidden: true }),
    el("button", { type: "button", class: "remove", textContent: "×", title: "remove" }),
  );
  row.querySelector(".trigger").addEventListener("change", () => {
    row.querySelector(".at").hidden = row.querySelector(".trigger").value !== "at";
  });
  row.querySelector(".remove").addEventListener("click", () => row.remove());
  $("inject-rows").append(row);
  fillInjectRow(row);
}

function taskBody() {
  const body = { instruction: $("instruction").value };
  if (state.robot) body.robot = state.robot;
  const scene = $("scene").value;
  if (scene) {
    const seed = $("seed").value.trim();
    body.scene = { name: scene, seed: seed === "" ? 0 : Number(seed) };
  }
  body.inject = [...$("inject-rows").children].map((row) => {
    const trigger = row.querySelector(".trigger").value;
    const spec = { type: row.querySelector(".type").value };
    if (trigger === "at") spec.at_s = Number(row.querySelector(".at").value);
    else spec.on = trigger.slice("on:".length);
    return spec;
  });
  return body;
}

async function submitTask(event) {
  event.preventDefault();
  const status = $("form-status");
  $("submit").disabled = true;
  status.textContent = "submitting…";
  try {
    const accepted = await api("POST", "/tasks", taskBody());
    status.textContent = `submitted task ${accepted.id}`;
    if (!state.tasks.has(accepted.id)) {
      state.tasks.set(accepted.id, { id: accepted.id, status: accepted.status, instruction: $("instruction").value });
    }
    await select(accepted.id);
  } catch (e) {
    status.textContent = `refused: ${e.message}`;
  } finally {
    $("submit").disabled = false;
  }
}

// ------------------------------------------------------------------ the task list (GET /events)
function openLive() {
  const source = new EventSource("/events");
  source.addEventListener("task", (e) => {
    const line = JSON.parse(e.data);
    state.tasks.set(line.id, line);
    renderTaskList();
    if (line.id === state.selected) renderStatus();
  });
  source.addEventListener("robot", (e) => {
    const line = JSON.parse(e.data);
    const known = state.robots.get(line.id);
    if (!known) {
      refreshRobots();
      return;
    }
    Object.assign(known, { connected: line.connected, estop: line.estop, task: line.task, status: line.status, live: line });
    renderRobots();
  });
}

function renderTaskList() {
  const lines = [...state.tasks.values()].reverse().slice(0, MAX_LISTED);
  $("no-tasks").hidden = lines.length > 0;
  $("task-list").replaceChildren(
    ...lines.map((t) => {
      const li = el(
        "li",
        { "data-id": t.id, "data-status": t.status, class: t.id === state.selected ? "selected" : "" },
        el("span", { class: `badge ${t.status}`, textContent: t.status }),
        el("span", { class: "instr", textContent: t.instruction, title: t.instruction }),
        el("span", { class: "tid", textContent: t.id }),
      );
      li.addEventListener("click", () => select(t.id));
      return li;
    }),
  );
}

// ------------------------------------------------------------------ the selected task
async function select(id) {
  if (state.taskSource) state.taskSource.close();
  Object.assign(state, { selected: id, record: null, events: [], shown: { program: null, vlm: null } });
  if (location.hash !== `#${id}`) history.replaceState(null, "", `#${id}`);
  $("task").hidden = false;
  $("no-task").hidden = true;
  $("task").dataset.final = "false";
  renderTaskList();
  await refetch();
  if (state.selected !== id) return;
  const source = new EventSource(`/tasks/${encodeURIComponent(id)}/events`);
  state.taskSource = source;
  const onEvent = (e) => {
    if (state.selected !== id) return;
    const ev = JSON.parse(e.data);
    state.events[Number(e.lastEventId) - 1] = ev;
    if (ev.kind === "program" || ev.kind === "status" || ev.kind === "error" || (ev.kind === "info" && ev.data.tier)) {
      refetchSoon();
    }
    renderTask();
  };
  for (const kind of ["status", "program", "node", "info", "error"]) source.addEventListener(kind, onEvent);
  source.addEventListener("result", () => {
    source.close(); // the stream has ended; EventSource would open it again
    if (state.selected === id) refetch();
  });
}

function refetchSoon() {
  if (state.refetchTimer) return;
  state.refetchTimer = setTimeout(() => {
    state.refetchTimer = null;
    refetch();
  }, 250);
}

async function refetch() {
  const id = state.selected;
  if (!id) return;
  try {
    const rec = await api("GET", `/tasks/${encodeURIComponent(id)}`);
    if (state.selected !== id) return;
    state.record = rec;
    if (state.robots.has(rec.robot) && state.robot !== rec.robot) {
      state.robot = rec.robot; // the camera and the e-stop are the task's robot's
      renderRobots();
    }
    renderTask();
  } catch (e) {
    notice(`task ${id}: ${e.message}`);
  }
}

function events() {
  const live = state.events.filter(Boolean);
  const kept = (state.record && state.record.events) || [];
  return live.length >= kept.length ? live : kept;
}

function currentStatus() {
  const rec = state.record;
  if (rec && rec.result) return rec.status;
  const line = state.tasks.get(state.selected);
  return (line && line.status) || (rec && rec.status) || "";
}

function renderStatus() {
  const status = currentStatus();
  const badge = $("task-status");
  badge.textContent = status;
  badge.className = `badge ${status}`;
  badge.dataset.status = status;
  $("cancel").disabled = !status || TERMINAL.has(status);
}

function renderTask() {
  const rec = state.record;
  if (!rec) return;
  const evs = events();
  $("task-title").textContent = rec.instruction;
  const meta = [rec.id, `robot ${rec.robot}`];
  if (rec.scene) meta.push(`scene ${rec.scene.name}, seed ${rec.scene.seed}`);
  for (const i of rec.inject || []) meta.push(`inject ${i.type} ${i.on ? `on ${i.on}${i.count > 1 ? ` #${i.count}` : ""}` : `at ${i.at_s} s`}`);
  if (rec.reason) meta.push(rec.reason);
  $("task-meta").textContent = meta.join(" · ");
  renderStatus();
  renderVerdict(rec);
  renderTimeline(rec, evs);
  renderProgram(rec, evs);
  renderVlm(rec);
  $("task").dataset.final = rec.result ? "true" : "false";
}

function renderVerdict(rec) {
  const v = $("verdict");
  if (rec.verdict) {
    v.textContent = `${rec.verdict.success ? "success" : "failure"}: ${rec.verdict.reason}`;
    v.className = rec.verdict.success ? "ok" : "bad";
  } else {
    v.textContent = rec.scene ? "not judged yet" : "no referee: a task with no scene is judged by its outcome";
    v.className = "muted";
  }
  const facts = [];
  if (rec.outcome) facts.push(["brain's outcome", `${rec.outcome.outcome}: ${rec.outcome.reason}`]);
  facts.push(["VLM calls", String(rec.vlm_calls)]);
  if (rec.plan_source && rec.plan_source.kind) {
    const src = rec.plan_source;
    facts.push(["program from", [src.kind, src.backend, src.model].filter(Boolean).join(" ")]);
  }
  if (rec.lines_of_code) facts.push(["lines of code", String(rec.lines_of_code)]);
  const t = rec.timings || {};
  if (t.total_s !== undefined) facts.push(["wall time", secs(t.total_s)]);
  if (t.sim_s !== undefined) facts.push(["simulated time", secs(t.sim_s)]);
  $("facts").replaceChildren(...facts.flatMap(([k, val]) => [el("dt", { textContent: k }), el("dd", { textContent: val })]));
}

// ------------------------------------------------------------------ the timeline
function tierTag(tier) {
  return tier ? el("span", { class: `tier t${tier}`, textContent: `tier ${tier}` }) : null;
}

function detectionText(d) {
  const what = [d.detector, d.name].filter(Boolean).join(" ");
  const objects = d.objects && d.objects.length ? ` (${d.objects.join(", ")})` : "";
  const how = d.resolved ? "resolved" : "not resolved";
  const why = d.diagnosis || d.reason || "";
  return `${what}${objects}, ${how}${why ? `: ${why}` : ""}${d.expert ? ` [expert: ${d.expert}]` : ""}`;
}

function injectionText(i) {
  const on = i.objects && i.objects.length ? ` on ${i.objects.join(", ")}` : "";
  const head = `injected ${i.type} (${i.class})${on}`;
  if (i.status === "detected") {
    const late = typeof i.latency_sim_s === "number" ? ` ${i.latency_sim_s.toFixed(2)} s later` : "";
    return `${head}: detected by ${[i.detector, i.name].filter(Boolean).join(" ")}${late}, ${i.resolved ? "resolved" : "not resolved"}`;
  }
  return `${head}: ${i.status === "not_applied" ? "it found nothing to act on" : i.status}`;
}

function timelineMarks(rec, evs) {
  const marks = [];
  for (const i of rec.injected || []) {
    marks.push({ t: i.injected_sim_s, lane: 1, kind: "injection", type: i.type, tier: i.tier, status: i.status, text: injectionText(i) });
  }
  if (rec.result) {
    for (const d of rec.anomalies || []) {
      marks.push({ t: d.detected_sim_s, lane: 2, kind: "detection", tier: d.tier, text: detectionText(d) });
    }
  } else {
    // Live, before the brain's account: what its events say, at the robot's clock when the gateway got them.
    for (const ev of evs) {
      if (typeof ev.sim_time !== "number") continue;
      if (ev.kind === "node" && ev.data.state === "handler") {
        marks.push({ t: ev.sim_time, lane: 2, kind: "monitor", tier: 1, text: ev.message });
      } else if (ev.kind === "info" && ev.data.tier) {
        marks.push({ t: ev.sim_time, lane: 2, kind: "tier", tier: ev.data.tier, text: ev.message });
      } else if (ev.kind === "program" && ev.data.attempt > 1) {
        marks.push({ t: ev.sim_time, lane: 2, kind: "replan", tier: 3, text: `replanned: ${ev.message}` });
      }
    }
  }
  if (rec.verdict && rec.verdict.details && typeof rec.verdict.details.time === "number") {
    const v = rec.verdict;
    marks.push({ t: v.details.time, lane: 3, kind: "verdict", text: `verdict: ${v.success ? "success" : "failure"}, ${v.reason}` });
  }
  return marks.filter((m) => typeof m.t === "number").sort((a, b) => a.t - b.t);
}

function skillBars(evs) {
  const bars = [];
  const open = new Map();
  for (const ev of evs) {
    if (ev.kind !== "node" || !ev.data.skill || typeof ev.sim_time !== "number") continue;
    if (ev.data.state === "started") {
      const bar = { label: ev.data.node, skill: ev.data.skill, t0: ev.sim_time, t1: null, status: "running" };
      open.set(ev.data.node, bar);
      bars.push(bar);
    } else if (SKILL_END.has(ev.data.state) && open.has(ev.data.node)) {
      Object.assign(open.get(ev.data.node), { t1: ev.sim_time, status: ev.data.state });
      open.delete(ev.data.node);
    }
  }
  return bars;
}

const LANES = ["skills", "injected", "brain", "referee"];
const COLORS = { succeeded: "#9fd3b0", failed: "#f0a39c", cancelled: "#c9ced3", running: "#9cc3ee" };
const TIER_COLORS = { 1: "#7b4fc9", 2: "#d2691e", 3: "#c2185b" };

function renderTimeline(rec, evs) {
  const marks = timelineMarks(rec, evs);
  const bars = skillBars(evs);
  const clock = Math.max(0, ...evs.map((e) => (typeof e.sim_time === "number" ? e.sim_time : 0)));
  const tmax = Math.max(1, clock, ...marks.map((m) => m.t), ...bars.map((b) => b.t1 || 0)) * 1.03;
  const W = 1000;
  const X0 = 70;
  const H = 30 + LANES.length * 26;
  const x = (t) => X0 + ((W - X0 - 10) * t) / tmax;
  const laneY = (lane) => 14 + lane * 26;
  const root = svg("svg", { viewBox: `0 0 ${W} ${H}`, role: "img", "aria-label": "timeline of the task in simulated time" });
  LANES.forEach((name, lane) => root.append(svg("text", { x: 4, y: laneY(lane) + 12, class: "lane" }, name)));
  const axisY = H - 14;
  root.append(svg("line", { x1: X0, x2: W - 10, y1: axisY, y2: axisY, class: "axis" }));
  const step = [0.5, 1, 2, 5, 10, 20, 30, 60, 120].find((s) => tmax / s <= 12) || 300;
  for (let t = 0; t <= tmax; t += step) {
    root.append(svg("line", { x1: x(t), x2: x(t), y1: axisY, y2: axisY + 4, class: "axis" }));
    root.append(svg("text", { x: x(t) - 6, y: H - 1 }, `${Number(t.toFixed(1))}`));
  }
  for (const b of bars) {
    const x0 = x(b.t0);
    const x1 = Math.max(x0 + 2, x(b.t1 === null ? clock : b.t1));
    const bar = svg("rect", { x: x0, y: laneY(0), width: x1 - x0, height: 16, rx: 2, fill: COLORS[b.status] || "#ccc" });
    bar.append(svg("title", {}, `${b.label} ${b.status}`));
    root.append(bar);
    if (x1 - x0 > 8 + 6.5 * b.skill.length) root.append(svg("text", { x: x0 + 3, y: laneY(0) + 12 }, b.skill));
  }
  for (const m of marks) {
    const cx = x(m.t);
    const cy = laneY(m.lane) + 8;
    const color = m.kind === "verdict" ? (rec.verdict.success ? "#1f8a4c" : "#c23b30") : m.kind === "injection" ? "#333" : TIER_COLORS[m.tier] || "#666";
    const shape = m.kind === "injection" ? svg("path", { d: `M${cx - 6},${cy + 6} L${cx + 6},${cy + 6} L${cx},${cy - 6} Z`, fill: color }) : svg("circle", { cx, cy, r: 6, fill: color });
    shape.append(svg("title", {}, m.text));
    root.append(shape);
    const label = m.kind === "injection" ? `${m.type}${m.tier ? ` → T${m.tier}` : ""}` : m.tier ? `T${m.tier}` : "";
    if (label) root.append(svg("text", { x: cx + 8, y: cy + 4 }, label));
  }
  $("timeline").replaceChildren(root);
  $("timeline-list").replaceChildren(
    ...marks.map((m) =>
      el(
        "li",
        { "data-kind": m.kind, "data-tier": m.tier, "data-type": m.type, "data-status": m.status },
        el("span", { class: "when", textContent: secs(m.t) }),
        " ",
        tierTag(m.tier),
        " ",
        m.text,
      ),
    ),
  );
}

// ------------------------------------------------------------------ the program
function programText(rec, evs) {
  if (rec.program) return rec.program;
  const last = [...evs].reverse().find((e) => e.kind === "program");
  return last ? String(last.data.text || "") : "";
}

function renderProgram(rec, evs) {
  const text = programText(rec, evs);
  const lines = text.split("\n");
  if (lines.length && lines[lines.length - 1] === "") lines.pop();
  const lastProgram = evs.map((e) => e.kind).lastIndexOf("program");
  const done = new Map(); // line -> succeeded / failed
  let now = null;
  for (const ev of evs.slice(lastProgram + 1)) {
    if (ev.kind !== "node" || !ev.data.node) continue;
    const id = String(ev.data.node).split(":")[0];
    const st = ev.data.state;
    if (st === "started" || st === "entered") now = { id, label: ev.data.node };
    else if (SKILL_END.has(st)) {
      const line = rec.node_lines[id];
      if (line) done.set(line, st === "succeeded" ? "done" : "failed");
      if (now && now.id === id) now = null;
    }
  }
  if (rec.result) now = null;
  const nowLine = now ? rec.node_lines[now.id] : undefined;
  $("program-now").textContent = now ? `now: ${now.label}` : "";
  const key = JSON.stringify([text, nowLine, [...done]]);
  if (state.shown.program === key) return;
  state.shown.program = key;
  const pre = $("program");
  pre.replaceChildren(
    ...lines.map((line, i) => {
      const n = i + 1;
      const cls = ["ln", n === nowLine ? "now" : done.get(n) || ""].join(" ").trim();
      return el("span", { class: cls, "data-n": n }, line || " ");
    }),
  );
  // Follow the running node; otherwise show main, where the program starts.
  const follow = nowLine || lines.findIndex((l) => l.startsWith("def main(")) + 1;
  const at = follow ? pre.children[follow - 1] : null;
  if (at) pre.scrollTop = Math.max(0, at.offsetTop - pre.clientHeight / 3);
}

// ------------------------------------------------------------------ VLM calls
function tokens(usage) {
  if (!usage || !Object.keys(usage).length) return "no token counts (the backend reported none)";
  const u = usage;
  if (u.prompt_tokens !== undefined || u.completion_tokens !== undefined) {
    const total = u.total_tokens !== undefined ? `, ${u.total_tokens} in all` : "";
    return `tokens: ${u.prompt_tokens ?? "?"} in, ${u.completion_tokens ?? "?"} out${total}`;
  }
  return `tokens: ${Object.entries(u).map(([k, v]) => `${k} ${v}`).join(", ")}`;
}

function renderVlm(rec) {
  const key = JSON.stringify(rec.vlm);
  if (state.shown.vlm === key) return;
  state.shown.vlm = key;
  const box = $("vlm");
  if (!rec.vlm.length) {
    box.replaceChildren(el("p", { class: "muted", textContent: rec.vlm_calls ? "the calls were not seen by this gateway" : "none yet" }));
    return;
  }
  box.replaceChildren(
    ...rec.vlm.map((c) => {
      const answered = c.ok === undefined ? "waiting for the answer" : c.ok ? `answered in ${secs(c.latency_s)}` : "failed";
      const summary = el("summary", { textContent: `call ${c.call}: ${c.backend || "?"} ${c.model || ""} · ${answered} · ${tokens(c.usage)}` });
      const body = [summary];
      if (c.image !== undefined) body.push(el("p", { class: "muted", textContent: c.image ? "with the camera image" : "text only" }));
      for (const m of c.request || []) body.push(el("div", { class: "role", textContent: m.role }), el("pre", { textContent: m.text }));
      if (c.answer) body.push(el("div", { class: "role", textContent: "answer" }), el("pre", { textContent: c.answer }));
      if (c.error) body.push(el("div", { class: "role", textContent: "error" }), el("pre", { textContent: c.error }));
      return el("details", { "data-call": c.call }, ...body);
    }),
  );
}

// ------------------------------------------------------------------ the camera
function watchCamera(robot) {
  if (!robot || state.cameraRobot === robot) return;
  if (state.cameraSource) state.cameraSource.close();
  state.cameraRobot = robot;
  const source = new EventSource(`/robots/${encodeURIComponent(robot)}/camera`);
  state.cameraSource = source;
  source.addEventListener("frame", (e) => {
    const frame = JSON.parse(e.data);
    const img = $("camera-img");
    img.src = `data:image/jpeg;base64,${frame.jpeg}`;
    img.dataset.seq = frame.seq;
    const at = new Date(frame.time * 1000).toLocaleTimeString();
    $("camera-caption").textContent = `live camera of ${robot}: frame ${frame.seq}, taken ${at}`;
  });
}

// ------------------------------------------------------------------ start
async function cancelTask() {
  if (!state.selected) return;
  try {
    await api("DELETE", `/tasks/${encodeURIComponent(state.selected)}`);
    notice("");
    refetch();
  } catch (e) {
    notice(`cancel failed: ${e.message}`);
  }
}

function boot() {
  $("task-form").addEventListener("submit", submitTask);
  $("add-anomaly").addEventListener("click", addInjectRow);
  $("estop").addEventListener("click", () => estop(true));
  $("release").addEventListener("click", () => estop(false));
  $("cancel").addEventListener("click", cancelTask);
  $("robot").addEventListener("change", () => {
    state.robot = $("robot").value;
    renderRobots();
    fillForm();
  });
  renderRobots();
  refreshRobots();
  openLive();
  if (location.hash.length > 1) select(decodeURIComponent(location.hash.slice(1)));
}

boot();
