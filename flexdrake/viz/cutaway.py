"""The cut-away ("dollhouse") view of a replay: a closed room seen with the robot inside.

A real room has a ceiling and four walls, so from any camera outside it a replay shows the
outside of a box. Back-face culling cannot fix that in general: a wall is a solid (a CAD
box has faces toward the room *and* away from it) and a meshed scan's normals are not
reliably oriented. The cut-away uses no normals at all. On every browser frame, each room
fragment (the environment's meshes and the unknown-space boxes) at world point p is
discarded when

- p is above the **ceiling cut** ``ceiling_z`` (the highest point of the robot, its ghost and
  its held objects over the whole replay, plus ``CEILING_CLEARANCE_M``): the ceiling, and
  anything higher than the robot ever reaches, is gone; or
- p is nearer to the camera, along its viewing axis, than the robot's nearest point minus
  ``NEAR_MARGIN_M``, and above the **floor cut** ``floor_z`` (the crawler's lowest point
  plus ``FLOOR_CLEARANCE_M``): the walls, pipes and cabinets between the camera and the robot
  are gone, the floor stays.

A point farther along the viewing axis than every point of the robot cannot hide any of it
(for a perspective camera, depth along the axis grows along every ray), so what is left can
only hide the robot where it lies within the margin of the robot's own depth range. The
robot's nearest point is taken each frame from the bounding boxes of its visible meshes, so
the cut follows the camera (presets, or orbiting with the mouse) and the robot while it
plays, pauses or is scrubbed. The robot, its loci and the contact markers are never cut.
The overlay's ``cut-away`` button (key C) shows the whole room again.

The discard is a few lines added to three.js's own shaders of the room's materials
(``onBeforeCompile``), driven by uniforms; nothing is recompiled per frame.
"""

from __future__ import annotations

import numpy as np

#: The floor stays below the crawler's lowest point plus this (m).
FLOOR_CLEARANCE_M = 0.05
#: Everything above the robot's highest point plus this is cut (m).
CEILING_CLEARANCE_M = 0.15
#: Room within this depth (m, along the viewing axis) in front of the robot's nearest point
#: stays: an obstacle the robot touches on the camera's side is kept.
NEAR_MARGIN_M = 0.3


def shape_corners(shape) -> np.ndarray | None:
    """(8, 3) float, m: the corners of ``shape``'s bounding box in its own frame (Drake's
    Box, Cylinder and Capsule along z, Sphere, Ellipsoid, Mesh and Convex through their convex
    hull); None for a kind not handled."""
    from pydrake.geometry import Box, Capsule, Convex, Cylinder, Ellipsoid, Mesh, Sphere

    if isinstance(shape, Box):
        h = 0.5 * np.array([shape.width(), shape.depth(), shape.height()])
    elif isinstance(shape, Cylinder):
        h = np.array([shape.radius(), shape.radius(), 0.5 * shape.length()])
    elif isinstance(shape, Capsule):
        r = shape.radius()
        h = np.array([r, r, 0.5 * shape.length() + r])
    elif isinstance(shape, Sphere):
        h = np.full(3, shape.radius())
    elif isinstance(shape, Ellipsoid):
        h = np.array([shape.a(), shape.b(), shape.c()])
    elif isinstance(shape, Mesh | Convex):
        hull = shape.GetConvexHull()
        V = np.array([hull.vertex(i) for i in range(hull.num_vertices())], float)
        lo, hi = V.min(axis=0), V.max(axis=0)
        signs = np.array([[i >> 2 & 1, i >> 1 & 1, i & 1] for i in range(8)], float)
        return lo + signs * (hi - lo)
    else:
        return None
    signs = np.array([[i >> 2 & 1, i >> 1 & 1, i & 1] for i in range(8)], float) * 2 - 1
    return signs * h


def body_points(body) -> np.ndarray:
    """(k, 3) float, m: the bounding-box corners of every illustration geometry of ``body``
    (a :class:`flexdrake.viz.scene.BodyGeometry`), in the body's frame."""
    out = []
    for shape, X in zip(body.shapes, body.X_BG, strict=True):
        c = shape_corners(shape)
        if c is not None:
            X = np.asarray(X, float)
            out.append(c @ X[:3, :3].T + X[:3, 3])
    return np.concatenate(out) if out else np.zeros((0, 3))


def heights(bodies, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(lowest, highest), each (m, n_bodies) float, m: the lowest and highest z of each body's
    geometry (bounding-box corners) at each of the m frames of X (m, n_bodies, 4, 4)."""
    m = len(X)
    lo = np.full((m, len(bodies)), np.inf)
    hi = np.full((m, len(bodies)), -np.inf)
    for j, b in enumerate(bodies):
        P = body_points(b)
        if len(P):
            z = X[:, j, 2, :3] @ P.T + X[:, j, 2, 3][:, None]  # (m, k)
            lo[:, j], hi[:, j] = z.min(axis=1), z.max(axis=1)
    return lo, hi


def settings(bodies, X: np.ndarray, extra_top: float = -np.inf, on: bool = True) -> dict:
    """The cut-away's settings for the overlay's data (metres, world frame).

    bodies : the robot's bodies (:func:`flexdrake.viz.scene.robot_bodies`), the first its base
    X : (m, n_bodies, 4, 4) float, their poses at every frame (the robot's and the ghost's
        frames stacked, when there is a ghost)
    extra_top : highest point of anything else the robot carries (held objects), m
    """
    lo, hi = heights(bodies, X)
    top = max(float(np.max(hi[np.isfinite(hi)], initial=-np.inf)), float(extra_top))
    base = lo[:, 0] if np.isfinite(lo[:, 0]).any() else lo.min(axis=1)
    floor = float(np.min(base[np.isfinite(base)], initial=0.0))
    return {
        "on": bool(on),
        "floor_z": round(floor + FLOOR_CLEARANCE_M, 4),
        "ceiling_z": round(top + CEILING_CLEARANCE_M, 4) if np.isfinite(top) else 1e9,
        "near_margin_m": NEAR_MARGIN_M,
        "room": ["room", "unknown"],
        "robot": ["robot", "ghost", "held"],
    }


#: The browser side (run inside the overlay's script, which defines D and el).
JS = r"""
  const CUT = D.cutaway;
  const cut = { on: !!(CUT && CUT.on), mats: [], meshes: [], dirty: true, frame: 1, ready: false,
                U: { fdOn: { value: 0.0 }, fdCam: { value: [0, 0, 0] },
                     fdDir: { value: [0, 0, -1] }, fdNear: { value: -1e9 },
                     fdFloor: { value: 0.0 }, fdCeil: { value: 1e9 } } };
  function cutNode(name) {  // (find() would create a missing node)
    const c = viewer.scene_tree.children[name];
    return c ? c.object : null;
  }
  function cutMaterials() {
    // three.js shaders of the room's materials, plus the discard of the cut (see cutaway.py)
    if (!CUT) return;
    for (const name of CUT.room) {
      const root = cutNode(name);
      if (!root) continue;
      root.traverse((o) => {
        if (!o.material) return;
        for (const m of (Array.isArray(o.material) ? o.material : [o.material])) {
          if (m.flexdrakeCut) continue;
          m.flexdrakeCut = true;
          m.onBeforeCompile = (sh) => {
            Object.assign(sh.uniforms, cut.U);
            sh.vertexShader = 'varying vec3 vFdWorld;\n' + sh.vertexShader.replace(
              '#include <begin_vertex>',
              '#include <begin_vertex>\n  vFdWorld = (modelMatrix * vec4(transformed, 1.0)).xyz;');
            sh.fragmentShader = 'varying vec3 vFdWorld;\nuniform float fdOn, fdNear, fdFloor, ' +
              'fdCeil;\nuniform vec3 fdCam, fdDir;\n' + sh.fragmentShader.replace(
              '#include <clipping_planes_fragment>',
              '#include <clipping_planes_fragment>\n  if (fdOn > 0.5 && (vFdWorld.y > fdCeil ||' +
              ' (vFdWorld.y > fdFloor && dot(vFdWorld - fdCam, fdDir) < fdNear))) discard;');
          };
          m.customProgramCacheKey = () => 'flexdrake-cutaway';
          m.needsUpdate = true;
          cut.mats.push(m);
        }
      });
    }
    // three.js's world is y-up, (x, y, z)_drake -> (x, z, -y): heights are its y
    cut.U.fdFloor.value = CUT.floor_z;
    cut.U.fdCeil.value = CUT.ceiling_z;
  }
  function cutRobotMeshes() {
    const out = [];
    for (const name of CUT.robot) {
      const root = cutNode(name);
      if (!root) continue;
      root.traverse((o) => {
        if (!o.isMesh || !o.geometry) return;
        if (!o.geometry.boundingBox) o.geometry.computeBoundingBox();
        const b = o.geometry.boundingBox;
        const c = [];
        for (let i = 0; i < 8; i++) {
          c.push([(i & 4) ? b.max.x : b.min.x, (i & 2) ? b.max.y : b.min.y,
                  (i & 1) ? b.max.z : b.min.z]);
        }
        out.push({ o: o, c: c, root: root });
      });
    }
    return out;
  }
  function shown(o, root) {
    // hidden below the root (a held object out of its interval, a contact's red copy); the
    // root itself may be hidden (Meshcat's tree) and the cut stays where the robot is
    for (let p = o; p && p !== root; p = p.parent) { if (!p.visible) return false; }
    return true;
  }
  function cutUpdate() {
    if (!CUT) { window.flexdrakeCutReady = true; return; }
    // scan every frame until the scene has arrived (its animation comes last), then now
    // and then
    const loaded = !!(viewer.animator && viewer.animator.actions.length);
    if (!cut.ready || (cut.frame++ % 120) === 0) {
      cutMaterials();
      cut.meshes = cutRobotMeshes();
      if (loaded && !cut.ready) { cut.ready = true; window.flexdrakeCutReady = true; }
    }
    const cam = viewer.camera;
    cam.updateWorldMatrix(true, false);
    const e = cam.matrixWorld.elements;
    const p = [e[12], e[13], e[14]];
    let d = [-e[8], -e[9], -e[10]];  // a camera looks along its -z
    const n = Math.hypot(d[0], d[1], d[2]) || 1;
    d = [d[0] / n, d[1] / n, d[2] / n];
    let near = Infinity;
    for (const m of cut.meshes) {
      if (!shown(m.o, m.root)) continue;
      m.o.updateWorldMatrix(true, false);
      const w = m.o.matrixWorld.elements;
      for (const c of m.c) {
        const x = w[0] * c[0] + w[4] * c[1] + w[8] * c[2] + w[12];
        const y = w[1] * c[0] + w[5] * c[1] + w[9] * c[2] + w[13];
        const z = w[2] * c[0] + w[6] * c[1] + w[10] * c[2] + w[14];
        near = Math.min(near, (x - p[0]) * d[0] + (y - p[1]) * d[1] + (z - p[2]) * d[2]);
      }
    }
    near = isFinite(near) ? near - CUT.near_margin_m : -1e9;
    const U = cut.U;
    const on = cut.on ? 1.0 : 0.0;
    const moved = Math.abs(U.fdNear.value - near) > 1e-4 || U.fdOn.value !== on ||
      [0, 1, 2].some((i) => Math.abs(U.fdCam.value[i] - p[i]) > 1e-4 ||
                            Math.abs(U.fdDir.value[i] - d[i]) > 1e-6);
    if (moved || cut.dirty) {
      for (let i = 0; i < 3; i++) { U.fdCam.value[i] = p[i]; U.fdDir.value[i] = d[i]; }
      U.fdNear.value = near;
      U.fdOn.value = on;
      cut.dirty = false;
      viewer.set_dirty();
    }
    const b = el('fd-cut');
    if (b) b.textContent = 'C cut-away: ' + (cut.on ? 'on' : 'off');
  }
  window.flexdrakeCutaway = function (on) {
    cut.on = (on === undefined) ? !cut.on : !!on;
    cut.dirty = true;
    return cut.on;
  };
"""
