(function () {
  var status = document.getElementById('status');
  var errors = [];
  function fail(msg) {
    errors.push(String(msg));
    status.setAttribute('data-status', 'error');
    status.textContent = 'error: ' + errors.join(' | ');
  }
  window.onerror = function (msg, src, line) { fail(msg + ' (line ' + line + ')'); };
  window.addEventListener('unhandledrejection', function (e) { fail('unhandled rejection: ' + e.reason); });
  var consoleError = console.error;
  console.error = function () {
    fail('console.error: ' + Array.prototype.join.call(arguments, ' '));
    consoleError.apply(console, arguments);
  };

  var data = JSON.parse(document.getElementById('dcdc-data').textContent);
  var A = data.animation, F = A.cm.length, N = A.ids.length;
  var canvas = document.getElementById('view'), g = canvas.getContext('2d');
  var scrub = document.getElementById('scrub'), play = document.getElementById('play');
  var label = document.getElementById('time');
  scrub.max = String(F - 1);

  // Bounds of everything drawn, in metres.
  var lo = [Infinity, Infinity, Infinity], hi = [-Infinity, -Infinity, -Infinity];
  function grow(p) { for (var a = 0; a < 3; a++) { var v = p[a] / 100;
    if (v < lo[a]) lo[a] = v; if (v > hi[a]) hi[a] = v; } }
  for (var f = 0; f < F; f++) for (var i = 0; i < N; i++) grow(A.cm[f][i]);
  A.path_cm.forEach(grow);
  var c = [(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, (lo[2] + hi[2]) / 2];
  var radius = Math.max(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2], 1) / 2;
  var yaw = -0.6, pitch = 0.75, zoom = 1.0;

  // Orbit camera: rotate about z (yaw), tilt about the view's x (pitch), perspective.
  function project(p) {
    var x = p[0] / 100 - c[0], y = p[1] / 100 - c[1], z = p[2] / 100 - c[2];
    var cy = Math.cos(yaw), sy = Math.sin(yaw), cp = Math.cos(pitch), sp = Math.sin(pitch);
    var x1 = cy * x - sy * y, y1 = sy * x + cy * y;
    var depth = cp * y1 + sp * z, up = -sp * y1 + cp * z;
    var dist = 3.2 * radius, s = zoom * Math.min(canvas.width, canvas.height) * 0.9 / (dist - depth);
    return [canvas.width / 2 + x1 * s * 1.6, canvas.height / 2 - up * s * 1.6, depth];
  }
  function line(a, b) { g.beginPath(); g.moveTo(a[0], a[1]); g.lineTo(b[0], b[1]); g.stroke(); }

  var frame = 0, follow = document.getElementById('follow');
  var home = [c.slice(), radius];
  function draw() {
    if (follow && follow.checked) {  // centre on this frame's team, zoom to its extent
      var m = [0, 0, 0], P0 = A.cm[frame], ext = 1;
      for (var i = 0; i < N; i++) for (var a = 0; a < 3; a++) m[a] += P0[i][a] / 100 / N;
      for (var i = 0; i < N; i++) for (var a = 0; a < 3; a++) ext = Math.max(ext, Math.abs(P0[i][a] / 100 - m[a]));
      c = m; radius = 1.3 * ext;
    } else { c = home[0]; radius = home[1]; }
    g.fillStyle = '#10151d';
    g.fillRect(0, 0, canvas.width, canvas.height);
    // ground grid at the lowest z
    g.strokeStyle = '#2a3340'; g.lineWidth = 1;
    var step = Math.pow(10, Math.floor(Math.log(radius) / Math.LN10));
    var z0 = lo[2] * 100;
    for (var gx = Math.floor(lo[0] / step) * step; gx <= hi[0] + 1e-9; gx += step)
      line(project([gx * 100, lo[1] * 100, z0]), project([gx * 100, hi[1] * 100, z0]));
    for (var gy = Math.floor(lo[1] / step) * step; gy <= hi[1] + 1e-9; gy += step)
      line(project([lo[0] * 100, gy * 100, z0]), project([hi[0] * 100, gy * 100, z0]));
    // the path d(t)
    g.strokeStyle = '#8899aa'; g.lineWidth = 1.5; g.beginPath();
    A.path_cm.forEach(function (p, k) { var q = project(p); if (k) g.lineTo(q[0], q[1]); else g.moveTo(q[0], q[1]); });
    g.stroke();
    // obstacles (solid while active, faint otherwise), windows, the geofence
    function loop(face, fill, stroke) {
      g.beginPath();
      face.forEach(function (p, k) { var q = project([p[0] * 100, p[1] * 100, p[2] * 100]);
        if (k) g.lineTo(q[0], q[1]); else g.moveTo(q[0], q[1]); });
      g.closePath(); if (fill) { g.fillStyle = fill; g.fill(); } g.strokeStyle = stroke; g.stroke();
    }
    g.lineWidth = 1;
    (A.obstacles || []).forEach(function (o) {
      var t = A.t[frame], on = !o.active || (t >= o.active[0] && t <= o.active[1]);
      o.faces.forEach(function (f) { loop(f, on ? 'rgba(255,149,0,0.16)' : null, on ? '#ff9500' : '#4a3a20'); });
      o.windows.forEach(function (w) { loop(w, null, on ? '#30d158' : '#20402a'); });
    });
    if (A.geofence) { g.setLineDash([4, 4]); A.geofence.forEach(function (f) { loop(f, null, '#5ac8fa'); }); g.setLineDash([]); }
    var P = A.cm[frame], Q = new Array(N);
    for (var i = 0; i < N; i++) Q[i] = project(P[i]);
    // close pairs
    g.strokeStyle = '#ff3b30'; g.lineWidth = 2;
    A.close[frame].forEach(function (pr) { line(Q[pr[0]], Q[pr[1]]); });
    // actual positions (simulation, flight) as rings where recorded
    [['sim_cm', 'show-sim', '#ffffff', 9], ['flight_cm', 'show-flight', '#ffd60a', 6.5]].forEach(function (o) {
      var box = document.getElementById(o[1]);
      var R = A[o[0]] && A[o[0]][frame];
      if (box) box.disabled = !A[o[0]];
      if (!R || !box || !box.checked) return;
      g.strokeStyle = o[2]; g.lineWidth = 1;
      for (var i = 0; i < N; i++) { if (!R[i]) continue; var q = project(R[i]);
        g.beginPath(); g.arc(q[0], q[1], N > 500 ? o[3] / 2.5 : o[3], 0, 2 * Math.PI); g.stroke(); }
    });
    // agents, far first
    var order = []; for (var k = 0; k < N; k++) order.push(k);
    order.sort(function (a, b) { return Q[a][2] - Q[b][2]; });
    var r = N > 500 ? 1.5 : 4;
    order.forEach(function (k) {
      g.fillStyle = A.colors[(A.layers[k] - 1) % A.colors.length];
      g.beginPath(); g.arc(Q[k][0], Q[k][1], r, 0, 2 * Math.PI); g.fill();
    });
    g.fillStyle = '#ccd'; g.font = '13px monospace';
    g.fillText('t = ' + A.t[frame].toFixed(2) + ' s   close pairs: ' + A.close[frame].length, 10, 20);
    label.textContent = 't = ' + A.t[frame].toFixed(2) + ' s';
    scrub.value = String(frame);
  }

  var playing = true, last = null, fps = Math.max(10, Math.min(60, F / 20));
  function tick(now) {
    if (playing) {
      if (last === null || now - last >= 1000 / fps) {
        frame = (frame + 1) % F; last = now; draw();
      }
    }
    window.requestAnimationFrame(tick);
  }
  play.addEventListener('click', function () {
    playing = !playing; last = null; play.textContent = playing ? 'pause' : 'play';
  });
  scrub.addEventListener('input', function () { frame = parseInt(scrub.value, 10) || 0; draw(); });
  ['show-sim', 'show-flight', 'follow'].forEach(function (id) {
    var box = document.getElementById(id); if (box) box.addEventListener('change', draw);
  });
  var drag = null;
  canvas.addEventListener('pointerdown', function (e) { drag = [e.clientX, e.clientY]; });
  window.addEventListener('pointerup', function () { drag = null; });
  canvas.addEventListener('pointermove', function (e) {
    if (!drag) return;
    yaw += (e.clientX - drag[0]) * 0.01;
    pitch = Math.max(0.05, Math.min(1.55, pitch + (e.clientY - drag[1]) * 0.01));
    drag = [e.clientX, e.clientY]; draw();
  });
  canvas.addEventListener('wheel', function (e) {
    e.preventDefault(); zoom *= e.deltaY < 0 ? 1.1 : 1 / 1.1; draw();
  }, {passive: false});

  // A moment can be linked: report.html?frame=120&follow=1&paused
  var query = window.location.search || '';
  var fm = /[?&]frame=(\d+)/.exec(query);
  if (fm) frame = Math.min(F - 1, parseInt(fm[1], 10));
  if (follow && /[?&]follow=1/.test(query)) follow.checked = true;
  if (/[?&]paused/.test(query)) { playing = false; play.textContent = 'play'; }

  draw();
  if (!errors.length) {
    status.setAttribute('data-status', 'ok');
    status.textContent = 'ok: ' + F + ' frames, ' + N + ' agents drawn';
  }
  window.requestAnimationFrame(tick);
})();
