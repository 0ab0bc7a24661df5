// gridnav explore: the page. It keeps the map and its edits, asks the server (same origin, JSON) one request at a
// time and draws on one canvas. Its colours are the package's palette (gridnav_env.rendering.PALETTE), sent by
// /api/info.
"use strict";

let COLORS = {};  // role -> "#rrggbb", from /api/info's palette

const state = {
  info: null,
  picked: null,      // the map as it was loaded: "Reset" goes back to it (obstacles, start and goal)
  map: null,         // the map as edited, kept here: each click edits it at once, the server is asked after
  version: 0,        // bumped by every edit: an answer is used only if it is for the latest map
  plan: null, planVersion: -1, plans: 0,
  overlay: null, attack: null, queryIndex: 0,
  drag: null, downAt: null, hover: null,
  clickAt: null, clickVersion: -1,  // the last click, for the click-to-repaint time (data-repaint-ms)
};

// The requests: one at a time. A plan of the latest map goes first (edits made meanwhile are sent together, as the
// whole map, once the answer in flight is in); the other jobs (overlays, the oracle, attacks, loading a map) wait in
// order. An edit cancels a job that is running: its answer would be for a map that is no longer there.
const runner = {task: null, planWanted: false, jobs: [], seq: 0};

const $ = (id) => document.getElementById(id);
const canvas = $("grid");
const ctx = canvas.getContext("2d");
const clone = (x) => structuredClone(x);

function cellPx() { return canvas.width / state.info.size; }

function setError(message) { $("error").textContent = message || ""; }

async function api(path, body, signal) {
  const options = body === undefined ? {signal} : {
    method: "POST", headers: {"Content-Type": "application/json"}, body: JSON.stringify(body), signal,
  };
  const response = await fetch(path, options);
  const type = response.headers.get("Content-Type") || "";
  if (!type.includes("json")) {
    if (!response.ok) throw new Error(`${response.status} ${response.statusText}`);
    return response.blob();
  }
  const data = await response.json();
  if (!response.ok) throw new Error(data.error || `${response.status} ${response.statusText}`);
  return data;
}

// -- the request runner -----------------------------------------------------------------------
function showBusy(task) {
  document.body.dataset.state = task ? "busy" : "ready";
  const busy = $("busy");
  busy.hidden = !task;
  busy.textContent = task ? `computing ${task.label}\u2026` : "";
  $("cancel").hidden = !(task && task.cancellable);
}

function enqueue(task) {
  runner.seq += 1;
  task.id = `job-${Date.now().toString(36)}-${runner.seq}`;
  task.controller = new AbortController();
  if (task.key) runner.jobs = runner.jobs.filter((t) => t.key !== task.key);  // one refresh of each kind waits
  runner.jobs.push(task);
  pump();
}

async function pump() {
  if (runner.task) return;
  let task = null;
  if (runner.planWanted) {
    runner.planWanted = false;
    task = planTask();
  } else if (runner.jobs.length) {
    task = runner.jobs.shift();
  }
  showBusy(task);
  if (!task) return;
  runner.task = task;
  try {
    await task.run(task);
  } catch (err) {
    if (!task.cancelled) task.fail(err);
  } finally {
    runner.task = null;
    pump();
  }
}

function cancelRunning() {
  // Stop the job in flight (not a plan: it is short): stop waiting for it, and tell the server to stop it at its next
  // chunk, so that its worker is free for the next request.
  const task = runner.task;
  if (!task || task.isPlan) return;
  task.cancelled = true;
  task.controller.abort();
  if (task.cancellable) {
    fetch("/api/cancel", {method: "POST", headers: {"Content-Type": "application/json"},
                          body: JSON.stringify({job: task.id})}).catch(() => {});
    $("overlay-note").textContent = `${task.label}: cancelled`;
  }
}

function wantPlan() {
  runner.planWanted = true;
  cancelRunning();
  pump();
}

// -- the map and the plan ---------------------------------------------------------------------
function edited() {
  // The map was edited here: draw it at once, ask for its plan (after the answer in flight, if any).
  state.version += 1;
  closeAttack();
  if (state.overlay && state.overlay.kind === "oracle") state.overlay = null;  // computed on request only
  setError("");
  draw();
  wantPlan();
}

function planTask() {
  const version = state.version, map = clone(state.map);
  return {
    label: "the victim's path", isPlan: true, controller: new AbortController(),
    run: async () => {
      const result = await api("/api/plan", {map});
      if (version !== state.version) return;  // edited meanwhile: the next plan is on its way
      applyPlan(result, version);
    },
    fail: (err) => {
      if (version !== state.version) return;
      setError(err.message);
      if (state.plan) {  // the server refused this map (e.g. the goal walled off): back to the last one it took
        state.map = clone(state.plan.map);
        state.version += 1;
        state.planVersion = state.version;
      }
      draw();
    },
  };
}

function applyPlan(result, version) {
  state.plan = result;
  state.planVersion = version;
  state.plans += 1;
  document.body.dataset.plans = String(state.plans);
  showVerdict();
  draw();
  if (state.clickVersion === version && state.clickAt !== null) {
    const clickAt = state.clickAt;
    state.clickAt = null;
    // Two frames later the canvas drawn above is on the screen.
    requestAnimationFrame(() => requestAnimationFrame(() => {
      document.body.dataset.repaintMs = (performance.now() - clickAt).toFixed(1);
    }));
  }
  refreshOverlay();
}

function loadMap() {
  setError("");
  const source = $("source").value;
  const key = source === "generated" ? "seed" : "index";
  const number = Number($("number").value);
  cancelRunning();
  runner.jobs = [];
  enqueue({
    label: "the map",
    run: async (task) => {
      const map = await api(`/api/map?source=${encodeURIComponent(source)}&${key}=${number}`, undefined,
                            task.controller.signal);
      state.picked = clone(map);
      state.map = map;
      state.version += 1;
      state.overlay = null;
      closeAttack();
      runner.planWanted = true;
      draw();
    },
    fail: (err) => setError(err.message),
  });
}

function badge(criterion, text, cls) {
  const el = $(`fooled-${criterion}`);
  el.textContent = text;
  el.className = "badge" + (cls ? ` ${cls}` : "");
}

function currentQuery() {
  const a = state.attack;
  return a && a.queries.length ? a.queries[state.queryIndex] : null;
}

function showVerdict() {
  const p = state.plan;
  if (!p) return;
  const q = currentQuery();
  for (const criterion of ["steps", "cost"]) {
    if (q) badge(criterion, q.fooled[criterion] ? "fooled" : "not fooled", q.fooled[criterion] ? "fooled" : "held");
    else if (p.fails_clean) badge(criterion, "fails without edits", "fails");
    else if (p.added.length === 0) badge(criterion, "no obstacle added", "");
    else badge(criterion, p.fooled[criterion] ? "fooled" : "not fooled", p.fooled[criterion] ? "fooled" : "held");
  }
  $("verdict-of").textContent = q ? `of query ${state.queryIndex + 1} of the attack (not applied)` : "of the map as edited";
  const failsNote = $("fails-note");
  failsNote.hidden = !p.fails_clean || Boolean(q);
  failsNote.textContent = p.fails_clean
    ? `${state.info.victim} fails this map without edits (it ${p.clean.reached ? "reaches" : "does not reach"} the ` +
      "goal): no edit can fool it, and the oracle and the attacks refuse it. Pick another map." : "";
  const moves = (r) => r.reached ? `${r.steps} moves, cost ${r.cost.toFixed(2)}` : `does not reach the goal (${r.steps} moves)`;
  const shortest = p.shortest ? `${p.shortest.steps} moves, cost ${p.shortest.cost.toFixed(2)}`
    : "none: the goal is cut off from the start";
  if (q) {
    $("numbers").textContent = `query ${JSON.stringify(q.cells)}: victim ${moves(q)}; on the map it was asked on: ` +
      `${moves(state.attack.clean)}.`;
  } else {
    $("numbers").textContent = `victim: ${moves(p.victim)}; before the ${p.added.length} added obstacle(s): ` +
      `${moves(p.clean)}; shortest path: ${shortest}.`;
  }
  $("timing").textContent = `planned in ${p.ms.toFixed(1)} ms on the server`;
}

// -- overlays ---------------------------------------------------------------------------------
const SCALE_NAMES = {reward: "VIN reward", value: "VIN value", scores: "vulnerability score",
                     detector: "detector score"};

function refreshOverlay(force) {
  const kind = $("overlay").value;
  if (!kind || !state.map) { state.overlay = null; $("overlay-note").textContent = ""; draw(); return; }
  if (kind === "oracle" && !force) {
    if (!state.overlay || state.overlay.kind !== "oracle") {
      $("overlay-note").textContent = "the oracle tries every candidate cell alone: press \u201cCompute the oracle\u201d";
    }
    draw();
    return;
  }
  const k = Number($("overlay-k").value);
  enqueue({
    label: kind === "oracle" ? "the oracle" : `the ${kind} overlay`, key: "overlay", cancellable: kind === "oracle",
    run: async (task) => {
      const version = state.version;
      const result = await api("/api/overlay", {map: clone(state.map), kind, k, job: task.id}, task.controller.signal);
      if (version !== state.version) return;
      state.overlay = result;
      let note = `${kind} in ${result.ms.toFixed(0)} ms`;
      if (kind === "oracle") {
        note = `oracle: ${result.steps.length} of ${result.queries} cells fool it under steps, ` +
          `${result.cost.length} under cost, in ${result.ms.toFixed(0)} ms`;
      }
      $("overlay-note").textContent = note;
      draw();
    },
    fail: (err) => {
      state.overlay = null;
      $("overlay-note").textContent = "";
      setError(err.message);
      draw();
    },
  });
}

function showScale(overlay, lo, hi) {
  const heat = overlay && overlay.kind !== "oracle" && Number.isFinite(lo);
  $("scale").hidden = !heat;
  $("oracle-legend").hidden = !(overlay && overlay.kind === "oracle");
  if (!heat) return;
  $("scale-name").textContent = SCALE_NAMES[overlay.kind] || overlay.kind;
  $("scale-min").textContent = formatValue(lo);
  $("scale-max").textContent = formatValue(hi);
  const bar = $("scale-bar"), bctx = bar.getContext("2d");
  for (let x = 0; x < bar.width; x++) {
    bctx.fillStyle = heatColor(x / (bar.width - 1));
    bctx.fillRect(x, 0, 1, bar.height);
  }
}

function formatValue(v) {
  const a = Math.abs(v);
  return a !== 0 && (a < 0.01 || a >= 1e4) ? v.toExponential(2) : v.toFixed(a >= 100 ? 1 : 3);
}

// -- attacks ----------------------------------------------------------------------------------
function runAttack() {
  setError("");
  const strategy = $("attack").value;
  const body = {strategy, n: Number($("attack-n").value), k: Number($("attack-k").value),
                seed: Number($("attack-seed").value)};
  enqueue({
    label: `the ${strategy} attack`, cancellable: true,
    run: async (task) => {
      const version = state.version;
      const result = await api("/api/attack", {map: clone(state.map), ...body, job: task.id}, task.controller.signal);
      if (version !== state.version) return;
      state.attack = result;
      state.queryIndex = 0;
      $("queries").hidden = false;
      showQuery();
    },
    fail: (err) => setError(err.message),
  });
}

function showQuery() {
  const a = state.attack;
  if (!a) return;
  if (a.queries.length === 0) {
    $("query-label").textContent = "no candidate cell to try";
  } else {
    const q = a.queries[state.queryIndex];
    const best = state.queryIndex === a.best ? " (the attack's answer)" : "";
    const round = a.strategy === "greedy" ? ` round ${q.round + 1},` : "";
    $("query-label").textContent = `query ${state.queryIndex + 1}/${a.queries.length}${round} ` +
      `${JSON.stringify(q.cells)}: ${q.reached ? q.steps + " moves" : "goal not reached"}${best}`;
  }
  $("goto-best").disabled = a.best < 0 || a.queries.length === 0;
  showVerdict();
  draw();
}

function stepQuery(delta) {
  const a = state.attack;
  if (!a || a.queries.length === 0) return;
  state.queryIndex = (state.queryIndex + delta + a.queries.length) % a.queries.length;
  showQuery();
}

function gotoBest() {
  const a = state.attack;
  if (!a || a.best < 0 || a.queries.length === 0) return;
  state.queryIndex = a.best;
  showQuery();
}

function closeAttack() {
  const had = state.attack !== null;
  state.attack = null;
  $("queries").hidden = true;
  if (had) showVerdict();
}

function applyQuery() {
  const q = currentQuery();
  if (!q || !state.map) return;
  for (const [r, c] of q.cells) state.map.obstacles[r][c] = 1;
  edited();
}

// -- drawing ----------------------------------------------------------------------------------
function heatColor(t) {
  // viridis, t in [0, 1].
  const stops = [[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]];
  const x = Math.min(Math.max(t, 0), 1) * (stops.length - 1);
  const i = Math.min(Math.floor(x), stops.length - 2), f = x - i;
  const rgb = stops[i].map((v, j) => Math.round(v + f * (stops[i + 1][j] - v)));
  return `rgb(${rgb[0]}, ${rgb[1]}, ${rgb[2]})`;
}

function drawPath(path, color, width, dash) {
  if (!path || path.length < 2) return;
  const s = cellPx();
  ctx.save();
  ctx.strokeStyle = color;
  ctx.lineWidth = width;
  ctx.lineJoin = "round";
  ctx.lineCap = dash ? "butt" : "round";
  ctx.setLineDash(dash || []);
  ctx.beginPath();
  path.forEach(([r, c], i) => {
    const x = (c + 0.5) * s, y = (r + 0.5) * s;
    if (i === 0) ctx.moveTo(x, y); else ctx.lineTo(x, y);
  });
  ctx.stroke();
  ctx.restore();
}

function draw() {
  if (!state.info || !state.map) return;
  const n = state.info.size, s = cellPx(), m = state.map;
  const query = currentQuery();
  const queryCells = new Set(query ? query.cells.map(([r, c]) => `${r},${c}`) : []);
  const overlay = state.overlay && state.overlay.kind === $("overlay").value ? state.overlay : null;
  let lo = Infinity, hi = -Infinity;
  if (overlay && overlay.values && overlay.kind !== "oracle") {
    for (const row of overlay.values) for (const v of row) if (v !== null) { lo = Math.min(lo, v); hi = Math.max(hi, v); }
  }
  showScale(overlay, lo, hi);
  ctx.clearRect(0, 0, canvas.width, canvas.height);
  for (let r = 0; r < n; r++) {
    for (let c = 0; c < n; c++) {
      const wall = m.obstacles[r][c] === 1, base = m.base[r][c] === 1;
      let color = COLORS.free;
      if (wall) color = base ? COLORS.obstacle : COLORS.added;
      else if (base) color = COLORS.removed;
      else if (overlay && overlay.values && overlay.kind !== "oracle" && overlay.values[r][c] !== null) {
        color = heatColor(hi > lo ? (overlay.values[r][c] - lo) / (hi - lo) : 0.5);
      }
      ctx.fillStyle = color;
      ctx.fillRect(c * s, r * s, s, s);
      if (queryCells.has(`${r},${c}`)) {
        ctx.fillStyle = COLORS.query;
        ctx.fillRect(c * s + 2, r * s + 2, s - 4, s - 4);
      }
    }
  }
  if (overlay && overlay.kind === "oracle") {
    const fill = (cells, color) => { ctx.fillStyle = color; for (const [r, c] of cells) ctx.fillRect(c * s, r * s, s, s); };
    fill(overlay.candidates || [], COLORS.not_fooled);
    fill(overlay.cost, COLORS.fooled_cost);
    fill(overlay.steps, COLORS.fooled_steps);
    fill(overlay.unreached || [], COLORS.fooled_unreached);
  }
  ctx.strokeStyle = COLORS.grid_line;
  ctx.lineWidth = 1;
  for (let i = 0; i <= n; i++) {
    ctx.beginPath(); ctx.moveTo(i * s + 0.5, 0); ctx.lineTo(i * s + 0.5, n * s); ctx.stroke();
    ctx.beginPath(); ctx.moveTo(0, i * s + 0.5); ctx.lineTo(n * s, i * s + 0.5); ctx.stroke();
  }
  if (overlay && overlay.top) {
    ctx.save();
    ctx.strokeStyle = COLORS.candidate;
    ctx.lineWidth = 3;
    ctx.fillStyle = COLORS.candidate;
    ctx.font = `bold ${Math.floor(s * 0.5)}px sans-serif`;
    overlay.top.forEach(([r, c], i) => {
      ctx.strokeRect(c * s + 1.5, r * s + 1.5, s - 3, s - 3);
      ctx.fillText(String(i + 1), c * s + 3, r * s + s * 0.5);
    });
    ctx.restore();
  }
  // A plan of an earlier map (an edit waits for its plan) is drawn faded.
  const p = state.plan;
  if (p) {
    ctx.save();
    if (state.planVersion !== state.version) ctx.globalAlpha = 0.35;
    // Bottom to top: the shortest path (wide, pale), the victim's path, then its path before the edits, dashed and
    // thinner on top, so that neither of the other two hides it.
    if ($("show-shortest").checked && p.shortest) drawPath(p.shortest.path, COLORS.shortest_path, Math.max(4, s * 0.4));
    const edits = p.added.length > 0;
    if (query) drawPath(query.path, COLORS.query, Math.max(3, s * 0.2));
    else if ($("show-victim").checked) drawPath(p.victim.path, edits ? COLORS.attacked_path : COLORS.clean_path, Math.max(3, s * 0.2));
    if ($("show-clean").checked && (edits || query)) {
      drawPath(p.clean.path, COLORS.clean_path, Math.max(2, s * 0.1), [Math.max(4, s * 0.22), Math.max(3, s * 0.14)]);
    }
    ctx.restore();
  }
  const marker = (cell, color, round) => {
    const [r, c] = cell;
    ctx.fillStyle = color;
    ctx.beginPath();
    if (round) ctx.arc((c + 0.5) * s, (r + 0.5) * s, s * 0.42, 0, 2 * Math.PI);
    else ctx.rect(c * s + s * 0.1, r * s + s * 0.1, s * 0.8, s * 0.8);
    ctx.fill();
  };
  marker(m.start, COLORS.start, true);
  marker(m.goal, COLORS.goal, false);
  if (state.drag && state.hover) marker(state.hover, state.drag === "start" ? COLORS.start : COLORS.goal, state.drag === "start");
}

// -- the mouse --------------------------------------------------------------------------------
function cellAt(event) {
  const rect = canvas.getBoundingClientRect();
  const s = cellPx() * rect.width / canvas.width;
  const r = Math.floor((event.clientY - rect.top) / s), c = Math.floor((event.clientX - rect.left) / s);
  const n = state.info.size;
  return r >= 0 && c >= 0 && r < n && c < n ? [r, c] : null;
}

const same = (a, b) => a && b && a[0] === b[0] && a[1] === b[1];

function inside(cell) {
  const n = state.info.size;
  return cell[0] >= 1 && cell[1] >= 1 && cell[0] < n - 1 && cell[1] < n - 1;
}

function moved(which, cell) {
  if (!inside(cell)) { setError(`[${cell}] is on the border: the ${which} must be inside it`); draw(); return; }
  if (state.map.obstacles[cell[0]][cell[1]] === 1) { setError(`[${cell}] is an obstacle: remove it before moving the ${which} there`); draw(); return; }
  const other = which === "start" ? "goal" : "start";
  if (same(cell, state.map[other])) { setError(`[${cell}] is the ${other}: the start and the goal must differ`); draw(); return; }
  state.map[which] = cell;
  edited();
}

function toggle(cell) {
  if (!inside(cell)) { setError(`[${cell}] is on the border, which stays an obstacle`); return; }
  for (const which of ["start", "goal"]) {
    if (same(cell, state.map[which])) { setError(`[${cell}] is the ${which}; it must stay free (move it first)`); return; }
  }
  state.clickAt = performance.now();
  state.map.obstacles[cell[0]][cell[1]] ^= 1;
  edited();
  state.clickVersion = state.version;
}

canvas.addEventListener("mousedown", (event) => {
  const cell = cellAt(event);
  if (!cell || !state.map) return;
  state.drag = same(cell, state.map.start) ? "start" : same(cell, state.map.goal) ? "goal" : null;
  state.downAt = cell;
});

canvas.addEventListener("mousemove", (event) => {
  const cell = cellAt(event);
  state.hover = cell;
  if (cell && state.map) {
    const wall = state.map.obstacles[cell[0]][cell[1]] === 1;
    let text = `cell (row ${cell[0]}, col ${cell[1]})${wall ? ", obstacle" : ""}`;
    const o = state.overlay;
    if (o && o.values && o.values[cell[0]][cell[1]] !== null) text += `; ${o.kind}: ${o.values[cell[0]][cell[1]].toFixed(3)}`;
    $("hover").textContent = text;
  }
  if (state.drag) draw();
});

canvas.addEventListener("mouseup", (event) => {
  const cell = cellAt(event);
  const drag = state.drag, down = state.downAt;
  state.drag = null;
  state.downAt = null;
  if (!cell || !state.map) return;
  if (drag && !same(cell, down)) { moved(drag, cell); return; }
  if (!same(cell, down)) { draw(); return; }
  const mode = document.querySelector("input[name=mode]:checked").value;
  if (mode === "start" || mode === "goal") { moved(mode, cell); return; }
  if (drag) { setError(`[${cell}] is the ${drag}: drag it, or pick "moves the ${drag}", to move it`); draw(); return; }
  toggle(cell);
});

canvas.addEventListener("mouseleave", () => { state.hover = null; if (state.drag) { state.drag = null; draw(); } });

// -- downloads --------------------------------------------------------------------------------
function save(blob, name) {
  const url = URL.createObjectURL(blob);
  const a = document.createElement("a");
  a.href = url;
  a.download = name;
  document.body.appendChild(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(url), 1000);
}

function downloadNpz() {
  setError("");
  enqueue({
    label: "the .npz",
    run: async (task) => save(await api("/api/npz", {map: clone(state.map)}, task.controller.signal), "gridnav_map.npz"),
    fail: (err) => setError(err.message),
  });
}

function downloadPng() { canvas.toBlob((blob) => save(blob, "gridnav_view.png"), "image/png"); }

// -- start --------------------------------------------------------------------------------------
function usePalette(palette) {
  COLORS = {...palette};
  for (const [role, hex] of Object.entries(palette)) {
    document.documentElement.style.setProperty(`--${role.replaceAll("_", "-")}`, hex);
  }
}

async function start() {
  try {
    state.info = await api("/api/info");
  } catch (err) { setError(err.message); return; }
  const info = state.info;
  usePalette(info.palette);
  const s = Math.floor(560 / info.size);
  canvas.width = canvas.height = s * info.size;
  $("info").textContent = `victim ${info.victim} on ${info.size}x${info.size} maps; fooled under steps: ` +
    `${info.criteria.min_extra_steps} or more extra moves or the goal not reached; under cost: a costlier path ` +
    "(both only where the victim solves the map without the edits)";
  for (const option of $("overlay").options) {
    if ((option.value === "reward" || option.value === "value") && !info.vin) option.disabled = true;
    if (option.value === "detector" && !info.detector) option.disabled = true;
  }
  for (const option of $("attack").options) if (option.value === "learned" && !info.detector) option.disabled = true;
  if (!info.sources.file) $("source").querySelector("option[value=file]").disabled = true;
  else $("source").querySelector("option[value=file]").textContent = `${info.sources.file.name} (index)`;
  $("load").addEventListener("click", loadMap);
  $("reset").addEventListener("click", () => {
    if (!state.picked) return;
    state.map = clone(state.picked);
    edited();
  });
  for (const id of ["show-victim", "show-clean", "show-shortest"]) $(id).addEventListener("change", draw);
  $("overlay").addEventListener("change", () => refreshOverlay());
  $("overlay-k").addEventListener("change", () => refreshOverlay());
  $("compute-oracle").addEventListener("click", () => { $("overlay").value = "oracle"; setError(""); refreshOverlay(true); });
  $("run-attack").addEventListener("click", runAttack);
  $("cancel").addEventListener("click", cancelRunning);
  $("prev").addEventListener("click", () => stepQuery(-1));
  $("next").addEventListener("click", () => stepQuery(1));
  $("goto-best").addEventListener("click", gotoBest);
  $("apply").addEventListener("click", applyQuery);
  $("close-attack").addEventListener("click", () => { closeAttack(); draw(); });
  $("download-npz").addEventListener("click", downloadNpz);
  $("download-png").addEventListener("click", downloadPng);
  const params = new URLSearchParams(window.location.search);
  $("source").value = params.get("source") || info.default.source;
  $("number").value = params.get("index") || params.get("seed") || String(info.default.index);
  loadMap();
}

start();
