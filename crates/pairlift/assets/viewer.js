// pairlift view: the page. Plain JavaScript and a 2D canvas with its own 3D projection; no
// third-party code. It reads the server's JSON API (see crates/pairlift/src/viewer/http.rs).
'use strict';

(() => {
  const $ = (id) => document.getElementById(id);
  const NJ = 17;
  const RGB = { a: [58, 123, 213], b: [222, 92, 58] };
  // Capsule radius (metres) of each bone, by its child joint (SPEC 1 order).
  const RADIUS = [0, 0.062, 0.062, 0.048, 0.062, 0.062, 0.048, 0.1, 0.11, 0.05, 0.095,
    0.055, 0.045, 0.037, 0.055, 0.045, 0.037];
  const PAGE = 2000;

  const state = {
    run: null,          // /api/run
    src: 0,
    chain: 0,
    i: 0,
    playing: false,
    speed: 30,
    carry: 0,
    follow: false,
    drawn: 0,           // frames drawn (for tests)
    ground: 0,
    target: [0, 0.9, 0],
    nearest: null,
    restart: null,      // {id, status, total, error}
    loadToken: 0,
  };
  const cam = { yaw: 0.7, pitch: 0.28, dist: 4.0 };
  const chains = new Map(); // "src:chain" -> {samples: [], total, status}
  const nearestCache = new Map();
  let dirty = true;

  // ---- server ---------------------------------------------------------------------------
  async function api(path, opts) {
    const r = await fetch(path, opts);
    let body = null;
    try { body = await r.json(); } catch (_) { /* not JSON */ }
    if (!r.ok) throw new Error((body && body.error) || `${r.status} ${r.statusText}`);
    return body;
  }

  function say(text, isError) {
    const m = $('message');
    m.textContent = text || '';
    m.classList.toggle('error', !!isError);
  }

  function fatal(text) {
    const f = $('fatal');
    f.hidden = false;
    f.textContent = text;
  }

  const key = (src, chain) => `${src}:${chain}`;
  const current = () => chains.get(key(state.src, state.chain)) || { samples: [], total: 0 };
  const sourceInfo = (id) => (state.run ? state.run.sources.find((s) => s.id === id) : null);

  async function loadRun() {
    state.run = await api('/api/run');
    const name = state.run.dir || '';
    $('run-name').textContent = name;
    $('run-name').title = name;
    fillSources();
    return state.run;
  }

  function fillSources() {
    const sel = $('source');
    const keep = state.src;
    sel.textContent = '';
    for (const s of state.run.sources) {
      const o = document.createElement('option');
      o.value = s.id;
      let label = s.label;
      if (s.parent) label += ` \u2190 ${s.parent.source ? 'restart ' + String(s.parent.source).padStart(3, '0') : 'run'}, chain ${s.parent.chain}, step ${s.parent.step}`;
      const st = (s.state && s.state.status) || s.status;
      label += s.error ? ' (unreadable)' : ` (${s.samples} samples, ${st})`;
      o.textContent = label;
      sel.appendChild(o);
    }
    sel.value = String(keep);
  }

  function fillChains() {
    const sel = $('chain');
    const s = sourceInfo(state.src);
    sel.textContent = '';
    for (const c of (s ? s.chains : [])) {
      const o = document.createElement('option');
      o.value = c.chain;
      o.textContent = `chain ${c.chain} (${c.samples} samples, acceptance ${c.acceptance.toFixed(3)})`;
      sel.appendChild(o);
    }
    sel.value = String(state.chain);
  }

  // Loads a whole chain, page by page; a newer selection cancels an older load.
  async function loadChain(src, chain) {
    const token = ++state.loadToken;
    const k = key(src, chain);
    let entry = chains.get(k);
    if (!entry) {
      entry = { samples: [], total: 0, status: '' };
      chains.set(k, entry);
    }
    for (;;) {
      const from = entry.samples.length;
      const page = await api(`/api/samples?src=${src}&chain=${chain}&from=${from}&to=${from + PAGE}`);
      if (token !== state.loadToken) return;
      appendSamples(entry, page);
      say(`loaded ${entry.samples.length} / ${entry.total} samples`);
      if (!page.samples.length || entry.samples.length >= entry.total) break;
    }
    say('');
  }

  // Joints are kept as one Float32Array a sample (x, y, z of joint k at 3k): a tenth of the
  // memory of nested arrays, for long chains.
  const J = (j, k) => [j[3 * k], j[3 * k + 1], j[3 * k + 2]];

  function appendSamples(entry, page) {
    for (const s of page.samples) {
      if (s.i !== entry.samples.length) continue;
      s.joints = Float32Array.from(s.joints.flat());
      entry.samples.push(s);
    }
    entry.total = page.total;
    entry.status = page.status || entry.status;
    if (entry === current()) {
      if (entry.samples.length && state.i === 0 && state.drawn === 0) placeCamera();
      updateScrub();
      if (state.follow) setIndex(entry.samples.length - 1);
      dirty = true;
    }
  }

  async function selectSource(src, chain, live) {
    state.src = src;
    state.chain = chain || 0;
    state.i = 0;
    $('source').value = String(src);
    fillChains();
    const info = sourceInfo(src);
    if (info) $('restart-steps').value = info.steps || '';
    updateScrub();
    if (live) return; // a running restart's poller fills its chain
    await loadChain(state.src, state.chain);
    placeCamera();
    setIndex(state.follow ? current().samples.length - 1 : 0);
  }

  // ---- playback -------------------------------------------------------------------------
  function updateScrub() {
    const n = current().samples.length;
    const sc = $('scrub');
    sc.max = Math.max(0, n - 1);
    sc.value = Math.min(state.i, Math.max(0, n - 1));
    $('position').textContent = `${n ? state.i + 1 : 0} / ${n}`;
  }

  function setIndex(i) {
    const n = current().samples.length;
    state.i = Math.max(0, Math.min(n - 1, i | 0));
    if (n === 0) state.i = 0;
    updateScrub();
    showStats();
    scheduleNearest();
    dirty = true;
  }

  function setPlaying(p) {
    state.playing = p;
    $('play').textContent = p ? 'Pause' : 'Play';
    state.carry = 0;
    if (!p) scheduleNearest();
  }

  const fmt = (x, d) => (x === null || x === undefined ? '\u2212\u221e' : Number(x).toFixed(d));

  function showStats() {
    const e = current();
    const s = e.samples[state.i];
    const set = (id, v) => { $(id).textContent = v; };
    if (!s) {
      for (const id of ['st-chain', 'st-step', 'st-row', 'st-accepted', 'st-prior', 'st-lik', 'st-post', 'st-rate']) set(id, '');
      return;
    }
    set('st-chain', state.chain);
    set('st-step', s.step);
    set('st-row', s.row);
    set('st-accepted', s.accepted ? 'yes' : 'no');
    set('st-prior', fmt(s.log_prior, 3));
    set('st-lik', fmt(s.log_likelihood, 3));
    set('st-post', fmt(s.log_posterior, 3));
    let acc = 0;
    for (let k = 0; k <= state.i; k++) if (e.samples[k].accepted) acc++;
    set('st-rate', (acc / (state.i + 1)).toFixed(3));
  }

  // ---- nearest annotations (Fig. 11) ------------------------------------------------------
  let nearestTimer = 0;
  let nearestBusy = false;
  function scheduleNearest() {
    clearTimeout(nearestTimer);
    nearestTimer = setTimeout(fetchNearest, state.playing ? 0 : 80);
  }

  async function fetchNearest() {
    const s = current().samples[state.i];
    if (!s || nearestBusy) return;
    const k = `${state.src}:${s.row}`;
    let v = nearestCache.get(k);
    if (!v) {
      nearestBusy = true;
      try {
        v = await api(`/api/nearest?src=${state.src}&row=${s.row}`);
      } catch (e) {
        v = { error: e.message };
      } finally {
        nearestBusy = false;
      }
      nearestCache.set(k, v);
      if (nearestCache.size > 500) nearestCache.delete(nearestCache.keys().next().value);
    }
    state.nearest = { key: k, ...v };
    drawNearest();
    const now = current().samples[state.i];
    if (now && `${state.src}:${now.row}` !== k && !state.playing) scheduleNearest();
  }

  function drawNearest() {
    const figs = $('nearest').querySelectorAll('figure');
    const v = state.nearest || {};
    const list = v.annotations || [];
    $('nearest-note').textContent = v.error
      ? v.error
      : 'Coloured: the annotation. Grey: this sample projected under the view that matches it best, aligned onto it.';
    figs.forEach((fig, n) => {
      const c = fig.querySelector('canvas');
      const ctx = c.getContext('2d');
      ctx.clearRect(0, 0, c.width, c.height);
      const a = list[n];
      fig.querySelector('figcaption').textContent = a
        ? `#${n + 1} ${a.sequence}, frame ${a.frame} \u00b7 d_I ${fmt(a.d_i, 3)}`
        : '';
      fig.dataset.di = a ? a.d_i : '';
      if (a) draw2d(ctx, c.width, c.height, a.points, a.projection);
    });
  }

  function draw2d(ctx, w, h, pts, proj) {
    const all = pts.concat(proj);
    let [x0, y0, x1, y1] = [Infinity, Infinity, -Infinity, -Infinity];
    for (const [x, y] of all) { x0 = Math.min(x0, x); x1 = Math.max(x1, x); y0 = Math.min(y0, y); y1 = Math.max(y1, y); }
    const s = 0.86 * Math.min(w / Math.max(x1 - x0, 1e-6), h / Math.max(y1 - y0, 1e-6));
    const cx = (x0 + x1) / 2, cy = (y0 + y1) / 2;
    const P = ([x, y]) => [w / 2 + s * (x - cx), h / 2 - s * (y - cy)];
    const bones = state.run.bones;
    ctx.lineCap = 'round';
    for (let p = 0; p < 2; p++) {
      const rgb = p ? RGB.b : RGB.a;
      ctx.strokeStyle = `rgb(${rgb})`;
      ctx.lineWidth = 3;
      ctx.beginPath();
      for (const [u, v] of bones) {
        const [ax, ay] = P(pts[p * NJ + u]); const [bx, by] = P(pts[p * NJ + v]);
        ctx.moveTo(ax, ay); ctx.lineTo(bx, by);
      }
      ctx.stroke();
    }
    ctx.strokeStyle = 'rgba(40,44,52,.55)';
    ctx.lineWidth = 1.3;
    ctx.beginPath();
    for (let p = 0; p < 2; p++) {
      for (const [u, v] of bones) {
        const [ax, ay] = P(proj[p * NJ + u]); const [bx, by] = P(proj[p * NJ + v]);
        ctx.moveTo(ax, ay); ctx.lineTo(bx, by);
      }
    }
    ctx.stroke();
  }

  // ---- 3D view ----------------------------------------------------------------------------
  const sub = (a, b) => [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
  const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
  const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
  const norm = (a) => { const l = Math.hypot(a[0], a[1], a[2]) || 1; return [a[0] / l, a[1] / l, a[2] / l]; };

  // Centres the orbit on the current chain's first sample and puts the ground under its feet.
  function placeCamera() {
    const e = current();
    const s = e.samples[state.i] || e.samples[0];
    if (!s) return;
    const j = s.joints;
    let lo = Infinity;
    for (let k = 0; k < 2 * NJ; k++) lo = Math.min(lo, j[3 * k + 1]);
    state.ground = lo - 0.04;
    const a = J(j, 0), b = J(j, NJ);
    state.target = [(a[0] + b[0]) / 2, state.ground + 0.95, (a[2] + b[2]) / 2];
    dirty = true;
  }

  function camera(w, h) {
    const t = state.target;
    const cp = Math.cos(cam.pitch);
    const eye = [t[0] + cam.dist * cp * Math.sin(cam.yaw), t[1] + cam.dist * Math.sin(cam.pitch), t[2] + cam.dist * cp * Math.cos(cam.yaw)];
    const fwd = norm(sub(t, eye));
    const right = norm(cross(fwd, [0, 1, 0]));
    const up = cross(right, fwd);
    const f = 0.5 * h / Math.tan(0.5 * 0.75); // vertical field of view 43 degrees
    return {
      eye, fwd, right, up, f, w, h,
      toCam(p) { const v = sub(p, eye); return [dot(v, right), dot(v, up), dot(v, fwd)]; },
      screen(c) { return [w / 2 + f * c[0] / c[2], h / 2 - f * c[1] / c[2]]; },
    };
  }

  const NEAR = 0.05;
  function clipSegment(a, b) {
    if (a[2] < NEAR && b[2] < NEAR) return null;
    const lerp = (p, q) => { const t = (NEAR - p[2]) / (q[2] - p[2]); return [p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1]), NEAR]; };
    if (a[2] < NEAR) a = lerp(a, b);
    if (b[2] < NEAR) b = lerp(b, a);
    return [a, b];
  }

  function clipPolygon(poly) {
    const out = [];
    for (let k = 0; k < poly.length; k++) {
      const p = poly[k], q = poly[(k + 1) % poly.length];
      const pin = p[2] >= NEAR, qin = q[2] >= NEAR;
      if (pin) out.push(p);
      if (pin !== qin) {
        const t = (NEAR - p[2]) / (q[2] - p[2]);
        out.push([p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1]), NEAR]);
      }
    }
    return out;
  }

  let shadowCanvas = null;

  function drawGround(ctx, C) {
    const g = state.ground, t = state.target, R = 3;
    const corners = [[-R, -R], [R, -R], [R, R], [-R, R]].map(([x, z]) => C.toCam([t[0] + x, g, t[2] + z]));
    const poly = clipPolygon(corners);
    if (poly.length >= 3) {
      ctx.fillStyle = '#e3e6ea';
      ctx.beginPath();
      poly.forEach((c, k) => { const [x, y] = C.screen(c); if (k) ctx.lineTo(x, y); else ctx.moveTo(x, y); });
      ctx.closePath();
      ctx.fill();
    }
    ctx.lineWidth = 1;
    for (let k = -12; k <= 12; k++) {
      const d = k * 0.25;
      ctx.strokeStyle = k === 0 ? 'rgba(90,98,110,.5)' : (k % 4 === 0 ? 'rgba(90,98,110,.32)' : 'rgba(90,98,110,.16)');
      for (const [p, q] of [[[t[0] + d, g, t[2] - R], [t[0] + d, g, t[2] + R]], [[t[0] - R, g, t[2] + d], [t[0] + R, g, t[2] + d]]]) {
        const s = clipSegment(C.toCam(p), C.toCam(q));
        if (!s) continue;
        const [ax, ay] = C.screen(s[0]); const [bx, by] = C.screen(s[1]);
        ctx.beginPath(); ctx.moveTo(ax, ay); ctx.lineTo(bx, by); ctx.stroke();
      }
    }
  }

  function drawShadows(ctx, C, j) {
    if (!shadowCanvas) shadowCanvas = document.createElement('canvas');
    if (shadowCanvas.width !== C.w || shadowCanvas.height !== C.h) { shadowCanvas.width = C.w; shadowCanvas.height = C.h; }
    const s = shadowCanvas.getContext('2d');
    s.clearRect(0, 0, C.w, C.h);
    s.strokeStyle = '#000';
    s.lineCap = 'round';
    for (let p = 0; p < 2; p++) {
      for (const [u, v] of state.run.bones) {
        const a = J(j, p * NJ + u), b = J(j, p * NJ + v);
        const seg = clipSegment(C.toCam([a[0], state.ground, a[2]]), C.toCam([b[0], state.ground, b[2]]));
        if (!seg) continue;
        const [ax, ay] = C.screen(seg[0]); const [bx, by] = C.screen(seg[1]);
        s.lineWidth = Math.max(1, 2 * RADIUS[v] * C.f / ((seg[0][2] + seg[1][2]) / 2));
        s.beginPath(); s.moveTo(ax, ay); s.lineTo(bx, by); s.stroke();
      }
    }
    ctx.save();
    ctx.globalAlpha = 0.16;
    ctx.drawImage(shadowCanvas, 0, 0);
    ctx.restore();
  }

  function shade(rgb, k) {
    return `rgb(${rgb.map((c) => Math.round(Math.max(0, Math.min(255, k >= 1 ? c + (255 - c) * (k - 1) : c * k))))})`;
  }

  function drawFigures(ctx, C, j) {
    const segs = [];
    for (let p = 0; p < 2; p++) {
      const rgb = p ? RGB.b : RGB.a;
      for (const [u, v] of state.run.bones) {
        const seg = clipSegment(C.toCam(J(j, p * NJ + u)), C.toCam(J(j, p * NJ + v)));
        if (!seg) continue;
        const z = (seg[0][2] + seg[1][2]) / 2;
        segs.push({ a: C.screen(seg[0]), b: C.screen(seg[1]), z, r: RADIUS[v] * C.f / z, rgb });
      }
    }
    segs.sort((x, y) => y.z - x.z);
    ctx.lineCap = 'round';
    for (const s of segs) {
      const [ax, ay] = s.a, [bx, by] = s.b;
      let nx = -(by - ay), ny = bx - ax;
      const l = Math.hypot(nx, ny);
      if (l < 1e-6) { nx = 0; ny = -1; } else { nx /= l; ny /= l; }
      if (nx * -0.5 + ny * -0.85 < 0) { nx = -nx; ny = -ny; } // n points towards the light (up left)
      const mx = (ax + bx) / 2, my = (ay + by) / 2;
      const fog = Math.max(0.75, Math.min(1, 1.35 - 0.1 * s.z));
      const gr = ctx.createLinearGradient(mx + nx * s.r, my + ny * s.r, mx - nx * s.r, my - ny * s.r);
      gr.addColorStop(0, shade(s.rgb, 1.45 * fog));
      gr.addColorStop(0.4, shade(s.rgb, 1.0 * fog));
      gr.addColorStop(1, shade(s.rgb, 0.55 * fog));
      ctx.strokeStyle = 'rgba(20,24,30,.45)';
      ctx.lineWidth = 2 * s.r + 2;
      ctx.beginPath(); ctx.moveTo(ax, ay); ctx.lineTo(bx, by); ctx.stroke();
      ctx.strokeStyle = gr;
      ctx.lineWidth = 2 * s.r;
      ctx.beginPath(); ctx.moveTo(ax, ay); ctx.lineTo(bx, by); ctx.stroke();
    }
  }

  function draw() {
    const c = $('view3d');
    const dpr = window.devicePixelRatio || 1;
    const w = Math.max(1, Math.round(c.clientWidth * dpr)), h = Math.max(1, Math.round(c.clientHeight * dpr));
    if (c.width !== w || c.height !== h) { c.width = w; c.height = h; }
    const ctx = c.getContext('2d');
    const bg = ctx.createLinearGradient(0, 0, 0, h);
    bg.addColorStop(0, '#fbfcfd');
    bg.addColorStop(1, '#d9dde3');
    ctx.fillStyle = bg;
    ctx.fillRect(0, 0, w, h);
    const s = current().samples[state.i];
    if (!state.run || !s) {
      ctx.fillStyle = '#66707c';
      ctx.font = `${14 * dpr}px system-ui, sans-serif`;
      ctx.textAlign = 'center';
      ctx.fillText(state.run ? 'no samples in this chain yet' : 'loading\u2026', w / 2, h / 2);
      return;
    }
    const C = camera(w, h);
    drawGround(ctx, C);
    drawShadows(ctx, C, s.joints);
    drawFigures(ctx, C, s.joints);
    state.drawn++;
    document.body.dataset.drawn = String(state.drawn);
  }

  function frame(t) {
    if (state.playing) {
      const e = current();
      const dt = Math.min(0.25, (t - (state.lastT || t)) / 1000);
      state.carry += dt * state.speed;
      const n = Math.floor(state.carry);
      if (n > 0) {
        state.carry -= n;
        if (state.i + n >= e.samples.length - 1) {
          const live = isLive(state.src);
          setIndex(e.samples.length - 1);
          if (!live) setPlaying(false);
        } else {
          setIndex(state.i + n);
        }
      }
    }
    state.lastT = t;
    if (dirty) { dirty = false; draw(); }
    requestAnimationFrame(frame);
  }

  // ---- restarts ---------------------------------------------------------------------------
  const isLive = (src) => !!(state.restart && state.restart.id === src && state.restart.status === 'running');

  function showRestart() {
    const r = state.restart;
    const el = $('restart-status');
    if (!r) { el.textContent = ''; el.dataset.status = 'none'; el.dataset.samples = '0'; return; }
    const info = sourceInfo(r.id);
    const steps = info ? info.steps : '?';
    el.dataset.status = r.status;
    el.dataset.samples = String(r.total);
    el.dataset.id = String(r.id);
    el.textContent = `restart ${String(r.id).padStart(3, '0')}: ${r.total} / ${steps} samples, ${r.status}` +
      (r.error ? ` \u2014 ${r.error}` : '') + (r.dir ? ` \u2014 saved in ${r.dir}` : '');
    $('restart-stop').disabled = r.status !== 'running';
  }

  async function restart() {
    const s = current().samples[state.i];
    if (!s) return;
    const steps = parseInt($('restart-steps').value, 10);
    const q = `src=${state.src}&row=${s.row}` + (steps > 0 ? `&steps=${steps}` : '');
    $('restart').disabled = true;
    try {
      const r = await api(`/api/restart?${q}`, { method: 'POST' });
      state.restart = { id: r.id, status: 'running', total: 0, dir: r.dir };
      chains.delete(key(r.id, 0));
      await loadRun();
      state.follow = true;
      $('follow').checked = true;
      await selectSource(r.id, 0, true);
      showRestart();
      pollRestart(r.id);
    } catch (e) {
      say(`restart: ${e.message}`, true);
    } finally {
      $('restart').disabled = false;
    }
  }

  async function pollRestart(id) {
    const k = key(id, 0);
    if (!chains.has(k)) chains.set(k, { samples: [], total: 0, status: 'running' });
    for (;;) {
      if (!state.restart || state.restart.id !== id) return;
      const entry = chains.get(k);
      let page;
      try {
        page = await api(`/api/restart/${id}/samples?from=${entry.samples.length}`);
      } catch (e) {
        say(`restart ${id}: ${e.message}`, true);
        return;
      }
      appendSamples(entry, page);
      state.restart.status = page.status;
      state.restart.total = page.total;
      state.restart.error = page.error;
      showRestart();
      if (page.status !== 'running' && page.samples.length === 0) break;
      await new Promise((res) => setTimeout(res, page.samples.length ? 150 : 400));
    }
    await loadRun();
    fillChains();
    showRestart();
  }

  async function stopRestart() {
    if (!state.restart) return;
    await api(`/api/restart/${state.restart.id}/stop`, { method: 'POST' }).catch((e) => say(e.message, true));
  }

  // ---- input ------------------------------------------------------------------------------
  function wire() {
    const c = $('view3d');
    let drag = null;
    c.addEventListener('pointerdown', (e) => { drag = [e.clientX, e.clientY]; c.setPointerCapture(e.pointerId); });
    c.addEventListener('pointermove', (e) => {
      if (!drag) return;
      cam.yaw -= (e.clientX - drag[0]) * 0.008;
      cam.pitch = Math.max(0.02, Math.min(1.5, cam.pitch + (e.clientY - drag[1]) * 0.006));
      drag = [e.clientX, e.clientY];
      dirty = true;
    });
    c.addEventListener('pointerup', () => { drag = null; });
    c.addEventListener('wheel', (e) => {
      e.preventDefault();
      cam.dist = Math.max(0.8, Math.min(25, cam.dist * Math.exp(e.deltaY * 0.0012)));
      dirty = true;
    }, { passive: false });
    c.addEventListener('dblclick', () => { placeCamera(); });
    $('play').addEventListener('click', () => {
      if (!state.playing && state.i >= current().samples.length - 1 && !isLive(state.src)) setIndex(0);
      setPlaying(!state.playing);
    });
    $('prev').addEventListener('click', () => { setPlaying(false); setIndex(state.i - 1); });
    $('next').addEventListener('click', () => { setPlaying(false); setIndex(state.i + 1); });
    $('first').addEventListener('click', () => { setPlaying(false); setIndex(0); });
    $('last').addEventListener('click', () => { setPlaying(false); setIndex(current().samples.length - 1); });
    $('scrub').addEventListener('input', (e) => { setIndex(parseInt(e.target.value, 10)); });
    $('speed').addEventListener('change', (e) => { state.speed = parseFloat(e.target.value); });
    $('follow').addEventListener('change', (e) => {
      state.follow = e.target.checked;
      if (state.follow) setIndex(current().samples.length - 1);
    });
    $('source').addEventListener('change', (e) => {
      setPlaying(false);
      selectSource(parseInt(e.target.value, 10), 0).catch((err) => say(err.message, true));
    });
    $('chain').addEventListener('change', (e) => {
      setPlaying(false);
      selectSource(state.src, parseInt(e.target.value, 10)).catch((err) => say(err.message, true));
    });
    $('restart').addEventListener('click', restart);
    $('restart-stop').addEventListener('click', stopRestart);
    window.addEventListener('resize', () => { dirty = true; });
    document.addEventListener('keydown', (e) => {
      if (e.target instanceof HTMLInputElement || e.target instanceof HTMLSelectElement) return;
      if (e.key === ' ') { e.preventDefault(); $('play').click(); }
      else if (e.key === 'ArrowLeft') { setPlaying(false); setIndex(state.i - 1); }
      else if (e.key === 'ArrowRight') { setPlaying(false); setIndex(state.i + 1); }
      else if (e.key === 'Home') { setPlaying(false); setIndex(0); }
      else if (e.key === 'End') { setPlaying(false); setIndex(current().samples.length - 1); }
    });
  }

  // For tests and the curious: the page's state, read-only by convention.
  window.pairliftViewer = { state, cam, chains, current };

  async function main() {
    wire();
    requestAnimationFrame(frame);
    try {
      await loadRun();
      await selectSource(0, 0);
      if (state.run.running) {
        state.restart = { id: state.run.running, status: 'running', total: 0 };
        pollRestart(state.run.running);
      }
      document.body.dataset.ready = '1';
    } catch (e) {
      fatal(`pairlift view cannot show this run: ${e.message}`);
      say('error', true);
    }
  }

  main();
})();
