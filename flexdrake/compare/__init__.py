"""Optimal against manual: :func:`compare` plans an activity, derives and simulates the manual
(console) sequence, and sets them side by side per step; :func:`write_compare_files` writes
``compare.json``, ``compare.csv``, ``manual_ops.csv``, ``manual_trajectory.csv`` and the
figures.

>>> from flexdrake.compare import compare                       # doctest: +SKIP
>>> c = compare(Activity.load("examples/rubble_removal.yaml"))  # doctest: +SKIP
>>> c.optimal_s, c.manual_s, c.ratio, c.manual_operations       # doctest: +SKIP
"""

from flexdrake.compare.compare import Comparison, compare, step_times
from flexdrake.compare.files import write_compare_files, write_manual_files

__all__ = ["Comparison", "compare", "step_times", "write_compare_files", "write_manual_files"]
