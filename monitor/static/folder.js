// The page of a finished sweep, calibration or tuning folder (gimbal view); a run folder
// has the run page (run.js).
"use strict";
const content = document.getElementById("content");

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

// before/after side by side: a table with a bar per value, scaled to the row's larger one
function compare(parent, rows, before, after, id) {
  const t = el("table", { class: "data", id, style: "margin:6px 10px" });
  const head = el("tr"); head.append(el("th", {}, ""), el("th", {}, before), el("th", {}, after)); t.append(head);
  for (const [name, a, b] of rows) {
    const top = Math.max(Math.abs(a ?? 0), Math.abs(b ?? 0)) || 1, tr = el("tr");
    tr.append(el("td", {}, name));
    for (const [v, color] of [[a, "#9aa5b8"], [b, "#2e7d32"]]) {
      const td = el("td", { style: "text-align:left;min-width:220px" });
      const bar = el("span", { style: `display:inline-block;height:10px;background:${color};width:${Math.round(160 * Math.abs(v ?? 0) / top)}px` });
      td.append(bar, el("span", { style: "margin-left:6px" }, v === null ? "n/a" : Number(v).toPrecision(4)));
      tr.append(td);
    }
    t.append(tr);
  }
  parent.append(t);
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
  const hist = section("distribution of max mRMS against the limit (dashed)", "sweep-hist");
  for (const g of d.gimbals) {
    const values = col(`max_mrms.${g}`).filter((v) => typeof v === "number").map((v) => v * 1e3);
    const limit = d.limits[g] * 1e3, bins = 20;
    const lo = Math.min(...values, limit), hi = Math.max(...values, limit);
    const width = (hi - lo) / bins || 1, centres = [], counts = new Array(bins).fill(0);
    for (let i = 0; i < bins; i++) centres.push(lo + (i + 0.5) * width);
    for (const v of values) counts[Math.min(bins - 1, Math.floor((v - lo) / width))] += 1;
    const u = chart(hist, { title: `${g}: max mRMS, ${values.length} runs; limit ${fmt(limit, 2)} mrad`,
                            xlabel: "max mRMS (mrad)", ylabel: "runs", height: 220, id: `hist-${g}`,
                            series: [{ label: `${g} runs`, bars: true }],
                            xRange: [lo - width, hi + width], hooks: { draw: [vline(limit)] } });
    u.setData([centres, counts]);
  }
  for (const v of d.varied) {
    const box = section(`max mRMS against ${v}`, `sweep-scatter-${v}`);
    const order = d.rows.map((_, i) => i).filter((i) => typeof col(v)[i] === "number")
      .sort((a, b) => col(v)[a] - col(v)[b]);
    const series = [], data = [order.map((i) => col(v)[i])];
    for (const g of d.gimbals) {
      for (const ok of [true, false]) {
        series.push({ label: `${g} ${ok ? "passed" : "failed"}`, points: true });
        data.push(order.map((i) => {
          const y = col(`max_mrms.${g}`)[i];
          return passed[i] === ok && typeof y === "number" ? y * 1e3 : null;
        }));
      }
    }
    chart(box, { title: "", xlabel: v, ylabel: "max mRMS (mrad)", series, height: 240,
                 id: `scatter-${v}` }).setData(data);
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
  const pairs = [["fit (3.9) (%)", "fit_before", "fit_after", 1], ["position RMS (mrad)", "position_rms_before", "position_rms_after", 1e3],
                 ["current RMS (mA)", "current_rms_before", "current_rms_after", 1e3]].filter((p) => r[p[1]] !== undefined);
  compare(res, pairs.map(([name, a, b, k]) => [name, r[a] === null ? null : r[a] * k, r[b] === null ? null : r[b] * k]),
          "before (base model)", "after (calibrated)", "residuals-table");
  const cand = section("candidate effects and their evidence", "cal-candidates");
  const keys = ["round", "name", "improvement", "significant", "explains", "correlation"];
  const extra = r.candidates.length ? Object.keys(r.candidates[0]).filter((k) => !keys.includes(k) && typeof r.candidates[0][k] !== "object") : [];
  table(cand, [...keys, ...extra, "reasons"], r.candidates.map((c) => [...[...keys, ...extra].map((k) => c[k]),
        (c.reasons || []).join("; ")]), "candidates-table");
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
  const box = section("max mRMS (mrad) before (thesis tuning) and after (tuned); goal 2 mrad", "tuning-bars");
  const cases = [["nominal", "max_mrms"], ["one sample more delay", "max_mrms_delayed"], ["worst case", "max_mrms_worst"]];
  compare(box, cases.map(([name, k]) => [name, (t[`baseline_${k}`] ?? null) === null ? null : t[`baseline_${k}`] * 1e3,
                                          (t[k] ?? null) === null ? null : t[k] * 1e3]), "before", "after", "tuning-table");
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
