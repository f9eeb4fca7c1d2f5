"""The test field with an *occluded pocket*: a cabinet against the east wall, closed on the
three sides that face the stations and open at the top, 1.4 m high, so that no station
(tripods at 1.5 m) sees into the cavity between it and the wall. The small-bore pipe along
the east wall (``pipe_4``, z = 1.2 m) runs through the cavity: the part of it inside is never
scanned, the kind of thing unknown space hides.
"""

from __future__ import annotations

import numpy as np

from flexdrake.scans.scene import FIELD_HALF_M, Scene, _box, test_field_scene

#: The cabinet's cavity (m): x, y, z ranges of the space between its panels and the wall.
POCKET_LO = np.array([2.0, 0.7, 0.0])
POCKET_HI = np.array([FIELD_HALF_M, 1.5, 1.4])
PANEL_M = 0.1


def pocket_test_field() -> tuple[Scene, np.ndarray, np.ndarray]:
    """(scene, pocket_lo (3,), pocket_hi (3,)): the test field plus the cabinet; the pocket
    box is the cavity (its upper part near the rim may be partly seen)."""
    s = test_field_scene()
    lo, hi, t = POCKET_LO, POCKET_HI, PANEL_M
    s["cabinet_w"] = _box([lo[0] - t, lo[1] - t, 0.0], [lo[0], hi[1] + t, hi[2]])
    s["cabinet_s"] = _box([lo[0], lo[1] - t, 0.0], [hi[0], lo[1], hi[2]])
    s["cabinet_n"] = _box([lo[0], hi[1], 0.0], [hi[0], hi[1] + t, hi[2]])
    return s, lo.copy(), hi.copy()
