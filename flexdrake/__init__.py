"""flexdrake: plan collision-free, time-optimal motions of a hydraulic flexible-arm
decommissioning robot in a laser-scanned room, on Drake.

Data flow, one subpackage per stage::

    scans -> environment -> world (robot + room) -> ik, planning -> plan, durations -> schedule

Importing :mod:`flexdrake` is cheap: subpackages are imported on use, and heavy libraries
(open3d, matplotlib) only inside the functions that need them.
"""

from flexdrake.errors import FlexdrakeError

__all__ = ["FlexdrakeError", "__version__"]
__version__ = "0.1.0"
