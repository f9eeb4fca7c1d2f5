"""Figures of a comparison (PNG, matplotlib's Agg backend):

* ``compare_angles.png`` : each console part's angle (or stroke) against time, manual and
  optimal, one panel per part that moves (like the reference's Fig. 15);
* ``compare_steps.png`` : a bar chart of the step durations, optimal and manual;
* ``compare_flow.png`` : the pump flow against time for both, with the pump's flow.
"""

from __future__ import annotations

import io
import math
from pathlib import Path

import numpy as np

from flexdrake.compare.steps import task_steps

# what a panel shows: (title, unit, positions averaged); bends are the mean of the four joints
_PANELS = [
    ("crawler_turn", "deg", ["crawler_qz"]),
    ("crawler x", "m", ["crawler_x"]),
    ("crawler y", "m", ["crawler_y"]),
    ("turn1", "deg", ["turn1"]),
    ("swing1", "deg", ["swing1"]),
    ("swing2", "deg", ["swing2"]),
    ("bend (+down)", "deg", "qy"),
    ("bend (+right)", "deg", "qx"),
    ("swing3", "deg", ["swing3"]),
    ("suspension", "m", ["suspension"]),
    ("turn2", "deg", ["turn2"]),
    ("grip opening", "m", ["grip"]),
]


def _series(names: list[str], Q: np.ndarray, which) -> np.ndarray:
    if isinstance(which, str):
        idx = [i for i, n in enumerate(names) if n.startswith("arm") and n.endswith(which)]
    else:
        idx = [names.index(n) for n in which]
    return Q[:, idx].mean(axis=1)


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    return buf.getvalue()


def angles_png(names, t_opt, Q_opt, t_man, Q_man) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = []
    for title, unit, which in _PANELS:
        a, b = _series(names, Q_opt, which), _series(names, Q_man, which)
        scale = math.degrees(1.0) if unit == "deg" else 1.0
        if np.ptp(a) * scale < 1e-3 and np.ptp(b) * scale < 1e-3:
            continue
        panels.append((title, unit, a * scale, b * scale))
    n = max(len(panels), 1)
    fig, axes = plt.subplots(n, 1, figsize=(9, 1.6 * n + 0.8), sharex=True, squeeze=False)
    for ax, (title, unit, a, b) in zip(axes[:, 0], panels, strict=False):
        ax.plot(t_man, b, color="tab:red", lw=1.4, label="manual (one part at a time)")
        ax.plot(t_opt, a, color="tab:blue", lw=1.4, label="optimal (coordinated)")
        ax.set_ylabel(f"{title}\n[{unit}]", fontsize=8)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(loc="upper right", fontsize=8)
    axes[-1, 0].set_xlabel("time [s]")
    fig.suptitle("Operation parts against time: manual and optimal")
    fig.tight_layout()
    data = _png(fig)
    plt.close(fig)
    return data


def steps_png(steps: list[dict]) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [s["name"] for s in steps]
    x = np.arange(len(names))
    fig, ax = plt.subplots(figsize=(max(6, 0.9 * len(names) + 2), 4))
    opt = [s["optimal_s"] for s in steps]
    man = [s["manual_s"] for s in steps]
    ax.bar(x - 0.2, opt, 0.4, label="optimal", color="tab:blue")
    ax.bar(x + 0.2, man, 0.4, label="manual", color="tab:red")
    for i, s in enumerate(steps):
        ax.text(x[i] + 0.2, man[i], str(s["operations"]), ha="center", va="bottom", fontsize=7)
    ax.set_xticks(x, names, rotation=30, ha="right")
    ax.set_ylabel("duration [s]")
    ax.set_title("Step durations (numbers: manual operations)")
    ax.legend()
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    data = _png(fig)
    plt.close(fig)
    return data


def flow_png(series: dict, pump_l_min: float) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 3.5))
    for key, color in (("manual", "tab:red"), ("optimal", "tab:blue")):
        if key in series:
            t, f = series[key]
            ax.plot(t, f, color=color, lw=1.2, label=key)
    ax.axhline(pump_l_min, color="k", ls="--", lw=1, label=f"pump {pump_l_min:.0f} l/min")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("pump flow [l/min]")
    ax.set_title("Pump flow: manual and optimal")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    data = _png(fig)
    plt.close(fig)
    return data


def write_figures(comparison, out_dir) -> dict[str, str]:
    """Write the three PNGs of ``comparison`` to ``out_dir`` (atomically). {name: path}."""
    from flexdrake.config import write_atomic

    out = Path(out_dir)
    plan, run = comparison.plan, comparison.run
    names = list(run.position_names)
    files = {
        "compare_angles.png": angles_png(names, plan.trajectory.t, plan.trajectory.q, run.t, run.Q),
        "compare_steps.png": steps_png(comparison.steps),
        "compare_flow.png": flow_png(comparison.flow_series, comparison.flow["pump_flow_l_min"]),
    }
    files |= task_pngs(comparison)  # the task steps: the task path against both tool paths
    return {k: str(write_atomic(out / k, v)) for k, v in files.items()}


# -- the task steps: the task path against both tool-point paths ---------------------------
def _tool_points(robot, names, Q, p_T):
    from flexdrake.ik.track import Tracker

    idx = [names.index(n) for n in robot.position_names]
    tr = Tracker(robot, np.ones(robot.nq, bool), p_T)
    return tr.poses(np.asarray(Q)[:, idx])[0]


def task_pngs(comparison) -> dict[str, bytes]:
    """{``compare_task_<step>.png``: PNG} for every task step of the comparison."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plan, run = comparison.plan, comparison.run
    if plan is None or run is None:
        return {}
    robot = getattr(comparison, "robot", None)
    tasks = task_steps(plan)
    if not tasks or robot is None:
        return {}
    man = {s["name"]: s for s in comparison.steps}
    out = {}
    for s in tasks:
        p_T = np.asarray(s.task.get("tool_point_m", [0.0, 0.0, 0.0]), float)
        tr = plan.trajectory
        sel = (tr.t >= s.t_start_s) & (tr.t <= s.t_end_s)
        P_opt = _tool_points(robot, list(tr.position_names), tr.q[sel], p_T)
        m = man.get(s.name, {})
        a = m.get("manual_start_s")
        b = m.get("manual_end_s")
        P_man = None
        if a is not None and b is not None:
            selm = (run.t >= a) & (run.t <= b)
            if selm.any():
                P_man = _tool_points(robot, list(run.position_names), run.Q[selm], p_T)
        path = np.asarray(s.task.get("path_m", []), float).reshape(-1, 3)
        fig, axes = plt.subplots(1, 2, figsize=(10, 4.5))
        for ax, (i, j, lab) in zip(
            axes, ((0, 1, "top (x, y)"), (0, 2, "side (x, z)")), strict=True
        ):
            if len(path):
                ax.plot(path[:, i], path[:, j], "k-", lw=3, alpha=0.35, label="task path")
            ax.plot(P_opt[:, i], P_opt[:, j], "b-", lw=1, label="optimal tool point")
            if P_man is not None:
                ax.plot(P_man[:, i], P_man[:, j], "r--", lw=1, label="manual tool point")
            ax.set_title(f"{s.name} ({s.kind}, {s.task.get('mode', '')}): {lab}")
            ax.set_aspect("equal", adjustable="datalim")
            ax.set_xlabel("m")
        axes[0].legend(loc="best", fontsize=8)
        fig.tight_layout()
        out[f"compare_task_{s.name}.png"] = _png(fig)
        plt.close(fig)
    return out
