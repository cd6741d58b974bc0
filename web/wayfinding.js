// Where the goal is: its bearing from the robot, whether the 3-D view's camera can see it
// (the server relays the browser's own viser camera to the page), and a top-down minimap of
// the world, the robot and its heading, the goal and the laser fan. Used by game.js and
// replay.js; nothing here talks to the server.
"use strict";

const Wayfinding = (() => {
  const BEACON_HEIGHTS = [0, 1, 2, 3]; // metres: the goal's column in the 3-D view (viser_world)
  const EDGE = 0.95; // a point this close to the view's edge counts as out of view
  const FAN = ["#e12828", "#f59614", "#ebcd28", "#46b95f"]; // by range, as the 3-D view

  function wrapDeg(deg) {
    return ((deg + 540) % 360) - 180;
  }

  /** Degrees from the robot's heading to the goal, positive to the left (the server's
   * goal_heading observation times 180). */
  function bearingDeg(pose, goal) {
    const [x, y, yaw] = pose;
    return wrapDeg((Math.atan2(goal[1] - y, goal[0] - x) - yaw) * 180 / Math.PI);
  }

  const sub = (a, b) => [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
  const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
  const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
  const unit = (a) => { const n = Math.hypot(...a) || 1; return [a[0] / n, a[1] / n, a[2] / n]; };

  /** A world point in normalised view coordinates (-1..1 across, -1..1 bottom to top) and
   * its depth, for a camera {position, look_at, up, fov (vertical, rad)} and aspect w/h. */
  function project(camera, point, aspect) {
    const forward = unit(sub(camera.look_at, camera.position));
    const right = unit(cross(forward, camera.up));
    const up = cross(right, forward);
    const d = sub(point, camera.position);
    const depth = dot(d, forward);
    const t = Math.tan(camera.fov / 2);
    return { x: dot(d, right) / (depth * t * aspect), y: dot(d, up) / (depth * t), depth };
  }

  /** Whether any part of the goal's beacon is inside the view. */
  function goalInView(camera, goal, aspect) {
    if (!camera || !goal) return false;
    return BEACON_HEIGHTS.some((z) => {
      const p = project(camera, [goal[0], goal[1], z], aspect);
      return p.depth > 0 && Math.abs(p.x) <= EDGE && Math.abs(p.y) <= EDGE;
    });
  }

  /** Point the needle at the goal (up on screen = straight ahead, as the camera looks
   * over the robot); hidden while the goal is in view. The needle glyph points right, so
   * its rotation is -90 - bearing degrees. Returns the bearing shown. */
  function updateArrow(element, { pose, goal, camera, aspect }) {
    if (!pose || !goal) { element.hidden = true; return null; }
    const bearing = bearingDeg(pose, goal);
    element.hidden = goalInView(camera, goal, aspect);
    element.querySelector(".needle").style.transform = `rotate(${-90 - bearing}deg)`;
    element.dataset.bearing = bearing.toFixed(1);
    element.querySelector(".distance").textContent =
      `goal ${Math.hypot(goal[0] - pose[0], goal[1] - pose[1]).toFixed(1)} m`;
    return bearing;
  }

  function band(range, danger, rangeMax) {
    const edges = [danger.collision_distance, danger.proximity_distance, rangeMax / 2];
    return edges.filter((e) => range >= e).length;
  }

  /** Draw the whole world north-up: solids, goal, the path of an earlier best drive of
   * this mission (``ghost``: poses), the laser fan (ranges in metres) and the robot as an
   * arrow along its heading. */
  function drawMinimap(canvas, scene, { pose, goal, ranges, ghost }) {
    const dpr = window.devicePixelRatio || 1;
    const w = canvas.clientWidth, h = canvas.clientHeight;
    if (canvas.width !== Math.round(w * dpr)) { canvas.width = Math.round(w * dpr); canvas.height = Math.round(h * dpr); }
    const ctx = canvas.getContext("2d");
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    ctx.clearRect(0, 0, w, h);
    const [x0, x1] = scene.bounds.x, [y0, y1] = scene.bounds.y;
    const pad = 6, s = Math.min((w - 2 * pad) / (x1 - x0), (h - 2 * pad) / (y1 - y0));
    const ox = (w - s * (x1 - x0)) / 2, oy = (h - s * (y1 - y0)) / 2;
    const X = (x) => ox + (x - x0) * s, Y = (y) => h - oy - (y - y0) * s;
    ctx.fillStyle = scene.colors.ground;
    ctx.fillRect(X(x0), Y(y1), (x1 - x0) * s, (y1 - y0) * s);
    const solid = (o, color) => {
      ctx.fillStyle = color;
      ctx.save();
      ctx.translate(X(o.position[0]), Y(o.position[1]));
      if (o.shape === "box") {
        ctx.rotate(-o.yaw);
        ctx.fillRect(-o.size[0] * s / 2, -o.size[1] * s / 2, o.size[0] * s, o.size[1] * s);
      } else {
        ctx.beginPath(); ctx.arc(0, 0, Math.max(o.radius * s, 1), 0, 2 * Math.PI); ctx.fill();
      }
      ctx.restore();
    };
    for (const o of scene.obstacles) solid(o, scene.colors[o.shape]);
    for (const wall of scene.walls) solid(wall, scene.colors.wall);
    if (goal) {
      ctx.fillStyle = "#e11e1e";
      ctx.beginPath(); ctx.arc(X(goal[0]), Y(goal[1]), Math.max(scene.danger.goal_radius * s, 4), 0, 2 * Math.PI); ctx.fill();
    }
    if (ghost && ghost.length > 1) {
      ctx.strokeStyle = "#5d6678"; ctx.lineWidth = 1.5; ctx.setLineDash([3, 3]);
      ctx.beginPath();
      ghost.forEach(([gx, gy], i) => (i ? ctx.lineTo(X(gx), Y(gy)) : ctx.moveTo(X(gx), Y(gy))));
      ctx.stroke(); ctx.setLineDash([]);
    }
    if (!pose) return;
    const [x, y, yaw] = pose;
    if (ranges) {
      ctx.lineWidth = 1;
      scene.laser.angles.forEach((a, i) => {
        ctx.strokeStyle = FAN[band(ranges[i], scene.danger, scene.laser.range_max)];
        ctx.beginPath(); ctx.moveTo(X(x), Y(y));
        ctx.lineTo(X(x + ranges[i] * Math.cos(yaw + a)), Y(y + ranges[i] * Math.sin(yaw + a)));
        ctx.stroke();
      });
    }
    ctx.save();
    ctx.translate(X(x), Y(y)); ctx.rotate(-yaw);
    ctx.fillStyle = "#12735a"; ctx.strokeStyle = "#fff"; ctx.lineWidth = 1.5;
    ctx.beginPath(); ctx.moveTo(9, 0); ctx.lineTo(-6, 6); ctx.lineTo(-2, 0); ctx.lineTo(-6, -6); ctx.closePath();
    ctx.fill(); ctx.stroke();
    ctx.restore();
  }

  /** One line about software or missing WebGL (viser's own notice is hidden in the view). */
  function webglHint() {
    const gl = document.createElement("canvas").getContext("webgl2") ||
      document.createElement("canvas").getContext("webgl");
    if (!gl) return "This browser cannot draw 3-D (WebGL is off): use the map.";
    const info = gl.getExtension("WEBGL_debug_renderer_info");
    const renderer = info ? String(gl.getParameter(info.UNMASKED_RENDERER_WEBGL)) : "";
    return /swiftshader|llvmpipe|softpipe|software/i.test(renderer)
      ? "3-D is drawn in software (no GPU): it may be slow." : "";
  }

  return { bearingDeg, project, goalInView, updateArrow, drawMinimap, webglHint };
})();
