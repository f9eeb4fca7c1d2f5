"""Sweeps: many independent plans of variants of activities on Dask's distributed scheduler.

>>> from flexdrake.sweep import run_sweep, load_sweep            # doctest: +SKIP
>>> result = run_sweep(load_sweep("sweep.yaml"), "results/sweep")  # doctest: +SKIP
>>> result.counts, result.best                                   # doctest: +SKIP

Modules: :mod:`.variants` (the sweep file, the variants), :mod:`.cache` (the worker-side
world cache), :mod:`.engine` (tasks on Dask), :mod:`.outputs` (per-variant files, table,
summary), :mod:`.figures`, :mod:`.runner` (:func:`run_sweep`), :mod:`.place` (where the
crawler should stand).
"""


def __getattr__(name):
    if name == "run_sweep":
        from flexdrake.sweep.runner import run_sweep

        return run_sweep
    if name == "load_sweep":
        from flexdrake.sweep.variants import load_sweep

        return load_sweep
    raise AttributeError(name)


__all__ = ["load_sweep", "run_sweep"]
