// vrbopt player: plays a solved show embedded in this page (plain WebGL, no network).
// Data (see vrbopt/outputs/player.py): frame times t (float64), positions q (int16, origin +
// (q + 32768) * step, metres, z up), the VRB's origin and axes (float32), and two series per frame.
"use strict";
(function () {
 try {
  const D = JSON.parse(document.getElementById("vrb-data").textContent);
  const M = D.meta;
  const raw = (b64) => { const s = atob(b64); const u = new Uint8Array(s.length); for (let i = 0; i < s.length; i++) u[i] = s.charCodeAt(i); return u.buffer; };
  const T = new Float64Array(raw(D.t)), Q = new Int16Array(raw(D.q)), VRB = new Float32Array(raw(D.vrb));
  const SEP = new Float32Array(raw(D.sep)), ACT = new Float32Array(raw(D.act));
  const N = M.names.length, F = M.frames, O = M.origin_m, S = M.step_m;
  const T0 = T[0], T1 = T[F - 1];
  const A = M.clearance_m, C = M.clearance_vertical_m;
  const COL = new Float32Array(N * 3);
  M.colors.forEach((c, i) => { COL[3 * i] = c[0] / 255; COL[3 * i + 1] = c[1] / 255; COL[3 * i + 2] = c[2] / 255; });
  const $ = (id) => document.getElementById(id);

  // ---- state
  const st = { t: T0, playing: false, speed: 1, selected: [], shape: -1, dirty: true, frames: 0, last: 0 };
  const P = new Float32Array(N * 3);  // positions at st.t
  const lo = [O[0], O[1], O[2]], hi = [0, 1, 2].map((a) => O[a] + 65535 * S[a]);
  const extent = Math.max(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2], 1);

  function frameAt(t) {  // largest f with T[f] <= t
    let a = 0, b = F - 1;
    if (t <= T[0]) return 0;
    if (t >= T[b]) return b;
    while (b - a > 1) { const m = (a + b) >> 1; if (T[m] <= t) a = m; else b = m; }
    return a;
  }
  function interpolate(t) {
    const f = frameAt(t), g = Math.min(f + 1, F - 1);
    const w = g === f ? 0 : (t - T[f]) / (T[g] - T[f]);
    const a = f * N * 3, b = g * N * 3;
    for (let k = 0; k < N * 3; k++) {
      const ax = k % 3;
      P[k] = O[ax] + ((1 - w) * (Q[a + k] + 32768) + w * (Q[b + k] + 32768)) * S[ax];
    }
    return f;
  }

  // ---- WebGL
  const canvas = $("gl"), overlay = $("overlay"), ctx = overlay.getContext("2d");
  // no multisampling: without a GPU (SwiftShader) it costs half the frame rate; the dots' edges
  // are smoothed in their shader instead
  const gl = canvas.getContext("webgl", { antialias: false });
  if (!gl) throw new Error("this page needs WebGL, and the browser gives none");
  function program(vs, fs) {
    const p = gl.createProgram();
    for (const [type, src] of [[gl.VERTEX_SHADER, vs], [gl.FRAGMENT_SHADER, fs]]) {
      const s = gl.createShader(type); gl.shaderSource(s, src); gl.compileShader(s);
      if (!gl.getShaderParameter(s, gl.COMPILE_STATUS)) throw new Error(gl.getShaderInfoLog(s));
      gl.attachShader(p, s);
    }
    gl.linkProgram(p);
    if (!gl.getProgramParameter(p, gl.LINK_STATUS)) throw new Error(gl.getProgramInfoLog(p));
    return p;
  }
  const dots = program(
    "attribute vec3 p; attribute vec3 col; uniform mat4 mvp; uniform float size; varying vec3 vc; varying float ps;" +
    "void main(){ gl_Position = mvp * vec4(p, 1.0); gl_PointSize = size; ps = size; vc = col; }",
    "precision mediump float; varying vec3 vc; varying float ps;" +
    "void main(){ float r = 2.0 * length(gl_PointCoord - 0.5); float a = 1.0 - smoothstep(1.0 - 2.0 / ps, 1.0, r);" +
    " if (a <= 0.0) discard; gl_FragColor = vec4(vc, a); }");
  const lines = program(
    "attribute vec3 p; attribute vec4 col; uniform mat4 mvp; varying vec4 vc;" +
    "void main(){ gl_Position = mvp * vec4(p, 1.0); vc = col; }",
    "precision mediump float; varying vec4 vc; void main(){ gl_FragColor = vc; }");
  const dl = { p: gl.getAttribLocation(dots, "p"), col: gl.getAttribLocation(dots, "col") }, du = { mvp: gl.getUniformLocation(dots, "mvp"), size: gl.getUniformLocation(dots, "size") };
  const ll = { p: gl.getAttribLocation(lines, "p"), col: gl.getAttribLocation(lines, "col") }, lu = { mvp: gl.getUniformLocation(lines, "mvp") };
  const posBuf = gl.createBuffer(), colBuf = gl.createBuffer(), selBuf = gl.createBuffer(), selCol = gl.createBuffer();
  const gridBuf = gl.createBuffer(), dynBuf = gl.createBuffer();
  gl.bindBuffer(gl.ARRAY_BUFFER, colBuf); gl.bufferData(gl.ARRAY_BUFFER, COL, gl.STATIC_DRAW);
  const dotSize = N <= 30 ? 10 : N <= 300 ? 7 : N <= 3000 ? 4 : 2.5;

  // ground grid at z = 0, metres marked
  const nice = [0.1, 0.25, 0.5, 1, 2, 5, 10, 20, 50, 100, 200, 500];
  const span = Math.max(hi[0] - lo[0], hi[1] - lo[1], 1) * 1.2;
  const step = nice.find((s) => span / s <= 24) || 1000;
  const gx0 = Math.floor((lo[0] - 0.1 * span) / step) * step, gx1 = Math.ceil((hi[0] + 0.1 * span) / step) * step;
  const gy0 = Math.floor((lo[1] - 0.1 * span) / step) * step, gy1 = Math.ceil((hi[1] + 0.1 * span) / step) * step;
  const grid = [];
  const gridLine = (x0, y0, x1, y1, a) => grid.push(x0, y0, 0, 0.55, 0.6, 0.65, a, x1, y1, 0, 0.55, 0.6, 0.65, a);
  for (let x = gx0; x <= gx1 + 1e-9; x += step) gridLine(x, gy0, x, gy1, Math.abs(x) < 1e-9 ? 0.7 : 0.3);
  for (let y = gy0; y <= gy1 + 1e-9; y += step) gridLine(gx0, y, gx1, y, Math.abs(y) < 1e-9 ? 0.7 : 0.3);
  gl.bindBuffer(gl.ARRAY_BUFFER, gridBuf); gl.bufferData(gl.ARRAY_BUFFER, new Float32Array(grid), gl.STATIC_DRAW);
  const gridCount = grid.length / 7;

  // ---- camera (z up): orbit about target
  const cam = { target: [(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, (lo[2] + hi[2]) / 2], dist: 1.35 * extent + 0.5, az: -0.95, el: 0.5, fov: 0.8 };
  let MVP = new Float32Array(16), W = 1, H = 1;
  function eye() {
    const c = Math.cos(cam.el);
    return [cam.target[0] + cam.dist * c * Math.cos(cam.az), cam.target[1] + cam.dist * c * Math.sin(cam.az), cam.target[2] + cam.dist * Math.sin(cam.el)];
  }
  function basis() {  // camera right, up, back (unit vectors)
    const e = eye(), b = [0, 1, 2].map((i) => e[i] - cam.target[i]), n = Math.hypot(...b);
    const z = b.map((v) => v / n), r = [-z[1], z[0], 0], rn = Math.hypot(...r) || 1;
    const x = r.map((v) => v / rn), y = [z[1] * x[2] - z[2] * x[1], z[2] * x[0] - z[0] * x[2], z[0] * x[1] - z[1] * x[0]];
    return [x, y, z, e];
  }
  function updateMatrix() {
    const [x, y, z, e] = basis();
    const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    const view = [x[0], y[0], z[0], 0, x[1], y[1], z[1], 0, x[2], y[2], z[2], 0, -dot(x, e), -dot(y, e), -dot(z, e), 1];
    const near = cam.dist * 0.01, far = cam.dist * 20 + extent * 4, f = 1 / Math.tan(cam.fov / 2), asp = W / H;
    const proj = [f / asp, 0, 0, 0, 0, f, 0, 0, 0, 0, (far + near) / (near - far), -1, 0, 0, 2 * far * near / (near - far), 0];
    for (let c = 0; c < 4; c++) for (let r = 0; r < 4; r++) {
      let s = 0; for (let k = 0; k < 4; k++) s += proj[k * 4 + r] * view[c * 4 + k]; MVP[c * 4 + r] = s;
    }
  }
  function toScreen(x, y, z) {  // CSS pixels; w <= 0: behind the camera
    const m = MVP, w = m[3] * x + m[7] * y + m[11] * z + m[15];
    const px = (m[0] * x + m[4] * y + m[8] * z + m[12]) / w, py = (m[1] * x + m[5] * y + m[9] * z + m[13]) / w;
    return [(px + 1) / 2 * W, (1 - py) / 2 * H, w];
  }
  function resize() {
    const dpr = window.devicePixelRatio || 1;
    W = Math.max(1, canvas.clientWidth); H = Math.max(1, canvas.clientHeight);
    for (const c of [canvas, overlay]) { c.width = Math.round(W * dpr); c.height = Math.round(H * dpr); }
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    for (const c of [$("timeline"), $("sepplot"), $("actplot")]) { c.width = Math.round(c.clientWidth * dpr); c.height = Math.round(c.clientHeight * dpr); c.getContext("2d").setTransform(dpr, 0, 0, dpr, 0, 0); }
    st.view = null; drawBar(); st.dirty = true;
  }

  // ---- dynamic lines: close pairs, trails, the VRB's axes, a clearance shape
  let dyn = new Float32Array(7 * 2 * 4096), dynN = 0;
  function seg(x0, y0, z0, x1, y1, z1, r, g, b, a) {
    if ((dynN + 2) * 7 > dyn.length) { const d = new Float32Array(dyn.length * 2); d.set(dyn); dyn = d; }
    const o = dynN * 7, v = dyn;
    v[o] = x0; v[o + 1] = y0; v[o + 2] = z0; v[o + 3] = r; v[o + 4] = g; v[o + 5] = b; v[o + 6] = a;
    v[o + 7] = x1; v[o + 8] = y1; v[o + 9] = z1; v[o + 10] = r; v[o + 11] = g; v[o + 12] = b; v[o + 13] = a;
    dynN += 2;
  }
  // close pairs: a spatial hash of cells of the largest pair reach (1.5x), as linked lists in
  // typed arrays (no allocation per frame); a bucket shared by two cells is told apart by the cell
  const pairReach = 1.5 * 2 * Math.max(...A, ...C);
  let closePairs = 0, closest = Infinity;
  const BUCKETS = 1 << Math.max(4, Math.ceil(Math.log2(2 * N))), head = new Int32Array(BUCKETS), next = new Int32Array(N);
  const cell = new Int32Array(N * 3);
  const bucket = (a, b, c) => ((Math.imul(a, 73856093) ^ Math.imul(b, 19349663) ^ Math.imul(c, 83492791)) >>> 0) & (BUCKETS - 1);
  function pairs() {
    const h = pairReach, draw = $("pairs").checked;
    head.fill(-1);
    for (let i = 0; i < N; i++) {
      const a = Math.floor(P[3 * i] / h), b = Math.floor(P[3 * i + 1] / h), c = Math.floor(P[3 * i + 2] / h);
      cell[3 * i] = a; cell[3 * i + 1] = b; cell[3 * i + 2] = c;
      const k = bucket(a, b, c); next[i] = head[k]; head[k] = i;
    }
    closePairs = 0; closest = Infinity;
    for (let i = 0; i < N; i++) {
      const ci = cell[3 * i], cj = cell[3 * i + 1], ck = cell[3 * i + 2];
      const xi = P[3 * i], yi = P[3 * i + 1], zi = P[3 * i + 2];
      for (let da = -1; da <= 1; da++) for (let db = -1; db <= 1; db++) for (let dc = -1; dc <= 1; dc++) {
        const a = ci + da, b = cj + db, c = ck + dc;
        for (let j = head[bucket(a, b, c)]; j >= 0; j = next[j]) {
          if (j <= i || cell[3 * j] !== a || cell[3 * j + 1] !== b || cell[3 * j + 2] !== c) continue;
          const dx = P[3 * j] - xi, dy = P[3 * j + 1] - yi, dz = P[3 * j + 2] - zi;
          const ah = A[i] + A[j], cv = C[i] + C[j];
          const e = Math.sqrt((dx * dx + dy * dy) / (ah * ah) + dz * dz / (cv * cv));
          if (e < closest) closest = e;
          if (e >= 1.5) continue;
          closePairs++;
          if (!draw) continue;
          const u = Math.max(0, Math.min(1, (e - 1) / 0.5));  // 0 at the clearance, 1 at 1.5x
          if (e <= 1) seg(xi, yi, zi, P[3 * j], P[3 * j + 1], P[3 * j + 2], 1, 0.15, 0.15, 1);
          else seg(xi, yi, zi, P[3 * j], P[3 * j + 1], P[3 * j + 2], 1, 0.45 + 0.5 * u, 0.1, 1 - 0.6 * u);
        }
      }
    }
  }
  function trails(f) {
    const back = N > 2000 ? 1 : 2, f0 = frameAt(st.t - back);
    for (let i = 0; i < N; i++) {
      let px = P[3 * i], py = P[3 * i + 1], pz = P[3 * i + 2];
      for (let g = f; g >= f0; g--) {
        const b = (g * N + i) * 3;
        const x = O[0] + (Q[b] + 32768) * S[0], y = O[1] + (Q[b + 1] + 32768) * S[1], z = O[2] + (Q[b + 2] + 32768) * S[2];
        const fade = 0.55 * (1 - (st.t - T[g]) / back);
        seg(px, py, pz, x, y, z, COL[3 * i], COL[3 * i + 1], COL[3 * i + 2], Math.max(0.05, fade));
        px = x; py = y; pz = z;
      }
    }
  }
  function axes(f) {
    const g = Math.min(f + 1, F - 1), w = g === f ? 0 : Math.max(0, Math.min(1, (st.t - T[f]) / (T[g] - T[f])));
    const v = (k) => (1 - w) * VRB[12 * f + k] + w * VRB[12 * g + k];
    const L = Math.max(0.3, 0.12 * extent), o = [v(0), v(1), v(2)];
    const rgb = [[1, 0.3, 0.3], [0.3, 1, 0.3], [0.35, 0.55, 1]];
    for (let k = 0; k < 3; k++) seg(o[0], o[1], o[2], o[0] + L * v(3 + 3 * k), o[1] + L * v(4 + 3 * k), o[2] + L * v(5 + 3 * k), ...rgb[k], 1);
  }
  function shape(i) {
    const x = P[3 * i], y = P[3 * i + 1], z = P[3 * i + 2], a = A[i], c = C[i], n = 48;
    for (let k = 0; k < n; k++) {
      const u0 = 2 * Math.PI * k / n, u1 = 2 * Math.PI * (k + 1) / n;
      seg(x + a * Math.cos(u0), y + a * Math.sin(u0), z, x + a * Math.cos(u1), y + a * Math.sin(u1), z, 1, 1, 1, 0.85);
      seg(x + a * Math.cos(u0), y, z + c * Math.sin(u0), x + a * Math.cos(u1), y, z + c * Math.sin(u1), 1, 1, 1, 0.85);
      seg(x, y + a * Math.cos(u0), z + c * Math.sin(u0), x, y + a * Math.cos(u1), z + c * Math.sin(u1), 1, 1, 1, 0.85);
    }
  }

  function drawLines(buf, count) {
    gl.useProgram(lines);
    gl.uniformMatrix4fv(lu.mvp, false, MVP);
    gl.bindBuffer(gl.ARRAY_BUFFER, buf);
    gl.enableVertexAttribArray(ll.p); gl.vertexAttribPointer(ll.p, 3, gl.FLOAT, false, 28, 0);
    gl.enableVertexAttribArray(ll.col); gl.vertexAttribPointer(ll.col, 4, gl.FLOAT, false, 28, 12);
    gl.drawArrays(gl.LINES, 0, count);
  }
  function drawDots(pos, col, count, size) {
    gl.useProgram(dots);
    gl.uniformMatrix4fv(du.mvp, false, MVP); gl.uniform1f(du.size, size * (window.devicePixelRatio || 1));
    gl.bindBuffer(gl.ARRAY_BUFFER, pos); gl.enableVertexAttribArray(dl.p); gl.vertexAttribPointer(dl.p, 3, gl.FLOAT, false, 0, 0);
    gl.bindBuffer(gl.ARRAY_BUFFER, col); gl.enableVertexAttribArray(dl.col); gl.vertexAttribPointer(dl.col, 3, gl.FLOAT, false, 0, 0);
    gl.drawArrays(gl.POINTS, 0, count);
  }

  function render() {
    const f = interpolate(st.t);
    updateMatrix();
    gl.viewport(0, 0, canvas.width, canvas.height);
    gl.clearColor(0.063, 0.078, 0.094, 1); gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
    gl.enable(gl.BLEND); gl.blendFunc(gl.SRC_ALPHA, gl.ONE_MINUS_SRC_ALPHA);
    drawLines(gridBuf, gridCount);
    dynN = 0;
    pairs();
    if ($("trails").checked) trails(f);
    if ($("axes").checked) axes(f);
    if (st.shape >= 0) shape(st.shape);
    gl.bindBuffer(gl.ARRAY_BUFFER, dynBuf); gl.bufferData(gl.ARRAY_BUFFER, dyn.subarray(0, dynN * 7), gl.DYNAMIC_DRAW);
    drawLines(dynBuf, dynN);
    if (st.selected.length) {  // a white ring under each selected dot
      const sp = new Float32Array(st.selected.length * 3), sc = new Float32Array(st.selected.length * 3).fill(1);
      st.selected.forEach((i, k) => sp.set(P.subarray(3 * i, 3 * i + 3), 3 * k));
      gl.bindBuffer(gl.ARRAY_BUFFER, selBuf); gl.bufferData(gl.ARRAY_BUFFER, sp, gl.DYNAMIC_DRAW);
      gl.bindBuffer(gl.ARRAY_BUFFER, selCol); gl.bufferData(gl.ARRAY_BUFFER, sc, gl.DYNAMIC_DRAW);
      drawDots(selBuf, selCol, st.selected.length, dotSize + 8);
    }
    gl.bindBuffer(gl.ARRAY_BUFFER, posBuf); gl.bufferData(gl.ARRAY_BUFFER, P, gl.DYNAMIC_DRAW);
    drawDots(posBuf, colBuf, N, dotSize);
    labels();
    bar();
    st.frames++;
  }

  let labelKey = "";
  function labels() {  // redrawn when the camera moves, or every frame while vehicles are selected
    const key = MVP.join(",") + W + "x" + H;
    if (key === labelKey && !st.selected.length) return;
    labelKey = key;
    ctx.clearRect(0, 0, W, H);
    ctx.font = "11px system-ui, sans-serif"; ctx.fillStyle = "#8fa0b0";
    const ex = Math.max(1, Math.ceil((gx1 - gx0) / step / 10)), ey = Math.max(1, Math.ceil((gy1 - gy0) / step / 10));
    for (let k = 0, x = gx0; x <= gx1 + 1e-9; k++, x = gx0 + k * step) {
      if (k % ex) continue;
      const [sx, sy, w] = toScreen(x, gy0, 0); if (w > 0) ctx.fillText(`x ${+x.toFixed(2)} m`, sx + 2, sy + 12);
    }
    for (let k = 0, y = gy0; y <= gy1 + 1e-9; k++, y = gy0 + k * step) {
      if (k % ey) continue;
      const [sx, sy, w] = toScreen(gx0, y, 0); if (w > 0) ctx.fillText(`y ${+y.toFixed(2)} m`, sx - 56, sy);
    }
    ctx.fillStyle = "#ffffff";
    for (const i of st.selected) {
      const [sx, sy, w] = toScreen(P[3 * i], P[3 * i + 1], P[3 * i + 2]);
      if (w > 0) ctx.fillText(M.names[i], sx + 9, sy - 7);
    }
  }

  // ---- timeline and plots
  const tl = $("timeline"), sepc = $("sepplot"), actc = $("actplot");
  const xOf = (t, w) => (t - T0) / Math.max(T1 - T0, 1e-9) * w;
  const tOf = (x, w) => T0 + Math.max(0, Math.min(1, x / w)) * (T1 - T0);
  let markers = [];
  // the timeline and the plots are drawn once (and on resize); the cursors are positioned elements
  function drawTimeline() {
    const g = tl.getContext("2d"), w = tl.clientWidth, h = tl.clientHeight;
    g.clearRect(0, 0, w, h);
    g.font = "11px system-ui, sans-serif"; g.textBaseline = "middle";
    for (const p of M.phases) {
      const x0 = xOf(p.start_s, w), x1 = xOf(p.end_s, w);
      g.fillStyle = p.kind === "hold" ? "#25323f" : "#3a3160"; g.fillRect(x0, 14, Math.max(1, x1 - x0 - 1), h - 14);
      const text = p.kind === "hold" ? `hold ${p.formation}` : `\u2192 ${p.formation} (${p.method})`;
      if (g.measureText(text).width < x1 - x0 - 6) { g.fillStyle = "#c6d2de"; g.fillText(text, x0 + 4, 14 + (h - 14) / 2); }
    }
    markers = M.violations.map((v, k) => ({ k, x: xOf(v.time_s, w) }));
    g.fillStyle = "#ff5a5a";
    for (const m of markers) { g.beginPath(); g.moveTo(m.x - 5, 2); g.lineTo(m.x + 5, 2); g.lineTo(m.x, 12); g.fill(); }
  }
  function plot(c, series, zeroLabel) {
    const g = c.getContext("2d"), w = c.clientWidth, h = c.clientHeight;
    g.clearRect(0, 0, w, h);
    let mn = 0, mx = 0;
    for (let f = 0; f < F; f++) { mn = Math.min(mn, series[f]); mx = Math.max(mx, series[f]); }
    if (mx - mn < 1e-12) mx = mn + 1;
    const y = (v) => 4 + (h - 8) * (1 - (v - mn) / (mx - mn));
    g.strokeStyle = "#ff6b6b"; g.setLineDash([4, 3]); g.beginPath(); g.moveTo(0, y(0)); g.lineTo(w, y(0)); g.stroke(); g.setLineDash([]);
    g.fillStyle = "#8fa0b0"; g.font = "10px system-ui, sans-serif"; g.fillText(zeroLabel, 2, y(0) - 3); g.fillText(mx.toPrecision(3), 2, 10);
    if (mn < 0) g.fillText(mn.toPrecision(3), 2, h - 2);
    g.strokeStyle = "#7fc4ff"; g.beginPath();
    for (let f = 0; f < F; f++) { const x = xOf(T[f], w); if (f) g.lineTo(x, y(series[f])); else g.moveTo(x, y(series[f])); }
    g.stroke();
  }
  function drawBar() { drawTimeline(); if (N > 1) plot(sepc, SEP, "0 (clearance)"); plot(actc, ACT, "0 (limit)"); }
  if (N < 2) sepc.closest("figure").querySelector("figcaption").textContent = "no pairs: one vehicle";
  const cursors = [tl, sepc, actc].map((c) => {
    const d = document.createElement("div"); d.className = "cursor"; c.parentNode.insertBefore(d, c.nextSibling); return d;
  });
  const readout = [$("sepvalue"), $("actvalue")];
  function bar() {
    const f = frameAt(st.t);
    [tl, sepc, actc].forEach((c, k) => {
      const d = cursors[k]; d.style.left = `${c.offsetLeft + xOf(st.t, c.clientWidth) - 1}px`; d.style.top = `${c.offsetTop}px`; d.style.height = `${c.clientHeight}px`;
    });
    if (N > 1) readout[0].textContent = `${SEP[f].toPrecision(3)} m`; readout[1].textContent = ACT[f].toPrecision(3);
    $("clock").textContent = `${st.t.toFixed(2)} s / ${T1.toFixed(2)} s` + (closest < Infinity ? ` \u00b7 closest pair at ${closest.toFixed(2)}\u00d7 its clearance \u00b7 ${closePairs} pairs under 1.5\u00d7` : "");
    $("selected").textContent = st.selected.map((i) => `${M.names[i]}: (${P[3 * i].toFixed(3)}, ${P[3 * i + 1].toFixed(3)}, ${P[3 * i + 2].toFixed(3)}) m`).join("\n");
  }

  // ---- control
  function seek(t) { st.t = Math.max(T0, Math.min(T1, t)); st.dirty = true; }
  function select(ids) {
    st.selected = ids.slice(); st.shape = ids.length ? ids[0] : -1; $("shape").value = String(st.shape); st.dirty = true;
  }
  function jump(k) { const v = M.violations[k]; pause(); seek(v.time_s); select(v.vehicles); }
  function play() { if (st.t >= T1) st.t = T0; st.playing = true; $("play").textContent = "Pause"; }
  function pause() { st.playing = false; $("play").textContent = "Play"; st.dirty = true; }
  $("play").onclick = () => (st.playing ? pause() : play());
  $("speed").onchange = (e) => { st.speed = +e.target.value; };
  for (const id of ["pairs", "trails", "axes"]) $(id).onchange = () => { st.dirty = true; };
  $("shape").onchange = (e) => { st.shape = +e.target.value; st.dirty = true; };
  document.addEventListener("keydown", (e) => { if (e.code === "Space" && e.target === document.body) { e.preventDefault(); st.playing ? pause() : play(); } });
  tl.addEventListener("mousedown", (e) => {
    const r = tl.getBoundingClientRect(), x = e.clientX - r.left, y = e.clientY - r.top;
    const m = y < 16 && markers.reduce((b, m) => (Math.abs(m.x - x) <= 6 && (!b || Math.abs(m.x - x) < Math.abs(b.x - x)) ? m : b), null);
    if (m) { jump(m.k); return; }
    const move = (ev) => seek(tOf(ev.clientX - r.left, r.width));
    move(e);
    const up = () => { window.removeEventListener("mousemove", move); window.removeEventListener("mouseup", up); };
    window.addEventListener("mousemove", move); window.addEventListener("mouseup", up);
  });
  for (const c of [sepc, actc]) c.addEventListener("mousedown", (e) => { const r = c.getBoundingClientRect(); seek(tOf(e.clientX - r.left, r.width)); });

  function project() {  // every vehicle's dot in CSS pixels of the 3-D view, at the cursor
    updateMatrix(); interpolate(st.t);
    const out = [];
    for (let i = 0; i < N; i++) {
      const [x, y, w] = toScreen(P[3 * i], P[3 * i + 1], P[3 * i + 2]);
      out.push([x, y, w > 0 && x >= 0 && y >= 0 && x <= W && y <= H]);
    }
    return out;
  }
  function pick(mx, my) {
    let best = -1, bd = 10 * 10;
    const pr = project();
    pr.forEach(([x, y, ok], i) => { const d = (x - mx) ** 2 + (y - my) ** 2; if (ok && d < bd) { bd = d; best = i; } });
    return best;
  }
  let drag = null;
  canvas.addEventListener("contextmenu", (e) => e.preventDefault());
  canvas.addEventListener("mousedown", (e) => { drag = { x: e.clientX, y: e.clientY, moved: false, pan: e.button === 2 || e.shiftKey }; });
  window.addEventListener("mouseup", (e) => {
    if (drag && !drag.moved) { const r = canvas.getBoundingClientRect(); const i = pick(e.clientX - r.left, e.clientY - r.top); select(i >= 0 ? [i] : []); }
    drag = null;
  });
  window.addEventListener("mousemove", (e) => {
    const r = canvas.getBoundingClientRect(), tip = $("tip");
    if (drag) {
      const dx = e.clientX - drag.x, dy = e.clientY - drag.y;
      if (Math.abs(dx) + Math.abs(dy) > 2) drag.moved = true;
      drag.x = e.clientX; drag.y = e.clientY;
      if (drag.pan) {
        const [x, y] = basis(), k = 2 * cam.dist * Math.tan(cam.fov / 2) / H;
        for (let a = 0; a < 3; a++) cam.target[a] += -k * dx * x[a] + k * dy * y[a];
      } else { cam.az -= dx * 0.008; cam.el = Math.max(-1.5, Math.min(1.5, cam.el + dy * 0.008)); }
      st.dirty = true; tip.hidden = true; return;
    }
    const mx = e.clientX - r.left, my = e.clientY - r.top;
    if (mx < 0 || my < 0 || mx > r.width || my > r.height) { tip.hidden = true; return; }
    const i = pick(mx, my);
    if (i < 0) { tip.hidden = true; return; }
    tip.hidden = false; tip.style.left = `${mx + 12}px`; tip.style.top = `${my + 8}px`;
    tip.textContent = `${M.names[i]}\n(${P[3 * i].toFixed(3)}, ${P[3 * i + 1].toFixed(3)}, ${P[3 * i + 2].toFixed(3)}) m`;
  });
  canvas.addEventListener("wheel", (e) => { e.preventDefault(); cam.dist *= Math.exp(e.deltaY * 0.001); st.dirty = true; }, { passive: false });
  window.addEventListener("resize", resize);

  // ---- panel
  $("title").textContent = M.show;
  const v = $("verdict");
  if (M.passed) { v.className = "pass"; v.textContent = "PASSED: every check of the verdict holds"; }
  else {
    v.className = "fail"; v.textContent = `FAILED: ${M.violations.length} violation${M.violations.length === 1 ? "" : "s"}. `;
    if (M.violations.length) {
      const b = document.createElement("button"); b.id = "first-violation"; b.type = "button"; b.textContent = "go to the first";
      b.onclick = () => jump(0); v.appendChild(b);
    }
  }
  for (const x of M.transitions) {  // failed or stalled (they fail the show), or fallen back
    const p = document.createElement("p"); p.className = x.outcome === "fallback" ? "" : "fail";
    p.textContent = `transition ${x.phase} (${x.method}) ${x.text}`; v.after(p);
  }
  $("facts").textContent = `${N} vehicles, ${(T1 - T0).toFixed(1)} s; table at ${M.table_rate_hz} Hz, shown at ${M.display_rate_hz.toPrecision(3)} frames/s of show time (linear between); positions within ${(M.resolution_m * 1000).toPrecision(2)} mm`;
  $("note").textContent = M.decimated ? `Decimated: ${F} frames to keep the page small; the verdict's markers are exact, the plots are at the frames.` : "";
  M.violations.slice(0, 1000).forEach((x, k) => {
    const li = document.createElement("li"), b = document.createElement("button");
    b.type = "button"; b.textContent = `${x.time_s.toFixed(3)} s: ${x.message}`; b.onclick = () => jump(k);
    li.appendChild(b); $("violations").appendChild(li);
  });
  if (M.violations.length > 1000) { const li = document.createElement("li"); li.textContent = `and ${M.violations.length - 1000} more (diagnostics.json)`; $("violations").appendChild(li); }
  M.names.forEach((n, i) => { const o = document.createElement("option"); o.value = String(i); o.textContent = n; $("shape").appendChild(o); });

  // ---- loop
  function tick(now) {
    if (st.playing) {
      st.t += Math.min(0.25, (now - (st.last || now)) / 1000) * st.speed;
      if (st.t >= T1) { st.t = T1; pause(); }
      st.dirty = true;
    }
    st.last = now;
    if (st.dirty) { st.dirty = false; render(); }
    requestAnimationFrame(tick);
  }
  resize(); render();
  requestAnimationFrame(tick);

  // the page's state, for scripts and tests
  window.vrbPlayer = {
    get time() { return st.t; }, get playing() { return st.playing; }, get selected() { return st.selected.slice(); },
    get renders() { return st.frames; }, get mvp() { return Array.from(MVP); }, get size() { return [W, H]; },
    get closest() { return closest; }, get closePairs() { return closePairs; },
    n: N, frames: F, times: () => Array.from(T), dotSize,
    seek(t) { seek(t); render(); }, play, pause, setSpeed(x) { st.speed = x; }, select, jump, project,
    positions() { interpolate(st.t); return Array.from(P); },
    measureFps(ms) {  // frames drawn per second while playing, over ms of wall time
      return new Promise((done) => {
        const start = performance.now(), r0 = st.frames; seek(T0); play();
        setTimeout(() => { const n = st.frames - r0, dt = performance.now() - start; pause(); done(1000 * n / dt); }, ms);
      });
    },
  };
 } catch (e) {  // say so on the page, and to scripts waiting for the player
  window.vrbPlayerError = String(e && e.stack || e);
  document.body.textContent = "The player failed: " + window.vrbPlayerError;
  throw e;
 }
})();
