"""The collision world: the robot and a scanned, non-convex room, checked truthfully.

Why this route (measured on Drake 1.51.1, see ``benchmarks/collision.py``): Drake's pairwise
queries treat a non-convex Mesh as its convex hull, convex decomposition of a thin-walled
scanned room loses most of its volume, and SceneGraph's memory grows with the square of the
number of geometries. So the room is a *distance field* with provable bounds
(:mod:`.field`), and the robot is a set of *sphere trees that contain its primitives*
(:mod:`.spheres`), placed by vectorised forward kinematics (:mod:`.kinematics`). A pose is
called free (status ``ok``) only when it lies within the joint limits and a lower bound on
its clearance is at least the margin: the fast path may call a free pose colliding, never the
reverse. The robot's own plant and SceneGraph (``robot.plant``, built once by
:func:`flexdrake.robot.build`) stay the model of record (robot, self-collision); the world
builds no plant of its own. :meth:`World.verify` is an independent exact check against the
true triangles (open3d).

>>> from flexdrake.world import build_world          # doctest: +SKIP
>>> world = build_world(robot, environment)          # doctest: +SKIP
>>> world.check(q).status                            # doctest: +SKIP
<Status.OK: 'ok'>
"""

from flexdrake.world.build import build_world
from flexdrake.world.config import WorldConfig
from flexdrake.world.parts import Primitive, WorldPart, environment_parts
from flexdrake.world.reports import CollisionReport, Contact, ManyReport, PathReport
from flexdrake.world.world import World

__all__ = [
    "CollisionReport",
    "Contact",
    "ManyReport",
    "PathReport",
    "Primitive",
    "World",
    "WorldConfig",
    "WorldPart",
    "build_world",
    "environment_parts",
]
