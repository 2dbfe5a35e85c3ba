// The page of a finished sweep, calibration or tuning folder (gimbal view); a run folder
// has the run page (run.js).
"use strict";
const content = document.getElementById("content");
const CONFIG = { displaylogo: false, responsive: true };

function section(title, id) {
  const box = el("div", { class: "plot", id });
  if (title) box.append(el("h2", { style: "font-size:14px;margin:6px 10px" }, title));
  content.append(box);
  return box;
}
function card(parent, title, rows) {
  const c = el("div", { class: "card" });
  c.append(el("h2", {}, title));
  const t = el("table");
  for (const [k, v, id] of rows) {
    const r = el("tr"); r.append(el("td", {}, k), el("td", id ? { id } : {}, v)); t.append(r);
  }
  c.append(t); parent.append(c); return c;
}
function table(parent, columns, rows, id) {
  const wrap = el("div", { class: "scroll" }), t = el("table", { class: "data", id });
  const head = el("tr");
  for (const c of columns) head.append(el("th", {}, c));
  t.append(head);
  for (const r of rows) {
    const tr = el("tr");
    for (const v of r) tr.append(el("td", {}, typeof v === "number" ? (Number.isInteger(v) ? String(v) : v.toPrecision(5)) : String(v ?? "")));
    t.append(tr);
  }
  wrap.append(t); parent.append(wrap); return t;
}
function images(names) {
  if (!names.length) return;
  const box = section("figures written by the command", "figures");
  for (const n of names) {
    box.append(el("div", { style: "margin:4px 10px" }, n));
    box.append(el("img", { class: "figure", src: `/files/${encodeURIComponent(n)}`, alt: n }));
  }
}

// ---------------------------------------------------------------- sweep
function matches(row, columns, terms) {
  return terms.every((term) => {
    const m = /^([\w.]+)\s*(<=|>=|!=|=|<|>)\s*(.+)$/.exec(term);
    if (!m || !columns.includes(m[1])) return row.some((v) => String(v).toLowerCase().includes(term.toLowerCase()));
    const v = row[columns.indexOf(m[1])], want = Number(m[3]);
    const num = typeof v === "number" && !Number.isNaN(want);
    switch (m[2]) {
      case "<": return num && v < want;
      case ">": return num && v > want;
      case "<=": return num && v <= want;
      case ">=": return num && v >= want;
      case "!=": return num ? v !== want : String(v) !== m[3];
      default: return num ? v === want : String(v) === m[3];
    }
  });
}

function showSweep(d) {
  const s = d.summary, cards = el("div", { class: "cards" });
  content.append(cards);
  card(cards, "runs", [["runs", `${s.runs} of ${s.planned}`, "sweep-runs"], ["passed", String(s.passed), "sweep-passed"],
                       ["failed", String(s.failed)], ["not completed", String(s.errors)],
                       ["pass rate", fmt(s.pass_rate * 100, 1) + " %"], ["workers", String(s.workers)]]);
  for (const g of d.gimbals) {
    const q = (s.max_mrms_quantiles_rad || {})[g] || {};
    card(cards, `max mRMS ${g}`, [["5 %", mrad(q.p5)], ["median", mrad(q.p50)], ["95 %", mrad(q.p95)],
                                  ["limit", mrad(d.limits[g])]]);
  }
  const col = (name) => d.rows.map((r) => r[d.columns.indexOf(name)]);
  const passed = col("passed").map((v) => String(v) === "true");
  const hist = section("distribution of max mRMS against the limit", "sweep-hist");
  const data = [], shapes = [];
  d.gimbals.forEach((g, i) => {
    const axis = i === 0 ? "" : String(i + 1);
    data.push({ x: col(`max_mrms.${g}`).map((v) => (typeof v === "number" ? v * 1e3 : null)), type: "histogram",
                name: `${g} max mRMS (mrad)`, xaxis: `x${axis}`, yaxis: `y${axis}`, nbinsx: 30 });
    shapes.push({ type: "line", xref: `x${axis}`, yref: `y${axis} domain`, x0: d.limits[g] * 1e3, x1: d.limits[g] * 1e3,
                  y0: 0, y1: 1, line: { color: "red", dash: "dash" } });
  });
  const layout = { height: 320, grid: { rows: 1, columns: d.gimbals.length, pattern: "independent" }, shapes,
                   margin: { t: 20, l: 50, r: 10, b: 50 } };
  d.gimbals.forEach((g, i) => {
    layout[i === 0 ? "xaxis" : `xaxis${i + 1}`] = { title: { text: `${g}: max mRMS (mrad); limit dashed` } };
    layout[i === 0 ? "yaxis" : `yaxis${i + 1}`] = { title: { text: "runs" } };
  });
  const hdiv = el("div"); hist.append(hdiv); Plotly.newPlot(hdiv, data, layout, CONFIG);
  for (const v of d.varied) {
    const box = section(`max mRMS against ${v}`, `sweep-scatter-${v}`);
    const sd = [];
    d.gimbals.forEach((g) => {
      for (const ok of [true, false]) {
        const pick = d.rows.map((_, i) => passed[i] === ok);
        sd.push({ x: col(v).filter((_, i) => pick[i]), y: col(`max_mrms.${g}`).filter((_, i) => pick[i]).map((y) => (typeof y === "number" ? y * 1e3 : null)),
                  mode: "markers", type: "scatter", name: `${g} ${ok ? "passed" : "failed"}`,
                  marker: { symbol: ok ? "circle" : "x", size: 7 } });
      }
    });
    const div = el("div"); box.append(div);
    Plotly.newPlot(div, sd, { height: 300, margin: { t: 10, l: 60, r: 10, b: 50 }, xaxis: { title: { text: v } },
                              yaxis: { title: { text: "max mRMS (mrad)" } } }, CONFIG);
  }
  const tbox = section("runs", "sweep-runs-table");
  const bar = el("div", { style: "margin:4px 10px" });
  const input = el("input", { id: "filter", placeholder: "filter: text, or column<value, e.g. passed=false max_mrms.outer>0.002" });
  const shown = el("span", { id: "rows-shown", style: "margin-left:8px" });
  bar.append(input, shown); tbox.append(bar);
  const t = table(tbox, d.columns, d.rows, "sweep-table");
  const apply = () => {
    const terms = input.value.trim().split(/\s+/).filter(Boolean);
    let n = 0;
    [...t.querySelectorAll("tr")].slice(1).forEach((tr, i) => {
      const ok = matches(d.rows[i], d.columns, terms);
      tr.classList.toggle("hidden", !ok); n += ok ? 1 : 0;
    });
    shown.textContent = `${n} of ${d.rows.length} runs shown`;
    shown.dataset.count = String(n);
  };
  input.addEventListener("input", apply); apply();
  images(d.figures);
}

// ---------------------------------------------------------------- calibration
function showCalibration(d) {
  const r = d.report, cards = el("div", { class: "cards" });
  content.append(cards);
  card(cards, "calibration", [["axis", r.axis], ["effect found", r.effect || "none", "cal-effect"],
       ["fit before", fmt(r.fit_before, 2) + " %", "cal-fit-before"], ["fit after", fmt(r.fit_after, 2) + " %", "cal-fit-after"]]);
  const res = section("residuals on the held-out runs, before and after", "cal-residuals");
  const div = el("div"); res.append(div);
  const pairs = [["fit (3.9) (%)", "fit_before", "fit_after", 1], ["position RMS (mrad)", "position_rms_before", "position_rms_after", 1e3],
                 ["current RMS (mA)", "current_rms_before", "current_rms_after", 1e3]].filter((p) => r[p[1]] !== undefined);
  const bars = [["before (base model)", 1], ["after (calibrated)", 2]].map(([name, k]) => ({
    type: "bar", name, x: pairs.map((p) => p[0]), y: pairs.map((p) => (r[p[k]] === null ? null : r[p[k]] * p[3])) }));
  Plotly.newPlot(div, bars, { height: 300, barmode: "group", margin: { t: 10, l: 60, r: 10, b: 40 },
                              yaxis: { title: { text: "value (units on each bar group)" } } }, CONFIG);
  const cand = section("candidate effects and their evidence", "cal-candidates");
  const keys = ["round", "name", "improvement", "significant", "explains", "correlation"];
  const extra = r.candidates.length ? Object.keys(r.candidates[0]).filter((k) => !keys.includes(k) && typeof r.candidates[0][k] !== "object") : [];
  table(cand, [...keys, ...extra], r.candidates.map((c) => [...keys, ...extra].map((k) => c[k])), "candidates-table");
  const par = section("fitted parameters with their 95 % intervals", "cal-parameters");
  const iv = r.parameter_intervals || {};
  table(par, ["parameter", "value", "low", "high"], Object.entries(r.parameters).map(([k, v]) => {
    const i = iv[k] || {};
    return [k, v, i.low ?? i.lower ?? (Array.isArray(i) ? i[0] : ""), i.high ?? i.upper ?? (Array.isArray(i) ? i[1] : "")];
  }), "parameters-table");
  images(d.figures);
}

// ---------------------------------------------------------------- tuning
function showTuning(d) {
  const t = d.tuning, cards = el("div", { class: "cards" });
  content.append(cards);
  card(cards, "tuning", [["axis", t.axis], ["controller", t.strategy], ["feasible", String(t.feasible)],
                         ["simulations", String(t.simulations)], ["seed", String(t.seed)]]);
  const box = section("max mRMS before (thesis tuning) and after (tuned)", "tuning-bars");
  const div = el("div"); box.append(div);
  const cases = [["nominal", "max_mrms"], ["one sample more delay", "max_mrms_delayed"], ["worst case", "max_mrms_worst"]];
  Plotly.newPlot(div, [["before", "baseline_"], ["after", ""]].map(([name, pre]) => ({
    type: "bar", name, x: cases.map((c) => c[0]), y: cases.map((c) => (t[pre + c[1]] ?? null) * 1e3) })),
    { height: 300, barmode: "group", margin: { t: 10, l: 60, r: 10, b: 40 }, yaxis: { title: { text: "max mRMS (mrad)" } },
      shapes: [{ type: "line", xref: "paper", x0: 0, x1: 1, y0: 2, y1: 2, line: { color: "red", dash: "dot" } }] }, CONFIG);
  const gains = section("gains", "tuning-gains");
  table(gains, ["gain", "before", "after"], Object.keys(t.gains).map((k) => [k, (t.baseline_gains || {})[k], t.gains[k]]), "gains-table");
  if (t.cases) {
    const c = section("cases", "tuning-cases");
    table(c, ["timing", "plant", "max mRMS (rad)", "max voltage (V)", "beyond travel", "hit stop"],
          t.cases.map((x) => [x.timing, x.plant, x.max_mrms, x.max_voltage, x.beyond_travel, x.hit_stop]), "cases-table");
  }
  images(d.figures);
}

(async () => {
  const d = await getJSON("/api/describe");
  document.getElementById("title").textContent = `gimbal view: ${d.kind}`;
  document.getElementById("kind").textContent = d.kind;
  const status = await getJSON("/api/status");
  document.getElementById("folder").textContent = status.folder || "";
  ({ sweep: showSweep, calibration: showCalibration, tuning: showTuning })[d.kind](d);
  window.viewReady = true;
})();
