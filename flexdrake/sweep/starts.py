"""The start map's task: is the crawler, in the activity's start posture, free at each of a
list of base poses? (A worker's task of ``flexdrake place --step start``, below the engine
and the place command that both use it.)"""

from __future__ import annotations

import math

from flexdrake.results import Status


def check_starts(world, activity, poses) -> dict:
    """{"poses": [{x_m, y_m, yaw_deg, status, blocked_by, clearance_m}]} for the start
    posture of ``activity`` at each (x, y, yaw_deg) of ``poses``, checked in ``world``."""
    from flexdrake.planning.activity import start_posture

    robot = world.robot
    q0 = start_posture(activity, robot)
    ix, iy, iw = (robot.index(n) for n in ("crawler_x", "crawler_y", "crawler_qz"))
    out = []
    for x, y, w in poses:
        q = q0.copy()
        q[ix], q[iy], q[iw] = x, y, math.radians(w)
        rep = world.check(q)
        kinds = sorted({c.kind for c in rep.contacts})
        d = rep.to_dict()
        clear = d.get("env_clearance_m")
        out.append(
            {
                "x_m": x,
                "y_m": y,
                "yaw_deg": w,
                "status": Status(rep.status).value,
                "blocked_by": "+".join(kinds) if not rep.free else "",
                "clearance_m": clear,
            }
        )
    return {"status": "ok", "reason": "", "poses": out}
