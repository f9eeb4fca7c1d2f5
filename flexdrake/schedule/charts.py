"""Gantt charts: plotly (HTML) and matplotlib (PNG). The critical path is red, robot
activities are hatched and marked, and a second CPM (before an update or recovery) is drawn
as thin grey bars behind."""

from __future__ import annotations

import os
from pathlib import Path

from flexdrake.schedule.model import ScheduleError

RED, BLUE, GREY = "#d62728", "#1f77b4", "#9e9e9e"


def gantt(result, path: str | os.PathLike, *, before=None, title: str = "") -> Path:
    """Draw ``result`` (a CpmResult) to ``path`` (.html: plotly, .png: matplotlib), with
    ``before`` (another CpmResult of the same activities) overlaid. Written atomically."""
    path = Path(path)
    ext = path.suffix.lower()
    if ext not in (".html", ".png"):
        raise ScheduleError(f"{path}: expected a .html (plotly) or .png (matplotlib) file")
    rows = list(result.activities)
    prev = before.by_id() if before is not None else {}
    if ext == ".html":
        return _plotly(rows, prev, result, path, title)
    return _matplotlib(rows, prev, result, path, title)


def _label(a) -> str:
    return f"{a.id} {'[robot] ' if a.robot else ''}{a.name}".strip()


def _plotly(rows, prev, result, path, title):
    import plotly.graph_objects as go

    from flexdrake.config import write_atomic

    y = [_label(a) for a in rows]
    fig = go.Figure()
    if prev:
        b = [prev.get(a.id) for a in rows]
        fig.add_bar(
            y=y,
            x=[(p.ef_h - p.es_h) if p else 0 for p in b],
            base=[p.es_h if p else 0 for p in b],
            orientation="h",
            marker_color=GREY,
            opacity=0.55,
            width=0.35,
            name="before",
            offset=0.05,
        )
    for crit in (True, False):
        sel = [a for a in rows if a.critical == crit]
        if not sel:
            continue
        fig.add_bar(
            y=[_label(a) for a in sel],
            x=[a.ef_h - a.es_h for a in sel],
            base=[a.es_h for a in sel],
            orientation="h",
            name="critical" if crit else "with float",
            marker_color=RED if crit else BLUE,
            marker_pattern_shape=["/" if a.robot else "" for a in sel],
            customdata=[[a.total_float_h, a.es_date or "", a.ef_date or ""] for a in sel],
            hovertemplate="%{y}<br>ES %{base:.2f} h, EF %{x:.2f} h long<br>"
            "total float %{customdata[0]:.2f} h<br>%{customdata[1]} - %{customdata[2]}"
            "<extra></extra>",
        )
    fig.update_layout(
        title=title or "Gantt",
        barmode="overlay",
        xaxis_title="hours from the project start",
        yaxis={"autorange": "reversed", "categoryorder": "array", "categoryarray": y},
        height=max(300, 28 * len(rows) + 120),
    )
    fig.add_vline(x=result.project_finish_h, line_dash="dash", line_color=RED)
    return write_atomic(path, fig.to_html(include_plotlyjs=True, full_html=True))


def _matplotlib(rows, prev, result, path, title):
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from flexdrake.config import write_atomic

    fig, ax = plt.subplots(figsize=(11, max(3.0, 0.38 * len(rows) + 1.2)))
    for k, a in enumerate(rows):
        p = prev.get(a.id)
        if p is not None:
            ax.barh(k + 0.28, p.ef_h - p.es_h, left=p.es_h, height=0.22, color=GREY)
        ax.barh(
            k,
            a.ef_h - a.es_h,
            left=a.es_h,
            height=0.5,
            color=RED if a.critical else BLUE,
            hatch="//" if a.robot else None,
            edgecolor="black" if a.robot else None,
        )
    ax.set_yticks(range(len(rows)), [_label(a) for a in rows], fontsize=8)
    ax.invert_yaxis()
    ax.axvline(result.project_finish_h, color=RED, ls="--", lw=1)
    ax.set_xlabel("hours from the project start")
    ax.set_title(title or "Gantt (red: critical; hatched: robot; grey: before)", fontsize=9)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return write_atomic(path, buf.getvalue())
