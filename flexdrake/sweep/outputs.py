"""What a sweep writes: one file per finished variant (at once, atomically), then the table,
the summary and the figures.

``DIR/variants/ID.yaml``  the variant's activity (``flexdrake plan`` plans the same)
``DIR/done/ID.json``      its row, written the moment its result arrives; ``--resume`` keeps
                          every row whose variant is unchanged (same activity text, seed and
                          compare) and plans only the others (and those the engine lost:
                          ``engine_error``, e.g. a task that killed every worker it had)
``DIR/results.parquet``   one row per variant (pyarrow), and ``results.csv``: variant, one
                          column per varied path (named by the path), status, reason,
                          optimal_s, manual_s (when compared), min_clearance_m,
                          planning_time_s, then seed, worker, world_built, world_build_s,
                          task_s
``DIR/summary.json``      counts by status, the best variant, duration quantiles, timing
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

from flexdrake.config import write_atomic, write_atomic_with

#: The columns after the varied paths, in this order (manual_s only when compared).
TAIL = ["status", "reason", "optimal_s", "manual_s", "min_clearance_m", "planning_time_s"]
EXTRA = ["seed", "plan_status", "worker", "world_built", "world_build_s", "task_s"]
QUANTILES = (0.0, 0.1, 0.25, 0.5, 0.75, 0.9, 1.0)


def fingerprint(task: dict) -> str:
    """What makes a variant's result: its activity text, seed, compare flag and kind."""
    data = [
        task["yaml"],
        task.get("seed"),
        bool(task.get("compare")),
        task.get("kind", "plan"),
        task.get("poses"),
    ]
    return hashlib.sha256(json.dumps(data, default=str).encode()).hexdigest()[:16]


class Store:
    """The per-variant result files of a sweep in ``out_dir``."""

    def __init__(self, out_dir, resume: bool = False):
        self.dir = Path(out_dir)
        self.done_dir = self.dir / "done"
        self.done_dir.mkdir(parents=True, exist_ok=True)
        if not resume:
            for p in self.done_dir.glob("*.json"):
                p.unlink()

    def finished(self, tasks: list[dict]) -> dict[str, dict]:
        """{id: row} of the tasks whose row is on disk for the same fingerprint."""
        out = {}
        for t in tasks:
            p = self.done_dir / f"{t['id']}.json"
            if not p.is_file():
                continue
            try:
                row = json.loads(p.read_text())
            except (OSError, json.JSONDecodeError):
                continue  # never half-written (atomic); unreadable: plan it again
            if row.get("fingerprint") == t["fingerprint"] and not row.get("engine_error"):
                out[t["id"]] = row
        return out

    def write(self, row: dict) -> Path:
        """Write one finished row now (a temporary file, then a rename)."""
        return write_atomic(self.done_dir / f"{row['variant']}.json", json.dumps(row))

    def write_variant(self, task: dict) -> Path:
        (self.dir / "variants").mkdir(exist_ok=True)
        return write_atomic(self.dir / "variants" / f"{task['id']}.yaml", task["yaml"])


def columns(paths: list[str], compare: bool, several: bool) -> list[str]:
    """The table's columns in order."""
    tail = [c for c in TAIL if compare or c != "manual_s"]
    cols = ["variant", *(["activity"] if several else []), *paths, *tail, *EXTRA]
    return list(dict.fromkeys(cols))  # `seed` once when it is varied


def table_rows(rows: list[dict], variants: list, paths: list[str], names: list[str]) -> list:
    """The rows in variant order, each with the variant's values of the varied paths."""
    by_id = {r["variant"]: r for r in rows}
    out = []
    for v in variants:
        r = dict(by_id.get(v.id, {"status": "failed", "reason": "no result"}))
        r["variant"] = v.id
        r["activity"] = names[v.activity_index]
        for p in paths:
            r[p] = v.values.get(p)
        out.append(r)
    return out


def write_table(out_dir, rows: list[dict], cols: list[str]) -> dict[str, str]:
    """results.parquet and results.csv (values that are lists as JSON text in the CSV)."""
    import csv
    import io

    import pyarrow as pa
    import pyarrow.parquet as pq

    out_dir = Path(out_dir)
    data = {c: [_clean(r.get(c)) for r in rows] for c in cols}
    arrays = {}
    for c, vals in data.items():
        try:
            arrays[c] = pa.array(vals)
        except (pa.ArrowInvalid, pa.ArrowTypeError):
            arrays[c] = pa.array([None if v is None else json.dumps(v) for v in vals])
    table = pa.table(arrays)
    files = {}
    files["results.parquet"] = str(
        write_atomic_with(out_dir / "results.parquet", lambda tmp: pq.write_table(table, tmp))
    )
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for r in rows:
        w.writerow([_csv(r.get(c)) for c in cols])
    files["results.csv"] = str(write_atomic(out_dir / "results.csv", buf.getvalue()))
    return files


def _clean(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def _csv(v):
    if v is None:
        return ""
    if isinstance(v, list | dict):
        return json.dumps(v)
    if isinstance(v, float):
        return repr(v)
    return v


def summarize(rows: list[dict], paths: list[str]) -> dict:
    """Counts by status, the best variant (shortest ok optimal_s) with its values, the
    quantiles of the ok durations (s), and the task timing figures."""
    import numpy as np

    counts: dict[str, int] = {}
    for r in rows:
        counts[r["status"]] = counts.get(r["status"], 0) + 1
    ok = [r for r in rows if r["status"] == "ok" and r.get("optimal_s") is not None]
    best = None
    if ok:
        b = min(ok, key=lambda r: (r["optimal_s"], r["variant"]))
        best = {
            "variant": b["variant"],
            "optimal_s": b["optimal_s"],
            "values": {p: b.get(p) for p in paths},
        }
        if b.get("manual_s") is not None:
            best["manual_s"] = b["manual_s"]
    d = np.array([r["optimal_s"] for r in ok], float)
    quant = {f"p{int(q * 100)}": float(np.quantile(d, q)) for q in QUANTILES} if len(d) else {}
    task = np.array([r["task_s"] for r in rows if r.get("task_s") is not None], float)
    builds: dict[str, int] = {}
    for r in rows:
        if r.get("worker"):
            builds.setdefault(r["worker"], 0)
            builds[r["worker"]] += bool(r.get("world_built"))
    return {
        "variants": len(rows),
        "counts": counts,
        "best": best,
        "duration_quantiles_s": quant,
        "task_s": {
            "median": float(np.median(task)) if len(task) else None,
            "max": float(task.max()) if len(task) else None,
            "sum": float(task.sum()),
        },
        "world_builds_by_worker": builds,
    }


def write_summary(out_dir, summary: dict) -> str:
    return str(write_atomic(Path(out_dir) / "summary.json", json.dumps(summary, indent=1)))
