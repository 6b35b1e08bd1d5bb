// Copyright 2026 The wrist_fes authors. SPDX-License-Identifier: Apache-2.0
// The operator console page: one WebSocket to the console node, a canvas plot, and
// STOP on the button, Space and Escape. No framework, no network beyond this console.
'use strict';
(function () {
  const TOKEN = document.querySelector('meta[name="console-token"]').content;
  const SESSION = sessionStorage.getItem('wrist_fes_session') ||
      (crypto.getRandomValues(new Uint32Array(2)).join('-'));
  sessionStorage.setItem('wrist_fes_session', SESSION);
  const $ = (id) => document.getElementById(id);
  const PW_MAX_AXIS_US = 350;
  const series = {angle: [], reference: [], pw: []};
  const stats = {updates: 0, draws: 0, latest_stamp: null, draw_log: [], stops: [],
                 replies: [], connected: false};
  window.consoleStats = stats;
  let socket = null;
  let nextId = 1;
  let config = {window_s: 30, angle_max_deg: null};
  let lastT = null;
  let limit = null;
  let armCode = null;
  let drawPending = false;
  let updateTimes = [];
  const pending = new Map();

  // ------------------------------------------------------------------ connection
  function connect() {
    const url = `ws://${location.host}/ws?token=${encodeURIComponent(TOKEN)}` +
        `&session=${encodeURIComponent(SESSION)}`;
    socket = new WebSocket(url);
    socket.onopen = () => { stats.connected = true; setPill('connection', 'ok', 'connected'); };
    socket.onclose = () => {
      stats.connected = false;
      setPill('connection', 'bad', 'DISCONNECTED: retrying');
      setTimeout(connect, 500);
    };
    socket.onmessage = (event) => onMessage(JSON.parse(event.data));
  }

  function send(message, onReply) {
    message.id = nextId++;
    if (onReply) pending.set(message.id, onReply);
    if (socket && socket.readyState === WebSocket.OPEN) {
      socket.send(JSON.stringify(message));
      return true;
    }
    // No WebSocket: the same message over HTTP, so STOP still gets through.
    fetch(`/api/${message.type}?token=${encodeURIComponent(TOKEN)}`, {
      method: 'POST', headers: {'Content-Type': 'application/json',
                                'X-Console-Session': SESSION},
      body: JSON.stringify(message)})
      .then((r) => r.json()).then(onReplyMessage)
      .catch((err) => note(`request failed: ${err}`));
    return false;
  }

  function onMessage(msg) {
    if (msg.type === 'hello') {
      config = msg.config;
      applyLimit(config.angle_max_deg);
      showReadyProfiles(config.profiles || []);
    }
    else if (msg.type === 'update') onUpdate(msg);
    else if (msg.type === 'reply') onReplyMessage(msg);
  }

  function onReplyMessage(msg) {
    stats.replies.push({id: msg.id, ok: msg.ok, message: msg.message});
    const handler = pending.get(msg.id);
    pending.delete(msg.id);
    if (handler) handler(msg);
  }

  // ------------------------------------------------------------------ STOP
  function stop(source) {
    stats.stops.push({source: source, t_wall_ms: Date.now()});  // the host's wall clock
    send({type: 'stop'}, (r) => note(`STOP: ${r.message}`, !r.ok));
    $('confirm').hidden = true;
    armCode = null;
  }
  $('stop').addEventListener('click', () => stop('button'));
  document.addEventListener('keydown', (event) => {
    if (event.key === ' ' || event.key === 'Spacebar' || event.key === 'Escape') {
      event.preventDefault();
      event.stopPropagation();
      if (!event.repeat) stop(event.key === 'Escape' ? 'Escape' : 'Space');
    }
  }, true);

  // ------------------------------------------------------------------ arm / disarm
  $('arm').addEventListener('click', () => {
    send({type: 'arm_request'}, (r) => {
      armCode = r.code;
      $('confirm_text').textContent = r.message;
      $('confirm').hidden = false;
    });
  });
  $('confirm_yes').addEventListener('click', () => {
    const code = armCode;
    armCode = null;
    $('confirm').hidden = true;
    send({type: 'arm_confirm', code: code}, (r) => note(`arm: ${r.message}`, !r.ok));
  });
  $('confirm_no').addEventListener('click', () => { armCode = null; $('confirm').hidden = true; });
  $('disarm').addEventListener('click', () =>
    send({type: 'disarm'}, (r) => note(`disarm: ${r.message}`, !r.ok)));

  // ------------------------------------------------------------------ reference
  function sendReference(value) {
    const shown = $('ref_msg');
    const number = Number(value);
    if (refBlock) {
      shown.className = 'msg bad';
      shown.textContent = `not sent: ${refBlock}`;
      return;
    }
    if (value === '' || !Number.isFinite(number) || limit === null ||
        number < 0 || number > limit) {
      shown.className = 'msg bad';
      shown.textContent = limit === null
        ? 'not sent: the subject limit is not known yet'
        : `not sent: ${value} is outside 0 to ${limit} deg (safety.angle_max_deg)`;
      return;
    }
    send({type: 'reference', value: number}, (r) => {
      shown.className = r.ok ? 'msg ok' : 'msg bad';
      shown.textContent = r.message;
      if (r.ok) { $('ref_slider').value = number; $('ref_value').value = number; }
    });
  }
  $('ref_slider').addEventListener('input', () => { $('ref_value').value = $('ref_slider').value; });
  $('ref_slider').addEventListener('change', () => sendReference($('ref_slider').value));
  $('ref_send').addEventListener('click', () => sendReference($('ref_value').value));
  $('ref_value').addEventListener('keydown', (event) => {
    if (event.key === 'Enter') sendReference($('ref_value').value);
  });

  function applyLimit(value) {
    if (value === limit) return;
    limit = value;
    const max = value === null ? 0 : value;
    for (const id of ['ref_slider', 'ref_value']) $(id).max = String(max);
    applyReferenceEnabled();
  }

  // The typed reference and a playing profile must not fight over wrist/reference.
  let refBlock = '';
  function applyReferenceEnabled() {
    const off = limit === null || refBlock !== '';
    for (const id of ['ref_slider', 'ref_value', 'ref_send']) $(id).disabled = off;
    for (const b of $('presets').children) b.disabled = off;
    $('ref_block').textContent = refBlock ? `disabled: ${refBlock}` : '';
  }

  function showPresets(presets) {
    const box = $('presets');
    const key = presets.join(',');
    if (box.dataset.key === key) return;
    box.dataset.key = key;
    box.replaceChildren(...presets.map((p) => {
      const b = document.createElement('button');
      b.textContent = `${p}°`;
      b.addEventListener('click', () => { $('ref_value').value = p; $('ref_slider').value = p;
                                          sendReference(String(p)); });
      return b;
    }));
    applyReferenceEnabled();
  }

  // ------------------------------------------------------------------ reference profile
  function showReadyProfiles(profiles) {
    const select = $('profile_select');
    const chosen = select.value;
    select.replaceChildren(...profiles.map((p) => {
      const option = document.createElement('option');
      option.value = p.name;
      option.textContent = `${p.title} (${fmt(p.duration_s)} s, peak ${fmt(p.peak_deg)}°)`;
      return option;
    }));
    if (chosen) select.value = chosen;
  }

  function profileReply(what) {
    return (r) => {
      $('profile_msg').className = r.ok ? 'msg ok' : 'msg bad';
      $('profile_msg').textContent = r.message;
      note(`${what}: ${r.message}`, !r.ok);
    };
  }
  $('profile_load').addEventListener('click', () =>
    send({type: 'profile_load', name: $('profile_select').value}, profileReply('profile load')));
  for (const action of ['start', 'pause', 'stop']) {
    $(`profile_${action}`).addEventListener('click', () =>
      send({type: `profile_${action}`}, profileReply(`profile ${action}`)));
  }

  function showProfile(view) {
    if (!view) return;
    stats.profile = view;  // for tests and benchmarks, as the rest of consoleStats
    const actions = view.actions || {};
    const set = (id, action) => {
      const why = actions[action] || '';
      $(id).disabled = why !== '';
      $(id).title = why;
    };
    set('profile_load', 'load');
    set('profile_start', 'start');
    set('profile_pause', 'pause');
    set('profile_stop', 'stop');
    $('profile_select').disabled = !view.present;
    $('profile_start').textContent = view.state === 'paused' ? 'Resume' : 'Start';
    $('profile_status').className = view.present ? 'msg ok' : 'msg bad';
    $('profile_status').textContent = view.present
      ? `reference_profile running: profile ${view.state || 'state unknown'}` : view.message;
    const loaded = view.loaded;
    $('profile_loaded').textContent = loaded
      ? `${loaded.name || loaded.kind} (${fmt(loaded.duration_s)} s, peak ${fmt(loaded.peak_deg)}°)`
      : (view.present ? 'none' : '-');
    $('profile_warning').textContent = loaded && loaded.warning
      ? `clamped by reference_profile: ${loaded.warning}` : '';
    $('profile_state').textContent = view.state || '-';
    const hasTime = view.present && view.duration_s !== undefined;
    $('profile_time').textContent = hasTime
      ? `${Number(view.elapsed_s).toFixed(1)} of ${Number(view.duration_s).toFixed(1)} s` : '-';
    $('profile_bar').value = hasTime && view.duration_s > 0 ? view.elapsed_s / view.duration_s : 0;
    $('profile_rep').textContent = !(view.present && view.repetitions) ? '-'
      : view.repetition ? `${view.repetition} of ${view.repetitions}`
        : `- of ${view.repetitions} (not in a repetition: a rest, or not started)`;
    if (refBlock !== (view.reference_block || '')) {
      refBlock = view.reference_block || '';
      applyReferenceEnabled();
    }
  }

  // ------------------------------------------------------------------ recording
  let recordingOwn = null;
  $('record').addEventListener('click', () => send({type: 'record', on: !recordingOwn}, (r) => {
    $('record_msg').className = r.ok ? 'msg ok' : 'msg bad';
    $('record_msg').textContent = r.message;
  }));

  // ------------------------------------------------------------------ identification
  $('ident_start').addEventListener('click', () => send({type: 'identification_start'}, (r) => {
    $('ident_msg').className = r.ok ? 'msg ok' : 'msg bad';
    $('ident_msg').textContent = r.message;
  }));

  function showIdentification(view) {
    if (!view) { $('ident_phase').textContent = 'no identification node'; return; }
    const phase = view.phase || '-';
    $('ident_phase').textContent = view.message && !view.message.startsWith(phase)
      ? `${phase}: ${view.message}` : (view.message || phase);
    $('ident_trial').textContent = view.trials ? `${view.trial} of ${view.trials}` : '-';
    $('ident_left').textContent = view.session_left_s !== undefined
      ? `${fmtTime(Number(view.session_left_s))} (phase ${Number(view.phase_left_s).toFixed(1)} s)`
      : '-';
    $('ident_result').textContent = view.result || view.result_yaml || '-';
    showFit(view.fit, view.result_yaml);
  }

  let fitKey = null;
  function showFit(fit, path) {
    const box = $('fit_box');
    if (!fit) { box.hidden = true; return; }
    const key = `${path}|${JSON.stringify(fit.kept)}|${fit.curve ? fit.curve.length : 0}`;
    if (key === fitKey) return;
    fitKey = key;
    box.hidden = false;
    if (fit.error) { $('fit_title').textContent = fit.error; return; }
    $('fit_title').textContent = `${fit.subject_id}: ${fit.structure}, static curve ` +
        '(steady-state angle for a constant pulse width)';
    $('fit_table').tBodies[0].replaceChildren(...(fit.structures || []).map((r) => {
      const tr = document.createElement('tr');
      const kept = fit.kept && fit.kept.structure === r.name;
      const cells = [r.name + (kept ? ' (kept)' : ''),
                     r.held_out_percent === null ? '-' : `${fmt(r.held_out_percent)} %`,
                     r.usable ? 'controller-usable' : 'comparison only'];
      for (const text of cells) {
        const td = document.createElement('td');
        td.textContent = text;
        tr.appendChild(td);
      }
      return tr;
    }));
    requestAnimationFrame(() => drawFit(fit.curve || []));
  }

  function drawFit(curve) {
    const canvas = $('fit_plot');
    const ratio = window.devicePixelRatio || 1;
    const w = canvas.clientWidth, h = canvas.clientHeight;
    canvas.width = Math.round(w * ratio);
    canvas.height = Math.round(h * ratio);
    const g = canvas.getContext('2d');
    g.setTransform(ratio, 0, 0, ratio, 0, 0);
    g.clearRect(0, 0, w, h);
    const left = 40, right = 10, top = 8, bottom = 30;
    const yMax = Math.max(10, Math.ceil(Math.max(...curve.map((p) => p[1]), 0) / 10) * 10);
    const x = (u) => left + (w - left - right) * u / PW_MAX_AXIS_US;
    const y = (a) => top + (h - top - bottom) * (1 - a / yMax);
    g.strokeStyle = '#e5e7eb'; g.fillStyle = '#4b5563'; g.font = '11px system-ui';
    for (let a = 0; a <= yMax; a += 10) {
      g.beginPath(); g.moveTo(left, y(a)); g.lineTo(w - right, y(a)); g.stroke();
      g.fillText(`${a}°`, 6, y(a) + 4);
    }
    for (let u = 0; u <= PW_MAX_AXIS_US; u += 50) g.fillText(`${u}`, x(u) - 8, h - 16);
    g.fillText('pulse width (us)', w / 2 - 40, h - 3);
    line(g, curve, x, y, '#7c3aed', 2, false);
  }

  function fmt(value) {
    if (typeof value !== 'number' || Number.isInteger(value)) return String(value);
    return String(Number(value.toPrecision(5)));
  }

  function fmtTime(s) {
    if (!Number.isFinite(s)) return '-';
    const m = Math.floor(s / 60);
    return `${m}:${String(Math.round(s - 60 * m)).padStart(2, '0')}`;
  }

  // ------------------------------------------------------------------ state
  function setPill(id, kind, text) { $(id).className = `pill ${kind}`; $(id).textContent = text; }

  function note(text, bad) {
    const li = document.createElement('li');
    li.textContent = `${new Date().toLocaleTimeString()} ${text}`;
    if (bad) li.className = 'bad';
    $('events').prepend(li);
    while ($('events').children.length > 40) $('events').lastChild.remove();
  }

  function showState(msg) {
    const s = msg.summary;
    const kinds = {armed: 'armed', disarmed: 'ok', fault: 'bad', unknown: 'unknown'};
    setPill('state', kinds[s.state] || 'unknown', s.state.toUpperCase());
    setPill('link', s.link === 'up' ? 'ok' : s.link === 'down' ? 'bad' : 'unknown',
            `link ${s.link}`);
    $('cause').textContent = s.cause || '';
    $('imu_rate').textContent = s.imu_rate_hz === null ? '-' : `${s.imu_rate_hz.toFixed(1)} Hz`;
    const owner = msg.owner_present;
    $('owner').textContent = owner.armed_by_page ? 'yes' : 'no';
    $('policy').textContent = owner.policy ? `on (${owner.timeout_s} s)` : 'OFF';
    const body = $('nodes').tBodies[0];
    body.replaceChildren(...msg.nodes.map((n) => {
      const tr = document.createElement('tr');
      for (const [text, cls] of [[n.name, ''], [n.level, `lvl ${n.level}`], [n.message, '']]) {
        const td = document.createElement('td');
        td.textContent = text;
        if (cls) td.className = cls;
        tr.appendChild(td);
      }
      return tr;
    }));
    const subject = $('subject').tBodies[0];
    subject.replaceChildren(...Object.entries(msg.subject).map(([k, v]) => {
      const tr = document.createElement('tr');
      const th = document.createElement('th');
      const td = document.createElement('td');
      th.textContent = k;
      td.textContent = Array.isArray(v) ? v.map(fmt).join(', ') : fmt(v);
      tr.append(th, td);
      return tr;
    }));
    const rec = msg.recording;
    $('recording').textContent = rec.on
      ? `ON: ${rec.path || ''} (${rec.messages || 0} messages)` : `off: ${rec.message}`;
    recordingOwn = rec.console_recording || null;
    $('record').textContent = recordingOwn ? 'Stop recording' : 'Start recording';
    const events = $('console_events');
    const key = (msg.log || []).join('\n');
    if (events.dataset.key !== key) {
      events.dataset.key = key;
      events.replaceChildren(...(msg.log || []).slice().reverse().map((line) => {
        const li = document.createElement('li');
        li.textContent = line;
        return li;
      }));
    }
    applyLimit(msg.angle_max_deg);
    showPresets(msg.presets || []);
    showIdentification(msg.identification);
    showProfile(msg.profile);
  }

  function onUpdate(msg) {
    stats.updates += 1;
    const now = performance.now();
    updateTimes.push(now);
    while (updateTimes.length && now - updateTimes[0] > 2000) updateTimes.shift();
    lastT = msg.t;
    for (const name of Object.keys(series)) {
      const points = msg.series[name] || [];
      for (const p of points) series[name].push(p);
      const keepFrom = msg.t - config.window_s - 2;
      let cut = 0;
      while (cut < series[name].length && series[name][cut][0] < keepFrom) cut += 1;
      if (cut) series[name].splice(0, cut);
    }
    if (msg.angle_stamp !== null) stats.latest_stamp = msg.angle_stamp;
    showState(msg);
    if (!drawPending) { drawPending = true; requestAnimationFrame(draw); }
  }

  // ------------------------------------------------------------------ plot
  function draw() {
    drawPending = false;
    const canvas = $('plot');
    const ratio = window.devicePixelRatio || 1;
    const w = canvas.clientWidth;
    const h = canvas.clientHeight;
    if (canvas.width !== Math.round(w * ratio)) {
      canvas.width = Math.round(w * ratio);
      canvas.height = Math.round(h * ratio);
    }
    const g = canvas.getContext('2d');
    g.setTransform(ratio, 0, 0, ratio, 0, 0);
    g.clearRect(0, 0, w, h);
    const left = 46, right = 52, top = 10, bottom = 26;
    const pw = w - left - right, ph = h - top - bottom;
    const span = config.window_s;
    const degMax = Math.max(10, Math.ceil(((limit || 60) + 5) / 10) * 10);
    const degMin = -10;
    const x = (t) => left + pw * (1 - (lastT - t) / span);
    const yDeg = (v) => top + ph * (1 - (v - degMin) / (degMax - degMin));
    const yUs = (v) => top + ph * (1 - v / PW_MAX_AXIS_US);
    g.strokeStyle = '#e5e7eb'; g.fillStyle = '#4b5563'; g.font = '11px system-ui';
    g.lineWidth = 1;
    for (let d = degMin; d <= degMax; d += 10) {
      g.beginPath(); g.moveTo(left, yDeg(d)); g.lineTo(left + pw, yDeg(d)); g.stroke();
      g.fillText(`${d}°`, 6, yDeg(d) + 4);
    }
    for (let u = 0; u <= PW_MAX_AXIS_US; u += 50) g.fillText(`${u}`, left + pw + 6, yUs(u) + 4);
    for (let s = 0; s <= span; s += 5) g.fillText(s ? `-${s} s` : 'now', x(lastT - s) - 12, h - 8);
    if (lastT === null) return;
    if (limit !== null) {
      g.save(); g.setLineDash([6, 4]); g.strokeStyle = '#b91c1c'; g.lineWidth = 1.5;
      g.beginPath(); g.moveTo(left, yDeg(limit)); g.lineTo(left + pw, yDeg(limit)); g.stroke();
      g.fillStyle = '#b91c1c'; g.fillText(`limit ${fmt(limit)}°`, left + 4, yDeg(limit) - 4);
      g.restore();
    }
    g.save(); g.beginPath(); g.rect(left, top, pw, ph); g.clip();
    line(g, series.pw, x, yUs, '#dc2626', 1.2, false);
    line(g, series.reference, x, yDeg, '#111', 2, true);
    line(g, series.angle, x, yDeg, '#2563eb', 2, false);
    g.restore();
    stats.draws += 1;
    if (stats.latest_stamp !== null) {
      // Date.now() is the host's wall clock, the clock the IMU stamps are anchored to.
      const newest = series.angle.length ? series.angle[series.angle.length - 1][0] : null;
      stats.draw_log.push([stats.latest_stamp, Date.now(), newest]);
      if (stats.draw_log.length > 5000) stats.draw_log.splice(0, 1000);
    }
    $('rate').textContent = `${(updateTimes.length / 2).toFixed(0)} updates/s`;
  }

  function line(g, points, x, y, color, width, steps) {
    if (!points.length) return;
    g.strokeStyle = color; g.lineWidth = width; g.beginPath();
    points.forEach((p, i) => {
      if (i === 0) g.moveTo(x(p[0]), y(p[1]));
      else {
        if (steps) g.lineTo(x(p[0]), y(points[i - 1][1]));
        g.lineTo(x(p[0]), y(p[1]));
      }
    });
    g.stroke();
  }

  connect();
})();
