"""Activity plans: time-optimal, collision-free motion of a whole activity under the joint
rates and the pump's flow.

>>> from flexdrake.planning import Activity, load_world, plan   # doctest: +SKIP
>>> activity = Activity.load("examples/rubble_removal.yaml")     # doctest: +SKIP
>>> robot, environment, world = load_world(activity)             # doctest: +SKIP
>>> result = plan(activity, world)                               # doctest: +SKIP
>>> result.status, result.duration_s, result.trajectory.q.shape  # doctest: +SKIP
"""

from flexdrake.planning.activity import KINDS, Activity, BasePose, EnvironmentEntry, Hold, Step
from flexdrake.planning.loading import load_world
from flexdrake.planning.plan import PlannerConfig, lower_bound, plan
from flexdrake.planning.result import Plan, PlanStep, Trajectory, steps_table, write_plan_files

__all__ = [
    "KINDS",
    "Activity",
    "BasePose",
    "EnvironmentEntry",
    "Hold",
    "Plan",
    "PlanStep",
    "PlannerConfig",
    "Step",
    "Trajectory",
    "load_world",
    "lower_bound",
    "plan",
    "steps_table",
    "write_plan_files",
]
