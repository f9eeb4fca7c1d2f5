"""``flexdrake collide``: collision and clearance of configurations from a CSV."""

from __future__ import annotations

import json

import click

from flexdrake.cli import emit


@click.command()
@click.option(
    "--env",
    "env_files",
    multiple=True,
    required=True,
    type=click.Path(),
    help="Environment file (mesh OBJ/PLY/STL/GLB, or a scan to mesh); repeatable.",
)
@click.option(
    "--configs",
    required=True,
    type=click.Path(),
    help="CSV, one column per position name; missing columns take the default pose.",
)
@click.option("--margin", default=0.02, show_default=True, help="Safety margin, m.")
@click.option("--exact", is_flag=True, help="Use the exact verifier instead of the fast path.")
@click.option("--json", "as_json", is_flag=True, help="Print a JSON list in row order.")
def cli(env_files, configs, margin, exact, as_json):
    """Is each configuration colliding, and what is its clearance?"""
    from flexdrake.world.configs import collide

    results = collide(list(env_files), configs, margin_m=margin, exact=exact)
    if as_json:
        emit(json.dumps(results, indent=1))
        return
    emit(f"{'row':>4} {'verdict':<10} {'clearance_m':>12}  contacts")
    for r in results:
        c = r["min_clearance_m"]
        contacts = ", ".join(f"{k['link']}-{k['other']}" for k in r["contacts"][:4])
        emit(f"{r['row']:>4} {r['status']:<10} {'n/a' if c is None else f'{c:12.4f}'}  {contacts}")
