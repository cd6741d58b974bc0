// The operator dashboard: runs, live training curves (two runs overlaid), checkpoints, pool.
// Reads the public API; operator actions send the token kept in sessionStorage.
"use strict";

const DASH = {
  refreshMs: 3000,
  staleAfterS: 30, // a running learner heartbeats every few seconds; say so when it goes quiet
  tokenKey: "navcoach-operator-token",
  colors: { A: "#1f6fd0", B: "#e0771b" },
  // One chart per entry: the learner's metric names it shows, and whether the page's trailing
  // window applies (reward_mean already is the learner's 4000-step moving mean, as in the paper).
  charts: [
    { title: "Mean step reward (4000-step moving mean)", metrics: ["reward_mean"], windowed: false },
    { title: "Mean Q (trailing window)", metrics: ["q_mean"], windowed: true },
    { title: "Critic loss", metrics: ["critic_loss"], windowed: false },
    { title: "Actor loss", metrics: ["actor_loss"], windowed: false },
    { title: "Share of demonstrations and of hindsight copies in sampled batches",
      metrics: ["demo_fraction", "hindsight_fraction"],
      labels: ["demonstrations", "hindsight copies"], windowed: false },
    { title: "Evaluation per checkpoint: arrivals / collisions",
      metrics: ["eval_arrivals", "eval_collisions"], labels: ["arrivals", "collisions"],
      windowed: false },
    { title: "Episode return (self-play)", metrics: ["episode_return"], windowed: false },
    // early saturation (the actor copying the demonstrations' full speed) came before the
    // demonstration methods' early collapse in docs/results/
    { title: "Share of actor outputs at a bound", metrics: ["actor_saturation"], windowed: false },
    { title: "Throughput", metrics: ["env_steps_per_s", "updates_per_s"],
      labels: ["env steps/s", "updates/s"], windowed: false },
  ],
};

const selected = { A: null, B: null };
let knownRuns = [];

function token() {
  return sessionStorage.getItem(DASH.tokenKey) || "";
}

async function api(url, options = {}) {
  const headers = { ...(options.headers || {}) };
  if (token()) headers.Authorization = `Bearer ${token()}`;
  if (options.body) headers["Content-Type"] = "application/json";
  const response = await fetch(url, { ...options, headers });
  const body = await response.json().catch(() => ({}));
  if (!response.ok) throw new Error(body.detail || `${response.status} ${response.statusText}`);
  return body;
}

function el(tag, text, attrs = {}) {
  const node = document.createElement(tag);
  if (text !== undefined && text !== null) node.textContent = text;
  for (const [key, value] of Object.entries(attrs)) node.setAttribute(key, value);
  return node;
}

function row(tbody, cells) {
  const tr = tbody.insertRow();
  for (const c of cells) {
    const td = tr.insertCell();
    if (c instanceof Node) td.appendChild(c);
    else td.textContent = c ?? "";
  }
  return tr;
}

function counts(obj) {
  const parts = Object.entries(obj || {}).map(([k, v]) => `${k} ${v}`);
  return parts.length ? parts.join(", ") : "none";
}

// ---- operator sign-in -------------------------------------------------------------
async function checkLogin() {
  const state = document.getElementById("login-state");
  if (!token()) {
    state.textContent = "not signed in: starting and stopping runs needs the operator token";
    return;
  }
  try {
    await api("/api/operator/check");
    state.textContent = "signed in as operator";
  } catch (err) {
    state.textContent = `token refused: ${err.message}`;
  }
}

document.getElementById("login-form").onsubmit = (event) => {
  event.preventDefault();
  sessionStorage.setItem(DASH.tokenKey, document.getElementById("token").value.trim());
  document.getElementById("token").value = "";
  checkLogin();
};
document.getElementById("logout").onclick = () => {
  sessionStorage.removeItem(DASH.tokenKey);
  checkLogin();
};

// ---- start / stop -----------------------------------------------------------------
document.getElementById("start-form").onsubmit = async (event) => {
  event.preventDefault();
  const error = document.getElementById("start-error");
  const demos = document.getElementById("demos").value;
  const body = {
    world: document.getElementById("world").value,
    preset: document.getElementById("preset").value,
    steps: Number(document.getElementById("steps").value),
    seed: Number(document.getElementById("seed").value),
    demo_sources: demos === "" ? null : demos === "none" ? [] : demos.split(","),
  };
  try {
    const run = await api("/api/runs", { method: "POST", body: JSON.stringify(body) });
    error.textContent = "";
    if (selected.A === null) selected.A = run.id;
    else if (selected.B === null) selected.B = run.id;
    refresh();
  } catch (err) {
    error.textContent = `could not start: ${err.message}`;
  }
};

async function stopRun(id) {
  try {
    await api(`/api/runs/${id}/stop`, { method: "POST" });
  } catch (err) {
    document.getElementById("start-error").textContent = `could not stop run ${id}: ${err.message}`;
  }
  refresh();
}

// ---- runs table -------------------------------------------------------------------
function picker(slot, id) {
  const input = el("input", null, { type: "radio", name: `run-${slot}`, value: id });
  input.checked = selected[slot] === id;
  input.onchange = () => {
    selected[slot] = id;
    refresh();
  };
  return input;
}

function showRuns(runs) {
  const tbody = document.querySelector("#runs tbody");
  tbody.replaceChildren();
  for (const run of runs) {
    const status = el("span", run.status, { class: `status-${run.status}` });
    const message = el("pre", run.message || "", { class: "message" });
    const steps = run.config && run.config.steps ? ` / ${run.config.steps}` : "";
    const active = run.status === "running" || run.status === "starting";
    const silent = active && run.heartbeat_age_s > DASH.staleAfterS;
    const beat = run.heartbeat_at ? new Date(run.heartbeat_at).toLocaleTimeString() : "";
    let stop = "";
    if (active) {
      stop = el("button", "stop");
      stop.onclick = () => stopRun(run.id);
    }
    const config = run.config || {};
    const demos = config.demo_sources ? config.demo_sources.join("+") || "none" : "default";
    const tr = row(tbody, [
      picker("A", run.id), picker("B", run.id), run.id, run.world, run.preset, config.seed, demos,
      status,
      `${run.step ?? 0}${steps}`,
      silent ? `${beat} (silent for ${Math.round(run.heartbeat_age_s)} s)` : beat,
      message, stop,
    ]);
    tr.dataset.runId = run.id;
    tr.dataset.status = run.status;
  }
}

// ---- plots ------------------------------------------------------------------------
function chartCanvases() {
  const box = document.getElementById("charts");
  if (box.children.length === 0) {
    DASH.charts.forEach((chart, i) => {
      box.appendChild(el("canvas", null, { id: `chart-${i}`, "data-points": "0" }));
    });
  }
  return DASH.charts.map((_, i) => document.getElementById(`chart-${i}`));
}

async function metricsOf(runId, names, window) {
  if (runId === null) return {};
  const query = new URLSearchParams({ names: names.join(","), window: String(window) });
  return (await api(`/api/runs/${runId}/metrics?${query}`)).series;
}

async function showPlots() {
  const canvases = chartCanvases();
  const window = Math.max(0, Number(document.getElementById("window").value) || 0);
  const windowed = DASH.charts.filter((c) => c.windowed).flatMap((c) => c.metrics);
  const raw = DASH.charts.filter((c) => !c.windowed).flatMap((c) => c.metrics);
  const data = {};
  for (const slot of ["A", "B"]) {
    const [w, r] = await Promise.all([
      metricsOf(selected[slot], windowed, window),
      metricsOf(selected[slot], raw, 0),
    ]);
    data[slot] = { ...w, ...r };
  }
  DASH.charts.forEach((chart, i) => {
    const series = [];
    for (const slot of ["A", "B"]) {
      if (selected[slot] === null) continue;
      const run = knownRuns.find((r) => r.id === selected[slot]);
      const name = run ? `run ${run.id} ${run.preset}` : `run ${selected[slot]}`;
      chart.metrics.forEach((metric, k) => {
        series.push({
          label: chart.labels ? `${name} ${chart.labels[k]}` : name,
          color: DASH.colors[slot],
          dash: k === 0 ? [] : [6, 4],
          points: data[slot][metric] || [],
        });
      });
    }
    drawChart(canvases[i], { title: chart.title, integerX: true, series });
  });
  const shown = ["A", "B"].filter((s) => selected[s] !== null).map((s) => `${s}: run ${selected[s]}`);
  document.getElementById("plot-state").textContent = shown.length
    ? `${shown.join(", ")}; updated ${new Date().toLocaleTimeString()}`
    : "no run selected";
}

// ---- checkpoints ------------------------------------------------------------------
function evaluation(results) {
  if (!results) return "not evaluated";
  return Object.entries(results)
    .filter(([, v]) => typeof v !== "object")
    .map(([k, v]) => `${k} ${typeof v === "number" ? Number(v.toPrecision(4)) : v}`)
    .join(", ");
}

function percent(range) {
  return `${Math.round(100 * range[0])}-${Math.round(100 * range[1])}%`;
}

// the end-of-run evaluations: a candidate's selection round, the chosen one's final evaluation
const END_OF_RUN = {
  selection: "selection round (laser noise on)",
  noise_on: "final, laser noise on",
  noise_off: "final, laser noise off",
};

function finalEvaluation(final) {
  if (!final) return "";
  return Object.keys(END_OF_RUN).filter((k) => final[k]).map((k) => {
    const r = final[k];
    return `${END_OF_RUN[k]}: ${r.arrivals}/${r.missions} arrived ` +
      `(${percent(r.arrival_rate_95)}), ${r.collisions} collided (${percent(r.collision_rate_95)})`;
  }).join("; ");
}

async function showCheckpoints() {
  const tbody = document.querySelector("#checkpoints tbody");
  const rows = [];
  for (const slot of ["A", "B"]) {
    if (selected[slot] !== null && !(slot === "B" && selected.B === selected.A)) {
      rows.push(...(await api(`/api/runs/${selected[slot]}/checkpoints`)));
    }
  }
  tbody.replaceChildren();
  for (const c of rows) {
    const links = el("span");
    for (const [fmt, url] of Object.entries(c.downloads)) {
      links.appendChild(el("a", fmt, { href: url }));
      links.appendChild(document.createTextNode(" "));
    }
    const tr = row(tbody, [
      c.run_id, c.id, c.step, c.best ? "★ best of run" : "", evaluation(c.eval_results),
      finalEvaluation(c.final_eval), links,
    ]);
    if (c.best) tr.classList.add("best");
  }
}

async function showBestActor() {
  const world = document.getElementById("world").value;
  const links = document.getElementById("latest-actor");
  const query = world ? `world=${encodeURIComponent(world)}` : "";
  links.replaceChildren(document.createTextNode(`best actor${world ? ` of ${world}` : ""}: `));
  for (const fmt of ["onnx", "torchscript", "state_dict"]) {
    links.appendChild(el("a", fmt, { href: `/api/models/best?format=${fmt}&${query}` }));
    links.appendChild(document.createTextNode(" "));
  }
  links.appendChild(el("a", "card", { href: `/api/models/best/card?${query}` }));
  try {
    const { selection } = await api(`/api/models/best/card?${query}`);
    links.appendChild(el("span", ` (run ${selection.run_id}, step ${selection.step}, ` +
      `checkpoint ${selection.checkpoint_id}: chosen by ${selection.chosen_by}; ` +
      `this is what "watch the AI" drives)`, { class: "muted", id: "best-why" }));
  } catch (err) {
    links.appendChild(el("span", ` (${err.message})`, { class: "muted", id: "best-why" }));
  }
}

// ---- pool -------------------------------------------------------------------------
function showPool(stats) {
  document.getElementById("pool-summary").textContent =
    `${stats.players} players; transitions: ${counts(stats.total.transitions)}; ` +
    `episodes: ${counts(stats.total.episodes)}`;
  const worlds = document.querySelector("#pool-worlds tbody");
  worlds.replaceChildren();
  for (const [world, c] of Object.entries(stats.worlds)) {
    row(worlds, [world, counts(c.transitions), counts(c.episodes)]);
  }
  const episodes = document.querySelector("#episodes tbody");
  episodes.replaceChildren();
  for (const e of stats.recent_episodes) {
    row(episodes, [
      e.id, e.source, e.world, e.player_name ?? e.player_id ?? "", e.outcome ?? "open",
      typeof e.return === "number" ? e.return.toFixed(1) : "", e.steps,
      e.started_at ? new Date(e.started_at).toLocaleString() : "",
    ]);
  }
}

// ---- demonstration quality and moderation -------------------------------------------
function fixed(value, digits = 2) {
  return typeof value === "number" ? value.toFixed(digits) : "";
}

// A button that excludes or restores (operator token); asks why, as the audit log keeps it.
function moderationButton(target, id, excluded) {
  const action = excluded ? "restore" : "exclude";
  const button = el("button", action, { type: "button", "data-moderate": `${target}-${id}` });
  button.onclick = async () => {
    const reason = prompt(`Why ${action} ${target} ${id}? (kept in the audit log)`);
    if (!reason) return;
    const error = document.getElementById("moderation-error");
    try {
      await api(`/api/moderation/${target}s/${id}/${action}`, {
        method: "POST", body: JSON.stringify({ reason }),
      });
      error.textContent = "";
      await showDemonstrations();
    } catch (err) {
      error.textContent = `${action} ${target} ${id}: ${err.message}`;
    }
  };
  return button;
}

function trainingCell(target, id, excluded, note) {
  const span = el("span", excluded ? "excluded " : note || "used ");
  span.appendChild(moderationButton(target, id, excluded));
  return span;
}

async function showDemonstrations() {
  const players = document.querySelector("#quality-players tbody");
  players.replaceChildren();
  for (const p of await api("/api/quality/players?limit=50")) {
    row(players, [
      p.player_id, p.name, p.episodes, fixed(p.mean_score), fixed(p.mean_return_per_step, 1),
      fixed(p.mean_proximity_share), fixed(p.mean_action_jitter), p.used_in_training,
      trainingCell("player", p.player_id, p.excluded,
        p.excluded_episodes ? `episodes excluded: ${p.excluded_episodes}; ` : ""),
    ]);
  }
  const episodes = document.querySelector("#quality-episodes tbody");
  episodes.replaceChildren();
  for (const e of await api("/api/quality/episodes?limit=20")) {
    const q = e.quality || {};
    const who = e.player_name ?? e.player_id ?? "";
    row(episodes, [
      e.episode_id, e.source, e.world, e.player_excluded ? `${who} (excluded)` : who,
      e.outcome ?? "open", fixed(q.score), fixed(q.return_per_step, 1), fixed(q.proximity_share),
      fixed(q.action_jitter), e.learner ? fixed(e.learner.td_error) : "",
      trainingCell("episode", e.episode_id, e.excluded),
    ]);
  }
}

// ---- health -------------------------------------------------------------------------
function showHealth(health) {
  const line = document.getElementById("health");
  line.className = health.status === "ok" ? "muted" : "error";
  line.dataset.status = health.status;
  line.textContent = health.status === "ok"
    ? `server health: ok (version ${health.version})`
    : `server health: ${health.status}: ${health.reason}`;
}

// ---- loop -------------------------------------------------------------------------
async function loadWorlds() {
  const { worlds } = await api("/api/leaderboard");
  const select = document.getElementById("world");
  select.replaceChildren(...worlds.map((w) => el("option", w)));
  select.onchange = showBestActor;
  await showBestActor();
  const presets = await api("/api/presets");
  document.getElementById("preset").replaceChildren(...presets.presets.map((p) =>
    el("option", p.name, p.default ? { selected: "", title: p.description } : { title: p.description })));
  document.getElementById("preset-why").textContent =
    `${presets.default} is preselected: ${presets.default_reason}.`;
}

let refreshing = false;
async function refresh() {
  if (refreshing) return;
  refreshing = true;
  try {
    showHealth(await api("/api/health"));
    knownRuns = await api("/api/runs");
    if (selected.A === null && knownRuns.length) selected.A = knownRuns[knownRuns.length - 1].id;
    showRuns(knownRuns);
    await showPlots();
    await showCheckpoints();
    await showBestActor();
    showPool(await api("/api/pool/stats"));
    await showDemonstrations();
  } catch (err) {
    document.getElementById("plot-state").textContent = `refresh failed: ${err.message}`;
  } finally {
    refreshing = false;
  }
}

document.getElementById("window").onchange = refresh;
loadWorlds().catch((err) => {
  document.getElementById("start-error").textContent = err.message;
});
checkLogin();
refresh();
setInterval(refresh, DASH.refreshMs);
