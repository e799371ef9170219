// pbrlab live dashboard: follows the run's historian by short polls of /api/rows?after=CURSOR (every poll_s).
// Not an EventSource: a request that never ends keeps a headless browser's virtual time (and a screenshot taken
// with --virtual-time-budget) waiting for ever; short requests let the page finish loading and settle.
// Every value is written with textContent (never as HTML). window.pbrlabDashboard exposes the state to tests.
"use strict";
(() => {
  const MAX_POINTS = 20000;  // points kept in the charts (the latest)
  const MAX_ROWS = 20;       // last samples in the table
  const MAX_EVENTS = 200;    // alarms and audit rows kept
  const S = { t: [], X: [], y: [], y_ref: [], D_asked: [], D_applied: [], q0: [], light_back: [], q_led_asked: [],
              q_led_applied: [], oxygen_rate: [], last: [], alarms: [], audit: [], requests: new Map(), present: {}, nTicks: 0, lastK: -1, updates: 0, info: null, cursor: null, running: null,
              open: false };
  const MISSING = "not recorded";  // a setting the historian lacks (the header never shows "?")
  const $ = (id) => document.getElementById(id);

  function fmt(v, key) {
    if (v === null || v === undefined) return "–";
    if (key === "t" && typeof v === "number") return v.toFixed(3);
    if (key === "wall" && typeof v === "string") return v.slice(0, 19).replace("T", " ");
    if (typeof v === "number") return Number.isInteger(v) ? String(v) : v.toPrecision(4);
    return String(v);
  }
  function cell(tr, key, v, cls) {
    const td = document.createElement("td");
    td.textContent = fmt(v, key);
    td.dataset.value = v === null || v === undefined ? "" : String(v);
    if (cls) td.className = cls;
    tr.appendChild(td);
    return td;
  }
  function fill(tableId, rows, columns, rowClass) {
    const body = $(tableId).tBodies[0];
    const out = [];
    for (const r of rows) {
      const tr = document.createElement("tr");
      if (rowClass) tr.className = rowClass(r);
      for (const [key, cls] of columns) cell(tr, key, r[key], typeof cls === "function" ? cls(r) : cls);
      out.push(tr);
    }
    body.replaceChildren(...out);
  }

  const series = (label, stroke, dash) => ({ label, stroke, width: 1.5, dash, spanGaps: false, points: { show: false } });
  function chart(id, lines, yLabel, values) {
    const el = $(id);
    const y = values ? { label: yLabel, values, size: 70 } : { label: yLabel };
    const opts = { width: Math.max(300, el.clientWidth - 12), height: 230, scales: { x: { time: false } },
                   series: [{ label: "t [h]" }, ...lines], axes: [{ label: "t [h]" }, y] };
    return new uPlot(opts, [[], ...lines.map(() => [])], el);
  }
  const charts = {
    x: chart("chart-x", [series("X", "#888", [6, 4]), series("y", "#1f5fbf"), series("y_ref", "#c0392b", [4, 3])],
             "kg m^-3"),
    d: chart("chart-d", [series("D asked", "#8e44ad", [4, 3]), series("D applied", "#1d7a46")], "h^-1"),
    q: chart("chart-q", [series("q0", "#d68910"), { ...series("G(L) back", "#5d6d7e", [2, 2]), show: false },
                         { ...series("LED asked", "#8e44ad", [4, 3]), show: false },
                         { ...series("LED applied", "#1d7a46"), show: false }], "µmol m^-2 s^-1"),
    o: chart("chart-o", [series("oxygen rate", "#2874a6")], "mol m^-3 s^-1",
             (u, ticks) => ticks.map((v) => v.toExponential(1))),  // rates of 1e-4: the default reads "0"
  };
  // the measurements and the LED a run may lack: drawn (a series shown, the oxygen chart unhidden) once present
  const OPTIONAL = { light_back: ["q", 2], q_led_asked: ["q", 3], q_led_applied: ["q", 4], oxygen_rate: ["o", 1] };
  function redraw() {
    const data = { x: [S.t, S.X, S.y, S.y_ref], d: [S.t, S.D_asked, S.D_applied],
                   q: [S.t, S.q0, S.light_back, S.q_led_asked, S.q_led_applied], o: [S.t, S.oxygen_rate] };
    for (const [name, u] of Object.entries(charts)) {
      u.setData(data[name]);
      u.root.parentElement.dataset.points = String(u.data[0].length);
    }
    for (const [key, [name, i]] of Object.entries(OPTIONAL)) {
      if (!S.present[key] && S[key].some((v) => v !== null)) {
        S.present[key] = true;
        if (name === "o") {
          $("chart-o").hidden = false;
          charts.o.setSize({ width: Math.max(300, $("chart-o").clientWidth - 12), height: 230 });
        } else charts[name].setSeries(i, { show: true });
      }
    }
    $("chart-q").dataset.shown = charts.q.series.filter((x) => x.show).map((x) => x.label).slice(1).join(",");
  }
  window.addEventListener("resize", () => {
    for (const u of Object.values(charts)) u.setSize({ width: Math.max(300, u.root.parentElement.clientWidth - 12), height: 230 });
  });

  const verdictClass = (r) => r.verdict === "good" ? "verdict-good" : r.verdict === "missed" ? "verdict-missed" : "verdict-bad";
  const SERIES = ["t", "X", "y", "y_ref", "D_asked", "D_applied", "q0", "light_back", "q_led_asked", "q_led_applied",
                  "oxygen_rate"];
  function apply(msg) {
    S.cursor = msg.cursor;
    if (typeof msg.running === "boolean") S.running = msg.running;
    for (const tk of msg.ticks) {
      if (tk.k <= S.lastK) continue;  // already shown (a resumed stream)
      S.lastK = tk.k;
      S.nTicks += 1;
      for (const key of SERIES) S[key].push(tk[key] === undefined ? null : tk[key]);
      S.last.push(tk);
    }
    // trimmed once per message, not per tick (a shift is O(n): a batch of thousands of ticks made millions)
    for (const key of SERIES) if (S[key].length > MAX_POINTS) S[key].splice(0, S[key].length - MAX_POINTS);
    if (S.last.length > MAX_ROWS) S.last.splice(0, S.last.length - MAX_ROWS);
    S.alarms = S.alarms.concat(msg.alarms).slice(-MAX_EVENTS);
    S.audit = S.audit.concat(msg.audit).slice(-MAX_EVENTS);
    for (const r of msg.requests) S.requests.set(r.id, r);
    S.updates += 1;
    render(msg.ticks.length > 0);
  }
  function render(newTicks) {
    if (newTicks) redraw();
    const last = S.last[S.last.length - 1];
    $("n-ticks").textContent = String(S.nTicks);
    $("last-k").textContent = last ? String(last.k) : "–";
    $("last-t").textContent = last ? fmt(last.t, "t") : "–";
    $("last-verdict").textContent = last ? last.verdict : "–";
    fill("samples", S.last.slice().reverse(), [["k"], ["t"], ["y"], ["y_ref"], ["D_asked"], ["D_applied"], ["q0"],
         ["verdict", verdictClass], ["mode", "text"], ["response", "text"]]);
    fill("alarms", S.alarms.slice().reverse(), [["k"], ["t"], ["wall", "text"], ["code", "text"], ["severity"],
         ["message", "text"]], (r) => (r.severity >= 700 ? "severity-high" : ""));
    fill("audit", S.audit.slice().reverse(), [["k"], ["t"], ["wall", "text"], ["who", "text"], ["action", "text"],
         ["old", "text"], ["new", "text"]]);
    const reqs = [...S.requests.values()].sort((a, b) => b.id - a.id);
    fill("requests", reqs.map((r) => ({ ...r, result: r.result === null ? "pending" : r.result })),
         [["id"], ["wall", "text"], ["who", "text"], ["action", "text"], ["value", "text"], ["result", "text"]]);
    document.body.dataset.updates = String(S.updates);
    showStatus();
  }

  // "live" only while the stream is open AND a runtime writes the historian; "stopped" once it exited
  function showStatus() {
    const s = !S.open ? (S.updates ? "reconnecting" : "connecting") : S.running === false ? "stopped" : "live";
    const el = $("status");
    el.textContent = s === "stopped" ? "stopped (no controller writing this run)" : s;
    el.className = `status ${s}`;
    el.dataset.state = s;
  }
  let pollMs = 500;
  async function poll() {
    let again = pollMs;
    try {
      const res = await fetch(S.cursor === null ? "/api/rows" : `/api/rows?after=${encodeURIComponent(S.cursor)}`);
      if (!res.ok) throw new Error(`HTTP ${res.status}`);
      const msg = await res.json();
      const changed = msg.cursor !== S.cursor || msg.running !== S.running || !S.updates;
      S.open = true;
      if (changed) apply(msg); else showStatus();
      if (msg.ticks.length >= 5000 || msg.alarms.length >= 5000) again = 0;  // a full batch: more is waiting
    } catch (err) {
      S.open = false;
      showStatus();
      again = Math.max(pollMs, 1000);
    }
    setTimeout(poll, again);
  }
  function connect() {
    poll();
  }

  async function send(action, value) {
    const out = $("op-result");
    const body = { who: $("op-who").value, password: $("op-password").value, action, value };
    let res, data;
    try {
      res = await fetch("/api/request", { method: "POST", headers: { "Content-Type": "application/json" },
                                          body: JSON.stringify(body) });
      data = await res.json();
    } catch (err) {
      out.textContent = `request not sent: ${err}`;
      out.className = "result refused";
      return;
    }
    if (res.status === 201) {
      out.textContent = `request #${data.id} sent: ${data.action} = ${data.value} (applied by the runtime at its next tick)`;
      out.className = "result ok";
    } else {
      out.textContent = `refused (${res.status}): ${data.error}`;
      out.className = "result refused";
    }
    out.dataset.status = String(res.status);
  }

  async function start() {
    const info = await (await fetch("/api/info")).json();
    S.info = info;
    if (typeof info.poll_s === "number" && info.poll_s > 0) pollMs = Math.round(info.poll_s * 1000);
    const m = info.meta || {};
    const shown = (v, what) => (v === null || v === undefined || v === "" ? `${what} ${MISSING}` : String(v));
    $("run").textContent = `${info.db} · ${shown(m.scenario, "scenario")} · ${shown(m.controller, "controller")}`;
    // the reference mode of the run (pbrlab control records it: the plant's node, a constant, a schedule, ...)
    $("reference-mode").textContent = m.reference ? `reference: ${m.reference}` : "";
    const endpoint = info.endpoint || m.endpoint;
    $("endpoint").textContent = endpoint ? `watching ${endpoint}` : "";
    if (info.endpoint_mismatch) {
      $("warning").textContent = `this run was recorded from ${m.endpoint}, not from ${info.endpoint}`;
      $("warning").hidden = false;
    }
    $("operator").hidden = !info.allow_writes;
    $("readonly").hidden = info.allow_writes;
    $("op-send-mode").addEventListener("click", () => send("mode", $("op-mode").value));
    // a number, never the input's text: the server refuses a string ("0.2"); an empty field sends null (refused)
    $("op-send-reference").addEventListener("click", () => {
      const v = $("op-reference").valueAsNumber;
      send("reference", Number.isFinite(v) ? v : null);
    });
    // "auto": back to the runtime's own reference (computed or configured), giving up an operator's override
    $("op-reference-auto").addEventListener("click", () => send("reference", "auto"));
  }
  window.pbrlabDashboard = { state: S, charts, chartLength: () => charts.x.data[0].length };
  // polling starts once the settings are read and the page has loaded
  const loaded = new Promise((ok) => (document.readyState === "complete" ? ok()
                                     : window.addEventListener("load", ok, { once: true })));
  Promise.all([start(), loaded]).then(connect, connect);
})();
