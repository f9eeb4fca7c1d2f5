"""The interface every collision world offers: :class:`CollisionWorld`.

:class:`flexdrake.world.World` (the room and the robot) and
:class:`flexdrake.world.held.HeldWorld` (the same with an object in the gripper) both satisfy
it; the planner, the manual run, the viewers and the sweeps use only what is written here.
Frames and units: configurations q (nq,) and Q (m, nq) in Drake's position order, SI (rad,
m); clearances in m (negative: penetration where the room's inside is known).
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class CollisionWorld(Protocol):
    """What a collision world answers. Verdicts are claims: ``free`` only with a lower bound
    of the clearance at the margin or above (see :mod:`flexdrake.world.reports`)."""

    #: the one :class:`flexdrake.robot.Robot`
    robot: Any
    #: :class:`flexdrake.world.WorldConfig` (margin, horizons, steps)
    config: Any
    #: the environment's parts (:class:`flexdrake.world.field.FieldPart`)
    parts: list
    #: notes about the world for the user (unknown space treated as free, far parts, ...)
    warnings: list[str]
    #: how unseen space is treated: "obstacle", "free", "unsafe" or "none"
    unknown_mode: str
    #: link poses of configurations (:class:`flexdrake.world.kinematics.Kinematics`)
    kin: Any
    #: the same poses compiled (:class:`flexdrake.world.compiled_kin.CompiledKinematics`):
    #: ``fk.many(Q) -> (R (m, nl, 3, 3), p (m, nl, 3))``, ``fk.one(q)``
    fk: Any
    #: the exact verifier of the robot's primitives against the true triangles
    verifier: Any
    #: the room's distance field
    field: Any
    #: (nq,) Drake's position names, in q order
    position_names: list[str]
    #: the indices into q of the angles (rad) and of the lengths (m)
    angle_idx: np.ndarray
    linear_idx: np.ndarray

    @property
    def margin_m(self) -> float:
        """The clearance (m) below which a configuration is not free."""

    def check(self, q) -> Any:
        """CollisionReport of one configuration (nq,): conservative, never free when
        touching."""

    def check_many(self, Q, accurate: bool = False, exact: bool = True) -> Any:
        """ManyReport of the rows of Q (m, nq), with the verdicts of :meth:`check`."""

    def check_path(self, qs, max_step_rad: float = ..., max_step_m: float = ...) -> Any:
        """PathReport of the straight joint segments through ``qs`` (k, nq), densified."""

    def verify(self, q) -> Any:
        """CollisionReport by the exact verifier (true triangles, exact self distances)."""

    def max_displacement(self, Qa: np.ndarray, Qb: np.ndarray) -> np.ndarray:
        """(m,) m: an upper bound on how far any point of the robot moves from Qa to Qb."""

    def max_displacement_along(self, Q: np.ndarray) -> np.ndarray:
        """(k - 1,) m: :meth:`max_displacement` between consecutive rows of Q (k, nq)."""

    def interpolate(self, qs, max_step_rad: float, max_step_m: float) -> np.ndarray:
        """(n, nq) the segments through ``qs`` sampled within the steps."""

    def clearance_gradient(self, q) -> Any:
        """The clearance's value and gradient at q (for the optimisers)."""

    def env_gradients(self, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(m,) m and (m, nq): the environment clearance bound and its gradient, per row."""

    def check_q(self, q, name: str = "q") -> np.ndarray:
        """q as a finite (nq,) float array; InputError naming ``name`` otherwise."""
