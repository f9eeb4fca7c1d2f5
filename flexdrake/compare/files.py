"""The data files of ``flexdrake compare`` and ``flexdrake manual`` (each written atomically);
their replays (compare.html, manual.html) are :mod:`flexdrake.viz.results`'."""

from __future__ import annotations

import json
from pathlib import Path


def _links(data: dict, activity) -> dict:
    """The keys ``flexdrake view`` reads: the activity and the trajectory files."""
    if activity is not None and getattr(activity, "source", ""):
        data["activity"] = str(Path(activity.source).resolve())
    return data


def write_manual_files(run, out_dir, *, activity=None) -> dict[str, str]:
    """manual.json and manual_trajectory.csv. Returns {name: path}."""
    from flexdrake.config import write_atomic

    out = Path(out_dir)
    data = _links(run.to_dict(), activity)
    data["trajectory_csv"] = "manual_trajectory.csv"
    paths = {
        "manual.json": write_atomic(out / "manual.json", json.dumps(data, indent=2)),
        "manual_trajectory.csv": write_atomic(out / "manual_trajectory.csv", run.trajectory_csv()),
    }
    return {k: str(v) for k, v in paths.items()}


def write_compare_files(
    comparison,
    out_dir,
    *,
    robot=None,
    activity=None,
    figures: bool = True,
) -> dict[str, str]:
    """compare.json, compare.csv, manual_ops.csv, manual_trajectory.csv and the PNG figures
    (``robot``: its parts table names the console parts). Returns {name: path}."""
    from flexdrake.config import write_atomic
    from flexdrake.manual.ops import to_csv_text

    out = Path(out_dir)
    run = comparison.run
    if robot is not None:
        parts = robot.parts
    else:
        from flexdrake.robot.operations import parts_table

        parts = parts_table(sum(1 for n in run.position_names if n.endswith("_qx")))
    data = _links(comparison.to_dict(), activity)
    data["trajectory_csv"] = "trajectory.csv"
    data["manual_trajectory_csv"] = "manual_trajectory.csv"
    plan = comparison.plan
    paths = {
        "compare.json": write_atomic(out / "compare.json", json.dumps(data, indent=2)),
        "plan.json": write_atomic(out / "plan.json", json.dumps(plan.to_dict(), indent=2)),
        "trajectory.csv": write_atomic(out / "trajectory.csv", plan.trajectory.to_csv()),
        "compare.csv": write_atomic(out / "compare.csv", comparison.csv()),
        "manual_ops.csv": write_atomic(
            out / "manual_ops.csv", to_csv_text(comparison.operations, parts)
        ),
        "manual_trajectory.csv": write_atomic(out / "manual_trajectory.csv", run.trajectory_csv()),
    }
    paths = {k: str(v) for k, v in paths.items()}
    if figures:
        from flexdrake.compare.figures import write_figures

        paths |= write_figures(comparison, out)
    return paths
