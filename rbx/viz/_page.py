"""The run report's page: HTML, CSS and the playback script (no network, no library).

The script draws a :class:`~rbx.viz.Motion` on a 2-D canvas with a pinhole camera
(:func:`rbx.viz.project` is the same map in Python): the eye sits at
target + d·(cos β cos α, cos β sin α, sin β) in z-up world coordinates (yaw α,
pitch β, distance d), looks at the target, and a point at depth z_c lands
f/z_c·(x_c, −y_c) pixels from the canvas centre, f = (H/2)/tan(fov/2).
A motion with ``up = "y"`` is first turned into z-up by (x, y, z) ↦ (x, −z, y).
The page reads ``#frame=K&yaw=…&pitch=…&trajectory=…`` from its address.
"""

STYLE = """
body{font-family:system-ui,sans-serif;margin:0 auto;max-width:1100px;padding:1em;color:#222}
h1{font-size:1.4em;margin:.2em 0}h2{font-size:1.1em;border-bottom:1px solid #ccc;margin-top:1.4em}
table{border-collapse:collapse;font-size:.9em}td,th{border:1px solid #ddd;padding:2px 8px;
text-align:left;vertical-align:top}pre{background:#f6f6f6;padding:.6em;overflow:auto;
font-size:.85em;max-height:30em}.warn{color:#a40;background:#fff4e5;padding:.4em}
.figure img{max-width:100%;border:1px solid #eee}#player{border:1px solid #ccc;
background:#fff;cursor:grab;display:block}#controls{margin:.4em 0;display:flex;gap:.6em;
align-items:center;flex-wrap:wrap}#frame{flex:1;min-width:200px}#errors{color:#b00}#errors:empty{display:none}
.legend span{display:inline-block;margin-right:1em}.swatch{display:inline-block;width:1em;
height:.6em;margin-right:.3em}
"""

SCRIPT = r"""
(function () {
  "use strict";
  const errors = document.getElementById("errors");
  function fail(msg) {
    errors.textContent += msg + "\n";
    document.body.dataset.errors = (document.body.dataset.errors || "") + msg + ";";
  }
  window.addEventListener("error", e => fail("script error: " + e.message));
  const node = document.getElementById("rbx-motion");
  if (!node) return;
  const M = JSON.parse(node.textContent);
  const canvas = document.getElementById("player");
  const ctx = canvas.getContext("2d");
  const slider = document.getElementById("frame");
  const label = document.getElementById("time");
  const play = document.getElementById("play");
  const speed = document.getElementById("speed");
  const which = document.getElementById("which");
  const T = M.t.length, P = M.names.length, B = M.points.length;
  const cam = Object.assign({}, M.camera);
  const params = new URLSearchParams(location.hash.slice(1));
  for (const k of ["yaw", "pitch", "distance"]) if (params.has(k)) cam[k] = +params.get(k);
  let frame = Math.min(T - 1, Math.max(0, parseInt(params.get("frame") || "0", 10) || 0));
  let shown = params.has("trajectory") ? +params.get("trajectory") : -1;
  slider.max = T - 1; slider.value = frame;
  M.labels.forEach((name, i) => {
    const o = document.createElement("option");
    o.value = i; o.textContent = name; which.appendChild(o);
  });
  which.value = shown;
  function zup(p) { return M.up === "y" ? [p[0], -p[2], p[1]] : p; }
  function basis() {
    const a = cam.yaw * Math.PI / 180, b = cam.pitch * Math.PI / 180;
    const e = [Math.cos(b) * Math.cos(a), Math.cos(b) * Math.sin(a), Math.sin(b)];
    const f = [-e[0], -e[1], -e[2]];
    let r = [f[1], -f[0], 0];  // f × ẑ
    const n = Math.hypot(r[0], r[1]) || 1; r = [r[0] / n, r[1] / n, 0];
    const u = [r[1] * f[2] - r[2] * f[1], r[2] * f[0] - r[0] * f[2], r[0] * f[1] - r[1] * f[0]];
    return {e, f, r, u};
  }
  function projector() {
    const {f, r, u} = basis();
    const W = canvas.width, H = canvas.height;
    const focal = (H / 2) / Math.tan(cam.fov * Math.PI / 360);
    const c = zup(cam.target);
    return function (p) {
      if (p === null || p[0] === null || p[1] === null || p[2] === null) return null;
      const q = zup(p), d = [q[0] - c[0], q[1] - c[1], q[2] - c[2]];
      const z = d[0] * f[0] + d[1] * f[1] + d[2] * f[2] + cam.distance;
      if (z < 1e-6) return null;
      const s = focal / z;
      return [W / 2 + s * (d[0] * r[0] + d[1] * r[1] + d[2] * r[2]),
              H / 2 - s * (d[0] * u[0] + d[1] * u[1] + d[2] * u[2]), z];
    };
  }
  function point(b, k, i) {
    const a = M.points[b], j = (k * P + i) * 3;
    return a[j] === null ? null : [a[j], a[j + 1], a[j + 2]];
  }
  function line(pr, a, b, colour, width) {
    const A = pr(a), Bp = pr(b);
    if (!A || !Bp) return;
    ctx.strokeStyle = colour; ctx.lineWidth = width;
    ctx.beginPath(); ctx.moveTo(A[0], A[1]); ctx.lineTo(Bp[0], Bp[1]); ctx.stroke();
  }
  function dot(pr, p, colour, radius) {
    const A = pr(p);
    if (!A) return;
    ctx.fillStyle = colour; ctx.beginPath();
    ctx.arc(A[0], A[1], radius, 0, 2 * Math.PI); ctx.fill();
  }
  function ground(pr) {  // a z-up motion's floor: a square grid at z = g.height
    const g = M.ground;
    if (!g) return;
    const z = g.height, lo = g.min, hi = g.max;
    for (let i = 0; i <= g.n; i++) {
      const x = lo[0] + i * (hi[0] - lo[0]) / g.n, y = lo[1] + i * (hi[1] - lo[1]) / g.n;
      line(pr, [x, lo[1], z], [x, hi[1], z], "#e4e4e4", 1);
      line(pr, [lo[0], y, z], [hi[0], y, z], "#e4e4e4", 1);
    }
  }
  function draw() {
    const pr = projector();
    ctx.clearRect(0, 0, canvas.width, canvas.height);
    ground(pr);
    for (let b = 0; b < B; b++) {
      if (shown >= 0 && b !== shown) continue;
      const colour = M.colours[b % M.colours.length];
      if (M.trail && M.marked >= 0) {
        ctx.globalAlpha = 0.35;
        for (let k = 1; k <= frame; k++) {
          line(pr, point(b, k - 1, M.marked), point(b, k, M.marked), colour, 1);
        }
        ctx.globalAlpha = 1;
      }
      for (const s of M.segments) line(pr, point(b, frame, s[0]), point(b, frame, s[1]), colour, 4);
      for (let i = 0; i < P; i++) dot(pr, point(b, frame, i), "#333", 3);
      if (M.arrows) {
        const a = M.arrows[b], A = a.length / T;
        for (let j = 0; j < A; j += 6) {
          const o = frame * A + j;
          line(pr, [a[o], a[o + 1], a[o + 2]], [a[o + 3], a[o + 4], a[o + 5]], "#0a0", 2);
        }
      }
      if (M.marked >= 0) dot(pr, point(b, frame, M.marked), "#ff00ff", 6);
    }
    slider.value = frame;
    label.textContent = "t = " + M.t[frame].toFixed(3) + " s (" + (frame + 1) + "/" + T + ")";
    document.body.dataset.frame = frame;
  }
  let playing = false, last = null, clock = M.t[frame];
  function tick(now) {
    if (!playing) return;
    if (last !== null) clock += (now - last) / 1000 * parseFloat(speed.value);
    last = now;
    if (clock > M.t[T - 1]) clock = M.t[0];
    let k = 0;
    while (k < T - 1 && M.t[k + 1] <= clock) k++;
    frame = k; draw();
    requestAnimationFrame(tick);
  }
  play.onclick = () => {
    playing = !playing; play.textContent = playing ? "pause" : "play"; last = null;
    if (playing) { clock = M.t[frame]; requestAnimationFrame(tick); }
  };
  slider.oninput = () => { frame = +slider.value; clock = M.t[frame]; draw(); };
  which.onchange = () => { shown = +which.value; draw(); };
  document.getElementById("reset").onclick = () => { Object.assign(cam, M.camera); draw(); };
  let drag = null;
  canvas.onmousedown = e => { drag = [e.clientX, e.clientY, cam.yaw, cam.pitch]; };
  window.onmouseup = () => { drag = null; };
  window.onmousemove = e => {
    if (!drag) return;
    cam.yaw = drag[2] - (e.clientX - drag[0]) * 0.4;
    cam.pitch = Math.max(-89, Math.min(89, drag[3] + (e.clientY - drag[1]) * 0.4));
    draw();
  };
  canvas.onwheel = e => { e.preventDefault(); cam.distance *= Math.exp(e.deltaY * 0.001); draw(); };
  draw();
  const box = canvas.getBoundingClientRect();  // where canvas pixel (0, 0) is on the page
  document.body.dataset.canvasOrigin =
    (box.left + canvas.clientLeft + scrollX) + "," + (box.top + canvas.clientTop + scrollY);
  document.body.dataset.ready = "1";
})();
"""
