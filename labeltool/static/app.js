// vsaa wingtip labelling page. Plain JS, no build step, no external resources.
// Pixel convention: integer (u, v) = pixel centre; top-left pixel centre is (0, 0).
// Screen x (CSS px from the crop's left edge) <-> u = x0 + x / mag - 0.5.
"use strict";

(function () {
  const NUDGE_PX = 0.1, NUDGE_FINE_PX = 0.02, NUDGE_COARSE_PX = 1.0;
  const GRAB_RADIUS_CSS = 10;       // a press this close to a tip drags it
  const LOUPE_FACTOR = 3;           // loupe magnification relative to the main view
  const IDLE_CAP_S = 30;            // longest gap between two actions that still counts as work
  const SIDES = ["left", "right"];
  const COLOURS = { left: "#00eeee", right: "#ff88cc", gt: "#ffd84a", auto: "#66ff66" };

  const $ = (id) => document.getElementById(id);
  const view = $("view"), vctx = view.getContext("2d");
  const loupe = $("loupe"), lctx = loupe.getContext("2d");
  const context = $("context"), cctx = context.getContext("2d");

  const st = {
    session: null, frames: [], idx: -1, frame: null, crop: null, img: null,
    label: null, active: "left", drag: null, undo: new Map(),
    spentS: 0, lastTick: 0, lastSavedSpentS: 0, serverHasRow: false,
    pending: 0, queue: new Map(), inFlight: false, failed: 0, lastError: null,
    review: false, reviewData: null, cursor: null, ready: false, saves: 0,
    contrast: 1, cropCanvas: null, centres: new Map(), lastCentre: null,
  };

  // ---------------------------------------------------------------- helpers
  const blankTip = () => ({ u: null, v: null, state: "visible" });
  const blankLabel = () => ({ left: blankTip(), right: blankTip(), done: false, seconds_spent: 0 });
  const placed = (t) => t && t.u !== null && t.v !== null;
  const r4 = (x) => Math.round(x * 1e4) / 1e4;
  const snapshot = () => JSON.stringify({ left: st.label.left, right: st.label.right, done: st.label.done });
  function fmt(x) { return x === null ? "–" : x.toFixed(3); }
  function message(text) { $("message").textContent = text || ""; }

  function tick() {
    const now = performance.now();
    if (st.lastTick) st.spentS += Math.min((now - st.lastTick) / 1000, IDLE_CAP_S);
    st.lastTick = now;
  }

  function toImage(ev) {
    // A mouse reports whole CSS pixels (the pixel's top-left corner): take the centre of that screen
    // pixel, so clicks are unbiased. Pens and touch report fractions, used as they are.
    const cx = Number.isInteger(ev.clientX) ? ev.clientX + 0.5 : ev.clientX;
    const cy = Number.isInteger(ev.clientY) ? ev.clientY + 0.5 : ev.clientY;
    const r = view.getBoundingClientRect();
    const x = (cx - r.left) * (view.width / r.width);
    const y = (cy - r.top) * (view.height / r.height);
    const m = st.crop.magnification;
    return { u: st.crop.x0_px + x / m - 0.5, v: st.crop.y0_px + y / m - 0.5, x, y };
  }
  function toScreen(u, v) {
    const m = st.crop.magnification;
    return { x: (u - st.crop.x0_px + 0.5) * m, y: (v - st.crop.y0_px + 0.5) * m };
  }
  function clampUV(u, v) {
    const W = st.session.width_px, H = st.session.height_px;
    return { u: Math.min(Math.max(u, -0.5), W - 0.5), v: Math.min(Math.max(v, -0.5), H - 0.5) };
  }

  async function api(method, url, body) {
    const opts = { method, headers: {} };
    if (body !== undefined) { opts.headers["Content-Type"] = "application/json"; opts.body = JSON.stringify(body); }
    const res = await fetch(url, opts);
    let data = null;
    try { data = await res.json(); } catch (e) { data = { ok: false, error: res.statusText }; }
    if (!res.ok) throw new Error(data && data.error ? data.error : `${res.status} ${res.statusText}`);
    return data;
  }

  // ---------------------------------------------------------------- saving
  function setSaveStatus(state, text) {
    const el = $("save-status");
    el.dataset.state = state; el.textContent = text;
    document.body.dataset.pending = String(st.pending);
  }

  // Every change is sent at once. While a PUT is in flight, newer changes of a frame replace each
  // other in a queue (only the latest state of each frame matters), so fast key repeat never piles up.
  function payloadOf(label) {
    const tip = (t) => ({ u: t.u === null ? null : r4(t.u), v: t.v === null ? null : r4(t.v), state: t.state });
    return { left: tip(label.left), right: tip(label.right), done: label.done,
             seconds_spent: Math.round(st.spentS * 100) / 100 };
  }

  function save() {
    tick();
    st.lastSavedSpentS = st.spentS;
    st.queue.set(st.frame, payloadOf(st.label));
    st.pending = st.queue.size + (st.inFlight ? 1 : 0);
    setSaveStatus("saving", "saving…");
    pump();
    updatePanel();
  }

  async function pump() {
    if (st.inFlight) return;
    while (st.queue.size) {
      const [frame, payload] = st.queue.entries().next().value;
      st.queue.delete(frame);
      st.inFlight = true;
      try {
        const data = await api("PUT", `/api/labels/${frame}`, payload);
        st.saves += 1;
        if (frame === st.frame) st.serverHasRow = true;
        const f = st.frames.find((x) => x.frame === frame);
        if (f) { f.done = data.label.done; f.seconds_spent = data.label.seconds_spent;
                 f.labelled = placed(data.label.left) || placed(data.label.right); }
      } catch (err) {
        st.lastError = String(err.message || err);
        st.failed += 1;
        message(`frame ${frame}: not saved: ${st.lastError}`);
        if (frame === st.frame && !st.queue.has(frame)) {  // put the page back in line with the file
          try { const d = await api("GET", `/api/labels/${frame}`); if (frame === st.frame) { st.label = d.label ? fromServer(d.label) : blankLabel(); draw(); } } catch (e) { /* shown above */ }
        }
      } finally {
        st.inFlight = false;
      }
      st.pending = st.queue.size;
      updatePanel();
    }
    st.pending = 0;
    if (st.lastError && st.failed) setSaveStatus("error", `NOT saved: ${st.lastError}`);
    else setSaveStatus("saved", `saved ${new Date().toLocaleTimeString()}`);
    st.failed = 0; st.lastError = null;
    updatePanel();
  }

  function change(fn) {  // every edit: remember for undo, apply, save at once
    if (st.review) { message("review mode is read-only: press V to go back to labelling"); return; }
    pushUndo();
    fn();
    draw(); save();
  }
  function pushUndo() {
    if (!st.undo.has(st.frame)) st.undo.set(st.frame, []);
    st.undo.get(st.frame).push(snapshot());
  }
  function undo() {
    const stack = st.undo.get(st.frame);
    if (st.review || !stack || !stack.length) { message("nothing to undo on this frame"); return; }
    const prev = JSON.parse(stack.pop());
    st.label.left = prev.left; st.label.right = prev.right; st.label.done = prev.done;
    draw(); save();
  }

  // ---------------------------------------------------------------- loading
  function fromServer(l) {
    return { left: { u: l.left.u, v: l.left.v, state: l.left.state },
             right: { u: l.right.u, v: l.right.v, state: l.right.state },
             done: l.done, seconds_spent: l.seconds_spent };
  }

  async function loadFrame(idx) {
    if (idx < 0 || idx >= st.frames.length) return;
    if (st.label && st.serverHasRow && st.spentS - st.lastSavedSpentS >= 1 && !st.review) save();  // keep the time
    st.ready = false; document.body.dataset.ready = "0";
    const frame = st.frames[idx].frame;
    // the crop is never placed by the ground truth: the annotator's own click in the overview on this
    // frame, else the server's detection, else the last click (the intruder moves little between frames)
    let data = await api("GET", centreUrl(frame, st.centres.get(frame)));
    if (!st.centres.has(frame) && data.crop.source === "image_centre" && st.lastCentre)
      data = await api("GET", centreUrl(frame, st.lastCentre));
    const img = new Image();
    img.src = data.image;
    await img.decode();
    st.idx = idx; st.frame = frame; st.crop = data.crop; st.img = img;
    st.label = data.label ? fromServer(data.label) : blankLabel();
    st.serverHasRow = !!data.label;
    st.spentS = st.label.seconds_spent || 0; st.lastSavedSpentS = st.spentS; st.lastTick = performance.now();
    st.active = !placed(st.label.left) ? "left" : (!placed(st.label.right) ? "right" : "left");
    st.reviewData = null;
    layoutCrop();
    if (st.review) await loadReview();
    message("");
    draw(); updatePanel();
    document.body.dataset.frame = String(frame);
    st.ready = true; document.body.dataset.ready = "1";
    view.focus();
  }

  function centreUrl(frame, c) {
    return c ? `/api/frame/${frame}?u=${c.u.toFixed(2)}&v=${c.v.toFixed(2)}` : `/api/frame/${frame}`;
  }

  function layoutCrop() {
    buildCrop();
    view.width = st.crop.width_px * st.crop.magnification;
    view.height = st.crop.height_px * st.crop.magnification;
    $("view-wrap").style.width = view.width + "px"; $("view-wrap").style.height = view.height + "px";
    const hint = st.crop.source === "image_centre" ? " — click the intruder in the whole-frame view to centre the crop" : "";
    $("crop-info").textContent = `crop u ${st.crop.x0_px}…${st.crop.x0_px + st.crop.width_px - 1}, ` +
      `v ${st.crop.y0_px}…${st.crop.y0_px + st.crop.height_px - 1} at ${st.crop.magnification}x ` +
      `(click resolution ${(1 / st.crop.magnification).toFixed(3)} px; centred by ${st.crop.source})` + hint;
    document.body.dataset.cropSource = st.crop.source;
  }

  // a click in the whole-frame view centres the crop there (the annotator finds the intruder, not the tool)
  context.addEventListener("click", async (ev) => {
    if (!st.ready || !st.session || st.navigating) return;
    const r = context.getBoundingClientRect();
    const W = st.session.width_px, H = st.session.height_px;
    const s = Math.min(context.width / W, context.height / H);
    const u = (ev.clientX - r.left) * (context.width / r.width) / s - 0.5;
    const v = (ev.clientY - r.top) * (context.height / r.height) / s - 0.5;
    if (u < -0.5 || v < -0.5 || u >= W - 0.5 || v >= H - 0.5) return;
    const c = { u, v };
    st.ready = false; document.body.dataset.ready = "0";
    try {
      const data = await api("GET", centreUrl(st.frame, c));
      st.centres.set(st.frame, c); st.lastCentre = c;
      st.crop = data.crop;
      layoutCrop(); draw(); updatePanel();
    } catch (err) { message(`cannot centre the crop: ${err.message || err}`); }
    st.ready = true; document.body.dataset.ready = "1";
    view.focus();
  });

  async function loadReview() {
    st.reviewData = null;
    try { st.reviewData = await api("GET", `/api/review/${st.frame}`); }
    catch (err) { message(String(err.message || err)); }
  }

  // Navigation is queued: keys pressed while a frame loads move the target, and the page loads
  // frames until it shows the latest target.
  async function navigate() {
    if (st.navigating) return;
    st.navigating = true;
    try {
      while (st.wantIdx !== st.idx) await loadFrame(st.wantIdx);
    } catch (err) { message(`cannot load frame: ${err.message || err}`); st.wantIdx = st.idx; }
    finally { st.navigating = false; }
  }
  const targetIdx = () => (st.wantIdx === undefined || st.wantIdx === null ? st.idx : st.wantIdx);
  function goto(idx) {
    if (st.drag) return;
    st.wantIdx = Math.min(Math.max(idx, 0), st.frames.length - 1);
    navigate();
  }
  function nextUnlabelled() {
    const n = st.frames.length, from = targetIdx();
    for (let k = 1; k <= n; k++) {
      const j = (from + k) % n;
      if (!st.frames[j].done) { goto(j); return; }
    }
    message("every frame is done");
  }

  // ---------------------------------------------------------------- contrast
  // The crop is copied into a small canvas; with contrast on, its levels are stretched between the
  // 1st and 99th percentile of the crop's luminance (levels 0 off, 1 stretch, 2 strong stretch).
  const CONTRAST_NAMES = ["off", "stretch", "strong"];
  function buildCrop() {
    const c = st.crop, cv = document.createElement("canvas");
    cv.width = c.width_px; cv.height = c.height_px;
    const g = cv.getContext("2d", { willReadFrequently: true });
    g.drawImage(st.img, c.x0_px, c.y0_px, c.width_px, c.height_px, 0, 0, c.width_px, c.height_px);
    if (st.contrast > 0) {  // per-channel auto levels (a neutral sky), gain capped to limit noise
      const im = g.getImageData(0, 0, cv.width, cv.height), d = im.data, n = d.length / 4;
      const q = st.contrast === 1 ? 0.01 : 0.002, minRange = st.contrast === 1 ? 48 : 16;
      for (let k = 0; k < 3; k++) {
        const ch = new Float32Array(n);
        for (let i = 0; i < n; i++) ch[i] = d[4 * i + k];
        ch.sort();
        let lo = ch[Math.floor(q * (n - 1))], hi = ch[Math.ceil((1 - q) * (n - 1))];
        if (hi - lo < minRange) { const mid = (hi + lo) / 2; lo = mid - minRange / 2; hi = mid + minRange / 2; }
        const gain = 255 / (hi - lo);
        for (let i = 0; i < n; i++) d[4 * i + k] = (d[4 * i + k] - lo) * gain;
      }
      g.putImageData(im, 0, 0);
    }
    st.cropCanvas = cv;
  }
  function cycleContrast() {
    st.contrast = (st.contrast + 1) % CONTRAST_NAMES.length;
    buildCrop(); draw(); updatePanel();
  }

  // ---------------------------------------------------------------- drawing
  function drawMarker(ctx, x, y, colour, text, big) {
    const g = big ? 4 : 3, L = big ? 22 : 12;
    ctx.save();
    ctx.strokeStyle = "rgba(0,0,0,0.7)"; ctx.lineWidth = 3;
    for (const pass of [0, 1]) {
      if (pass) { ctx.strokeStyle = colour; ctx.lineWidth = 1; }
      ctx.beginPath();
      ctx.moveTo(x - L, y); ctx.lineTo(x - g, y); ctx.moveTo(x + g, y); ctx.lineTo(x + L, y);
      ctx.moveTo(x, y - L); ctx.lineTo(x, y - g); ctx.moveTo(x, y + g); ctx.lineTo(x, y + L);
      ctx.stroke();
    }
    if (text) { ctx.fillStyle = colour; ctx.font = "bold 12px sans-serif"; ctx.fillText(text, x + 5, y - 5); }
    ctx.restore();
  }
  function drawX(ctx, x, y, colour, text) {
    ctx.save(); ctx.strokeStyle = colour; ctx.lineWidth = 1.5; ctx.beginPath();
    ctx.moveTo(x - 6, y - 6); ctx.lineTo(x + 6, y + 6); ctx.moveTo(x + 6, y - 6); ctx.lineTo(x - 6, y + 6);
    ctx.stroke(); if (text) { ctx.fillStyle = colour; ctx.font = "11px sans-serif"; ctx.fillText(text, x + 7, y + 12); }
    ctx.restore();
  }

  function draw() {
    if (!st.img) return;
    const c = st.crop;
    vctx.imageSmoothingEnabled = false;
    vctx.clearRect(0, 0, view.width, view.height);
    vctx.drawImage(st.cropCanvas, 0, 0, c.width_px, c.height_px, 0, 0, view.width, view.height);
    for (const side of SIDES) {
      const t = st.label[side];
      if (placed(t)) {
        const p = toScreen(t.u, t.v);
        drawMarker(vctx, p.x, p.y, COLOURS[side], (side === "left" ? "L" : "R") + (t.state === "hidden" ? "?" : ""), side === st.active);
      }
    }
    if (st.review && st.reviewData) {
      const gt = st.reviewData.groundtruth;
      if (gt) for (const side of SIDES) { const p = toScreen(gt[side].u, gt[side].v); drawX(vctx, p.x, p.y, COLOURS.gt, "gt " + side[0].toUpperCase()); }
      for (const a of st.reviewData.automatic || []) for (const side of SIDES) {
        if (placed(a[side])) { const p = toScreen(a[side].u, a[side].v); drawX(vctx, p.x, p.y, COLOURS.auto, a.source); }
      }
    }
    drawContext(); drawLoupe();
  }

  function drawContext() {
    const W = st.session.width_px, H = st.session.height_px;
    const s = Math.min(context.width / W, context.height / H);
    cctx.clearRect(0, 0, context.width, context.height);
    cctx.imageSmoothingEnabled = true;
    cctx.drawImage(st.img, 0, 0, W * s, H * s);
    cctx.strokeStyle = "#ff4"; cctx.lineWidth = 1;
    cctx.strokeRect(st.crop.x0_px * s - 1, st.crop.y0_px * s - 1, st.crop.width_px * s + 2, st.crop.height_px * s + 2);
  }

  function drawLoupe() {
    if (!st.cursor) { loupe.style.display = "none"; return; }
    const { u, v, x, y } = st.cursor;
    const L = st.crop.magnification * LOUPE_FACTOR, half = loupe.width / 2;
    lctx.imageSmoothingEnabled = false;
    lctx.fillStyle = "#000"; lctx.fillRect(0, 0, loupe.width, loupe.height);
    // image edge coordinates e = u + 0.5; the loupe's centre is the cursor
    lctx.drawImage(st.cropCanvas, u + 0.5 - st.crop.x0_px - half / L, v + 0.5 - st.crop.y0_px - half / L,
                   loupe.width / L, loupe.height / L, 0, 0, loupe.width, loupe.height);
    for (const side of SIDES) {
      const t = st.label[side];
      if (placed(t)) drawMarker(lctx, half + (t.u - u) * L, half + (t.v - v) * L, COLOURS[side], "", false);
    }
    lctx.strokeStyle = "rgba(255,255,255,0.8)"; lctx.lineWidth = 1; lctx.beginPath();
    lctx.moveTo(half, half - 10); lctx.lineTo(half, half - 3); lctx.moveTo(half, half + 3); lctx.lineTo(half, half + 10);
    lctx.moveTo(half - 10, half); lctx.lineTo(half - 3, half); lctx.moveTo(half + 3, half); lctx.lineTo(half + 10, half);
    lctx.stroke();
    let lx = x + 24, ly = y + 24;
    if (lx + loupe.width > view.width) lx = x - 24 - loupe.width;
    if (ly + loupe.height > view.height) ly = y - 24 - loupe.height;
    loupe.style.left = lx + "px"; loupe.style.top = ly + "px"; loupe.style.display = "block";
  }

  function updatePanel() {
    if (!st.label) return;
    for (const side of SIDES) {
      const t = st.label[side];
      $(`${side}-coords`).textContent = placed(t) ? `u ${fmt(t.u)}  v ${fmt(t.v)}` : "not placed";
      $(`${side}-state`).textContent = t.state.replace(/_/g, " ");
      $(`tip-${side}`).classList.toggle("active", st.active === side);
    }
    const t = st.label[st.active];
    $("btn-hidden").classList.toggle("on", t.state === "hidden");
    $("btn-out").classList.toggle("on", t.state === "out_of_frame");
    $("btn-done").classList.toggle("on", st.label.done);
    $("btn-done").textContent = st.label.done ? "done ✓" : "done";
    const done = st.frames.filter((f) => f.done);
    const prog = $("progress");
    prog.dataset.done = String(done.length); prog.dataset.total = String(st.frames.length);
    prog.textContent = `${done.length} / ${st.frames.length} done`;
    const mean = done.length ? done.reduce((a, f) => a + (f.seconds_spent || 0), 0) / done.length : 0;
    $("timing").textContent = `this frame ${st.spentS.toFixed(1)} s · ${done.length ? mean.toFixed(1) + " s/frame" : "– s/frame"}`;
    $("frame-name").textContent = `frame ${st.frame} (${st.idx + 1} of ${st.frames.length})${st.label.done ? " ✓" : ""}`;
    document.body.dataset.done = String(st.label.done);
    $("btn-contrast").textContent = `contrast: ${CONTRAST_NAMES[st.contrast]}`;
    const ri = $("review-info");
    if (st.review && st.reviewData && st.reviewData.groundtruth) {
      const gt = st.reviewData.groundtruth, lines = [];
      for (const side of SIDES) lines.push(`gt ${side.padEnd(5)} u ${gt[side].u.toFixed(3)} v ${gt[side].v.toFixed(3)}`);
      const a = st.label.left, b = st.label.right;
      if (placed(a) && placed(b)) {  // the pair is unordered: match by the smaller total distance
        const d = (p, q) => Math.hypot(p.u - q.u, p.v - q.v);
        const same = d(a, gt.left) + d(b, gt.right), swap = d(a, gt.right) + d(b, gt.left);
        const [el, er] = same <= swap ? [d(a, gt.left), d(b, gt.right)] : [d(b, gt.left), d(a, gt.right)];
        lines.push(`your error: ${el.toFixed(3)} px / ${er.toFixed(3)} px${swap < same ? " (tips swapped)" : ""}`);
      }
      ri.textContent = lines.join("\n");
    } else ri.textContent = st.review ? "review: frame not done, nothing shown" : "";
  }

  // ---------------------------------------------------------------- input
  function nearestTip(x, y) {
    let best = null, bestD = GRAB_RADIUS_CSS;
    for (const side of SIDES) {
      const t = st.label[side];
      if (!placed(t)) continue;
      const p = toScreen(t.u, t.v), d = Math.hypot(p.x - x, p.y - y);
      if (d <= bestD) { best = side; bestD = d; }
    }
    return best;
  }

  view.addEventListener("pointerdown", (ev) => {
    if (ev.button !== 0 || !st.ready) return;
    view.focus(); ev.preventDefault(); tick();
    if (st.review) { message("review mode is read-only: press V to go back to labelling"); return; }
    const p = toImage(ev);
    const grab = nearestTip(p.x, p.y);
    pushUndo();
    if (grab) {
      st.active = grab;
      st.drag = { side: grab, moved: false, placed: false, du: st.label[grab].u - p.u, dv: st.label[grab].v - p.v };
    } else {
      const t = st.label[st.active], q = clampUV(p.u, p.v);
      t.u = q.u; t.v = q.v;
      if (t.state === "out_of_frame") t.state = "visible";
      st.drag = { side: st.active, moved: true, placed: true, du: 0, dv: 0 };
    }
    try { view.setPointerCapture(ev.pointerId); } catch (e) { /* synthetic events */ }
    draw(); updatePanel();
  });
  view.addEventListener("pointermove", (ev) => {
    if (!st.ready) return;
    const p = toImage(ev);
    st.cursor = p;
    if (st.drag) {
      const t = st.label[st.drag.side], q = clampUV(p.u + st.drag.du, p.v + st.drag.dv);
      if (Math.abs(q.u - t.u) > 1e-9 || Math.abs(q.v - t.v) > 1e-9) { t.u = q.u; t.v = q.v; st.drag.moved = true; }
      draw(); updatePanel();
    } else drawLoupe();
  });
  function endDrag() {
    const d = st.drag;
    if (!d) return;
    st.drag = null;
    if (!d.moved) { st.undo.get(st.frame).pop(); draw(); updatePanel(); return; }
    if (d.placed && d.side === "left" && !placed(st.label.right)) st.active = "right";
    draw(); save();
  }
  view.addEventListener("pointerup", endDrag);
  view.addEventListener("pointercancel", endDrag);
  view.addEventListener("pointerleave", () => { if (!st.drag) { st.cursor = null; drawLoupe(); } });

  function nudge(du, dv) {
    const t = st.label[st.active];
    if (!placed(t)) { message(`place the ${st.active} tip first`); return; }
    change(() => { const q = clampUV(t.u + du, t.v + dv); t.u = q.u; t.v = q.v; });
  }
  function toggleState(state) {
    const t = st.label[st.active];
    change(() => {
      if (t.state === state) t.state = "visible";
      else { t.state = state; if (state === "out_of_frame") { t.u = null; t.v = null; } }
    });
  }
  function toggleDone(goNext) {
    if (st.review) { message("review mode is read-only"); return; }
    const target = goNext ? true : !st.label.done;
    if (st.label.done !== target) change(() => { st.label.done = target; });
    const f = st.frames[st.idx]; f.done = target;
    updatePanel();
    if (goNext) nextUnlabelled();
  }
  async function toggleReview() {
    st.review = !st.review;
    $("review-toggle").checked = st.review;
    if (st.review) await loadReview(); else st.reviewData = null;
    draw(); updatePanel();
  }
  function select(side) { st.active = side; draw(); updatePanel(); }

  document.addEventListener("keydown", (ev) => {
    if (ev.metaKey || ev.ctrlKey && ev.key !== "z" && ev.key !== "Z") return;
    const k = ev.key;
    if (!st.frames.length) return;
    // navigation works while a frame is loading; editing waits for it
    if (k === "n" || k === "N" || k === "PageDown") { goto(targetIdx() + 1); ev.preventDefault(); return; }
    if (k === "p" || k === "P" || k === "PageUp") { goto(targetIdx() - 1); ev.preventDefault(); return; }
    if (k === "u" || k === "U") { nextUnlabelled(); ev.preventDefault(); return; }
    if (!st.ready || st.navigating) return;
    tick();
    const step = ev.shiftKey ? NUDGE_FINE_PX : (ev.altKey ? NUDGE_COARSE_PX : NUDGE_PX);
    let handled = true;
    if (k === "ArrowLeft") nudge(-step, 0);
    else if (k === "ArrowRight") nudge(step, 0);
    else if (k === "ArrowUp") nudge(0, -step);
    else if (k === "ArrowDown") nudge(0, step);
    else if ((k === "z" || k === "Z") && !ev.altKey) undo();
    else if (k === "1" || k === "l" || k === "L") select("left");
    else if (k === "2" || k === "r" || k === "R") select("right");
    else if (k === "Tab") select(st.active === "left" ? "right" : "left");
    else if (k === "h" || k === "H") toggleState("hidden");
    else if (k === "o" || k === "O") toggleState("out_of_frame");
    else if (k === "Delete" || k === "Backspace") change(() => { st.label[st.active] = blankTip(); });
    else if (k === "d" || k === "D") toggleDone(false);
    else if (k === "Enter") toggleDone(true);
    else if (k === "v" || k === "V") toggleReview();
    else if (k === "c" || k === "C") cycleContrast();
    else handled = false;
    if (handled) ev.preventDefault();
  });

  // Buttons never take the keyboard focus (Enter on a focused button would act twice).
  for (const b of document.querySelectorAll("button")) {
    b.tabIndex = -1;
    b.addEventListener("mousedown", (ev) => ev.preventDefault());
  }
  for (const b of document.querySelectorAll("button.select")) b.addEventListener("click", () => select(b.dataset.side));
  $("btn-hidden").addEventListener("click", () => toggleState("hidden"));
  $("btn-out").addEventListener("click", () => toggleState("out_of_frame"));
  $("btn-clear").addEventListener("click", () => change(() => { st.label[st.active] = blankTip(); }));
  $("btn-undo").addEventListener("click", undo);
  $("btn-prev").addEventListener("click", () => goto(targetIdx() - 1));
  $("btn-next").addEventListener("click", () => goto(targetIdx() + 1));
  $("btn-next-unlabelled").addEventListener("click", nextUnlabelled);
  $("btn-done").addEventListener("click", () => toggleDone(false));
  $("btn-contrast").addEventListener("click", cycleContrast);
  $("review-toggle").addEventListener("change", (ev) => { if (ev.target.checked !== st.review) toggleReview(); });
  window.addEventListener("beforeunload", (ev) => { if (st.pending > 0) { ev.preventDefault(); ev.returnValue = ""; } });

  // ---------------------------------------------------------------- start
  async function start() {
    try {
      st.session = await api("GET", "/api/session");
      st.frames = st.session.frames;
      $("who").textContent = `${st.session.annotator} · ${st.session.dataset} (${st.session.width_px}x${st.session.height_px})`;
      if (!st.frames.length) { message("this dataset has no frames"); return; }
      const idx = Math.max(0, st.frames.findIndex((f) => f.frame === st.session.resume_frame));
      st.wantIdx = idx;
      await loadFrame(idx);
    } catch (err) { message(`cannot start: ${err.message || err}`); }
  }

  // test and debugging hook (read-only view of the state)
  window.labeltool = {
    state: st,
    idle: () => st.ready && !st.navigating && st.pending === 0,
    toScreen: (u, v) => toScreen(u, v),
    crop: () => st.crop,
    // screen point of image pixel (u, v) in the whole-frame view (tests click it like a person)
    contextPoint: (u, v) => {
      const r = context.getBoundingClientRect(), W = st.session.width_px, H = st.session.height_px;
      const s = Math.min(context.width / W, context.height / H);
      return { x: r.left + (u + 0.5) * s * (r.width / context.width), y: r.top + (v + 0.5) * s * (r.height / context.height) };
    },
  };
  start();
})();
