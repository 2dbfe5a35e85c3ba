// The run page: /api/stream pushes what is new 20 times a second and the charts grow; live,
// or a finished run (gimbal view) in one message.
"use strict";
const PANEL_PX = 160;
const ALARMS = new Set(["FAULT", "ESTOP", "WATCHDOG", "LIMIT_INNER", "LIMIT_OUTER", "OVERCURRENT"]);
// what the page did (tests and the bench read it): updates with new rows, points drawn,
// messages, the time spent drawing (ms), and a log of the messages: [page time (ms), points
// drawn, the first row the message held, the run's time, its state] (the first LOG_MAX)
const LOG_MAX = 20000;
window.monitor = { updates: 0, points: 0, approach: 0, events: 0, polls: 0, errors: 0,
                   render_ms: 0, log: [] };
let meta = null, next = { rows: 0, approach: 0, events: 0 }, haveFinal = false;
let approach = { columns: [], rows: [] };

function panels(m) {
  const list = [];
  const cols = m.point_columns;
  for (const [g, c] of Object.entries(m.gimbals)) {
    list.push({ title: `${g}: set point and position (rad)`, traces: [
      { name: `${g} set point (${c.setpoint})`, col: c.setpoint, dash: [6, 3] },
      { name: `${g} position (${c.position})`, col: c.position }] });
  }
  const gs = Object.keys(m.gimbals);
  if (gs.length) {
    list.push({ title: "error set point − position (mrad)",
                traces: gs.map((g) => ({ name: `${g} error`, col: `error.${g}`, scale: 1e3 })) });
    list.push({ title: "mRMS (4.3) (mrad), goal 2 mrad", goal: m.goal * 1e3,
                traces: gs.map((g) => ({ name: `${g} mRMS`, col: `mrms.${g}`, scale: 1e3 })) });
  }
  const positions = cols.filter((c) => /position$/.test(c) && !gs.some((g) => m.gimbals[g].position === c));
  if (positions.length) list.push({ title: "position (rad)", traces: positions.map((c) => ({ name: c, col: c })) });
  const volt = cols.filter((c) => /voltage$/.test(c));
  if (volt.length) list.push({ title: "voltage (V)", traces: volt.map((c) => ({ name: c, col: c })) });
  const amp = cols.filter((c) => /current$/.test(c));
  if (amp.length) list.push({ title: "current (A)", traces: amp.map((c) => ({ name: c, col: c })) });
  const timing = [];
  if (cols.includes("hardware.round_trip"))
    timing.push({ name: "link round trip", col: "hardware.round_trip", scale: 1e3 });
  if (m.paced) timing.push({ name: "step start lateness", col: "pacer.lateness", scale: 1e3 });
  if (timing.length) list.push({ title: "link and pacing (ms)", traces: timing });
  return list;
}

let charts = [], approachCharts = null;

// while the run runs the charts show its last LIVE_WINDOW_S, as a scope does (a redraw then
// costs the same at any length of run); the whole run once it has ended
const LIVE_WINDOW_S = 20;
let xRange = [0, 1], first = 0;
// every time the page holds (tests: the whole run, not only the window drawn)
window.monitorTimes = () => (charts.length ? charts[0].data[0] : []);

function setupPlot(m) {
  xRange = [m.start_time, m.stop_time];
  const box = document.getElementById("plot-run");
  for (const p of panels(m)) {
    const series = p.traces.map((t) => ({ label: t.name, dash: t.dash }));
    if (p.goal !== undefined) series.push({ label: `goal ${p.goal} mrad`, color: "#d00", dash: [4, 4] });
    const u = chart(box, { title: p.title, xlabel: "time (s)", ylabel: p.title.replace(/^.*\((.*)\).*$/, "$1"),
                           series, height: PANEL_PX, sync: "run", xRange: () => xRange });
    charts.push({ u, traces: p.traces.map((t) => ({ index: m.point_columns.indexOf(t.col), scale: t.scale || 1 })),
                  goal: p.goal, data: [[], ...series.map(() => [])], visible: true, stale: false });
  }
  // while the run runs, a chart scrolled out of view is not redrawn (a browser would raster
  // it all the same); it is redrawn as it comes into view
  const byBox = new Map(charts.map((c) => [c.u.root.parentElement, c]));
  const seen = new IntersectionObserver((entries) => {
    for (const e of entries) {
      const c = byBox.get(e.target);
      c.visible = e.isIntersecting;
      if (c.visible && c.stale) drawChart(c);
    }
  });
  for (const box of byBox.keys()) seen.observe(box);
}

function extend(points) {
  if (!points.length) return;
  const t = points[meta.point_columns.indexOf("time")];
  for (const c of charts) {
    for (const v of t) c.data[0].push(v);
    c.traces.forEach((tr, i) => {
      const col = tr.index < 0 ? t.map(() => null) : points[tr.index];
      for (const v of col) c.data[i + 1].push(v === null ? null : v * tr.scale);
    });
    if (c.goal !== undefined) for (let k = 0; k < t.length; k++) c.data[c.traces.length + 1].push(c.goal);
  }
  window.monitor.points += t.length;
}

// draw what the charts hold: the last LIVE_WINDOW_S while ``live``, else everything
function draw(live) {
  if (!charts.length || !charts[0].data[0].length) return;
  const times = charts[0].data[0], last = times[times.length - 1];
  const from = live ? Math.max(meta.start_time, last - LIVE_WINDOW_S) : meta.start_time;
  xRange = live ? [from, Math.max(from + LIVE_WINDOW_S, last)].map((x) => Math.min(x, Math.max(meta.stop_time, last)))
                : [meta.start_time, Math.max(meta.stop_time, last)];
  if (xRange[1] <= xRange[0]) xRange = [meta.start_time, meta.stop_time];
  first = 0;
  if (live) { let lo = 0, hi = times.length; while (lo < hi) { const mid = (lo + hi) >> 1; if (times[mid] < from) lo = mid + 1; else hi = mid; } first = lo; }
  for (const c of charts) {
    if (live && !c.visible) c.stale = true;
    else drawChart(c);
  }
}

// one chart, drawn from the window's first point (draw)
function drawChart(c) {
  c.stale = false;
  c.u.setData(first ? c.data.map((col) => col.slice(first)) : c.data);
}

function showApproach(d) {
  if (!d.approach.length) return;
  approach.columns = d.approach_columns;
  approach.rows.push(...d.approach);
  window.monitor.approach = approach.rows.length;
  const box = document.getElementById("plot-approach");
  box.classList.remove("hidden");
  const col = (name) => approach.rows.map((r) => r[approach.columns.indexOf(name)]);
  const axes = approach.columns.filter((c) => /\.target$/.test(c)).map((c) => c.split(".")[0]);
  // each gimbal against its own target (mrad): the gimbals' start positions are far apart
  const offset = (axis, what) => {
    const v = col(`${axis}.${what}`), target = col(`${axis}.target`);
    return v.map((x, i) => (x === null || target[i] === null ? null : (x - target[i]) * 1e3));
  };
  if (!approachCharts) {
    const x = "time from the start of the move (s)";
    approachCharts = [
      chart(box, { title: "move to the start (before t = 0): position and reference minus target (mrad)", xlabel: x,
                   ylabel: "mrad", height: 220, sync: "approach", id: "approach-position",
                   series: axes.flatMap((a) => [{ label: `${a} position − target` }, { label: `${a} reference − target`, dash: [4, 4] }]) }),
      chart(box, { title: "move to the start: voltage (V)", xlabel: x, ylabel: "V", height: 150, sync: "approach",
                   series: axes.map((a) => ({ label: `${a} voltage` })) })];
  }
  const t = col("time");
  approachCharts[0].setData([t, ...axes.flatMap((a) => [offset(a, "position"), offset(a, "reference")])]);
  approachCharts[1].setData([t, ...axes.map((a) => col(`${a}.voltage`))]);
}

// the status cards' rows are made once (and again only when the set of rows changes); each
// update then writes only the cells whose text changed
function rows(table, keys, make) {
  const key = keys.join("\n");
  if (table.dataset.keys !== key) {
    table.replaceChildren(...keys.map(make));
    table.dataset.keys = key;
  }
}

function cell(id) { return el("td", { id }); }

function showStatus(s) {
  const st = document.getElementById("state");
  setText(st, s.state); setAttr(st, "class", `badge ${s.state}`);
  setText(document.getElementById("time"), fmt(s.time, 2));
  setText(document.getElementById("stop-time"), fmt(s.stop_time, 2));
  const gimbals = Object.keys(s.max_mrms);
  rows(document.getElementById("mrms"), ["", ...gimbals], (g) => {
    const row = el("tr");
    if (g === "") row.append(el("td"), el("td", {}, "max"), el("td", {}, "now"), el("td", {}, "error"));
    else row.append(el("td", {}, g), cell(`max-mrms-${g}`), cell(`mrms-${g}`), cell(`error-${g}`));
    return row;
  });
  for (const g of gimbals) {
    const v = s.max_mrms[g], max = document.getElementById(`max-mrms-${g}`);
    setText(max, mrad(v));
    setAttr(max, "data-value", v === null ? "" : String(v));
    setAttr(max, "class", v === null ? "" : v < s.goal ? "ok" : "bad");
    setText(document.getElementById(`mrms-${g}`), mrad(s.mrms[g]));
    setText(document.getElementById(`error-${g}`), mrad(s.error[g]));
  }
  const ov = document.getElementById("overruns");
  setText(ov, s.overruns === null ? "not paced" : String(s.overruns));
  setAttr(ov, "data-value", s.overruns === null ? "" : String(s.overruns));
  setAttr(ov, "class", "big " + (s.late_overruns > s.max_overruns ? "bad" : "ok"));
  setText(document.getElementById("overrun-budget"), s.overruns === null ? "" :
    `${s.late_overruns} late of ${s.max_overruns} allowed`);
  const link = s.link || {}, counts = Object.keys(link);
  rows(document.getElementById("link"), ["round-trip", ...(counts.length ? counts : ["none"])], (k) => {
    const row = el("tr");
    if (k === "round-trip") row.append(el("td", {}, "round trip"), cell("round-trip"));
    else if (k === "none" && !counts.length) row.append(el("td", {}, "no hardware link"));
    else row.append(el("td", {}, k.replace(/_/g, " ")), cell(`link-${k}`));
    return row;
  });
  setText(document.getElementById("round-trip"),
          s.round_trip === null ? "n/a" : fmt(s.round_trip, 3, 1e3) + " ms");
  for (const k of counts) {
    const v = link[k], c = document.getElementById(`link-${k}`);
    setText(c, v === null ? "n/a" : String(v));
    setAttr(c, "data-value", String(v));
  }
  const dev = document.getElementById("device-status"), fault = document.getElementById("device-fault");
  const chips = s.device ? s.device.status : [];
  const shown = s.device ? chips.join(" ") : "model in the loop";
  if (dev.dataset.shown !== shown) {
    dev.dataset.shown = shown;
    if (s.device) dev.replaceChildren(...chips.map((f) => el("span", { class: ALARMS.has(f) ? "chip alarm" : "chip" }, f)));
    else dev.textContent = shown;
  }
  setText(fault, s.device ? s.device.fault || "none" : "–");
}

function showEvents(d) {
  if (!d.events.length) return;
  const list = document.getElementById("events");
  for (const e of d.events) {
    list.append(el("li", {}, `${e.time === null ? "" : "t = " + fmt(e.time, 3) + " s: "}${e.name}: ${e.what}`));
  }
  window.monitor.events = list.children.length;
}

function showFinal(m) {
  document.getElementById("card-criteria").classList.remove("hidden");
  const table = document.getElementById("criteria");
  table.replaceChildren();
  for (const c of m.criteria) {
    const row = el("tr", { class: "criterion" });
    row.append(el("td", { class: c.pass ? "ok" : "bad" }, c.pass ? "PASS" : "FAIL"), el("td", {}, c.criterion),
               el("td", { class: "value", "data-value": c.value === null ? "" : String(c.value) },
                  c.value === null ? "n/a" : Number(c.value).toPrecision(6)));
    table.append(row);
  }
  const v = document.getElementById("verdict");
  v.textContent = m.passed ? "PASSED" : `NOT PASSED (${m.status})`;
  v.className = "big " + (m.passed ? "ok" : "bad");
}

// one message of /api/stream (or /api/data): what is new since the cursors it was asked
// from; a part the page has already (a message after a reconnection) is skipped
function apply(d) {
  if (d.rows_next > next.rows) {
    const skip = next.rows - d.rows_from;
    extend(skip > 0 ? d.points.map((c) => c.slice(skip)) : d.points);
    window.monitor.updates += 1;
  }
  if (d.approach_next > next.approach) {
    showApproach({ ...d, approach: d.approach.slice(Math.max(0, next.approach - d.approach_from)) });
  }
  if (d.events_next > next.events) {
    showEvents({ events: d.events.slice(Math.max(0, next.events - d.events_from)) });
  }
  next = { rows: Math.max(next.rows, d.rows_next), approach: Math.max(next.approach, d.approach_next),
           events: Math.max(next.events, d.events_next) };
  showStatus(d.status);
  if (window.monitor.log.length < LOG_MAX) {
    window.monitor.log.push([performance.now(), window.monitor.points, d.rows_from, d.status.time, d.status.state]);
  }
  if (d.final && !haveFinal) { haveFinal = true; showFinal(d.final); }
  const ended = haveFinal && (d.status.state === "finished" || d.status.state === "failed");
  draw(!ended);
  return ended;
}

// the server pushes a message every 80 ms (12.5 a second) while the run runs; after a lost
// connection the page asks again from where it is
function connect() {
  const source = new EventSource(`/api/stream?rows=${next.rows}&approach=${next.approach}` +
                                 `&events=${next.events}&have_final=${haveFinal ? 1 : 0}`);
  source.onmessage = (event) => {
    const began = performance.now();
    window.monitor.polls += 1;
    window.monitor.done = apply(JSON.parse(event.data));
    window.monitor.render_ms += performance.now() - began;
    if (window.monitor.done) source.close();
  };
  source.onerror = () => {
    source.close();  // no automatic reconnection: it would start from the first cursors
    window.monitor.errors += 1;
    if (!window.monitor.done && window.monitor.errors < 30) setTimeout(connect, 1000);
  };
}

(async () => {
  meta = await getJSON("/api/describe");
  document.getElementById("scenario").textContent = meta.scenario;
  document.getElementById("description").textContent = meta.description || meta.folder || "";
  document.title = `${meta.scenario} – gimbal monitor`;
  setupPlot(meta);
  connect();
})();
