// The Terrex workbench: lists of the service's resources, the costmap viewer, planning,
// jobs with live progress, model cards. Everything it shows comes from the /v1 API.

import { api, login, logout, session, setTokenPrompt, upload, usesBearer } from "./api.js";
import { lineChart } from "./chart.js";
import { parseNpy } from "./npy.js";
import { finiteRange, hillShade, LUT, Viewer } from "./view.js";

const $ = (id) => document.getElementById(id);
const PATH_COLOURS = ["#00e5ff", "#76ff03", "#ffea00", "#ff4081"];
const ACTIVE = new Set(["queued", "running"]);

const state = {
  session: null,
  features: { risk: false, heading: false, layer: false, failure: false, pStuck: false },
  maps: [], costmaps: [], models: [], datasets: [], robots: [], jobs: [],
  cards: new Map(),       // name@version → model version (with card)
  elevations: new Map(),  // map id → {values, shade} | null
  view: null,             // {map, costmap, grid, elevation, layer}
  start: null, goal: null, picking: "start",
  watch: null,            // {job, source: EventSource, curve}
};

// --- small DOM helpers -----------------------------------------------------------------------

function el(tag, attributes = {}, ...children) {
  const node = document.createElement(tag);
  for (const [name, value] of Object.entries(attributes)) {
    if (name === "onclick") node.addEventListener("click", value);
    else if (value !== undefined && value !== null && value !== false) node.setAttribute(name, value === true ? "" : value);
  }
  node.append(...children.flat().filter((c) => c !== null && c !== undefined));
  return node;
}

const short = (id) => id.slice(0, 8);
const fmt = (v, digits = 3) => (v === null || v === undefined || Number.isNaN(v) ? "–" : Number(v).toPrecision(digits));

/** A table: columns [[heading, row => text|node]], rows; an empty note when there are none. */
function table(columns, rows, empty) {
  if (!rows.length) return el("p", { class: "empty" }, empty);
  return el("table", {},
    el("thead", {}, el("tr", {}, columns.map(([heading]) => el("th", { scope: "col" }, heading)))),
    el("tbody", {}, rows.map((row) => el("tr", {}, columns.map(([, cell]) => el("td", {}, cell(row)))))));
}

function button(text, onclick, attributes = {}) {
  return el("button", { type: "button", onclick, ...attributes }, text);
}

function report(id, error) {
  $(id).textContent = error ? error.message : "";
}

/** Run an async action, showing its error in element ``errorId``. */
async function guarded(errorId, action) {
  report(errorId, null);
  try {
    return await action();
  } catch (error) {
    report(errorId, error);
    return undefined;
  }
}

function fillSelect(select, options, placeholder) {
  const keep = select.value;
  select.replaceChildren(...(placeholder ? [el("option", { value: "" }, placeholder)] : []),
    ...options.map(([value, text]) => el("option", { value }, text)));
  if (options.some(([value]) => value === keep)) select.value = keep;
}

// --- session ---------------------------------------------------------------------------------

setTokenPrompt(() => refreshSession(), (message) => new Promise((resolve) => {
  const dialog = $("token-dialog");
  const form = $("token-form");
  $("token-message").textContent = message || "";
  $("token-input").value = "";
  const finish = (value) => {
    form.removeEventListener("submit", submit);
    $("token-cancel").removeEventListener("click", cancel);
    dialog.removeEventListener("cancel", cancel);
    if (dialog.open) dialog.close();
    resolve(value);
  };
  const submit = (event) => { event.preventDefault(); finish($("token-input").value); };
  const cancel = (event) => { event.preventDefault(); finish(null); };
  form.addEventListener("submit", submit);
  $("token-cancel").addEventListener("click", cancel);
  dialog.addEventListener("cancel", cancel);
  dialog.showModal();
  $("token-input").focus();
}));

async function refreshSession() {
  try {
    state.session = await session();
  } catch (error) {
    state.session = null;
    $("session-status").textContent = `session: ${error.message}`;
    return;
  }
  const s = state.session;
  const signedIn = usesBearer() || (s && s.authenticated);
  const needsToken = s ? s.token_required : false;
  $("session-status").textContent = signedIn ? "signed in" : needsToken ? "token needed" : "open service";
  $("sign-in").hidden = signedIn || !needsToken;
  $("sign-out").hidden = !signedIn;
}

$("sign-in").addEventListener("click", async () => {
  if (await login("Enter the service's token.")) { await refreshSession(); await refresh(); }
});
$("sign-out").addEventListener("click", async () => {
  await logout().catch(() => {});
  await refreshSession();
});

/** Which optional API features this service has (OpenAPI): planner risk κ, oriented and σ costmaps,
 * failure-aware plans (p_max, failure_cost on a costmap's p_stuck layer). */
async function detectFeatures() {
  try {
    const response = await fetch("/openapi.json", { credentials: "same-origin" });
    if (!response.ok) return;
    const doc = await response.json();
    const plan = doc.components?.schemas?.PlanIn?.properties ?? {};
    const params = (doc.paths?.["/v1/costmaps/{costmap_id}"]?.get?.parameters ?? []).map((p) => p.name);
    state.features = { risk: "risk" in plan, heading: params.includes("heading"), layer: params.includes("layer"),
      failure: "p_max" in plan };
  } catch {
    // no document: the controls every service has
  }
  $("plan-risk-label").hidden = !state.features.risk;
}

// --- lists -----------------------------------------------------------------------------------

function scorerOptions() {
  const robots = state.robots.filter((r) => r.default_model_resolved)
    .map((r) => [`robot:${r.name}`, `robot ${r.name} (${r.default_model_resolved})`]);
  const models = state.models.flatMap((m) => m.versions.map((v) => [`model:${v.ref}`, `model ${v.ref}`]));
  const geometric = state.robots.filter((r) => r.builtin)
    .map((r) => [`geometric:${r.name}`, `builtin:geometric for ${r.name} (no training)`]);
  return [...robots, ...models, ...geometric];
}

/** The request fields of a scorer option: a robot, a model, or builtin:geometric for a robot. */
function scorerBody(scorer) {
  const [kind, name] = scorer.split(/:(.*)/s);
  return kind === "geometric" ? { model: "builtin:geometric", robot: name } : { [kind]: name };
}

async function refresh() {
  const [maps, costmaps, models, datasets, robots, jobs] = await Promise.all([
    api("GET", "/v1/maps"), api("GET", "/v1/costmaps"), api("GET", "/v1/models"),
    api("GET", "/v1/datasets"), api("GET", "/v1/robots"), api("GET", "/v1/jobs?limit=50")]);
  Object.assign(state, { maps: maps.maps, costmaps: costmaps.costmaps, models: models.models,
    datasets: datasets.datasets, robots: robots.robots, jobs: jobs.jobs });
  renderLists();
  fillSelect($("view-map"), state.maps.map((m) => [m.id, `${short(m.id)} · ${m.shape[1]}×${m.shape[0]} · ${m.source ?? ""}`]), "— map —");
  fillSelect($("view-scorer"), scorerOptions(), "— robot or model —");
  fillSelect($("plan-compare"), scorerOptions(), "—");
  fillSelect($("job-robot"), state.robots.map((r) => [r.name, r.name]));
  fillSelect($("job-teacher"), state.models.flatMap((m) => m.versions.map((v) => [v.ref, v.ref])));
  renderJobDatasets();
}

function renderLists() {
  $("list-maps").replaceChildren(table([
    ["Map", (m) => el("span", { class: "mono", title: m.id }, short(m.id))],
    ["Cells", (m) => `${m.shape[1]}×${m.shape[0]}`],
    ["Size, m", (m) => m.size_m.map((v) => v.toFixed(1)).join("×")],
    ["Layers", (m) => m.channels.join(", ")],
    ["", (m) => button("View", () => { $("view-map").value = m.id; showSelected(); }, { "aria-label": `View map ${short(m.id)}` })],
  ], state.maps, "No maps yet: upload one."));
  $("list-costmaps").replaceChildren(table([
    ["Costmap", (c) => el("span", { class: "mono", title: c.id }, short(c.id))],
    ["Model", (c) => c.model],
    ["Map", (c) => el("span", { class: "mono" }, short(c.map_id))],
    ["Cost", (c) => `${fmt(c.stats.min)}–${fmt(c.stats.max)}`],
    ["", (c) => button("View", () => guarded("view-error", () => showCostmap(c)),
      { "aria-label": `View costmap ${short(c.id)}`, "data-costmap": c.id })],
  ], state.costmaps, "No costmaps yet: view a map with a robot or model."));
  $("list-models").replaceChildren(table([
    ["Version", (v) => v.ref],
    ["Aliases", (v) => v.aliases.join(", ")],
    ["Robot", (v) => v.robot ?? ""],
    ["Cost", (v) => v.cost_method ?? ""],
    ["", (v) => el("span", {},
      button("Card", () => guarded("view-error", () => showModel(v.ref)), { "aria-label": `Card of ${v.ref}`, "data-ref": v.ref }),
      " ",
      button("View", () => { $("view-scorer").value = `model:${v.ref}`; showSelected(); }, { "aria-label": `View with ${v.ref}` }))],
  ], state.models.flatMap((m) => m.versions), "No models yet: train one."));
  $("list-datasets").replaceChildren(table([
    ["Run", (d) => el("span", { title: d.id }, d.filename ?? short(d.id))],
    ["Robot", (d) => d.robot],
    ["Area", (d) => d.area],
    ["Poses", (d) => String(d.poses)],
    ["Costs", (d) => d.cost_methods.join(", ")],
  ], state.datasets, "No runs yet: upload run files."));
  $("list-robots").replaceChildren(table([
    ["Robot", (r) => r.name],
    ["Kind", (r) => r.kind],
    ["Window", (r) => String(r.window)],
    ["Channels", (r) => r.channels.join(", ")],
    ["Model", (r) => r.default_model_resolved ?? "none"],
    ["", (r) => (r.default_model_resolved
      ? button("View", () => { $("view-scorer").value = `robot:${r.name}`; showSelected(); }, { "aria-label": `View with robot ${r.name}` })
      : "")],
  ], state.robots, "No robots."));
  renderJobs();
}

function renderJobs() {
  $("list-jobs").replaceChildren(table([
    ["Job", (j) => el("span", { class: "mono", title: j.id }, short(j.id))],
    ["Kind", (j) => `${j.kind} ${j.spec.robot ?? ""}`],
    ["State", (j) => el("span", { class: `state-${j.state}` }, j.state)],
    ["Epoch", (j) => (j.progress?.epoch ? `${j.progress.epoch}/${j.progress.epochs}` : "")],
    ["Model", (j) => j.result?.model ?? ""],
    ["", (j) => el("span", {},
      button("Watch", () => watch(j), { "aria-label": `Watch job ${short(j.id)}` }),
      ACTIVE.has(j.state) ? [" ", button("Cancel", () => cancel(j), { "aria-label": `Cancel job ${short(j.id)}` })] : null)],
  ], state.jobs, "No jobs yet."));
}

// --- tabs --------------------------------------------------------------------------------------

const tabs = [...document.querySelectorAll('[role="tab"]')];
function selectTab(tab) {
  for (const t of tabs) {
    const selected = t === tab;
    t.setAttribute("aria-selected", String(selected));
    $(t.getAttribute("aria-controls")).hidden = !selected;
  }
}
tabs.forEach((tab, i) => {
  tab.addEventListener("click", () => selectTab(tab));
  tab.addEventListener("keydown", (event) => {
    const step = { ArrowRight: 1, ArrowLeft: -1 }[event.key];
    if (!step) return;
    const next = tabs[(i + step + tabs.length) % tabs.length];
    next.focus();
    selectTab(next);
  });
});
$("refresh").addEventListener("click", () => guarded("view-error", refresh));

// --- uploads ---------------------------------------------------------------------------------

function uploadForm(formId, path, errorId, noteId, progressId, describe) {
  $(formId).addEventListener("submit", (event) => {
    event.preventDefault();
    const form = new FormData();
    for (const input of $(formId).querySelectorAll("input")) {
      if (input.type === "file") for (const file of input.files) form.append(input.name, file, file.name);
      else if (input.value !== "") form.append(input.name, input.value);
    }
    const bar = $(progressId);
    bar.hidden = false;
    bar.value = 0;
    $(noteId).textContent = "uploading…";
    guarded(errorId, async () => {
      try {
        const body = await upload(path, form, (fraction) => { bar.value = fraction; });
        bar.value = 1;
        $(noteId).textContent = describe(body);
        await refresh();
        return body;
      } catch (error) {
        $(noteId).textContent = "";
        throw error;
      }
    }).then((body) => { if (body && body.id) { $("view-map").value = body.id; if ($("view-scorer").value) showSelected(); } });
  });
}

uploadForm("map-upload", "/v1/maps", "map-error", "map-note", "map-progress",
  (m) => `stored map ${short(m.id)}: ${m.shape[1]}×${m.shape[0]} cells, ${m.channels.join(", ")}`);
uploadForm("run-upload", "/v1/datasets", "run-error", "run-note", "run-progress",
  (d) => `stored ${d.datasets.length} run${d.datasets.length === 1 ? "" : "s"}: ${d.datasets.map((x) => x.filename).join(", ")}`);

// --- the costmap view -------------------------------------------------------------------------

const viewer = new Viewer(
  { viewport: $("viewport"), stage: $("stage"), canvas: $("costmap-canvas"), overlay: $("overlay"),
    paths: $("paths"), marks: $("marks") },
  { onPick: pick, onHover: hover });

function nextFrame() {
  return new Promise((resolve) => requestAnimationFrame(() => resolve()));
}

async function cardOf(ref) {
  if (!state.cards.has(ref)) {
    const [name, version] = ref.split("@");
    state.cards.set(ref, await api("GET", `/v1/models/${encodeURIComponent(name)}/versions/${encodeURIComponent(version)}`));
  }
  return state.cards.get(ref);
}

/** The map's elevation and hill shade (cached per map), null when the map has none or the
 * service does not serve layers. */
async function elevationOf(map) {
  if (!state.elevations.has(map.id)) {
    const layer = map.channels.includes("elevation") ? "elevation" : null;
    let value = null;
    if (layer) {
      try {
        const { data } = parseNpy(await api("GET", `/v1/maps/${map.id}/layers/${layer}`, { as: "buffer" }));
        value = { values: data, shade: hillShade(data, map.shape[1], map.shape[0], map.resolution) };
      } catch {
        value = null; // drawn without shading
      }
    }
    state.elevations.set(map.id, value);
  }
  return state.elevations.get(map.id);
}

/** The query for the costmap's values: npy, and heading / σ where the controls are shown. */
function valuesQuery() {
  const query = new URLSearchParams({ format: "npy" });
  if (!$("view-heading-label").hidden) query.set("heading", $("view-heading").value);
  if (!$("view-layer-label").hidden && $("view-layer").value !== "mean") query.set("layer", $("view-layer").value);
  return query;
}

/** Show the σ and heading controls where the costmap has them: a σ layer (an ensemble
 * model), K > 1 heading bins (its record's headings, else its model card's). */
async function configureControls(costmap) {
  let headings = costmap.headings;
  if (headings === undefined) {
    try { headings = (await cardOf(costmap.model)).card?.headings ?? 1; } catch { headings = 1; }
  }
  $("view-heading-label").hidden = !(state.features.heading && headings > 1);
  if (headings > 1 && $("view-heading").options.length !== headings + 1) {
    fillSelect($("view-heading"), [["min", "cheapest heading"],
      ...Array.from({ length: headings }, (_, k) => [String(k), `${Math.round((360 * k) / headings)}°`])]);
  }
  const layers = costmap.layers ?? ["mean"];
  const sigma = layers.includes("sigma");
  const pStuck = layers.includes("p_stuck");
  $("view-layer").querySelector('option[value="sigma"]').hidden = !sigma;
  $("view-layer").querySelector('option[value="p_stuck"]').hidden = !pStuck;
  $("view-layer-label").hidden = !(state.features.layer && (sigma || pStuck));
  if (!layers.includes($("view-layer").value)) $("view-layer").value = "mean";
  // the failure options act on the p_stuck layer: offered where the costmap has one
  state.features.pStuck = pStuck;
  for (const id of ["plan-p-max-label", "plan-failure-cost-label"]) $(id).hidden = !(state.features.failure && pStuck);
}

/** How the legend and the readout name a layer. */
function layerName(layer) {
  return { sigma: "σ", p_stuck: "P(stuck)" }[layer] ?? "cost";
}

/** Fetch a computed costmap's values and the map's elevation and draw them; records the time
 * from ``t0`` (the request) to the drawn frame on the canvas as data-draw-ms. */
async function showCostmap(costmap, t0 = performance.now()) {
  const map = state.maps.find((m) => m.id === costmap.map_id) ?? await api("GET", `/v1/maps/${costmap.map_id}`);
  const elevationPending = elevationOf(map);
  await configureControls(costmap);
  const [buffer, elevation] = await Promise.all([
    api("GET", `${costmap.links.self}?${valuesQuery()}`, { as: "buffer" }), elevationPending]);
  let { shape, data } = parseNpy(buffer);
  if (shape.length === 3) data = minOverHeadings(data, shape);
  const [height, width] = shape.slice(-2);
  const layer = new URLSearchParams(valuesQuery()).get("layer") ?? "mean";
  const grid = { width, height, resolution: costmap.resolution, origin: costmap.origin, values: data,
    shade: elevation?.shade ?? null, range: finiteRange(data) };
  if (state.view?.map.id !== map.id) clearPlan();
  state.view = { map, costmap, grid, elevation, layer };
  $("viewer-empty").hidden = true;
  viewer.show(grid);
  drawColourBar(grid.range, layerName(layer));
  await nextFrame();
  const canvas = $("costmap-canvas");
  canvas.dataset.drawMs = (performance.now() - t0).toFixed(1);
  canvas.dataset.drawn = costmap.id;
  $("view-map").value = map.id;
}

function minOverHeadings(data, [k, h, w]) {
  const out = new Float32Array(h * w).fill(NaN);
  for (let i = 0; i < k; i += 1) {
    for (let j = 0; j < h * w; j += 1) {
      const v = data[i * h * w + j];
      if (!(out[j] <= v)) out[j] = v;
    }
  }
  return out;
}

function drawColourBar([lo, hi], name) {
  const bar = $("colourbar");
  const ctx = bar.getContext("2d");
  const image = ctx.createImageData(256, 12);
  for (let x = 0; x < 256; x += 1) {
    for (let y = 0; y < 12; y += 1) {
      image.data.set([LUT[3 * x], LUT[3 * x + 1], LUT[3 * x + 2], 255], 4 * (y * 256 + x));
    }
  }
  ctx.putImageData(image, 0, 0);
  $("colourbar-lo").textContent = fmt(lo, 4);
  $("colourbar-hi").textContent = fmt(hi, 4);
  $("colourbar-label").textContent = name;
}

async function showSelected() {
  const scorers = $("view-scorer");
  if (!scorers.value && scorers.options.length > 1) scorers.selectedIndex = 1;
  const mapId = $("view-map").value;
  const scorer = scorers.value;
  if (!mapId || !scorer) {
    report("view-error", new Error("pick a map and a robot or model"));
    return;
  }
  await guarded("view-error", async () => {
    const t0 = performance.now();
    const costmap = await api("POST", "/v1/costmaps", { json: { map_id: mapId, ...scorerBody(scorer) } });
    await showCostmap(costmap, t0);
    if (!state.costmaps.some((c) => c.id === costmap.id)) await refresh();
  });
}

$("view-form").addEventListener("submit", (event) => { event.preventDefault(); showSelected(); });
for (const id of ["view-layer", "view-heading"]) {
  $(id).addEventListener("change", () => { if (state.view) guarded("view-error", () => showCostmap(state.view.costmap)); });
}
$("view-opacity").addEventListener("input", (event) => viewer.setOpacity(Number(event.target.value)));
$("zoom-in").addEventListener("click", () => viewer.zoomBy(1.25));
$("zoom-out").addEventListener("click", () => viewer.zoomBy(0.8));
$("zoom-fit").addEventListener("click", () => viewer.fit());
window.addEventListener("resize", () => viewer.fit());

function hover(cell) {
  const readout = $("readout");
  if (!cell || !state.view) {
    readout.textContent = "Move the pointer over the map to read a cell.";
    delete readout.dataset.row;
    return;
  }
  const { grid, elevation, layer } = state.view;
  const value = grid.values[cell.index];
  const z = elevation ? elevation.values[cell.index] : NaN;
  const name = layerName(layer);
  readout.textContent = `x ${cell.x.toFixed(3)} m, y ${cell.y.toFixed(3)} m · row ${cell.row}, col ${cell.col}` +
    ` · elevation ${Number.isNaN(z) ? "unknown" : `${z.toFixed(4)} m`} · ${name} ${Number.isNaN(value) ? "unknown" : value.toFixed(4)}`;
  Object.assign(readout.dataset, { row: cell.row, col: cell.col, value: Number.isNaN(value) ? "NaN" : value });
}

// --- planning --------------------------------------------------------------------------------

function setPoint(which, point) {
  state[which] = point;
  $(`${which}-x`).value = point ? point.x.toFixed(4) : "";
  $(`${which}-y`).value = point ? point.y.toFixed(4) : "";
  viewer.setMarks({ start: state.start, goal: state.goal });
}

function pick(cell) {
  if (state.picking === "start") {
    setPoint("start", { x: cell.x, y: cell.y });
    setPoint("goal", null);
    state.picking = "goal";
  } else {
    setPoint("goal", { x: cell.x, y: cell.y });
    state.picking = "start";
    plan();
  }
}

function clearPlan() {
  setPoint("start", null);
  setPoint("goal", null);
  state.picking = "start";
  viewer.setPaths([]);
  $("plan-results").replaceChildren();
}
$("plan-clear").addEventListener("click", clearPlan);

function pointFromInputs(which) {
  const x = $(`${which}-x`).valueAsNumber;
  const y = $(`${which}-y`).valueAsNumber;
  return Number.isFinite(x) && Number.isFinite(y) ? { x, y } : null;
}

async function plan() {
  await guarded("plan-error", async () => {
    if (!state.view) throw new Error("show a costmap first");
    const start = pointFromInputs("start");
    const goal = pointFromInputs("goal");
    if (!start || !goal) throw new Error("give the start and the goal (click the map or type x and y)");
    state.start = start;
    state.goal = goal;
    viewer.setMarks({ start, goal });
    const scorers = [$("view-scorer").value, $("plan-compare").value].filter((s, i, all) => s && all.indexOf(s) === i);
    const options = { start, goal, method: $("plan-method").value };
    if ($("plan-objective").value) options.objective = $("plan-objective").value;
    if (state.features.risk) options.risk = Number($("plan-risk").value) || 0;
    if (state.features.failure && state.features.pStuck) {
      if ($("plan-p-max").value !== "") options.p_max = Number($("plan-p-max").value);
      options.failure_cost = Number($("plan-failure-cost").value) || 0;
    }
    const results = await Promise.all(scorers.map((scorer) => {
      return api("POST", "/v1/plans", { json: { map_id: state.view.map.id, ...scorerBody(scorer), ...options } })
        .then((result) => ({ scorer, result }), (error) => ({ scorer, error }));
    }));
    const paths = [];
    $("plan-results").replaceChildren(...results.map(({ scorer, result, error }, i) => {
      const colour = PATH_COLOURS[i % PATH_COLOURS.length];
      const name = scorer.replace(":", " ");
      if (error) return el("li", { class: "error" }, `${name}: ${error.message}`);
      if (!result.found) return el("li", {}, `${name} (${result.model}): no path — ${result.message}`);
      paths.push({ points: result.path.poses.map((p) => [p.pose.position.x, p.pose.position.y]), color: colour,
        label: scorer, cost: result.cost });
      const s = result.stats;
      return el("li", { "data-scorer": scorer, "data-cost": result.cost },
        el("span", { class: "swatch", "aria-hidden": "true" }),
        el("strong", {}, `${name} (${result.model})`),
        ` cost ${result.cost.toFixed(3)} (${s.objective}) · ${s.length_m.toFixed(2)} m · ${s.poses} poses · ` +
        `${s.expanded} expanded · ${(s.seconds * 1000).toFixed(1)} ms` +
        (result.p_through == null ? "" : ` · P(through) ${result.p_through.toFixed(3)}`) +
        (s.cached_field ? " · cached field" : ""));
    }));
    $("plan-results").querySelectorAll(".swatch").forEach((swatch, i) => { swatch.style.background = paths[i]?.color; });
    viewer.setPaths(paths);
  });
}

$("plan-form").addEventListener("submit", (event) => { event.preventDefault(); plan(); });

// --- jobs ------------------------------------------------------------------------------------

/** One role select per run (training, validation, not used); runs of the job's robot start
 * as training runs, and a choice already made is kept unless ``reset``. */
function renderJobDatasets(reset = false) {
  const train = $("job-kind").value === "train";
  const box = $("job-datasets");
  const keep = reset ? new Map() : new Map([...box.querySelectorAll("select")].map((s) => [s.dataset.id, s.value]));
  const robot = $("job-robot").value;
  box.replaceChildren(...(state.datasets.length ? state.datasets.map((d, i) => {
    const select = el("select", { id: `job-ds-${i}`, "data-id": d.id },
      el("option", { value: "" }, "not used"), el("option", { value: "train" }, "training"),
      train ? el("option", { value: "val" }, "validation") : null);
    select.value = keep.get(d.id) ?? (d.robot === robot ? "train" : "");
    return el("label", { for: select.id }, select, `${d.filename ?? short(d.id)} · ${d.robot} · ${d.poses} poses`);
  }) : [el("p", { class: "empty" }, "Upload run files in the Datasets list first.")]));
}

function renderJobForm() {
  const transfer = $("job-kind").value === "transfer";
  $("job-teacher-label").hidden = !transfer;
  $("job-frozen-label").hidden = !transfer;
  renderJobDatasets();
}
$("job-kind").addEventListener("change", renderJobForm);
$("job-robot").addEventListener("change", () => renderJobDatasets(true));

$("job-form").addEventListener("submit", (event) => {
  event.preventDefault();
  guarded("job-error", async () => {
    const kind = $("job-kind").value;
    const roles = [...$("job-datasets").querySelectorAll("select")].map((s) => [s.dataset.id, s.value]);
    const body = { kind, robot: $("job-robot").value, epochs: Number($("job-epochs").value),
      datasets: roles.filter(([, r]) => r === "train").map(([id]) => id) };
    if (kind === "train") body.val_datasets = roles.filter(([, r]) => r === "val").map(([id]) => id);
    else Object.assign(body, { teacher: $("job-teacher").value,
      frozen: $("job-frozen").value === "auto" ? "auto" : Number($("job-frozen").value) });
    if ($("job-name").value) body.name = $("job-name").value;
    if ($("job-alias").value) body.alias = $("job-alias").value;
    if (!body.datasets.length) throw new Error("choose at least one training run");
    const job = await api("POST", "/v1/jobs", { json: body });
    await refresh();
    watch(job);
  });
});

function describeProgress(job, progress) {
  const p = progress ?? {};
  const parts = [job.state];
  if (p.stage) parts.push(p.stage);
  if (p.epoch) parts.push(`epoch ${p.epoch}/${p.epochs}`);
  if (p.loss != null) parts.push(`loss ${fmt(p.loss, 4)} %`);
  if (p.val_rmse != null) parts.push(`val RMSE ${fmt(p.val_rmse, 3)}`);
  return parts.join(" · ");
}

function drawCurve(curve, lossSvg, rmseSvg) {
  const stage = curve.stage ? ` (${curve.stage})` : "";
  lineChart(lossSvg, [{ name: "train", x: curve.epoch, y: curve.loss }, { name: "validation", x: curve.epoch, y: curve.val_loss }],
    { title: `MAPE, %${stage}` });
  lineChart(rmseSvg, [{ name: "validation", x: curve.epoch, y: curve.val_rmse }], { title: `val. RMSE${stage}` });
}

/** Follow a job's server-sent events: state, progress per epoch (the curve grows), end. */
function watch(job) {
  state.watch?.source.close();
  const curve = { epoch: [], loss: [], val_loss: [], val_rmse: [] };
  const source = new EventSource(job.links.events);
  const watched = { job, source, curve };
  state.watch = watched;
  $("job-watch").hidden = false;
  $("job-title").textContent = `${job.kind} ${job.spec.robot ?? ""} · job ${short(job.id)}`;
  const bar = $("job-progress");
  bar.value = 0;
  delete bar.dataset.epoch;
  const update = (progress) => {
    $("job-state").textContent = describeProgress(watched.job, progress);
    $("job-cancel").hidden = !ACTIVE.has(watched.job.state);
  };
  update(job.progress);
  drawCurve(curve, $("job-chart-loss"), $("job-chart-rmse"));
  source.addEventListener("state", (event) => {
    const data = JSON.parse(event.data);
    watched.job = { ...watched.job, state: data.state };
    update(null);
  });
  source.addEventListener("progress", (event) => {
    const p = JSON.parse(event.data);
    if (watched.job.state === "queued") watched.job = { ...watched.job, state: "running" };
    if (p.epoch && p.epochs) {
      bar.value = p.epoch / p.epochs;
      bar.dataset.epoch = p.epoch;
      // a transfer job trains several times (its stages): the curve shows the current one
      if (p.stage !== curve.stage) Object.assign(curve, { epoch: [], loss: [], val_loss: [], val_rmse: [], stage: p.stage });
      const x = p.stage_epoch ?? p.epoch;
      if (curve.epoch.at(-1) !== x) {
        curve.epoch.push(x);
        curve.loss.push(p.loss ?? null);
        curve.val_loss.push(p.val_loss ?? null);
        curve.val_rmse.push(p.val_rmse ?? null);
        drawCurve(curve, $("job-chart-loss"), $("job-chart-rmse"));
      }
    }
    update(p);
  });
  source.addEventListener("end", (event) => {
    source.close();
    watched.job = JSON.parse(event.data);
    if (watched.job.state === "succeeded") bar.value = 1;
    const result = watched.job.result?.model ? ` → ${watched.job.result.model}` : "";
    const error = watched.job.error ? ` — ${watched.job.error}` : "";
    $("job-state").textContent = `${describeProgress(watched.job, watched.job.progress)}${result}${error}`;
    $("job-state").dataset.state = watched.job.state;
    $("job-cancel").hidden = true;
    guarded("job-error", refresh);
  });
  source.onerror = () => {
    if (source.readyState === EventSource.CLOSED && state.watch === watched) {
      report("job-error", new Error("lost the job's event stream; Refresh lists to see its state"));
    }
  };
}

async function cancel(job) {
  await guarded("job-error", async () => {
    await api("POST", job.links.cancel);
    await refresh();
  });
}
$("job-cancel").addEventListener("click", () => state.watch && cancel(state.watch.job));

// --- model cards -----------------------------------------------------------------------------

function keyValues(pairs) {
  return el("dl", { class: "kv" }, pairs.filter(([, v]) => v !== undefined && v !== null && v !== "")
    .flatMap(([k, v]) => [el("dt", {}, k), el("dd", {}, v)]));
}

function lineageOf(card) {
  const lineage = card.lineage;
  if (!lineage) return el("p", {}, "Trained directly (no teacher).");
  const teacher = lineage.teacher;
  const auto = lineage.auto;
  return keyValues([
    ["teacher", teacher ? el("span", {}, `${teacher.ref} (${teacher.robot}, ${teacher.cost_method}, ${teacher.channels.join(", ")}) `,
      button("Teacher card", () => guarded("view-error", () => showModel(teacher.ref)))) : "none (direct model)"],
    ["frozen layers", String(lineage.frozen_layers ?? "")],
    ["adapter", lineage.adapter ? `${lineage.adapter.from.join(", ")} → ${lineage.adapter.to.join(", ")}` : "none"],
    ["auto choice", auto ? `${auto.choice}${auto.negative_transfer ? " (negative transfer: the direct model)" : ""}` : undefined],
  ]);
}

async function showModel(ref) {
  const version = await cardOf(ref);
  const card = version.card ?? {};
  const metrics = card.metrics ?? {};
  const metric = (m) => (m ? `RMSE ${fmt(m.rmse)} · MAPE ${fmt(m.mape)} % · n ${m.n}` : "–");
  const curve = card.learning_curve ?? {};
  const loss = document.createElementNS("http://www.w3.org/2000/svg", "svg");
  const rmse = document.createElementNS("http://www.w3.org/2000/svg", "svg");
  for (const [svg, name] of [[loss, "MAPE"], [rmse, "validation RMSE"]]) {
    Object.entries({ class: "chart", viewBox: "0 0 320 170", role: "img", "aria-label": `learning curve of ${ref}: ${name}` })
      .forEach(([k, v]) => svg.setAttribute(k, v));
  }
  drawCurve({ epoch: curve.epoch ?? [], loss: curve.loss ?? [], val_loss: curve.val_loss ?? [], val_rmse: curve.val_rmse ?? [] }, loss, rmse);
  $("model-detail").replaceChildren(
    el("h3", {}, version.ref, version.aliases.length ? ` (${version.aliases.join(", ")})` : ""),
    keyValues([
      ["robot", card.robot], ["cost method", card.cost_method], ["channels", (card.channels ?? []).join(", ")],
      ["window", card.window && `${card.window} cells`], ["resolution", card.resolution && `${card.resolution} m`],
      ["architecture", card.architecture?.id], ["headings", card.headings && String(card.headings)],
      ["training", card.training && `${card.training.epochs} epochs · ${fmt(card.training.seconds)} s`],
      ["train", metric(metrics.train)], ["validation", metric(metrics.val)],
      ["runs", (card.datasets ?? []).map((d) => `${d.role} ${d.robot} ${d.area} (${d.poses})`).join("; ")],
      ["created", version.created],
    ]),
    el("h3", {}, "Lineage"), lineageOf(card),
    el("h3", {}, "Learning curve"), el("div", { class: "charts" }, loss, rmse),
    button("View with this model", () => { $("view-scorer").value = `model:${ref}`; showSelected(); }),
    el("details", {}, el("summary", {}, "Card JSON"), el("pre", {}, JSON.stringify(card, null, 1))));
}

// --- start -----------------------------------------------------------------------------------

async function start() {
  await refreshSession();
  if (state.session?.token_required && !state.session.authenticated) {
    if (await login("This service needs a token.")) await refreshSession();
  }
  await detectFeatures();
  await guarded("view-error", refresh);
  renderJobForm();
  const active = state.jobs.find((j) => j.state === "running");
  if (active) watch(active);
  document.body.dataset.ready = "true";
}

start();
