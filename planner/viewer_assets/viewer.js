// gaitplan 3D plan viewer: a small canvas-2D renderer with a perspective camera.
// No dependency, no network: planner/viewer.py inlines this file into the page
// together with the plan and terrain JSON (script#gaitplan-data).
// World frame: x forward, y left, z up, metres. Mouse: drag to orbit,
// shift-drag or right-drag to pan, wheel to zoom, double-click to reset.
// Keys: space play/pause, left/right one knot, Home/End.
(function () {
  "use strict";

  const DATA = JSON.parse(document.getElementById("gaitplan-data").textContent);
  const PLAN = DATA.plan;
  const TRAJ = PLAN.trajectory;
  const LEGS = ["LF", "RF", "LH", "RH"];
  const COLORS = DATA.leg_colors;
  const SURFACES = DATA.surfaces;
  const STEP_NUMBER = DATA.step_number; // "LEG:index" -> touchdown order (1, 2, ...)
  const GUIDE = DATA.guide || null; // the root guide drawn under the plan (gaitplan view --guide), or none
  const G = 9.81;

  const $ = (id) => document.getElementById(id);
  const canvas = $("scene");
  const ctx = canvas.getContext("2d");
  const strip = $("gait");
  const sctx = strip.getContext("2d");
  const slider = $("time");
  const playBtn = $("play");

  // ------------------------------------------------------------------ vector helpers
  const sub = (a, b) => [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
  const add = (a, b) => [a[0] + b[0], a[1] + b[1], a[2] + b[2]];
  const scale = (a, s) => [a[0] * s, a[1] * s, a[2] * s];
  const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
  const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
  const norm = (a) => Math.sqrt(dot(a, a));
  const unit = (a) => scale(a, 1 / (norm(a) || 1));
  const lerp = (a, b, s) => [a[0] + (b[0] - a[0]) * s, a[1] + (b[1] - a[1]) * s, a[2] + (b[2] - a[2]) * s];

  // ------------------------------------------------------------------ scene bounds
  const points = [];
  SURFACES.forEach((s) => s.vertices.forEach((v) => points.push(v)));
  PLAN.footsteps.forEach((f) => points.push(f.position));
  if (TRAJ) TRAJ.com.forEach((c) => points.push(c));
  if (GUIDE) GUIDE.com.forEach((c) => points.push(c));
  [PLAN.start, PLAN.goal].forEach((p) => {
    if (p && p.xy) points.push([p.xy[0], p.xy[1], 0]);
  });
  if (!points.length) points.push([0, 0, 0]);
  const lo = [Infinity, Infinity, Infinity];
  const hi = [-Infinity, -Infinity, -Infinity];
  points.forEach((p) => {
    for (let i = 0; i < 3; i++) {
      lo[i] = Math.min(lo[i], p[i]);
      hi[i] = Math.max(hi[i], p[i]);
    }
  });
  const groundZ = SURFACES.length ? Math.min(...SURFACES.map((s) => Math.min(...s.vertices.map((v) => v[2])))) : lo[2];
  const extent = Math.max(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2], 0.5);

  // ------------------------------------------------------------------ camera
  const FOV = (45 * Math.PI) / 180;
  const home = {
    target: [(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, (lo[2] + hi[2]) / 3],
    yaw: (-115 * Math.PI) / 180, // seen from behind-right of the start, looking forward-left
    pitch: (32 * Math.PI) / 180,
    dist: (0.7 * extent) / Math.tan(FOV / 2), // the scene fills most of the view
  };
  const cam = { target: home.target.slice(), yaw: home.yaw, pitch: home.pitch, dist: home.dist };
  let view = null; // eye, right, up, fwd, f, w, h

  function setupView(w, h) {
    const cp = Math.cos(cam.pitch);
    const eye = add(cam.target, scale([cp * Math.cos(cam.yaw), cp * Math.sin(cam.yaw), Math.sin(cam.pitch)], cam.dist));
    const fwd = unit(sub(cam.target, eye));
    const right = unit(cross(fwd, [0, 0, 1]));
    const up = cross(right, fwd);
    view = { eye, fwd, right, up, f: h / 2 / Math.tan(FOV / 2), w, h };
  }

  // world point -> [sx, sy, depth] in CSS pixels, or null behind the camera
  function project(p) {
    const d = sub(p, view.eye);
    const z = dot(d, view.fwd);
    if (z < 0.02) return null;
    return [view.w / 2 + (view.f * dot(d, view.right)) / z, view.h / 2 - (view.f * dot(d, view.up)) / z, z];
  }

  // ------------------------------------------------------------------ plan state at time t
  const dt = PLAN.dt;
  const K = TRAJ ? TRAJ.time.length : 0;
  const duration = TRAJ ? TRAJ.time[K - 1] : 0;
  let t = 0;
  let playing = false;
  let speed = 1;

  // Body orientation: R = Rz(yaw) Ry(pitch) Rx(roll), base axes to world (rows of R here).
  // A plan without roll or pitch (written before they existed) reads 0.
  const angle = (key, k) => (TRAJ && TRAJ[key] ? TRAJ[key][k] : 0);
  function rotationZYX(roll, pitch, yaw) {
    const [cr, sr, cp, sp, cy, sy] = [Math.cos(roll), Math.sin(roll), Math.cos(pitch), Math.sin(pitch), Math.cos(yaw), Math.sin(yaw)];
    return [
      [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
      [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
      [-sp, cp * sr, cp * cr],
    ];
  }
  const rotate = (R, v) => [dot(R[0], v), dot(R[1], v), dot(R[2], v)];
  const rotateBack = (R, v) => [0, 1, 2].map((i) => R[0][i] * v[0] + R[1][i] * v[1] + R[2][i] * v[2]);

  // Nominal "hip" offsets in the body frame: the initial stance relative to the initial CoM.
  const hips = {};
  if (TRAJ) {
    const c0 = TRAJ.com[0];
    const r0 = rotationZYX(angle("roll", 0), angle("pitch", 0), angle("yaw", 0));
    LEGS.forEach((leg) => {
      const d = rotateBack(r0, sub(TRAJ.feet[leg][0], c0));
      // a trunk a little narrower than the stance, so the legs splay out as on the robot
      hips[leg] = [0.9 * d[0], 0.6 * d[1], 0];
    });
  }

  function stateAt(time) {
    const tt = Math.min(Math.max(time, 0), duration);
    let k = Math.min(Math.floor(tt / dt + 1e-9), K - 1);
    const k1 = Math.min(k + 1, K - 1);
    const tau = tt - TRAJ.time[k];
    const s = k1 > k ? tau / dt : 0;
    const v = TRAJ.com_velocity[k];
    const a = TRAJ.com_acceleration[k];
    const com = add(TRAJ.com[k], add(scale(v, tau), scale(a, 0.5 * tau * tau)));
    const [roll, pitch, yaw] = ["roll", "pitch", "yaw"].map((key) => angle(key, k) + (angle(key, k1) - angle(key, k)) * s);
    const kn = Math.min(Math.round(tt / dt), K - 1);
    const feet = {};
    const forces = {};
    const contact = {};
    LEGS.forEach((leg) => {
      feet[leg] = lerp(TRAJ.feet[leg][k], TRAJ.feet[leg][k1], s);
      forces[leg] = lerp(TRAJ.forces[leg][k], TRAJ.forces[leg][k1], s);
      contact[leg] = !!TRAJ.contact[leg][kn];
    });
    return { t: tt, k: kn, com, roll, pitch, yaw, feet, forces, contact, margin: TRAJ.margin[kn] };
  }

  // ------------------------------------------------------------------ drawing
  const LIGHT = unit([0.35, 0.25, 1.0]);

  function polygon(pts, fill, stroke, lineWidth, dash) {
    const q = pts.map(project);
    if (q.some((p) => p === null)) return;
    ctx.beginPath();
    q.forEach((p, i) => (i ? ctx.lineTo(p[0], p[1]) : ctx.moveTo(p[0], p[1])));
    ctx.closePath();
    if (fill) {
      ctx.fillStyle = fill;
      ctx.fill();
    }
    if (stroke) {
      ctx.setLineDash(dash || []);
      ctx.strokeStyle = stroke;
      ctx.lineWidth = lineWidth || 1;
      ctx.stroke();
      ctx.setLineDash([]);
    }
  }

  function polyline(pts, stroke, lineWidth, dash) {
    ctx.beginPath();
    let pen = false;
    pts.forEach((p) => {
      const q = project(p);
      if (!q) {
        pen = false;
        return;
      }
      if (pen) ctx.lineTo(q[0], q[1]);
      else ctx.moveTo(q[0], q[1]);
      pen = true;
    });
    ctx.setLineDash(dash || []);
    ctx.strokeStyle = stroke;
    ctx.lineWidth = lineWidth;
    ctx.stroke();
    ctx.setLineDash([]);
  }

  // a disc of radius r (m) lying on the horizontal plane through p
  function disc(p, r, fill, stroke, lineWidth) {
    const n = 16;
    const pts = [];
    for (let i = 0; i < n; i++) {
      const a = (2 * Math.PI * i) / n;
      pts.push([p[0] + r * Math.cos(a), p[1] + r * Math.sin(a), p[2] + 0.002]);
    }
    polygon(pts, fill, stroke, lineWidth);
  }

  // a ball: a screen-space circle whose radius follows the perspective
  function ball(p, r, fill, stroke) {
    const q = project(p);
    if (!q) return;
    ctx.beginPath();
    ctx.arc(q[0], q[1], Math.max(2, (view.f * r) / q[2]), 0, 2 * Math.PI);
    ctx.fillStyle = fill;
    ctx.fill();
    if (stroke) {
      ctx.strokeStyle = stroke;
      ctx.lineWidth = 1.5;
      ctx.stroke();
    }
  }

  function label(p, text, color, font) {
    const q = project(p);
    if (!q) return;
    ctx.font = font || "11px sans-serif";
    ctx.fillStyle = color;
    ctx.textAlign = "center";
    ctx.textBaseline = "middle";
    ctx.fillText(text, q[0], q[1]);
  }

  function arrow(p, d, color, lineWidth) {
    const end = add(p, d);
    polyline([p, end], color, lineWidth);
    const a = project(p);
    const b = project(end);
    if (!a || !b) return;
    const ang = Math.atan2(b[1] - a[1], b[0] - a[0]);
    const hl = 7;
    ctx.beginPath();
    ctx.moveTo(b[0], b[1]);
    ctx.lineTo(b[0] - hl * Math.cos(ang - 0.45), b[1] - hl * Math.sin(ang - 0.45));
    ctx.lineTo(b[0] - hl * Math.cos(ang + 0.45), b[1] - hl * Math.sin(ang + 0.45));
    ctx.closePath();
    ctx.fillStyle = color;
    ctx.fill();
  }

  function shade(normal, base) {
    const l = 0.55 + 0.45 * Math.max(0, dot(normal, LIGHT));
    return `rgb(${Math.round(base[0] * l)}, ${Math.round(base[1] * l)}, ${Math.round(base[2] * l)})`;
  }

  function drawGrid() {
    const step = extent > 4 ? 0.5 : 0.25;
    const pad = 0.5;
    const x0 = Math.floor((lo[0] - pad) / step) * step;
    const x1 = Math.ceil((hi[0] + pad) / step) * step;
    const y0 = Math.floor((lo[1] - pad) / step) * step;
    const y1 = Math.ceil((hi[1] + pad) / step) * step;
    const z = groundZ - 0.001;
    for (let x = x0; x <= x1 + 1e-9; x += step) polyline([[x, y0, z], [x, y1, z]], "#d5dae0", 1);
    for (let y = y0; y <= y1 + 1e-9; y += step) polyline([[x0, y, z], [x1, y, z]], "#d5dae0", 1);
    // world axes at the origin: x red, y green, z blue (0.2 m)
    arrow([0, 0, z], [0.2, 0, 0], "#c0392b", 1.5);
    arrow([0, 0, z], [0, 0.2, 0], "#27ae60", 1.5);
    arrow([0, 0, z], [0, 0, 0.2], "#2e6fd1", 1.5);
  }

  function drawTerrain(opts) {
    // A camera above the terrain never sees a lower surface in front of a higher one:
    // painting from the lowest surface up is a correct painter's order for steps and stones.
    // Raised surfaces get side walls down to the lowest one, so heights read at a glance.
    const order = SURFACES.slice().sort((a, b) => a.centroid[2] - b.centroid[2]);
    order.forEach((s) => {
      const v = s.vertices;
      for (let i = 0; i < v.length; i++) {
        const a = v[i];
        const b = v[(i + 1) % v.length];
        if (Math.min(a[2], b[2]) - groundZ < 0.005) continue;
        // outward normal of the wall (vertices are counter-clockwise seen from above)
        const n = unit([b[1] - a[1], a[0] - b[0], 0]);
        const mid = lerp(a, b, 0.5);
        if (dot(n, sub(view.eye, mid)) <= 0) continue; // faces away from the camera
        polygon([a, b, [b[0], b[1], groundZ], [a[0], a[1], groundZ]], shade(n, [176, 168, 150]), "#6d6757", 1);
      }
      polygon(v, shade(s.normal, [202, 194, 176]), "#5b5648", 1.2);
      if (s.inset && opts.insets) polygon(s.inset, null, "#8d8574", 1, [4, 4]);
    });
    if (opts.labels) {
      order.forEach((s) => {
        const z = s.centroid[2];
        label(s.centroid, Math.abs(z) > 5e-4 ? `${s.id} (z ${z.toFixed(2)} m)` : s.id, "#3d3a30", "12px sans-serif");
      });
    }
  }

  function drawFootholds() {
    PLAN.footsteps.forEach((f) => {
      const c = COLORS[f.leg];
      if (f.index === 0) disc(f.position, 0.025, "rgba(255,255,255,0.9)", c, 2);
      else disc(f.position, 0.025, c, "#ffffff", 1);
    });
    ctx.font = "bold 10px sans-serif";
    PLAN.footsteps.forEach((f) => {
      if (f.index === 0) return;
      label([f.position[0], f.position[1], f.position[2] + 0.045], String(STEP_NUMBER[`${f.leg}:${f.index}`]),
        COLORS[f.leg], "bold 11px sans-serif");
    });
  }

  // the guide under the plan: its CoM path, a heading tick every ~8 cm of it, its footholds as small points
  function drawGuide(opts) {
    if (!GUIDE) return;
    const color = GUIDE.color;
    if (opts.guideFeet) {
      LEGS.forEach((leg) => {
        let prev = null;
        GUIDE.footholds[leg].forEach((f) => {
          if (!f) return;
          // consecutive poses often certify the same foothold: draw each distinct point once
          if (prev && Math.abs(prev[0] - f[0]) + Math.abs(prev[1] - f[1]) + Math.abs(prev[2] - f[2]) < 1e-4) return;
          prev = f;
          const q = project([f[0], f[1], f[2] + 0.002]);
          if (!q) return;
          ctx.beginPath();
          ctx.arc(q[0], q[1], 2, 0, 2 * Math.PI);
          ctx.fillStyle = color;
          ctx.globalAlpha = 0.55;
          ctx.fill();
          ctx.globalAlpha = 1;
        });
      });
    }
    if (opts.guide) {
      ctx.globalAlpha = 0.75;
      polyline(GUIDE.com, color, 3);
      ctx.globalAlpha = 1;
    }
    if (opts.guideHeading) {
      let since = Infinity;
      GUIDE.com.forEach((c, i) => {
        if (i > 0) since += norm(sub(c, GUIDE.com[i - 1]));
        if (since < 0.08 && i !== GUIDE.com.length - 1) return;
        since = 0;
        const yaw = GUIDE.yaw[i];
        polyline([c, add(c, [0.06 * Math.cos(yaw), 0.06 * Math.sin(yaw), 0])], color, 1.5);
      });
    }
  }

  function drawStartGoal() {
    [["start", PLAN.start, "#333333"], ["goal", PLAN.goal, "#b8860b"]].forEach(([name, pose, color]) => {
      if (!pose || !pose.xy) return;
      const z = heightAt(pose.xy[0], pose.xy[1]);
      const p = [pose.xy[0], pose.xy[1], z];
      const yaw = pose.yaw || 0;
      disc(p, 0.05, null, color, 2);
      arrow(p, [0.15 * Math.cos(yaw), 0.15 * Math.sin(yaw), 0], color, 2);
      label([p[0], p[1], p[2] + 0.08], name, color, "bold 12px sans-serif");
    });
  }

  // height of the highest surface under (x, y), else the ground
  function heightAt(x, y) {
    let best = null;
    SURFACES.forEach((s) => {
      const v = s.vertices;
      let inside = true;
      for (let i = 0; i < v.length && inside; i++) {
        const a = v[i];
        const b = v[(i + 1) % v.length];
        if ((b[0] - a[0]) * (y - a[1]) - (b[1] - a[1]) * (x - a[0]) < -1e-9) inside = false;
      }
      if (!inside) return;
      const n = s.normal;
      const z = (dot(n, s.vertices[0]) - n[0] * x - n[1] * y) / n[2];
      if (best === null || z > best) best = z;
    });
    return best === null ? groundZ : best;
  }

  // the trunk's corners ("hips") in the world at state st, rotated by its roll, pitch and yaw
  function hipsAt(st) {
    const R = rotationZYX(st.roll, st.pitch, st.yaw);
    const hip = {};
    LEGS.forEach((leg) => {
      hip[leg] = add(st.com, rotate(R, hips[leg]));
    });
    return hip;
  }

  function drawRobot(st, opts) {
    const hip = hipsAt(st);
    // support polygon of the stance feet (LF, RF, RH, LH goes round the body)
    const stance = ["LF", "RF", "RH", "LH"].filter((leg) => st.contact[leg]).map((leg) => st.feet[leg]);
    if (stance.length >= 3) polygon(stance, "rgba(46, 111, 209, 0.16)", "rgba(46, 111, 209, 0.7)", 1.5);
    else if (stance.length === 2) polyline(stance, "rgba(46, 111, 209, 0.8)", 2);
    // CoM shadow: a vertical line down to the terrain
    const zg = heightAt(st.com[0], st.com[1]);
    polyline([st.com, [st.com[0], st.com[1], zg]], "rgba(0,0,0,0.35)", 1, [3, 3]);
    disc([st.com[0], st.com[1], zg], 0.02, "rgba(0,0,0,0.3)", null);
    // legs behind the body first, then the body, then the near legs
    const depth = (p) => dot(sub(p, view.eye), view.fwd);
    const legsByDepth = LEGS.slice().sort((a, b) => depth(hip[b]) - depth(hip[a]));
    const body = ["LF", "RF", "RH", "LH"].map((leg) => hip[leg]);
    const drawLeg = (leg) => {
      polyline([hip[leg], st.feet[leg]], COLORS[leg], 4);
      if (st.contact[leg]) ball(st.feet[leg], 0.022, COLORS[leg], "#ffffff");
      else ball(st.feet[leg], 0.022, "#ffffff", COLORS[leg]);
    };
    legsByDepth.slice(0, 2).forEach(drawLeg);
    polygon(body, "rgba(70, 76, 88, 0.35)", "#2d3139", 2);
    const front = lerp(hip.LF, hip.RF, 0.5);
    polyline([st.com, front], "#ffffff", 2);
    ball(st.com, 0.035, "#111111", "#ffffff");
    legsByDepth.slice(2).forEach(drawLeg);
    if (opts.forces) {
      const perNewton = 0.5 / (PLAN.robot.mass * G); // m/N: the weight is a 0.5 m arrow
      LEGS.forEach((leg) => {
        const f = st.forces[leg];
        if (st.contact[leg] && norm(f) > 1) arrow(st.feet[leg], scale(f, perNewton), "#8e44ad", 2.5);
      });
    }
  }

  function options() {
    return {
      forces: $("opt-forces").checked,
      paths: $("opt-paths").checked,
      labels: $("opt-labels").checked,
      insets: $("opt-insets").checked,
      follow: $("opt-follow").checked,
      guide: !!GUIDE && $("opt-guide").checked,
      guideHeading: !!GUIDE && $("opt-guide-heading").checked,
      guideFeet: !!GUIDE && $("opt-guide-feet").checked,
    };
  }

  let dirty = true;
  function render() {
    dirty = false;
    const dpr = window.devicePixelRatio || 1;
    const w = canvas.clientWidth;
    const h = canvas.clientHeight;
    if (canvas.width !== Math.round(w * dpr) || canvas.height !== Math.round(h * dpr)) {
      canvas.width = Math.round(w * dpr);
      canvas.height = Math.round(h * dpr);
    }
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    const opts = options();
    const st = TRAJ ? stateAt(t) : null;
    if (st && opts.follow) cam.target = [st.com[0], st.com[1], cam.target[2]];
    setupView(w, h);
    ctx.fillStyle = "#f4f6f8";
    ctx.fillRect(0, 0, w, h);
    drawGrid();
    drawTerrain(opts);
    drawStartGoal();
    drawGuide(opts);
    if (TRAJ && opts.paths) {
      LEGS.forEach((leg) => polyline(TRAJ.feet[leg], COLORS[leg], 1, [2, 3]));
    }
    drawFootholds();
    if (TRAJ) {
      polyline(TRAJ.com, "#111111", 2);
      drawRobot(st, opts);
    }
    drawStrip(st);
    updateReadout(st);
    document.body.dataset.ready = "1";
  }

  function requestRender() {
    if (!dirty) {
      dirty = true;
      window.requestAnimationFrame(() => {
        if (dirty) render();
      });
    }
  }

  // ------------------------------------------------------------------ gait strip
  function drawStrip(st) {
    const dpr = window.devicePixelRatio || 1;
    const w = strip.clientWidth;
    const h = strip.clientHeight;
    if (strip.width !== Math.round(w * dpr) || strip.height !== Math.round(h * dpr)) {
      strip.width = Math.round(w * dpr);
      strip.height = Math.round(h * dpr);
    }
    sctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    sctx.clearRect(0, 0, w, h);
    if (!TRAJ) return;
    const left = 34;
    const width = w - left - 8;
    const rowH = (h - 6) / 4;
    sctx.font = "11px sans-serif";
    sctx.textBaseline = "middle";
    LEGS.forEach((leg, r) => {
      const y = 3 + r * rowH;
      sctx.fillStyle = "#333";
      sctx.fillText(leg, 4, y + rowH / 2);
      sctx.fillStyle = COLORS[leg];
      const c = TRAJ.contact[leg];
      for (let k = 0; k < K; k++) {
        if (!c[k]) continue;
        const a = Math.max(0, TRAJ.time[k] - dt / 2);
        const b = Math.min(duration, TRAJ.time[k] + dt / 2);
        sctx.fillRect(left + (a / duration) * width, y + 2, ((b - a) / duration) * width + 0.5, rowH - 4);
      }
    });
    if (st) {
      const x = left + (st.t / duration) * width;
      sctx.fillStyle = "#111";
      sctx.fillRect(x - 1, 0, 2, h);
    }
  }

  // ------------------------------------------------------------------ readout and controls
  function updateReadout(st) {
    if (!st) return;
    $("t-readout").textContent = `t = ${st.t.toFixed(2)} s / ${duration.toFixed(2)} s (knot ${st.k})`;
    const swing = LEGS.filter((leg) => !st.contact[leg]);
    $("state-readout").textContent =
      `CoM (${st.com.map((v) => v.toFixed(3)).join(", ")}) m, ` +
      ["roll", "pitch", "yaw"].map((key) => `${key} ${((st[key] * 180) / Math.PI).toFixed(1)}°`).join(", ") + ", " +
      `margin α ${st.margin.toFixed(1)} N, swing: ${swing.length ? swing.join(" + ") : "none"}`;
    if (Math.abs(Number(slider.value) - st.t) > 1e-9) slider.value = String(st.t);
  }

  function setTime(value) {
    t = Math.min(Math.max(Number(value) || 0, 0), duration);
    requestRender();
  }

  function setPlaying(on) {
    playing = on && !!TRAJ;
    playBtn.textContent = playing ? "❚❚ Pause" : "▶ Play";
    playBtn.setAttribute("aria-pressed", playing ? "true" : "false");
    if (playing) {
      if (t >= duration - 1e-9) t = 0;
      last = null;
      window.requestAnimationFrame(tick);
    }
  }

  let last = null;
  function tick(now) {
    if (!playing) return;
    if (last !== null) {
      t += ((now - last) / 1000) * speed;
      if (t >= duration) {
        t = duration;
        setPlaying($("opt-loop").checked);
        if ($("opt-loop").checked) t = 0;
      }
    }
    last = now;
    render();
    if (playing) window.requestAnimationFrame(tick);
  }

  if (TRAJ) {
    slider.max = String(duration);
    slider.step = String(dt / 10);
    slider.value = "0";
    slider.addEventListener("input", () => {
      setPlaying(false);
      setTime(slider.value);
    });
    playBtn.addEventListener("click", () => setPlaying(!playing));
    $("speed").addEventListener("change", (e) => {
      speed = Number(e.target.value) || 1;
    });
    strip.addEventListener("click", (e) => {
      const r = strip.getBoundingClientRect();
      const left = 34;
      setPlaying(false);
      setTime(((e.clientX - r.left - left) / (r.width - left - 8)) * duration);
    });
  } else {
    slider.disabled = true;
    playBtn.disabled = true;
    strip.style.display = "none";
    $("speed").disabled = true;
  }
  ["opt-forces", "opt-paths", "opt-labels", "opt-insets", "opt-follow"]
    .concat(GUIDE ? ["opt-guide", "opt-guide-heading", "opt-guide-feet"] : [])
    .forEach((id) => $(id).addEventListener("change", requestRender));
  $("reset-view").addEventListener("click", resetView);

  function resetView() {
    cam.target = home.target.slice();
    cam.yaw = home.yaw;
    cam.pitch = home.pitch;
    cam.dist = home.dist;
    requestRender();
  }

  document.addEventListener("keydown", (e) => {
    if (e.target && (e.target.tagName === "SELECT" || e.target.tagName === "BUTTON")) return;
    if (!TRAJ) return;
    if (e.key === " ") {
      setPlaying(!playing);
      e.preventDefault();
    } else if (e.key === "ArrowRight" || e.key === "ArrowLeft") {
      // one knot, also when the slider has the focus (its own step is a tenth of a knot)
      setPlaying(false);
      setTime(Math.round(t / dt) * dt + (e.key === "ArrowRight" ? dt : -dt));
      e.preventDefault();
    } else if (e.key === "Home" || e.key === "End") {
      setPlaying(false);
      setTime(e.key === "Home" ? 0 : duration);
    }
  });

  // mouse: orbit, pan, zoom
  let drag = null;
  canvas.addEventListener("contextmenu", (e) => e.preventDefault());
  canvas.addEventListener("pointerdown", (e) => {
    drag = { x: e.clientX, y: e.clientY, pan: e.shiftKey || e.button === 2 || e.button === 1 };
    canvas.setPointerCapture(e.pointerId);
  });
  canvas.addEventListener("pointermove", (e) => {
    if (!drag) return;
    const dx = e.clientX - drag.x;
    const dy = e.clientY - drag.y;
    drag.x = e.clientX;
    drag.y = e.clientY;
    if (drag.pan) {
      const k = (cam.dist * Math.tan(FOV / 2) * 2) / canvas.clientHeight;
      cam.target = add(cam.target, add(scale(view.right, -dx * k), scale(view.up, dy * k)));
    } else {
      cam.yaw -= dx * 0.008;
      cam.pitch = Math.min(Math.max(cam.pitch + dy * 0.008, 0.05), 1.55);
    }
    requestRender();
  });
  const endDrag = () => {
    drag = null;
  };
  canvas.addEventListener("pointerup", endDrag);
  canvas.addEventListener("pointercancel", endDrag);
  canvas.addEventListener(
    "wheel",
    (e) => {
      cam.dist = Math.min(Math.max(cam.dist * Math.exp(e.deltaY * 0.001), 0.2), 60);
      requestRender();
      e.preventDefault();
    },
    { passive: false }
  );
  canvas.addEventListener("dblclick", resetView);
  window.addEventListener("resize", requestRender);

  // the plan JSON, downloadable from the page itself (no server needed)
  $("download").addEventListener("click", () => {
    const blob = new Blob([JSON.stringify(PLAN, null, 1)], { type: "application/json" });
    const a = document.createElement("a");
    a.href = URL.createObjectURL(blob);
    a.download = `${PLAN.terrain || "plan"}_${PLAN.robot.name}_${PLAN.gait}.json`;
    document.body.appendChild(a);
    a.click();
    a.remove();
    setTimeout(() => URL.revokeObjectURL(a.href), 1000);
  });

  // for scripts and tests: window.gaitplanViewer.setTime(1.2), .state()
  window.gaitplanViewer = {
    setTime: (v) => {
      setPlaying(false);
      setTime(v);
      render();
    },
    play: () => setPlaying(true),
    pause: () => setPlaying(false),
    state: () => ({ t, playing, duration, knots: K }),
    body: () => (TRAJ ? { ...stateAt(t), hips: hipsAt(stateAt(t)) } : null), // orientation (rad) and trunk corners
    guide: () => (GUIDE ? { poses: GUIDE.com.length, shown: options().guide } : null),
  };
  render();
})();
