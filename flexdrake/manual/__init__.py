"""The manual way: operation files, the console model and the manual run.

>>> from flexdrake import manual                                  # doctest: +SKIP
>>> ops = manual.load_operations("ops.csv", robot)                # doctest: +SKIP
>>> run = manual.simulate(ops, world, start_q)                    # doctest: +SKIP
>>> run.to_dict()["first_contact_s"]                              # doctest: +SKIP
"""

from flexdrake.manual.console import ConsoleConfig, Motion, sample, timeline
from flexdrake.manual.ops import CSV_HEADER, Operation, make_operation, to_csv_text, to_yaml_text
from flexdrake.manual.ops import load as load_operations
from flexdrake.manual.simulate import ManualRun, simulate, trajectory_csv

__all__ = [
    "CSV_HEADER",
    "ConsoleConfig",
    "ManualRun",
    "Motion",
    "Operation",
    "load_operations",
    "make_operation",
    "sample",
    "simulate",
    "timeline",
    "to_csv_text",
    "to_yaml_text",
    "trajectory_csv",
]
