"""
``fourwd-sim study``: the report's limits "depending on the parameters", on Dask.

:mod:`.spec` reads and checks a study (every car built before any work), :mod:`.measures`
computes one task's rows, :mod:`.engine` runs the tasks on a ``dask.distributed`` cluster
and streams them to the output directory (resumable), :mod:`.sensitivity` gives Sobol
indices by SALib, :mod:`.plots` the report.
"""
