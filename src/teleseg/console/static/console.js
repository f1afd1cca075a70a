// The operator's console: draw on the canvas (Pointer Events, coalesced samples, the browser's
// time stamps), watch the robot. Plain JavaScript, no library: the page works offline.
"use strict";

(function () {
  const pad = document.getElementById("pad");
  const ctx = pad.getContext("2d");
  const $ = (id) => document.getElementById(id);
  const S = {
    ws: null, hello: null, frame: [-10, -10, 10, 10], busy: true, connected: false,
    down: null,        // {id, t0 (ms, event time base), last (ms)} while the pen is down
    own: [],           // this letter's points [t (s since pen-down), x, y] in cm
    robot: [],         // the robot's reported positions this letter [[x, y], ...]
    robotNow: null,    // the latest reported robot position
    wait: 0,           // s from the pen-down to the letter's clock (the robot homing)
    delay: null,       // measured one-way delay (s)
    penUpT: null,      // s since pen-down of the pen-up
    n: 0, committed: null, events: [], records: [], errors: [],
    rec: { on: false, n: 0, teach: null, last: null },
  };
  window.teleseg = S;  // for the tests and the curious

  // ------------------------------------------------------------------ the bank's frame
  function geometry() {
    const [x0, y0, x1, y1] = S.frame;
    const m = 40;
    const s = Math.min((pad.width - 2 * m) / (x1 - x0), (pad.height - 2 * m) / (y1 - y0));
    return { s, cx: pad.width / 2, cy: pad.height / 2, xm: (x0 + x1) / 2, ym: (y0 + y1) / 2 };
  }
  function toPx(x, y) {
    const g = geometry();
    return [g.cx + (x - g.xm) * g.s, g.cy - (y - g.ym) * g.s];
  }
  function toCm(px, py) {
    const g = geometry();
    return [g.xm + (px - g.cx) / g.s, g.ym - (py - g.cy) / g.s];
  }
  function eventCm(ev) {
    const r = pad.getBoundingClientRect();
    const px = (ev.clientX - r.left) * (pad.width / r.width);
    const py = (ev.clientY - r.top) * (pad.height / r.height);
    return toCm(px, py);
  }
  // client (CSS) coordinates of a point in cm: what a test's mouse moves to
  S.toClient = function (x, y) {
    const r = pad.getBoundingClientRect();
    const [px, py] = toPx(x, y);
    return [r.left + px * (r.width / pad.width), r.top + py * (r.height / pad.height)];
  };

  // ------------------------------------------------------------------ the WebSocket
  function send(obj) {
    if (S.ws && S.ws.readyState === WebSocket.OPEN) S.ws.send(JSON.stringify(obj));
  }
  function status(text, cls) {
    const el = $("status");
    el.textContent = text;
    el.className = cls || "info";
  }
  function connect() {
    const ws = new WebSocket(`ws://${location.host}/ws`);
    S.ws = ws;
    ws.onopen = () => { S.connected = true; $("conn").textContent = "connected"; $("conn").className = "good"; };
    ws.onclose = () => {
      S.connected = false; S.busy = true;
      $("conn").textContent = "disconnected: reload when the console runs again";
      $("conn").className = "bad";
      status("the console's server went away", "err");
    };
    ws.onmessage = (e) => on(JSON.parse(e.data));
  }

  const handlers = {
    hello(m) {
      S.hello = m; S.frame = m.frame; S.busy = m.busy;
      fill($("protocol"), m.protocols, m.settings.protocol);
      fill($("scenario"), m.scenarios, m.settings.scenario);
      $("bankinfo").textContent = `session ${m.session} · bank ${m.bank.slice(0, 12)} · ` +
        `${m.labels.length} labels`;
      $("expect").textContent = `The box is the frame of the bank's ${m.labels.length} ` +
        `motions (${m.labels.slice(0, 8).join(" ")}${m.labels.length > 8 ? " …" : ""}). ` +
        `Draw one of them in one stroke, filling the box as the demonstrations do ` +
        `(${(m.frame[2] - m.frame[0]).toFixed(0)} × ${(m.frame[3] - m.frame[1]).toFixed(0)} cm), ` +
        `at about their pace (a letter takes about ${m.letter_s.toFixed(1)} s). Pen down starts ` +
        `the letter, pen up ends it. Where and how large you draw is not adapted to yet: ` +
        `stay inside the box.`;
      $("recordbox").style.display = m.record ? "" : "none";
      $("recinfo").textContent = S.rec.teach ? S.rec.teach.text :
        `Name a new label, draw it at least ${m.min_takes} times at about the pace above, ` +
        `then send: the Cloud retrains and both sides switch to the new bank.`;
      if (!m.busy) status("ready: draw a letter in the box", "ok");
    },
    idle() {
      S.busy = false;
      if (!S.down) status(S.rec.on ? "record mode: draw the label" : "ready: draw the next letter", "ok");
    },
    settings(m) {
      $("protocol").value = m.settings.protocol; $("scenario").value = m.settings.scenario;
    },
    stroke(m) {
      S.n = m.n; S.committed = null; S.events = []; S.robot = [];
      $("commit").textContent = "–"; $("executed").textContent = "–"; $("revisions").textContent = "0";
      status(`letter ${m.n}: protocol ${m.protocol}, network ${m.scenario}: the robot moves to ` +
             `your start`, "info");
    },
    clock(m) {
      S.wait = m.wait || 0;
      status(`letter ${m.n}: the robot was at your start ${(1e3 * S.wait).toFixed(0)} ms after ` +
             `your pen-down; the letter's clock starts there`, "info");
    },
    tick(m) {
      if (m.n !== S.n) return;
      if (m.robot) { S.robotNow = m.robot; S.robot.push(m.robot); }
      if (m.delay !== undefined) { S.delay = m.delay; $("delay").textContent = `${(1e3 * m.delay).toFixed(0)} ms`; }
      $("ltime").textContent = `${m.t.toFixed(2)} s`;
      $("revisions").textContent = String(m.revisions);
      bars(m.post);
    },
    event(m) {
      S.events.push(m);
      if (m.kind === "letter") {
        S.committed = m.letter;
        $("commit").textContent = `${m.letter} at ${m.t.toFixed(2)} s`;
        $("executed").textContent = m.letter;
      } else if (m.kind === "revision") {
        S.committed = m.letter;
        $("commit").textContent += ` → revised to ${m.letter} at ${m.t.toFixed(2)} s`;
        $("executed").textContent = m.letter;
      }
    },
    record(m) { S.records.push(m.row); row(m.row); },
    stopped(m) { status(`letter ${m.n}: ${m.text}`, "warn"); },
    refused(m) { status(`letter ${m.n} refused: ${m.text}`, "warn"); },
    busy(m) { status(m.text, "warn"); },
    error(m) { S.errors.push(m.text); status(`the console refused a message: ${m.text}`, "err"); },
    robot(m) { if (m.position) S.robotNow = m.position; },
    take(m) {
      const min = S.hello ? S.hello.min_takes : 4;
      S.rec.n = m.n; S.rec.last = m;
      if (m.ok) {
        $("recinfo").textContent = m.text ? `${m.label}: ${m.text}` :
          `take ${m.n} of ${m.label} kept (${m.dur.toFixed(1)} s); ` +
          (m.n >= min ? "send it, or draw more" : `${min - m.n} more to go`);
        $("recinfo").className = "hint";
      } else {
        $("recinfo").textContent = `not kept: ${m.text}`;
        $("recinfo").className = "hint bad-text";
        status(`record mode: ${m.text}`, "warn");
      }
      $("recsend").disabled = m.n < min;
      $("recclear").disabled = m.n === 0;
    },
    teach(m) {
      S.rec.teach = m;
      $("recinfo").textContent = m.text;
      $("recinfo").className = m.state === "error" ? "hint bad-text" : "hint";
      status(`teaching: ${m.text}`, m.state === "error" ? "err" : (m.state === "done" ? "ok" : "info"));
      if (m.state === "error") $("recsend").disabled = S.rec.n < (S.hello ? S.hello.min_takes : 4);
    },
  };
  function on(m) { const h = handlers[m.type]; if (h) h(m); }

  function fill(sel, options, value) {
    sel.innerHTML = "";
    for (const o of options) {
      const op = document.createElement("option");
      op.value = o; op.textContent = o; sel.appendChild(op);
    }
    sel.value = value;
  }
  function settingsChanged() {
    send({ type: "settings", protocol: $("protocol").value, scenario: $("scenario").value });
  }
  $("protocol").addEventListener("change", settingsChanged);
  $("scenario").addEventListener("change", settingsChanged);

  function bars(post) {
    const el = $("bars");
    el.innerHTML = "";
    post.forEach(([label, p], i) => {
      const d = document.createElement("div");
      d.className = "bar" + (i === 0 ? " top" : "");
      d.dataset.label = label;
      d.innerHTML = `<span></span><i></i><em></em>`;
      d.querySelector("span").textContent = label;
      d.querySelector("i").style.width = `${Math.round(240 * p)}px`;
      d.querySelector("em").textContent = p >= 0.995 ? ">0.99" : p.toFixed(2);
      el.appendChild(d);
    });
  }
  const fmt = (v, unit, k = 1) => (v === null || v === undefined ? "–" : `${(k * v).toFixed(k === 1 ? 2 : 0)} ${unit}`);
  function row(r) {
    const tr = document.createElement("tr");
    tr.dataset.executed = r.executed_letter || "";
    tr.dataset.letter = r.letter || "";
    tr.dataset.how = r.how || "";
    const ex = r.executed_letter || (r.protocol === "direct" || r.protocol === "I" ? "(followed)" : "–");
    const cells = [r.stroke, r.protocol, r.scenario, r.letter || "?", ex,
      fmt(r.completion_lag_s, "ms", 1e3), fmt(r.hidden_latency_s, "ms", 1e3), fmt(r.spatial_error_cm, "cm")];
    cells.forEach((c, i) => {
      const td = document.createElement("td");
      td.textContent = String(c);
      if (i === 4 && r.letter && r.executed_letter) td.className = r.executed_letter === r.letter ? "right" : "wrong";
      tr.appendChild(td);
    });
    $("rows").querySelector("tbody").prepend(tr);
    if (r.how && r.how !== "done") status(`letter ${r.stroke}: ${r.how}`, "warn");
  }

  // ------------------------------------------------------------------ pointer input
  let batch = [];
  function flush() {
    if (batch.length) { send({ type: "pts", pts: batch }); batch = []; }
  }
  pad.addEventListener("pointerdown", (ev) => {
    if (S.down || ev.button !== 0) return;
    if (!S.connected) { status("not connected to the console", "err"); return; }
    const rec = S.rec.on;
    if (rec && !$("reclabel").value.trim()) { status("record mode: name the label first", "warn"); return; }
    if (S.busy && !rec) { status("wait: the robot is still on the last letter", "warn"); return; }
    ev.preventDefault();
    pad.setPointerCapture(ev.pointerId);
    const [x, y] = eventCm(ev);
    if (rec) {  // a take: drawn here, sent whole at the pen-up; the robot does not move
      S.down = { id: ev.pointerId, t0: ev.timeStamp, last: ev.timeStamp,
                 off: performance.now() - ev.timeStamp, rec: true };
      S.own = [[0, x, y]]; S.robot = []; S.penUpT = null; S.delay = null;
      return;
    }
    // event time stamps of injected (automated) input may run on another origin than
    // performance.now(): the repeats and the ghost use the events' own time base
    S.down = { id: ev.pointerId, t0: ev.timeStamp, last: ev.timeStamp,
               off: performance.now() - ev.timeStamp };
    S.own = [[0, x, y]]; S.robot = []; S.penUpT = null; S.busy = true; S.wait = 0;
    send({ type: "down", x, y, label: $("label").value.trim() || null });
  });
  pad.addEventListener("pointermove", (ev) => {
    const d = S.down;
    if (!d || ev.pointerId !== d.id) return;
    const evs = ev.getCoalescedEvents ? ev.getCoalescedEvents() : [];
    for (const e of evs.length ? evs : [ev]) {
      const t = (e.timeStamp - d.t0) / 1e3;
      if (t <= S.own[S.own.length - 1][0]) continue;
      const [x, y] = eventCm(e);
      S.own.push([t, x, y]);
      if (!d.rec) batch.push([t, x, y]);
      d.last = e.timeStamp;
    }
    flush();
  });
  function penUp(ev) {
    const d = S.down;
    if (!d || ev.pointerId !== d.id) return;
    const [x, y] = eventCm(ev);
    const t = Math.max((ev.timeStamp - d.t0) / 1e3, S.own[S.own.length - 1][0]);
    S.own.push([t, x, y]); S.penUpT = t; S.down = null;
    if (d.rec) {
      send({ type: "take", label: $("reclabel").value.trim(), pts: S.own });
      return;
    }
    flush();
    send({ type: "up", t, x, y });
  }
  pad.addEventListener("pointerup", penUp);
  pad.addEventListener("pointercancel", penUp);
  // a pen at rest fires no events: repeat its position so the stroke's time goes on
  setInterval(() => {
    const d = S.down;
    if (!d) return;
    const now = performance.now() - d.off;
    if (now - d.last < 40) return;
    const [, x, y] = S.own[S.own.length - 1];
    const t = (now - d.t0) / 1e3;
    S.own.push([t, x, y]); d.last = now;
    if (!d.rec) { batch.push([t, x, y]); flush(); }
  }, 50);

  // ------------------------------------------------------------------ record mode
  function recState() {
    S.rec.on = $("recmode").checked;
    $("reclabel").disabled = false;
    status(S.rec.on ? "record mode: name a label and draw it (the robot does not move)"
                    : (S.busy ? "the robot is busy" : "ready: draw a letter"), S.rec.on ? "info" : "ok");
  }
  $("recmode").addEventListener("change", recState);
  $("recsend").addEventListener("click", () => {
    send({ type: "teach", label: $("reclabel").value.trim() });
    $("recsend").disabled = true;
  });
  $("recclear").addEventListener("click", () => send({ type: "discard", label: $("reclabel").value.trim() }));


  // ------------------------------------------------------------------ drawing
  function ghostAt(s) {  // the operator's position at stroke time s (seconds since pen-down)
    const o = S.own;
    if (!o.length || s < 0) return null;
    let i = 1;
    while (i < o.length && o[i][0] < s) i++;
    if (i >= o.length) return [o[o.length - 1][1], o[o.length - 1][2]];
    const a = o[i - 1], b = o[i], w = (s - a[0]) / Math.max(b[0] - a[0], 1e-9);
    return [a[1] + w * (b[1] - a[1]), a[2] + w * (b[2] - a[2])];
  }
  function path(points, get) {
    ctx.beginPath();
    points.forEach((p, i) => {
      const [px, py] = toPx(...get(p));
      if (i) ctx.lineTo(px, py); else ctx.moveTo(px, py);
    });
    ctx.stroke();
  }
  function draw() {
    ctx.clearRect(0, 0, pad.width, pad.height);
    const [x0, y0, x1, y1] = S.frame;
    const [ax, ay] = toPx(x0, y1), [bx, by] = toPx(x1, y0);
    ctx.setLineDash([6, 6]); ctx.strokeStyle = "#9aa3b5"; ctx.lineWidth = 1;
    ctx.strokeRect(ax, ay, bx - ax, by - ay);
    ctx.setLineDash([]);
    ctx.fillStyle = "#9aa3b5"; ctx.font = "12px system-ui";
    ctx.fillText(`the bank's frame: ${(x1 - x0).toFixed(0)} × ${(y1 - y0).toFixed(0)} cm`, ax, ay - 6);
    if (S.own.length > 1) {
      ctx.strokeStyle = "#1d2330"; ctx.lineWidth = 3; path(S.own, (p) => [p[1], p[2]]);
      // the direct-teleoperation ghost: the stroke delayed by the measured one-way delay
      if (S.delay !== null) {
        const since = S.down ? (performance.now() - S.down.off - S.down.t0) / 1e3 : null;
        const s = (since !== null ? since : ghostClock()) - S.wait - S.delay;
        const trail = S.own.filter((p) => p[0] <= s);
        const g = ghostAt(s);
        if (g) trail.push([s, g[0], g[1]]);
        ctx.setLineDash([7, 5]); ctx.strokeStyle = "#f39c12"; ctx.lineWidth = 2;
        if (trail.length > 1) path(trail, (p) => [p[1], p[2]]);
        ctx.setLineDash([]);
        if (g) dot(g, "#f39c12", 6);
      }
    }
    if (S.robot.length > 1) { ctx.strokeStyle = "#1e88e5"; ctx.lineWidth = 2; path(S.robot, (p) => p); }
    if (S.robotNow) dot(S.robotNow, "#1e88e5", 7);
    requestAnimationFrame(draw);
  }
  let upWall = null;
  function ghostClock() {  // seconds since the pen-down, after the pen-up
    if (S.penUpT === null) return 0;
    if (upWall === null || upWall.t !== S.penUpT) upWall = { t: S.penUpT, wall: performance.now() };
    return S.penUpT + (performance.now() - upWall.wall) / 1e3;
  }
  function dot([x, y], color, r) {
    const [px, py] = toPx(x, y);
    ctx.fillStyle = color; ctx.beginPath(); ctx.arc(px, py, r, 0, 2 * Math.PI); ctx.fill();
  }

  connect();
  requestAnimationFrame(draw);
})();
