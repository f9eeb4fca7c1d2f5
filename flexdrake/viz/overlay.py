"""The text overlay and the camera presets of a static Meshcat replay.

Drake's ``Meshcat.StaticHtml()`` gives one HTML page holding Meshcat's viewer (``viewer``, a
global of the page) and the scene. We add, before ``</body>``, a small fixed ``<div>`` and a
script that reads the animation's clock (``viewer.animator.time``, the time slider's value)
on every browser frame and shows the time, the current step, its clearance and any contact;
four buttons (and keys 1-4) put the camera at the named presets, and a button (key C)
switches the cut-away view (:mod:`flexdrake.viz.cutaway`). The page stays self-contained
and offline.

The clock is the slider's value in every state: playing (Meshcat sets it from its clips each
frame), paused and dragged (the slider sets it), and seeked from code: Meshcat's own
``animator.seek`` moves the posture but not the clock, so the script wraps it to move the
clock too. The frame loop re-arms itself before it draws, so an error cannot freeze the text.
"""

from __future__ import annotations

import html
import json

from flexdrake.viz.cutaway import JS as _CUT_JS

_CSS = """
#flexdrake-overlay { position: fixed; left: 10px; top: 10px; z-index: 10;
  font: 13px/1.35 monospace; color: #fff; background: rgba(0,0,0,0.62);
  padding: 8px 10px; border-radius: 4px; pointer-events: auto; max-width: 42vw; }
#flexdrake-overlay .fd-title { font-weight: bold; margin-bottom: 4px; }
#flexdrake-overlay .fd-contact { color: #ff5050; font-weight: bold; }
#flexdrake-overlay button { font: 12px monospace; margin: 4px 4px 0 0; }
"""

_JS = r"""
(function () {
  const D = JSON.parse(document.getElementById('flexdrake-data').textContent);
  const el = (id) => document.getElementById(id);
  function clockOnSeek(a) {
    // Meshcat's seek poses the clips at tau but leaves the clock (the slider) where it was
    if (!a || a.flexdrakeSeek) return;
    const seek = a.seek.bind(a);
    a.seek = function (tau) {
      seek(tau);
      const c = Math.max(0, Math.min(a.duration || 0, tau));
      if (a.time !== c) a.display_progress(c);
    };
    a.flexdrakeSeek = true;
  }
  function animTime() {
    const a = viewer.animator;  // its clock: the latest of the clips' times (or the slider's)
    clockOnSeek(a);
    return (a && typeof a.time === 'number' && isFinite(a.time)) ? a.time : 0.0;
  }
  function fmt(v, unit) {
    return (v === null || v === undefined) ? '-' : (v * 1000).toFixed(1) + ' mm';
  }
  function clearanceAt(t) {
    const c = D.clearance;
    if (!c || !c.values.length) return null;
    const k = Math.max(0, Math.min(c.values.length - 1, Math.round((t - c.t0) / c.dt)));
    return c.values[k];
  }
  let failed = false;
  function update() {
    requestAnimationFrame(update);  // first: an error below must not stop the loop
    try {
      show();
      cutUpdate();
    } catch (e) {
      if (!failed) console.error('flexdrake overlay:', e);
      failed = true;
    }
  }
  function show() {
    const tau = animTime();
    const t = D.t0 + tau;
    let step = null;
    for (const s of D.steps) { if (t >= s.t_start_s - 1e-9 && t <= s.t_end_s + 1e-9) step = s; }
    el('fd-time').textContent = 't = ' + t.toFixed(2) + ' s / ' + D.t_end.toFixed(2) + ' s';
    el('fd-step').textContent = step
      ? 'step ' + (step.index + 1) + '/' + D.steps.length + ': ' + step.name +
        (step.kind ? ' (' + step.kind + ')' : '') + ', clearance ' + fmt(step.min_clearance_m)
      : (D.steps.length ? 'step: -' : '');
    let g = null;
    for (const s of (D.ghost_steps || [])) {
      if (t >= s.t_start_s - 1e-9 && t <= s.t_end_s + 1e-9) g = s;
    }
    el('fd-ghost').textContent = g
      ? D.ghost_label + ' ' + (g.index + 1) + '/' + D.ghost_steps.length + ': ' + g.name : '';
    const c = clearanceAt(t);
    el('fd-clear').textContent = (c === null) ? '' : 'clearance now ' + fmt(c);
    const hits = D.contacts.filter((k) => t >= k.t_start_s - 1e-9 && t <= k.t_end_s + 1e-9);
    el('fd-contact').textContent = hits.length
      ? 'CONTACT: ' + hits.map((k) => k.parts.join(', ')).join('; ') : '';
    const holding = (D.held || []).some((h) => t >= h.t_start_s && t <= h.t_end_s);
    el('fd-held').textContent = holding ? 'holding the object' : '';
    window.flexdrakeTime = t;
    el('fd-time').dataset.t = String(t);
  }
  function camera(name) {
    const p = D.cameras[name];
    if (!p) return;
    // Meshcat's camera lives in a y-up frame: (x, y, z)_world -> (x, z, -y)
    viewer.camera.position.set(p.position[0], p.position[2], -p.position[1]);
    viewer.controls.target.set(p.target[0], p.target[2], -p.target[1]);
    viewer.controls.update();
    viewer.set_dirty();
  }
  window.flexdrakeCamera = camera;
  window.flexdrakeSeek = function (t) {
    const a = viewer.animator;
    clockOnSeek(a);
    a.pause(); a.seek(t - D.t0);
  };
__CUT__
  const bar = el('fd-cams');
  Object.keys(D.cameras).forEach((name, i) => {
    const b = document.createElement('button');
    b.textContent = (i + 1) + ' ' + name;
    b.onclick = () => camera(name);
    bar.appendChild(b);
  });
  if (D.cutaway) {
    const b = document.createElement('button');
    b.id = 'fd-cut';
    b.title = 'hide the ceiling and the room between the camera and the robot (key C)';
    b.onclick = () => window.flexdrakeCutaway();
    bar.appendChild(b);
  }
  document.addEventListener('keydown', (e) => {
    if (e.target && (e.target.tagName === 'INPUT' || e.target.tagName === 'TEXTAREA')) return;
    const names = Object.keys(D.cameras);
    const k = parseInt(e.key, 10);
    if (k >= 1 && k <= names.length) camera(names[k - 1]);
    if ((e.key === 'c' || e.key === 'C') && D.cutaway) window.flexdrakeCutaway();
  });
  requestAnimationFrame(update);
})();
"""


def overlay_html(data: dict) -> str:
    """The overlay's HTML (style, div, data and script) for ``data``:

    t0, t_end : float, s; title : str; legend : list[str]
    steps : list of {index, name, kind, t_start_s, t_end_s, min_clearance_m}
    contacts : list of {t_start_s, t_end_s, parts}
    clearance : {t0, dt, values} or None (metres)
    cameras : {name: {position: [x, y, z], target: [x, y, z]}} (world frame, metres)
    cutaway : None, or {on, floor_z, ceiling_z, near_margin_m, room: [node names], robot:
        [node names]} (:func:`flexdrake.viz.cutaway.settings`)
    """
    payload = json.dumps(data, allow_nan=False).replace("<", "\\u003c").replace(">", "\\u003e")
    legend = "".join(f"<div>{html.escape(line)}</div>" for line in data.get("legend", []))
    title = html.escape(data.get("title", ""))
    return (
        f"<style>{_CSS}</style>\n"
        '<div id="flexdrake-overlay">'
        f'<div class="fd-title">{title}</div>'
        '<div id="fd-time"></div><div id="fd-step"></div><div id="fd-ghost"></div>'
        '<div id="fd-clear"></div><div id="fd-held"></div>'
        f'<div id="fd-contact" class="fd-contact"></div>{legend}<div id="fd-cams"></div></div>\n'
        f'<script type="application/json" id="flexdrake-data">{payload}</script>\n'
        f"<script>{_JS.replace('__CUT__', _CUT_JS)}</script>\n"
    )


def inject(html: str, snippet: str, title: str = "") -> str:
    """``html`` with ``snippet`` inserted before its last ``</body>`` (and its ``<title>``
    set to ``title`` when given)."""
    import html as _html

    if title:
        html = html.replace(
            "<title>Drake MeshCat</title>", f"<title>{_html.escape(title)}</title>", 1
        )
    k = html.rfind("</body>")
    if k < 0:
        return html + snippet
    return html[:k] + snippet + html[k:]
