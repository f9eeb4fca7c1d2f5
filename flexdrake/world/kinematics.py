"""Vectorised forward kinematics of the robot for many configurations at once (numpy).

The chain comes from the robot's description (``robot.description``, made once by
:func:`flexdrake.robot.build`): every link's pose at q = 0
in the model frame (welded to the world at the identity), and every joint's type and axes in
its child's frame. For a joint from parent P to child C,

    X_WC(q) = X_WP(q) X_PC(0) J(q)

with J the joint's motion in C's frame: revolute ``Rot(axis, q)``, prismatic
``Trans(axis q)``, universal ``Rx(qx) Ry(qy)`` and planar ``Trans(x, y, 0) Rz(yaw)`` (Drake's
conventions; checked against ``CalcPoseInWorld`` in the tests).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flexdrake.robot.description import rpy_matrix


def _rodrigues_terms(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(K, K @ K) (3, 3) of the unit ``axis`` (3,): Rot(axis, a) = I + sin a K + (1 - cos a) K K."""
    k = axis / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return K, K @ K


def _rotated(R0: np.ndarray, K: np.ndarray, KK: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """(m, 3, 3) R0 Rot(axis, angle) from the precomputed R0 K and R0 K K (3, 3)."""
    s, c = np.sin(angle)[:, None, None], np.cos(angle)[:, None, None]
    return R0 + s * K + (1 - c) * KK


@dataclass
class _Step:
    link: int  # child link index
    parent: int  # parent link index (-1: world)
    R0: np.ndarray  # (3, 3) rotation of X_PC(0)
    p0: np.ndarray  # (3,) translation of X_PC(0)
    type: str  # fixed, revolute, prismatic, universal, planar
    axes: np.ndarray  # (k, 3)
    qi: list[int]  # indices into q
    terms: tuple = ()  # per axis (R0 K, R0 K K) (revolute, planar) or (K, K K) (universal)


class Kinematics:
    """Link poses for batches of configurations of ``robot`` (a :class:`flexdrake.robot.Robot`:
    its ``description`` and ``position_names``).

    link_names : list[str], every link of the robot (``anchor`` first)
    position_names : list[str], Drake's position names in q order
    """

    def __init__(self, robot):
        desc = robot.description
        position_names = list(robot.position_names)
        self.link_names = [link.name for link in desc.links]
        index = {n: i for i, n in enumerate(self.link_names)}
        X0 = {}
        for link in desc.links:
            X0[link.name] = (rpy_matrix(link.rpy), np.asarray(link.xyz, float))
        pos = {n: i for i, n in enumerate(position_names)}
        self.position_names = list(position_names)
        self.nq = len(position_names)
        joint_of_child = {j.child: j for j in desc.joints}
        self.steps: list[_Step] = []
        self.parent_of: dict[str, str] = {}
        for link in desc.links:
            Rc, pc = X0[link.name]
            j = joint_of_child.get(link.name)
            if j is None:  # welded to the world (anchor)
                self.steps.append(
                    _Step(index[link.name], -1, Rc, pc, "fixed", np.zeros((0, 3)), [])
                )
                continue
            self.parent_of[link.name] = j.parent
            Rp, pp = X0[j.parent]
            R0, p0 = Rp.T @ Rc, Rp.T @ (pc - pp)
            if j.type == "planar":
                qi = [pos[f"{j.name}_x"], pos[f"{j.name}_y"], pos[f"{j.name}_qz"]]
            elif j.type == "universal":
                qi = [pos[f"{j.name}_qx"], pos[f"{j.name}_qy"]]
            else:
                qi = [pos[j.name]]
            axes = np.asarray(j.axes, float).reshape(-1, 3)
            step = _Step(index[link.name], index[j.parent], R0, p0, j.type, axes, qi)
            if j.type == "revolute":
                K, KK = _rodrigues_terms(axes[0])
                step.terms = ((R0 @ K, R0 @ KK),)
            elif j.type == "planar":
                K, KK = _rodrigues_terms(np.array([0, 0, 1.0]))
                step.terms = ((R0 @ K, R0 @ KK),)
            elif j.type == "universal":
                step.terms = (_rodrigues_terms(np.eye(3)[0]), _rodrigues_terms(np.eye(3)[1]))
            self.steps.append(step)
        order = {n: k for k, n in enumerate(self.link_names)}
        # parents come before children in describe(); keep that as the evaluation order
        for s in self.steps:
            if s.parent >= 0 and order[self.link_names[s.parent]] >= s.link:
                raise RuntimeError("describe(): links are not in parent-before-child order")
        self.planar_children = [self.link_names[s.link] for s in self.steps if s.type == "planar"]

    def poses(self, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World poses of every link.

        Q : (m, nq) float, configurations
        Returns R_WL (m, n_links, 3, 3) and p_WL (m, n_links, 3), metres.
        """
        Q = np.asarray(Q, float)
        m = len(Q)
        n = len(self.link_names)
        R = np.empty((m, n, 3, 3))
        p = np.empty((m, n, 3))
        for s in self.steps:
            if s.parent < 0:
                R[:, s.link] = s.R0
                p[:, s.link] = s.p0
                continue
            Rp, pp = R[:, s.parent], p[:, s.parent]
            Rpc = np.broadcast_to(s.R0, (m, 3, 3))
            ppc = np.broadcast_to(s.p0, (m, 3))
            if s.type == "revolute":
                Rpc = _rotated(s.R0, *s.terms[0], Q[:, s.qi[0]])
            elif s.type == "prismatic":
                ppc = s.p0 + (Q[:, s.qi[0]][:, None] * (s.R0 @ s.axes[0]))
            elif s.type == "universal":
                Rx = _rotated(np.eye(3), *s.terms[0], Q[:, s.qi[0]])
                Ry = _rotated(np.eye(3), *s.terms[1], Q[:, s.qi[1]])
                Rpc = s.R0 @ (Rx @ Ry)
            elif s.type == "planar":
                Rpc = _rotated(s.R0, *s.terms[0], Q[:, s.qi[2]])
                t = np.zeros((m, 3))
                t[:, 0], t[:, 1] = Q[:, s.qi[0]], Q[:, s.qi[1]]
                ppc = s.p0 + t @ s.R0.T
            elif s.type != "fixed":
                raise NotImplementedError(f"joint type {s.type!r}")
            R[:, s.link] = Rp @ Rpc
            p[:, s.link] = pp + np.einsum("mij,mj->mi", Rp, ppc)
        return R, p

    def link_index(self, name: str) -> int:
        return self.link_names.index(name)
