// mirrorenv viewer: the page's and the Jupyter widget's user interface (plain JS, no
// dependencies). mount(root, transport) builds the controls and the image inside root;
// transport = {send(object), listen(callback(header, bytesOrNull))}. Protocol:
// mirrorenv/viewer/session.py. window.mirrorenvViewer exposes the state to tests.

const STYLE = `
.mev { font: 13px system-ui, sans-serif; color: #ddd; background: #222; padding: 8px;
       display: inline-block; border-radius: 4px; }
.mev canvas { display: block; background: #000; cursor: grab; touch-action: none;
              image-rendering: pixelated; }
.mev .row { margin: 4px 0; display: flex; flex-wrap: wrap; gap: 8px; align-items: center; }
.mev label { display: inline-flex; gap: 4px; align-items: center; }
.mev select, .mev input, .mev button { font: inherit; background: #333; color: #eee;
       border: 1px solid #555; border-radius: 3px; }
.mev input[type=number] { width: 5em; }
.mev input.define { width: 11em; }
.mev .status { font-family: ui-monospace, monospace; color: #9cf; }
.mev .error { color: #f88; min-height: 1.2em; font-family: ui-monospace, monospace; }
.mev .files a { color: #9cf; margin-right: 8px; }
`;

function el(tag, attrs = {}, ...children) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (k === "class") e.className = v; else e.setAttribute(k, v);
  }
  for (const c of children) e.append(c);
  return e;
}

function select(name, title) {
  const s = el("select", { name, "data-setting": name, title });
  return s;
}

function fill(s, values, current) {
  const want = values.map(String).join("\n");
  if (s.dataset.values !== want) {
    s.replaceChildren(...values.map((v) => el("option", { value: v }, String(v))));
    s.dataset.values = want;
  }
  if (current !== undefined) s.value = current === null ? "none" : String(current);
}

export function mount(root, transport, options = {}) {
  if (!document.getElementById("mev-style")) {
    const st = el("style", { id: "mev-style" }); st.textContent = STYLE; document.head.append(st);
  }
  const state = { frames: 0, displayed: [], fps: 0, spp: 0, last: null, latency: [],
                  errors: [], status: null, files: null, seq: 0, sent: new Map(),
                  drawn: 0, busy: false };
  window.mirrorenvViewer = state;

  const canvas = el("canvas", { width: 320, height: 240, id: "view" });
  const ctx2d = canvas.getContext("2d", { alpha: false });
  const renderer = select("renderer", "renderer");
  const compare = select("compare", "second renderer for the split/difference view");
  const compareMode = select("compare_mode", "split or difference");
  const split = el("input", { type: "range", min: 0, max: 1, step: 0.01, value: 0.5, "data-setting": "split", name: "split" });
  const env = select("environment", "environment");
  const form = select("form", "environment form");
  const rotation = el("input", { type: "range", min: -180, max: 180, step: 1, value: 0, "data-setting": "rotation", name: "rotation" });
  const exposure = el("input", { type: "range", min: -6, max: 6, step: 0.1, value: 0, "data-setting": "exposure", name: "exposure" });
  const tonemap = select("tonemap", "tone map");
  const eta = el("input", { type: "number", min: 1, max: 4, step: 0.05, "data-setting": "eta", name: "eta", placeholder: "scene" });
  const maxDepth = el("input", { type: "number", min: 0, max: 64, step: 1, "data-setting": "max_depth", name: "max_depth", placeholder: "default" });
  const splitDepth = el("input", { type: "number", min: 0, max: 8, step: 1, "data-setting": "split_depth", name: "split_depth", placeholder: "default" });
  const filter = select("filter", "footprint filter (integrators that have one)");
  const defines = el("span", { class: "defines" });
  const reset = el("button", { name: "reset" }, "reset camera");
  const save = el("button", { name: "save" }, "save this view");
  const status = el("div", { class: "status", id: "status" }, "connecting...");
  const error = el("div", { class: "error", id: "error" });
  const files = el("div", { class: "files", id: "files" });

  const ui = el("div", { class: "mev" },
    canvas,
    el("div", { class: "row" }, el("label", {}, "renderer", renderer), el("label", {}, "vs", compare),
       compareMode, el("label", {}, "split", split)),
    el("div", { class: "row" }, el("label", {}, "environment", env), el("label", {}, "form", form),
       el("label", {}, "rotation", rotation)),
    el("div", { class: "row" }, el("label", {}, "exposure", exposure), el("label", {}, "tone map", tonemap),
       el("label", {}, "eta", eta), el("label", {}, "max_depth", maxDepth),
       el("label", {}, "split_depth", splitDepth), el("label", {}, "filter", filter)),
    el("div", { class: "row" }, defines),
    el("div", { class: "row" }, reset, save),
    status, error, files);
  root.append(ui);
  fill(filter, ["footprint", "none"], "footprint");

  function send(msg) {
    state.seq += 1;
    msg.seq = state.seq;
    state.sent.set(state.seq, performance.now());
    transport.send(msg);
    return state.seq;
  }
  state.send = send;

  function setting(name, value) { send({ type: "set", settings: { [name]: value } }); }
  for (const c of [renderer, compare, compareMode, env, form, tonemap, filter]) {
    c.addEventListener("change", () => setting(c.dataset.setting, c.value === "none" && c !== filter ? null : c.value));
  }
  for (const c of [split, rotation, exposure]) {
    c.addEventListener("input", () => setting(c.dataset.setting, Number(c.value)));
  }
  for (const c of [eta, maxDepth, splitDepth]) {
    c.addEventListener("change", () => setting(c.dataset.setting, c.value === "" ? null : Number(c.value)));
  }
  reset.addEventListener("click", () => send({ type: "reset" }));
  save.addEventListener("click", () => send({ type: "export" }));

  // Camera: drag orbits (shift, right or middle button: pans), the wheel zooms;
  // touch: one finger orbits, two pinch-zoom. Every move is sent at once: the server
  // merges what arrives while it renders (the latest camera state wins).
  const pointers = new Map();
  let pinch = 0;
  canvas.addEventListener("contextmenu", (e) => e.preventDefault());
  canvas.addEventListener("pointerdown", (e) => {
    canvas.setPointerCapture(e.pointerId);
    pointers.set(e.pointerId, { x: e.clientX, y: e.clientY, pan: e.shiftKey || e.button !== 0 });
    if (pointers.size === 2) { const [a, b] = [...pointers.values()]; pinch = Math.hypot(a.x - b.x, a.y - b.y); }
  });
  canvas.addEventListener("pointermove", (e) => {
    const p = pointers.get(e.pointerId);
    if (!p) return;
    const dx = e.clientX - p.x, dy = e.clientY - p.y;
    p.x = e.clientX; p.y = e.clientY;
    if (pointers.size === 2) {
      const [a, b] = [...pointers.values()];
      const d = Math.hypot(a.x - b.x, a.y - b.y);
      if (pinch > 0 && d > 0) send({ type: "zoom", factor: pinch / d });
      pinch = d;
      return;
    }
    if (dx === 0 && dy === 0) return;
    const w = canvas.clientWidth || canvas.width;
    if (p.pan) send({ type: "pan", dx: dx / w, dy: dy / w });
    else send({ type: "orbit", dx: -dx * 0.4, dy: dy * 0.4 });
  });
  const up = (e) => { pointers.delete(e.pointerId); pinch = 0; };
  canvas.addEventListener("pointerup", up);
  canvas.addEventListener("pointercancel", up);
  canvas.addEventListener("wheel", (e) => { e.preventDefault(); send({ type: "zoom", factor: Math.pow(1.0015, e.deltaY) }); }, { passive: false });

  // Initial settings from the page's address (?renderer=mirror&environment=courtyard),
  // validated by the server like any other.
  const initial = options.initial || {};
  if (Object.keys(initial).length) send({ type: "set", settings: initial });

  function showStatus() {
    const h = state.last;
    const lat = state.latency.length ? (state.latency.reduce((a, b) => a + b, 0) / state.latency.length) : NaN;
    const s = state.status ? state.status.settings : {};
    status.textContent = `${state.fps.toFixed(1)} frames/s  ` +
      (h ? `${h.spp} spp${h.final ? " (final)" : ""}  render ${h.render_ms} ms  ` : "") +
      `latency ${isNaN(lat) ? "-" : lat.toFixed(0) + " ms"}  ` +
      `exposure ${Number(s.exposure || 0).toFixed(1)} EV  ${s.tonemap || ""}`;
  }

  let pending = null;   // the newest frame not yet drawn: older ones are dropped
  async function draw() {
    if (state.busy || !pending) return;
    state.busy = true;
    const [h, bytes] = pending; pending = null;
    try {
      const bitmap = await createImageBitmap(new Blob([bytes], { type: h.mime }),
        { colorSpaceConversion: "none", premultiplyAlpha: "none" });
      if (canvas.width !== bitmap.width || canvas.height !== bitmap.height || !canvas.style.width) {
        canvas.width = bitmap.width; canvas.height = bitmap.height;
        // small frames shown at twice their size (pixelated: each pixel stays visible)
        canvas.style.width = (bitmap.width <= 400 ? 2 * bitmap.width : bitmap.width) + "px";
      }
      ctx2d.drawImage(bitmap, 0, 0);
      bitmap.close && bitmap.close();
      const now = performance.now();
      state.frames += 1; state.drawn = now;
      if (!state.last || state.last.version !== h.version) state.views = (state.views || 0) + 1;
      state.last = h;
      state.displayed.push(now);
      while (state.displayed.length && now - state.displayed[0] > 1000) state.displayed.shift();
      state.fps = state.displayed.length > 1 ? (state.displayed.length - 1) * 1000 / (now - state.displayed[0]) : 0;
      state.spp = h.spp;
      state.renderMs = (state.renderMs || []).concat([h.render_ms]).slice(-120);
      if (h.input && state.sent.has(h.input)) {
        state.latency.push(now - state.sent.get(h.input));
        if (state.latency.length > 30) state.latency.shift();
        for (const k of state.sent.keys()) if (k <= h.input) state.sent.delete(k);
      }
      showStatus();
    } finally {
      state.busy = false;
      if (pending) draw();
    }
  }

  transport.listen((h, bytes) => {
    if (h.type === "frame") { pending = [h, bytes]; draw(); }
    else if (h.type === "status") {
      state.status = h;
      error.textContent = "";
      const c = h.choices, s = h.settings;
      fill(renderer, c.renderer, s.renderer);
      fill(compare, ["none", ...c.renderer], s.compare);
      fill(compareMode, c.compare_mode, s.compare_mode);
      fill(env, c.environment, s.environment);
      fill(form, c.form, s.form);
      fill(tonemap, c.tonemap, s.tonemap);
      fill(filter, c.filter, s.filter === null ? "footprint" : s.filter);
      if (document.activeElement !== rotation) rotation.value = s.rotation;
      if (document.activeElement !== exposure) exposure.value = s.exposure;
      if (document.activeElement !== split) split.value = s.split;
      for (const [c2, k] of [[eta, "eta"], [maxDepth, "max_depth"], [splitDepth, "split_depth"]]) {
        if (document.activeElement !== c2) c2.value = s[k] === null ? "" : s[k];
      }
      eta.disabled = !h.eta_define;
      const names = Object.keys(h.defines).sort();
      if (defines.dataset.names !== names.join(",")) {
        defines.replaceChildren(...names.map((k) => {
          const i = el("input", { class: "define", name: "define-" + k, value: h.defines[k] });
          i.addEventListener("change", () => send({ type: "set", settings: { defines: { [k]: i.value } } }));
          return el("label", { title: "scene parameter $" + k }, k, i);
        }));
        defines.dataset.names = names.join(",");
      }
      showStatus();
    } else if (h.type === "error") {
      state.errors.push(h.message);
      error.textContent = h.message;
    } else if (h.type === "exported") {
      state.files = h.files;
      const base = options.exportBase;
      files.replaceChildren("saved: ", ...Object.entries(h.files).map(([k, p]) => {
        const name = p.split(/[\\/]/).pop();
        return base ? el("a", { href: base + name, download: name }, name) : el("span", {}, p + " ");
      }));
    }
  });
  return state;
}
