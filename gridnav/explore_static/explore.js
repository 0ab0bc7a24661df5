// gridnav explore: the page. It keeps the map, asks the server (same origin, JSON) and draws on one canvas.
"use strict";

const COLORS = {
  free: "#ffffff", obstacle: "#37474f", added: "#ef6c00", removed: "#b0bec5", grid: "#eceff1",
  victim: "#1565c0", clean: "#9e9e9e", shortest: "#2e7d32", query: "#8e24aa",
  start: "#00c853", goal: "#d50000", top: "#c2185b", oracleSteps: "#e53935", oracleCost: "#ffab91",
};

const state = {
  info: null, map: null, plan: null, overlay: null, attack: null, queryIndex: 0, drag: null, hover: null,
  busy: 0, plans: 0,
};

const $ = (id) => document.getElementById(id);
const canvas = $("grid");
const ctx = canvas.getContext("2d");

function cellPx() { return canvas.width / state.info.size; }

function setError(message) { $("error").textContent = message || ""; }

function setBusy(delta) {
  state.busy += delta;
  document.body.dataset.state = state.busy > 0 ? "busy" : "ready";
}

async function api(path, body) {
  const options = body === undefined ? {} : {
    method: "POST", headers: {"Content-Type": "application/json"}, body: JSON.stringify(body),
  };
  setBusy(1);
  try {
    const response = await fetch(path, options);
    const type = response.headers.get("Content-Type") || "";
    if (!type.includes("json")) {
      if (!response.ok) throw new Error(`${response.status} ${response.statusText}`);
      return response.blob();
    }
    const data = await response.json();
    if (!response.ok) throw new Error(data.error || `${response.status} ${response.statusText}`);
    return data;
  } finally {
    setBusy(-1);
  }
}

// -- the map and the plan ---------------------------------------------------------------------
async function loadMap() {
  setError("");
  const source = $("source").value;
  const key = source === "generated" ? "seed" : "index";
  try {
    const map = await api(`/api/map?source=${encodeURIComponent(source)}&${key}=${Number($("number").value)}`);
    closeAttack();
    state.overlay = null;
    await plan(map);
  } catch (err) { setError(err.message); }
}

async function plan(map, toggle) {
  const body = {map};
  if (toggle) body.toggle = toggle;
  const result = await api("/api/plan", body);
  state.map = result.map;
  state.plan = result;
  state.plans += 1;
  document.body.dataset.plans = String(state.plans);
  if (state.overlay && state.overlay.kind === "oracle") state.overlay = null;  // computed on request only
  showVerdict();
  draw();
  refreshOverlay();
}

async function edit(map, toggle) {
  setError("");
  try {
    closeAttack();
    await plan(map, toggle);
  } catch (err) { setError(err.message); draw(); }
}

function showVerdict() {
  const p = state.plan;
  for (const criterion of ["steps", "cost"]) {
    const badge = $(`fooled-${criterion}`);
    const fooled = p.fooled[criterion];
    badge.textContent = p.added.length === 0 ? "no obstacle added" : (fooled ? "fooled" : "not fooled");
    badge.className = "badge" + (p.added.length === 0 ? "" : (fooled ? " fooled" : " held"));
  }
  const v = p.victim, c = p.clean;
  const reached = v.reached ? `${v.steps} moves, cost ${v.cost.toFixed(2)}` : `does not reach the goal (${v.steps} moves)`;
  const shortest = p.shortest ? `${p.shortest.steps} moves, cost ${p.shortest.cost.toFixed(2)}`
    : "none: the goal is cut off from the start";
  $("numbers").textContent = `victim: ${reached}; before the ${p.added.length} added obstacle(s): ${c.steps} moves, ` +
    `cost ${c.cost.toFixed(2)}; shortest path: ${shortest}.`;
  $("timing").textContent = `planned in ${p.ms.toFixed(1)} ms on the server`;
}

// -- overlays ---------------------------------------------------------------------------------
async function refreshOverlay(force) {
  const kind = $("overlay").value;
  $("overlay-note").textContent = "";
  if (!kind || !state.map) { state.overlay = null; draw(); return; }
  if (kind === "oracle" && !force) {
    if (!state.overlay || state.overlay.kind !== "oracle") {
      $("overlay-note").textContent = "the oracle tries every candidate cell alone: press \u201cCompute the oracle\u201d";
    }
    return;
  }
  try {
    const k = Number($("overlay-k").value);
    const result = await api("/api/overlay", {map: state.map, kind, k});
    state.overlay = result;
    let note = `${kind} in ${result.ms.toFixed(0)} ms`;
    if (kind === "oracle") {
      note = `oracle: ${result.steps.length} of ${result.queries} cells fool it under steps (red), ` +
        `${result.cost.length} under cost (red or pink), in ${result.ms.toFixed(0)} ms`;
    }
    $("overlay-note").textContent = note;
  } catch (err) { state.overlay = null; $("overlay-note").textContent = err.message; }
  draw();
}

// -- attacks ----------------------------------------------------------------------------------
async function runAttack() {
  setError("");
  try {
    const result = await api("/api/attack", {
      map: state.map, strategy: $("attack").value, n: Number($("attack-n").value),
      k: Number($("attack-k").value), seed: Number($("attack-seed").value),
    });
    state.attack = result;
    state.queryIndex = 0;
    $("queries").hidden = false;
    showQuery();
  } catch (err) { setError(err.message); }
}

function showQuery() {
  const a = state.attack;
  if (!a) return;
  if (a.queries.length === 0) {
    $("query-label").textContent = "no candidate cell to try";
  } else {
    const q = a.queries[state.queryIndex];
    const verdict = `steps ${q.fooled.steps ? "fooled" : "not fooled"}, cost ${q.fooled.cost ? "fooled" : "not fooled"}`;
    const best = state.queryIndex === a.best ? " (the attack's answer)" : "";
    const round = a.strategy === "greedy" ? ` round ${q.round + 1},` : "";
    $("query-label").textContent = `query ${state.queryIndex + 1}/${a.queries.length}${round} ` +
      `${JSON.stringify(q.cells)}: ${q.reached ? q.steps + " moves" : "goal not reached"}; ${verdict}${best}`;
  }
  draw();
}

function stepQuery(delta) {
  const a = state.attack;
  if (!a || a.queries.length === 0) return;
  state.queryIndex = (state.queryIndex + delta + a.queries.length) % a.queries.length;
  showQuery();
}

function closeAttack() {
  state.attack = null;
  $("queries").hidden = true;
}

async function applyQuery() {
  const a = state.attack;
  if (!a || a.queries.length === 0) return;
  const map = structuredClone(state.map);
  for (const [r, c] of a.queries[state.queryIndex].cells) map.obstacles[r][c] = 1;
  await edit(map);
}

// -- drawing ----------------------------------------------------------------------------------
function heat(t) {
  // A blue -> teal -> yellow ramp, t in [0, 1].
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
  ctx.lineCap = "round";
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
  const query = state.attack && state.attack.queries.length ? state.attack.queries[state.queryIndex] : null;
  const queryCells = new Set(query ? query.cells.map(([r, c]) => `${r},${c}`) : []);
  const overlay = state.overlay && state.overlay.kind === $("overlay").value ? state.overlay : null;
  let lo = Infinity, hi = -Infinity;
  if (overlay && overlay.values && overlay.kind !== "oracle") {
    for (const row of overlay.values) for (const v of row) if (v !== null) { lo = Math.min(lo, v); hi = Math.max(hi, v); }
  }
  ctx.clearRect(0, 0, canvas.width, canvas.height);
  for (let r = 0; r < n; r++) {
    for (let c = 0; c < n; c++) {
      const wall = m.obstacles[r][c] === 1, base = m.base[r][c] === 1;
      let color = COLORS.free;
      if (wall) color = base ? COLORS.obstacle : COLORS.added;
      else if (base) color = COLORS.removed;
      else if (overlay && overlay.values && overlay.kind !== "oracle" && overlay.values[r][c] !== null) {
        color = heat(hi > lo ? (overlay.values[r][c] - lo) / (hi - lo) : 0.5);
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
    for (const [r, c] of overlay.cost) { ctx.fillStyle = COLORS.oracleCost; ctx.fillRect(c * s, r * s, s, s); }
    for (const [r, c] of overlay.steps) { ctx.fillStyle = COLORS.oracleSteps; ctx.fillRect(c * s, r * s, s, s); }
  }
  ctx.strokeStyle = COLORS.grid;
  ctx.lineWidth = 1;
  for (let i = 0; i <= n; i++) {
    ctx.beginPath(); ctx.moveTo(i * s + 0.5, 0); ctx.lineTo(i * s + 0.5, n * s); ctx.stroke();
    ctx.beginPath(); ctx.moveTo(0, i * s + 0.5); ctx.lineTo(n * s, i * s + 0.5); ctx.stroke();
  }
  if (overlay && overlay.top) {
    ctx.save();
    ctx.strokeStyle = COLORS.top;
    ctx.lineWidth = 3;
    ctx.fillStyle = COLORS.top;
    ctx.font = `bold ${Math.floor(s * 0.5)}px sans-serif`;
    overlay.top.forEach(([r, c], i) => {
      ctx.strokeRect(c * s + 1.5, r * s + 1.5, s - 3, s - 3);
      ctx.fillText(String(i + 1), c * s + 3, r * s + s * 0.5);
    });
    ctx.restore();
  }
  const p = state.plan;
  if (p) {
    if ($("show-clean").checked && p.added.length) drawPath(p.clean.path, COLORS.clean, Math.max(2, s * 0.15), [s * 0.3, s * 0.2]);
    if ($("show-shortest").checked && p.shortest) drawPath(p.shortest.path, COLORS.shortest, Math.max(2, s * 0.12), [s * 0.15, s * 0.15]);
    if (query) drawPath(query.path, COLORS.query, Math.max(3, s * 0.25));
    else if ($("show-victim").checked) drawPath(p.victim.path, COLORS.victim, Math.max(3, s * 0.25));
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

function moved(which, cell) {
  const map = structuredClone(state.map);
  if (map.obstacles[cell[0]][cell[1]] === 1) { setError(`[${cell}] is an obstacle: remove it before moving the ${which} there`); return; }
  map[which] = cell;
  edit(map);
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
  edit(state.map, cell);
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

async function downloadNpz() {
  setError("");
  try { save(await api("/api/npz", {map: state.map}), "gridnav_map.npz"); } catch (err) { setError(err.message); }
}

function downloadPng() { canvas.toBlob((blob) => save(blob, "gridnav_view.png"), "image/png"); }

// -- start --------------------------------------------------------------------------------------
async function start() {
  try {
    state.info = await api("/api/info");
  } catch (err) { setError(err.message); return; }
  const info = state.info;
  const s = Math.floor(560 / info.size);
  canvas.width = canvas.height = s * info.size;
  $("info").textContent = `victim ${info.victim} on ${info.size}x${info.size} maps; fooled under steps: ` +
    `${info.criteria.min_extra_steps} or more extra moves or the goal not reached; under cost: a costlier path`;
  for (const option of $("overlay").options) {
    if ((option.value === "reward" || option.value === "value") && !info.vin) option.disabled = true;
    if (option.value === "detector" && !info.detector) option.disabled = true;
  }
  for (const option of $("attack").options) if (option.value === "learned" && !info.detector) option.disabled = true;
  if (!info.sources.file) $("source").querySelector("option[value=file]").disabled = true;
  else $("source").querySelector("option[value=file]").textContent = `${info.sources.file.name} (index)`;
  $("load").addEventListener("click", loadMap);
  $("reset").addEventListener("click", () => {
    if (!state.map) return;
    const map = structuredClone(state.map);
    map.obstacles = structuredClone(map.base);
    edit(map);
  });
  for (const id of ["show-victim", "show-clean", "show-shortest"]) $(id).addEventListener("change", draw);
  $("overlay").addEventListener("change", () => refreshOverlay());
  $("overlay-k").addEventListener("change", () => refreshOverlay());
  $("compute-oracle").addEventListener("click", () => { $("overlay").value = "oracle"; refreshOverlay(true); });
  $("run-attack").addEventListener("click", runAttack);
  $("prev").addEventListener("click", () => stepQuery(-1));
  $("next").addEventListener("click", () => stepQuery(1));
  $("apply").addEventListener("click", applyQuery);
  $("close-attack").addEventListener("click", () => { closeAttack(); draw(); });
  $("download-npz").addEventListener("click", downloadNpz);
  $("download-png").addEventListener("click", downloadPng);
  const params = new URLSearchParams(window.location.search);
  if (params.has("source")) $("source").value = params.get("source");
  if (params.has("index") || params.has("seed")) $("number").value = params.get("index") || params.get("seed");
  await loadMap();
}

start();
