"""The main job (``make demo``): plan the rubble removal in the virtual test field.

Reads ``examples/rubble_removal.yaml`` (drive to the rubble, reach above the 278 mm cone,
descend, grasp, lift, carry, drop, home, drive back), meshes the test field's laser scan,
plans every step (IK goal, path, KTO refinement, toppra under the joint rates and the pump
flow, exact re-check) and writes ``results/plan.json``, ``results/trajectory.csv`` and
``results/plan.html``; prints a short table of the steps.

    .venv/bin/python examples/rubble_removal.py [--config examples/rubble_removal.yaml]
        [--out-dir results] [--seed N]
"""

import argparse
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def main(argv=None) -> int:
    from flexdrake.errors import FlexdrakeError
    from flexdrake.planning import Activity, load_world, plan, steps_table, write_plan_files
    from flexdrake.viz.results import write_plan_html

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default=str(REPO / "examples" / "rubble_removal.yaml"))
    parser.add_argument("--out-dir", default=str(REPO / "results"))
    parser.add_argument("--seed", type=int, default=None)
    args = parser.parse_args(argv)
    try:
        t0 = time.perf_counter()
        activity = Activity.load(args.config)
        robot, environment, world = load_world(activity)
        t_load = time.perf_counter() - t0
        result = plan(activity, world, seed=args.seed)
        files = write_plan_files(result, args.out_dir)
        html = Path(args.out_dir) / "plan.html"
        write_plan_html(html, result, robot=robot, world=world, environment=environment)
        files["plan.html"] = str(html)
    except FlexdrakeError as exc:
        print(f"rubble_removal: error: {exc}", file=sys.stderr)
        return 2
    print(
        f"activity: {args.config} ({len(activity.steps)} steps); scan meshed and world "
        f"built in {t_load:.1f} s"
    )
    print(steps_table(result))
    print("wrote " + ", ".join(files.values()))
    return result.exit_code


if __name__ == "__main__":
    sys.exit(main())
