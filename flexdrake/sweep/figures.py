"""Figures of a sweep: a feasibility and duration heat map over the base positions (PNG with
matplotlib's Agg backend, and an interactive plotly HTML that opens offline), and a histogram
of the durations (under perturbation when the environment's transform was perturbed).

The heat map's axes are the first varied pair ``PREFIX.x_m`` / ``PREFIX.y_m`` (a drive
target ``steps.NAME.to`` or ``start.base``). A cell is one (x, y): its feasibility is the
fraction of its variants that are ok (over yaws, seeds, flows...), its duration the median
optimal_s of those ok; a cell with none ok has no duration. Sampled (not gridded) positions
are binned on a grid of about sqrt(n) x sqrt(n) cells.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from flexdrake.config import write_atomic, write_atomic_with


def base_axes(paths: list[str]) -> tuple[str, str] | None:
    """The first (PREFIX.x_m, PREFIX.y_m) pair among the varied paths, or None."""
    for p in paths:
        if p.endswith(".x_m") and p[:-4] + ".y_m" in paths:
            return p, p[:-4] + ".y_m"
    return None


def _centres(values: np.ndarray, nbins: int) -> tuple[np.ndarray, np.ndarray]:
    """(cell centres, the cell index of each value): the distinct values when there are few
    (a grid), else nbins equal bins."""
    u = np.unique(values)
    if len(u) <= max(nbins, 12):
        return u, np.searchsorted(u, values)
    edges = np.linspace(values.min(), values.max(), nbins + 1)
    idx = np.clip(np.searchsorted(edges, values, side="right") - 1, 0, nbins - 1)
    return 0.5 * (edges[:-1] + edges[1:]), idx


def grid(rows: list[dict], xp: str, yp: str, value: str = "optimal_s"):
    """(xs, ys, feasible (ny, nx) fraction ok or NaN, duration (ny, nx) median s or NaN,
    count (ny, nx))."""
    x = np.array([float(r[xp]) for r in rows])
    y = np.array([float(r[yp]) for r in rows])
    nb = max(2, round(math.sqrt(len(rows))))
    xs, ix = _centres(x, nb)
    ys, iy = _centres(y, nb)
    feas = np.full((len(ys), len(xs)), np.nan)
    dur = np.full_like(feas, np.nan)
    count = np.zeros(feas.shape, int)
    cells: dict = {}
    for r, i, j in zip(rows, iy, ix, strict=True):
        cells.setdefault((i, j), []).append(r)
    for (i, j), rs in cells.items():
        ok = [r[value] for r in rs if r["status"] == "ok" and r.get(value) is not None]
        count[i, j] = len(rs)
        feas[i, j] = len(ok) / len(rs)
        if ok:
            dur[i, j] = float(np.median(ok))
    return xs, ys, feas, dur, count


DURATION = ("feasible (fraction of variants ok)", "optimal duration (s, median of ok)")


def heatmap_png(path, rows, xp, yp, title="", value="optimal_s", labels=DURATION) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    xs, ys, feas, dur, _ = grid(rows, xp, yp, value)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.6), constrained_layout=True)
    ext = _extent(xs, ys)
    for ax, data, label, cmap in (
        (axes[0], feas, labels[0], "RdYlGn"),
        (axes[1], dur, labels[1], "viridis_r" if value == "optimal_s" else "viridis"),
    ):
        im = ax.imshow(
            data,
            origin="lower",
            extent=ext,
            aspect="auto",
            cmap=cmap,
            vmin=0 if data is feas else None,
            vmax=1 if data is feas else None,
        )
        fig.colorbar(im, ax=ax, label=label)
        ax.set_xlabel(xp)
        ax.set_ylabel(yp)
        for i, yv in enumerate(ys):
            for j, xv in enumerate(xs):
                v = data[i, j]
                if np.isfinite(v) and len(xs) * len(ys) <= 80:
                    ax.text(
                        xv,
                        yv,
                        f"{v:.2f}"
                        if data is feas
                        else f"{v:.1f}"
                        if value == "optimal_s"
                        else f"{v:.3f}",
                        ha="center",
                        va="center",
                        fontsize=7,
                    )
    fig.suptitle(title or "sweep over the base position")
    write_atomic_with(path, lambda tmp: fig.savefig(tmp, dpi=110))
    plt.close(fig)
    return str(path)


def _extent(xs, ys):
    def half(v):
        return 0.5 * (v[1] - v[0]) if len(v) > 1 else 0.05

    return (xs[0] - half(xs), xs[-1] + half(xs), ys[0] - half(ys), ys[-1] + half(ys))


def heatmap_html(path, rows, xp, yp, title="", value="optimal_s", labels=DURATION) -> str:
    import plotly.graph_objects as go
    from plotly.subplots import make_subplots

    xs, ys, feas, dur, count = grid(rows, xp, yp, value)
    fig = make_subplots(
        rows=1,
        cols=2,
        subplot_titles=labels,
        horizontal_spacing=0.14,
    )
    text = [[f"{count[i, j]} variants" for j in range(len(xs))] for i in range(len(ys))]
    fig.add_trace(
        go.Heatmap(
            x=xs,
            y=ys,
            z=feas,
            zmin=0,
            zmax=1,
            colorscale="RdYlGn",
            text=text,
            colorbar={"x": 0.43},
            hovertemplate="x %{x:.3f} m<br>y %{y:.3f} m<br>ok %{z:.2f}<br>%{text}<extra></extra>",
        ),
        1,
        1,
    )
    fig.add_trace(
        go.Heatmap(
            x=xs,
            y=ys,
            z=dur,
            colorscale="Viridis",
            reversescale=value == "optimal_s",
            text=text,
            hovertemplate="x %{x:.3f} m<br>y %{y:.3f} m<br>%{z:.3f}<br>%{text}<extra></extra>",
        ),
        1,
        2,
    )
    for c in (1, 2):
        fig.update_xaxes(title_text=xp, row=1, col=c)
        fig.update_yaxes(title_text=yp, row=1, col=c, scaleanchor=f"x{'' if c == 1 else 2}")
    fig.update_layout(title=title or "sweep over the base position", width=1100, height=520)
    return str(write_atomic(path, fig.to_html(include_plotlyjs=True, full_html=True)))


def histogram_png(path, rows, title="") -> str | None:
    """Histogram of the ok variants' optimal durations; None when no variant is ok."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    d = np.array(
        [r["optimal_s"] for r in rows if r["status"] == "ok" and r.get("optimal_s") is not None],
        float,
    )
    if not len(d):
        return None
    fig, ax = plt.subplots(figsize=(6.4, 4.2), constrained_layout=True)
    ax.hist(d, bins=max(5, min(40, int(math.sqrt(len(d))) + 1)), color="#3a7", edgecolor="k")
    ax.axvline(np.median(d), color="k", ls="--", label=f"median {np.median(d):.2f} s")
    n_bad = sum(r["status"] != "ok" for r in rows)
    ax.set_xlabel("optimal duration (s)")
    ax.set_ylabel("variants")
    ax.set_title(title or "durations", fontsize=10)
    ax.legend(title=f"{len(d)} ok, {n_bad} not ok")
    write_atomic_with(path, lambda tmp: fig.savefig(tmp, dpi=110))
    plt.close(fig)
    return str(path)


def write_figures(out_dir, rows: list[dict], paths: list[str], noise: dict | None) -> dict:
    """The figures that the varied paths allow: heatmap.png/.html over a base position
    pair, durations.png (titled by the perturbation when there is one)."""
    out_dir = Path(out_dir)
    files = {}
    pair = base_axes(paths)
    if pair and rows:
        xp, yp = pair
        files["heatmap.png"] = heatmap_png(out_dir / "heatmap.png", rows, xp, yp)
        files["heatmap.html"] = heatmap_html(out_dir / "heatmap.html", rows, xp, yp)
    if noise:
        title = (
            f"durations under perturbation of the environment (sigma {noise['sigma_m']} m, "
            f"{noise['sigma_deg']} deg)"
        )
    else:
        title = f"durations over {len(rows)} variants"
    h = histogram_png(out_dir / "durations.png", rows, title)
    if h:
        files["durations.png"] = h
    return files
