"use strict";
// moirl report page: draws everything from the embedded JSON (id "moirl-data"), no network.
// The arm's point positions are computed by moirl (Rust) for every kept knot; the page only
// projects and draws them. SVG user units of the arm view are millimetres (y = -z up).
(function () {
  const D = JSON.parse(document.getElementById("moirl-data").textContent);
  const $ = (id) => document.getElementById(id);
  const NS = "http://www.w3.org/2000/svg";
  const U = D.position_unit * 1000; // embedded integer -> mm
  const A = D.angle_unit * 180 / Math.PI; // embedded integer -> deg

  function svgEl(tag, attrs, parent) {
    const e = document.createElementNS(NS, tag);
    for (const k in attrs) e.setAttribute(k, attrs[k]);
    if (parent) parent.appendChild(e);
    return e;
  }
  function htmlEl(tag, attrs, text, parent) {
    const e = document.createElement(tag);
    for (const k in attrs || {}) e.setAttribute(k, attrs[k]);
    if (text !== undefined && text !== null) e.textContent = text;
    if (parent) parent.appendChild(e);
    return e;
  }
  const clear = (e) => { while (e.firstChild) e.removeChild(e.firstChild); };
  const colourOf = (p) => D.colours[Math.max(0, D.protocols.indexOf(p)) % D.colours.length];
  const featureColour = (i) => D.colours[i % D.colours.length];
  const fmt = (v, d) => (v === null || v === undefined || !isFinite(v)) ? "—" : Number(v).toFixed(d);
  const r1 = (v) => Math.round(v * 10) / 10;

  // ---- header -------------------------------------------------------------------------
  $("meta").textContent = [
    D.generator, "dataset " + D.dataset, "solver " + D.solver, "algorithm " + D.algorithm,
    "protocols " + D.protocols.join(", "), D.trials.length + " trials", D.fits.length + " fits",
    D.stride > 1 ? "animation: one knot in " + D.stride : "animation: every knot",
  ].join(" · ");
  for (const w of D.warnings) htmlEl("li", {}, w, $("warnings"));

  // ---- sortable tables ----------------------------------------------------------------
  function renderTable(t, parent, onRow) {
    const wrap = htmlEl("div", { class: "scroll" }, null, parent);
    const table = htmlEl("table", { id: "table-" + t.id }, null, wrap);
    htmlEl("caption", {}, t.title, table);
    const thead = htmlEl("thead", {}, null, table);
    const hr = htmlEl("tr", {}, null, thead);
    const tbody = htmlEl("tbody", {}, null, table);
    let rows = t.rows.slice();
    const state = { col: -1, dir: 1 };
    const ths = t.columns.map((c, i) => {
      const th = htmlEl("th", { scope: "col", tabindex: "0" }, c, hr);
      const sort = () => {
        state.dir = state.col === i ? -state.dir : 1;
        state.col = i;
        const num = t.digits[i] !== null;
        rows.sort((a, b) => {
          const x = a[i], y = b[i];
          if (x === null && y === null) return 0;
          if (x === null) return 1;
          if (y === null) return -1;
          return state.dir * (num ? x - y : String(x).localeCompare(String(y), undefined, { numeric: true }));
        });
        ths.forEach((h, j) => h.setAttribute("aria-sort", j === i ? (state.dir > 0 ? "ascending" : "descending") : "none"));
        fill();
      };
      th.addEventListener("click", sort);
      th.addEventListener("keydown", (e) => { if (e.key === "Enter") sort(); });
      return th;
    });
    function fill() {
      clear(tbody);
      for (const r of rows) {
        const tr = htmlEl("tr", onRow ? { class: "clickable" } : {}, null, tbody);
        r.forEach((v, i) => htmlEl("td", {}, t.digits[i] === null ? (v === null ? "—" : String(v)) : fmt(v, t.digits[i]), tr));
        if (onRow) tr.addEventListener("click", () => onRow(r));
      }
    }
    fill();
    if (t.note) htmlEl("p", { class: "tnote" }, t.note, parent);
    return table;
  }
  const tablesDiv = $("tables");
  for (const t of D.tables) {
    if (t.id === "trials") {
      const det = htmlEl("details", {}, null, tablesDiv);
      htmlEl("summary", {}, t.title + " — " + t.rows.length + " rows", det);
      renderTable(t, det, (r) => selectTrial(D.trials.findIndex((x) => x.id === r[0])));
    } else {
      renderTable(t, tablesDiv);
    }
  }

  // ---- trial picker -------------------------------------------------------------------
  const picker = $("trial");
  const groups = {};
  D.trials.forEach((t, i) => {
    if (!groups[t.subject]) groups[t.subject] = htmlEl("optgroup", { label: "subject " + t.subject }, null, picker);
    const held = t.predictions.filter((p) => p.held_out && p.protocol !== "oracle").map((p) => p.protocol);
    const label = t.subject + " · " + t.posture + " · " + t.trial + (held.length ? "  — held out by " + held.join(", ") : "  — trained on by every fit");
    htmlEl("option", { value: String(i), "data-id": t.id }, label, groups[t.subject]);
  });

  // ---- state --------------------------------------------------------------------------
  const S = { trial: 0, frame: 0, playing: false, speed: 1, hidden: {}, fitProtocol: null, az: -0.9, el: 0.35, clock: 0, last: null };
  let cur = null; // the selected trial's drawing state

  function trialTime(t, f) { return t.kept[f] * t.dt; }
  function duration(t) { return (t.knots - 1) * t.dt; }

  // ---- arm view -----------------------------------------------------------------------
  function project(t, track, f, i) {
    const sk = D.skeletons[t.skeleton];
    const d = D.dims, base = (f * sk.names.length + i) * d;
    const p = track.p;
    if (d === 2) return [p[base] * U, -p[base + 1] * U];
    const x = p[base] * U, y = p[base + 1] * U, z = p[base + 2] * U;
    const sx = -Math.sin(S.az) * x + Math.cos(S.az) * y;
    const depth = Math.cos(S.az) * x + Math.sin(S.az) * y;
    return [sx, -(Math.cos(S.el) * z - Math.sin(S.el) * depth)];
  }
  function projectWorld(v) { // v: world mm [x, y, z]
    if (D.dims === 2) return [v[0], -v[2]];
    const sx = -Math.sin(S.az) * v[0] + Math.cos(S.az) * v[1];
    const depth = Math.cos(S.az) * v[0] + Math.sin(S.az) * v[1];
    return [sx, -(Math.cos(S.el) * v[2] - Math.sin(S.el) * depth)];
  }
  function targetPoint(t) {
    const v = [NaN, NaN, NaN];
    D.target_axes.forEach((a, k) => { v[a] = t.target[k] * 1000; });
    const need = D.dims === 2 ? [0, 2] : [0, 1, 2];
    return need.every((a) => isFinite(v[a])) ? v : null;
  }
  function tracksOf(t) {
    const list = [{ key: "recorded", label: "recorded", colour: "#111", width: 9, opacity: 0.4, track: t.recorded }];
    for (const p of t.predictions) {
      list.push({ key: p.protocol, label: p.protocol + (p.held_out ? " (held out)" : " (trained on)"), colour: colourOf(p.protocol), width: 4, track: p.track, pred: p });
    }
    return list;
  }

  function buildArm() {
    const t = D.trials[S.trial];
    const svg = $("arm");
    clear(svg);
    const sk = D.skeletons[t.skeleton];
    const tracks = tracksOf(t);
    // the view box: every point of every track, and the target
    let x0 = Infinity, x1 = -Infinity, y0 = Infinity, y1 = -Infinity;
    const grow = (p) => { x0 = Math.min(x0, p[0]); x1 = Math.max(x1, p[0]); y0 = Math.min(y0, p[1]); y1 = Math.max(y1, p[1]); };
    for (const tr of tracks) for (let f = 0; f < t.kept.length; f++) for (let i = 0; i < sk.names.length; i++) grow(project(t, tr.track, f, i));
    const tp = targetPoint(t);
    if (tp) grow(projectWorld(tp));
    const bar = !tp && D.target_axes.length === 1 && D.target_axes[0] === 0 ? t.target[0] * 1000 : null;
    if (bar !== null) { x0 = Math.min(x0, bar); x1 = Math.max(x1, bar); }
    const pad = 0.08 * Math.max(x1 - x0, y1 - y0, 100);
    let w = x1 - x0 + 2 * pad, h = y1 - y0 + 2 * pad;
    // 4:3 box
    if (w / h > 4 / 3) { const nh = w * 3 / 4; y0 -= (nh - h) / 2; h = nh; } else { const nw = h * 4 / 3; x0 -= (nw - w) / 2; w = nw; }
    const vx = x0 - pad, vy = y0 - pad;
    svg.setAttribute("viewBox", [r1(vx), r1(vy), r1(w), r1(h)].join(" "));
    const px = w / 400; // one "pixel" of a 400-wide drawing
    // the target
    if (bar !== null) {
      svgEl("line", { id: "target", x1: r1(bar), x2: r1(bar), y1: r1(vy), y2: r1(vy + h), stroke: "#999", "stroke-width": r1(3 * px), "stroke-dasharray": r1(8 * px) + " " + r1(5 * px) }, svg);
      svgEl("text", { x: r1(bar - 4 * px), y: r1(vy + 14 * px), "font-size": r1(12 * px), fill: "#666", "text-anchor": "end" }, svg).textContent = "target x = " + (bar / 1000).toFixed(3) + " m";
    } else if (tp) {
      const c = projectWorld(tp);
      svgEl("circle", { id: "target", cx: r1(c[0]), cy: r1(c[1]), r: r1(9 * px), fill: "none", stroke: "#999", "stroke-width": r1(3 * px) }, svg);
    }
    const arms = [];
    // the recording underneath, wide and pale; the predictions over it
    for (const tr of tracks) {
      const g = svgEl("g", { class: "arm", "data-track": tr.key, opacity: tr.opacity || 1 }, svg);
      if (S.hidden[tr.key]) g.setAttribute("display", "none");
      const path = svgEl("polyline", { class: "path", fill: "none", stroke: tr.colour, "stroke-opacity": 0.35, "stroke-width": r1(1.5 * px) }, g);
      const segs = sk.segments.map(() => svgEl("line", { class: "seg", stroke: tr.colour, "stroke-width": r1(tr.width * px), "stroke-linecap": "round" }, g));
      const pts = sk.names.map((n, i) => svgEl("circle", { class: "pt", "data-track": tr.key, "data-point": n, r: r1((sk.kinds[i] === "joint" ? 5 : 3.5) * px * (tr.key === "recorded" ? 1.5 : 1)), fill: tr.colour }, g));
      arms.push({ tr, g, path, segs, pts });
    }
    cur = { t, sk, arms, tracks };
    const slider = $("slider");
    slider.max = String(t.kept.length - 1);
    // legend with toggles
    const legend = $("legend");
    clear(legend);
    for (const tr of tracks) {
      const lab = htmlEl("label", {}, null, legend);
      const cb = htmlEl("input", { type: "checkbox", "data-track": tr.key }, null, lab);
      cb.checked = !S.hidden[tr.key];
      cb.addEventListener("change", () => { S.hidden[tr.key] = !cb.checked; buildTrial(false); });
      htmlEl("span", { class: "swatch", style: "background:" + tr.colour + ";opacity:" + (tr.opacity || 1) }, null, lab);
      lab.appendChild(document.createTextNode(tr.label + (tr.pred && tr.pred.rmse_deg !== null ? " · RMSE " + tr.pred.rmse_deg.toFixed(2) + "°" : "")));
    }
    $("view-note").textContent = D.dims === 2 ? "(sagittal plane, x forward, z up; mm)" : "(3-D, drag to orbit)";
  }

  function drawArm() {
    if (!cur) return;
    const { t, sk, arms } = cur;
    const f = S.frame;
    for (const a of arms) {
      const pos = sk.names.map((_, i) => project(t, a.tr.track, f, i));
      a.pts.forEach((c, i) => { c.setAttribute("cx", r1(pos[i][0])); c.setAttribute("cy", r1(pos[i][1])); });
      a.segs.forEach((l, k) => {
        const [i, j] = sk.segments[k];
        l.setAttribute("x1", r1(pos[i][0])); l.setAttribute("y1", r1(pos[i][1]));
        l.setAttribute("x2", r1(pos[j][0])); l.setAttribute("y2", r1(pos[j][1]));
      });
      const path = [];
      for (let g = 0; g <= f; g++) { const p = project(t, a.tr.track, g, sk.end); path.push(r1(p[0]) + "," + r1(p[1])); }
      a.path.setAttribute("points", path.join(" "));
    }
    const svg = $("arm");
    svg.setAttribute("data-frame", String(f));
    svg.setAttribute("data-knot", String(t.kept[f]));
    const time = trialTime(t, f);
    $("time").textContent = "t = " + time.toFixed(2) + " s (" + Math.round(100 * time / Math.max(duration(t), 1e-9)) + " %)";
    $("slider").value = String(f);
    drawCursors();
  }

  // ---- small charts -------------------------------------------------------------------
  function chart(svg, o) {
    clear(svg);
    const W = o.w || 480, H = o.h || 160, L = 46, R = 8, T = 18, B = 26;
    svg.setAttribute("viewBox", "0 0 " + W + " " + H);
    const sx = (x) => L + (x - o.x0) / ((o.x1 - o.x0) || 1) * (W - L - R);
    const sy = (y) => H - B - (y - o.y0) / ((o.y1 - o.y0) || 1) * (H - T - B);
    for (const v of ticks(o.y0, o.y1, 4)) {
      svgEl("line", { class: "grid", x1: L, x2: W - R, y1: r1(sy(v)), y2: r1(sy(v)) }, svg);
      svgEl("text", { class: "tick", x: L - 4, y: r1(sy(v) + 4), "text-anchor": "end" }, svg).textContent = o.ylog ? "1e" + v : +v.toFixed(6);
    }
    for (const v of ticks(o.x0, o.x1, 5)) {
      svgEl("text", { class: "tick", x: r1(sx(v)), y: H - B + 14, "text-anchor": "middle" }, svg).textContent = +v.toFixed(6);
    }
    svgEl("line", { class: "axis", x1: L, x2: W - R, y1: H - B, y2: H - B }, svg);
    svgEl("line", { class: "axis", x1: L, x2: L, y1: T, y2: H - B }, svg);
    if (o.xlabel) svgEl("text", { class: "tick", x: W - R, y: H - 2, "text-anchor": "end" }, svg).textContent = o.xlabel;
    if (o.ylabel) svgEl("text", { class: "tick", x: L, y: T - 6 }, svg).textContent = o.ylabel;
    return { sx, sy, W, H, L, R, T, B };
  }
  function ticks(a, b, n) {
    if (!(isFinite(a) && isFinite(b)) || b <= a) return [a];
    const step0 = (b - a) / n, mag = Math.pow(10, Math.floor(Math.log10(step0)));
    const step = [1, 2, 5, 10].map((m) => m * mag).find((s) => s >= step0) || step0;
    const out = [];
    for (let v = Math.ceil(a / step) * step; v <= b + 1e-9 * step; v += step) out.push(Math.abs(v) < 1e-12 ? 0 : v);
    return out;
  }
  function line(svg, pts, attrs) {
    const d = pts.filter((p) => isFinite(p[0]) && isFinite(p[1])).map((p) => r1(p[0]) + "," + r1(p[1])).join(" ");
    return svgEl("polyline", Object.assign({ points: d, fill: "none" }, attrs), svg);
  }

  // ---- joint angles -------------------------------------------------------------------
  let angleCharts = [];
  function buildAngles() {
    const t = D.trials[S.trial];
    const box = $("angles");
    clear(box);
    angleCharts = [];
    const nq = t.recorded.q.length / t.kept.length;
    const tracks = tracksOf(t).filter((tr) => !S.hidden[tr.key]);
    for (let j = 0; j < nq; j++) {
      const svg = svgEl("svg", { class: "angle", "data-joint": String(j) }, box);
      let y0 = Infinity, y1 = -Infinity;
      for (const tr of tracks) for (let f = 0; f < t.kept.length; f++) { const v = tr.track.q[f * nq + j] * A; y0 = Math.min(y0, v); y1 = Math.max(y1, v); }
      const m = 0.08 * Math.max(y1 - y0, 1);
      const c = chart(svg, { x0: 0, x1: duration(t), y0: y0 - m, y1: y1 + m, h: 130, xlabel: "t (s)", ylabel: (D.joints[j] || "q" + (j + 1)) + " (deg)" });
      for (const tr of tracks.slice().reverse()) {
        line(svg, t.kept.map((k, f) => [c.sx(k * t.dt), c.sy(tr.track.q[f * nq + j] * A)]), { stroke: tr.colour, "stroke-width": tr.key === "recorded" ? 2 : 1.5 });
      }
      const cursor = svgEl("line", { class: "cursor", y1: c.T, y2: c.H - c.B }, svg);
      angleCharts.push({ c, cursor });
    }
  }

  // ---- weights ------------------------------------------------------------------------
  let weightState = null;
  function buildWeights() {
    const t = D.trials[S.trial];
    const sel = $("fit-protocol");
    clear(sel);
    const preds = t.predictions.filter((p) => D.fits[p.fit_index].weights.length);
    if (!preds.some((p) => p.protocol === S.fitProtocol)) {
      const held = preds.find((p) => p.held_out && p.protocol !== "oracle");
      S.fitProtocol = (held || preds[0] || {}).protocol || null;
    }
    for (const p of preds) {
      const o = htmlEl("option", { value: p.protocol }, D.fits[p.fit_index].label + " — fit " + p.fit, sel);
      if (p.protocol === S.fitProtocol) o.selected = true;
    }
    const svg = $("weights");
    const legend = $("weights-legend");
    clear(legend);
    const pred = preds.find((p) => p.protocol === S.fitProtocol);
    if (!pred) { clear(svg); weightState = null; $("fit-note").textContent = "no converged fit predicts this trial"; drawMerit(); return; }
    const fit = D.fits[pred.fit_index];
    const nw = fit.weights.length;
    $("fit-note").textContent = nw + " window(s); weights scaled as w·Φ̄ / max (comparable across features); " + (pred.held_out ? "this trial is held out" : "this trial was learned from");
    clear(svg);
    const W = 480, H = 300, half = 150;
    svg.setAttribute("viewBox", "0 0 " + W + " " + H);
    const top = svgEl("svg", { x: 0, y: 0, width: W, height: half, viewBox: "0 0 " + W + " " + half }, svg);
    const bottom = svgEl("svg", { x: 0, y: half, width: W, height: half, viewBox: "0 0 " + W + " " + half }, svg);
    const ct = chart(top, { x0: 0, x1: 1, y0: 0, y1: 1.05, h: half, ylabel: "scaled weight" });
    const cb = chart(bottom, { x0: 0, x1: 1, y0: 0, y1: 1, h: half, xlabel: "normalised time", ylabel: "share of the cost" });
    D.features.forEach((name, i) => {
      const pts = [];
      for (let s = 0; s < nw; s++) { pts.push([ct.sx(s / nw), ct.sy(fit.weights[s][i])]); pts.push([ct.sx((s + 1) / nw), ct.sy(fit.weights[s][i])]); }
      line(top, pts, { stroke: featureColour(i), "stroke-width": 2 });
      const lab = htmlEl("span", {}, null, legend);
      htmlEl("span", { class: "swatch", style: "background:" + featureColour(i) }, null, lab);
      lab.appendChild(document.createTextNode(name));
    });
    if (fit.shares.length === nw) {
      for (let s = 0; s < nw; s++) {
        let acc = 0;
        D.features.forEach((_, i) => {
          const v = fit.shares[s][i] || 0;
          svgEl("rect", { x: r1(cb.sx(s / nw)), width: r1(cb.sx((s + 1) / nw) - cb.sx(s / nw)), y: r1(cb.sy(acc + v)), height: r1(Math.max(0, cb.sy(acc) - cb.sy(acc + v))), fill: featureColour(i), "fill-opacity": 0.82 }, bottom);
          acc += v;
        });
      }
    }
    const c1 = svgEl("line", { class: "cursor", y1: ct.T, y2: ct.H - ct.B }, top);
    const c2 = svgEl("line", { class: "cursor", y1: cb.T, y2: cb.H - cb.B }, bottom);
    weightState = { fit, nw, ct, cb, c1, c2 };
    drawMerit();
  }

  function drawCursors() {
    if (!cur) return;
    const t = cur.t, time = trialTime(t, S.frame), u = time / Math.max(duration(t), 1e-9);
    for (const a of angleCharts) { const x = r1(a.c.sx(time)); a.cursor.setAttribute("x1", x); a.cursor.setAttribute("x2", x); }
    if (weightState) {
      const w = weightState;
      for (const [c, l] of [[w.ct, w.c1], [w.cb, w.c2]]) { const x = r1(c.sx(u)); l.setAttribute("x1", x); l.setAttribute("x2", x); }
      const s = Math.min(w.nw - 1, Math.floor(u * w.nw));
      let best = 0;
      if (w.fit.shares.length === w.nw) w.fit.shares[s].forEach((v, i) => { if (v > w.fit.shares[s][best]) best = i; });
      const share = w.fit.shares.length === w.nw ? " — largest share: " + D.features[best] + " " + Math.round(100 * w.fit.shares[s][best]) + " %" : "";
      $("fit-note").dataset.window = String(s);
      $("fit-note").title = "window " + (s + 1) + " of " + w.nw + share;
      $("time").textContent += " · window " + (s + 1) + "/" + w.nw + share;
    }
    for (const a of intentCharts) { const x = r1(a.c.sx(time)); a.cursor.setAttribute("x1", x); a.cursor.setAttribute("x2", x); }
  }

  // ---- merit --------------------------------------------------------------------------
  function drawMerit() {
    const svg = $("merit");
    const fits = D.fits.filter((f) => f.merit.length);
    if (!fits.length) { clear(svg); return; }
    let x1 = 0, y0 = Infinity, y1 = -Infinity;
    for (const f of fits) for (const [n, m] of f.merit) { if (m > 0) { x1 = Math.max(x1, n); y0 = Math.min(y0, Math.log10(m)); y1 = Math.max(y1, Math.log10(m)); } }
    const c = chart(svg, { x0: 0, x1: x1 || 1, y0: Math.floor(y0), y1: Math.ceil(y1), h: 260, ylog: true, xlabel: "OCP solves", ylabel: "merit (log)" });
    const selected = weightState ? weightState.fit.id : null;
    const order = fits.slice().sort((a, b) => (a.id === selected) - (b.id === selected));
    for (const f of order) {
      const mine = f.id === selected;
      const pl = line(svg, f.merit.filter((p) => p[1] > 0).map(([n, m]) => [c.sx(n), c.sy(Math.log10(m))]), { stroke: colourOf(f.protocol), "stroke-width": mine ? 3 : 1, "stroke-opacity": mine ? 1 : 0.45, "data-fit": f.id });
      svgEl("title", {}, pl).textContent = f.id + ": " + f.ocp_solves + " solves, " + f.time_s.toFixed(1) + " s";
    }
    const legend = $("merit-legend");
    clear(legend);
    const seen = [];
    for (const f of fits) if (!seen.includes(f.protocol)) {
      seen.push(f.protocol);
      const lab = htmlEl("span", {}, null, legend);
      htmlEl("span", { class: "swatch", style: "background:" + colourOf(f.protocol) }, null, lab);
      lab.appendChild(document.createTextNode(f.label));
    }
    if (selected) htmlEl("span", {}, "bold: fit " + selected, legend);
  }

  // ---- intent -------------------------------------------------------------------------
  let intentCharts = [];
  const I = D.intent;
  if (I) {
    $("intent-section").hidden = false;
    renderTable(I.table, $("intent-table"));
    const ms = $("intent-method");
    const withCompletion = I.methods.filter((m) => I.completions.some((c) => c.method === m));
    (withCompletion.length ? withCompletion : I.methods).forEach((m, k) => { const o = htmlEl("option", { value: m }, m, ms); if (k === 0) o.selected = true; });
    ms.addEventListener("change", buildIntent);
    const ids = [];
    for (const r of I.rows) if (!ids.includes(r.trial)) ids.push(r.trial);
    const list = $("intent-trials");
    ids.forEach((id) => {
      const b = htmlEl("button", { type: "button" }, id, list);
      b.addEventListener("click", () => selectTrial(D.trials.findIndex((t) => t.id === id)));
      list.appendChild(document.createTextNode(" "));
    });
  }
  function buildIntent() {
    intentCharts = [];
    if (!I) return;
    const t = D.trials[S.trial];
    const plot = $("intent-plot"), rowsBox = $("intent-rows");
    clear(plot); clear(rowsBox);
    const rows = I.rows.filter((r) => r.trial === t.id);
    if (!rows.length) { $("intent-note").textContent = "no intent results for " + t.id + " (see the trials listed below)"; return; }
    const method = $("intent-method").value;
    const comps = I.completions.filter((c) => c.trial === t.id && c.method === method);
    $("intent-note").textContent = comps.length ? comps.length + " completion(s) of " + method : "no completions recorded for " + method;
    const nq = t.recorded.q.length / t.kept.length;
    for (let j = 0; j < Math.min(nq, 2); j++) {
      const svg = svgEl("svg", { class: "intent", "data-joint": String(j) }, plot);
      let y0 = Infinity, y1 = -Infinity, x1 = duration(t);
      for (let f = 0; f < t.kept.length; f++) { const v = t.recorded.q[f * nq + j] * A; y0 = Math.min(y0, v); y1 = Math.max(y1, v); }
      for (const c of comps) { const n = c.q.length / nq; x1 = Math.max(x1, (c.start + n - 1) * t.dt); for (let k = 0; k < n; k++) { const v = c.q[k * nq + j] * A; y0 = Math.min(y0, v); y1 = Math.max(y1, v); } }
      const m = 0.08 * Math.max(y1 - y0, 1);
      const ch = chart(svg, { x0: 0, x1, y0: y0 - m, y1: y1 + m, h: 150, xlabel: "t (s)", ylabel: (D.joints[j] || "q" + (j + 1)) + " (deg)" });
      line(svg, t.kept.map((k, f) => [ch.sx(k * t.dt), ch.sy(t.recorded.q[f * nq + j] * A)]), { stroke: "#111", "stroke-width": 2 });
      comps.forEach((c) => {
        const col = featureColour(I.fractions.indexOf(c.fraction) + 1);
        const n = c.q.length / nq, pts = [];
        for (let k = 0; k < n; k++) pts.push([ch.sx((c.start + k) * t.dt), ch.sy(c.q[k * nq + j] * A)]);
        line(svg, pts, { stroke: col, "stroke-width": 1.5, "stroke-dasharray": "5 3" });
        const xc = r1(ch.sx(c.start * t.dt));
        svgEl("line", { x1: xc, x2: xc, y1: ch.T, y2: ch.H - ch.B, stroke: col, "stroke-width": 1, "stroke-opacity": 0.6 }, svg);
        if (j === 0) svgEl("text", { class: "tick", x: xc + 2, y: ch.T + 10, fill: col }, svg).textContent = "cut " + c.fraction;
      });
      const cursor = svgEl("line", { class: "cursor", y1: ch.T, y2: ch.H - ch.B }, svg);
      intentCharts.push({ c: ch, cursor });
    }
    renderTable({
      id: "intent-trial", title: t.id, note: "",
      columns: ["fraction", "method", "target est (m)", "true (m)", "error (cm)", "end est (s)", "end true (s)", "remainder RMSE (deg)", "status"],
      digits: [2, null, 3, 3, 2, 2, 2, 2, null],
      rows: rows.map((r) => [r.fraction, r.method, r.target_est, r.target_true,
        r.target_est !== null && r.target_true !== null ? 100 * Math.abs(r.target_est - r.target_true) : null,
        r.end_time_est_s, r.end_time_true_s, r.remainder_rmse_deg, r.status]),
    }, rowsBox);
  }

  // ---- wiring -------------------------------------------------------------------------
  function buildTrial(resetFrame) {
    if (resetFrame) S.frame = 0;
    buildArm();
    buildAngles();
    buildWeights();
    buildIntent();
    drawArm();
  }
  function selectTrial(i) {
    if (!(i >= 0 && i < D.trials.length)) return;
    S.trial = i;
    picker.value = String(i);
    stop();
    buildTrial(true);
  }
  picker.addEventListener("change", () => selectTrial(Number(picker.value)));
  $("prev").addEventListener("click", () => selectTrial((S.trial + D.trials.length - 1) % D.trials.length));
  $("next").addEventListener("click", () => selectTrial((S.trial + 1) % D.trials.length));
  $("fit-protocol").addEventListener("change", () => { S.fitProtocol = $("fit-protocol").value; buildWeights(); drawArm(); });
  $("slider").addEventListener("input", () => { stop(); S.frame = Number($("slider").value); drawArm(); });
  $("speed").addEventListener("change", () => { S.speed = Number($("speed").value); });

  function frameAt(t, time) {
    let f = 0;
    while (f + 1 < t.kept.length && trialTime(t, f + 1) <= time + 1e-9) f++;
    return f;
  }
  function tick(now) {
    if (!S.playing) return;
    if (S.last !== null) S.clock += (now - S.last) / 1000 * S.speed;
    S.last = now;
    const t = D.trials[S.trial];
    if (S.clock >= duration(t)) { S.frame = t.kept.length - 1; drawArm(); stop(); return; }
    const f = frameAt(t, S.clock);
    if (f !== S.frame) { S.frame = f; drawArm(); }
    requestAnimationFrame(tick);
  }
  function play() {
    const t = D.trials[S.trial];
    if (S.frame >= t.kept.length - 1) S.frame = 0;
    S.clock = trialTime(t, S.frame);
    S.last = null;
    S.playing = true;
    $("play").textContent = "Pause";
    requestAnimationFrame(tick);
  }
  function stop() { S.playing = false; $("play").textContent = "Play"; }
  $("play").addEventListener("click", () => (S.playing ? stop() : play()));

  // orbit (3-D models): drag on the arm view
  if (D.dims === 3) {
    const svg = $("arm");
    let drag = null;
    svg.addEventListener("pointerdown", (e) => { drag = [e.clientX, e.clientY, S.az, S.el]; svg.setPointerCapture(e.pointerId); });
    svg.addEventListener("pointermove", (e) => {
      if (!drag) return;
      S.az = drag[2] - (e.clientX - drag[0]) * 0.01;
      S.el = Math.max(-1.5, Math.min(1.5, drag[3] + (e.clientY - drag[1]) * 0.01));
      buildArm(); drawArm();
    });
    svg.addEventListener("pointerup", () => { drag = null; });
  }

  // the first trial that some learning protocol holds out
  const first = D.trials.findIndex((t) => t.predictions.some((p) => p.held_out && p.protocol !== "oracle"));
  selectTrial(first >= 0 ? first : 0);
  document.body.setAttribute("data-ready", "1");
})();
