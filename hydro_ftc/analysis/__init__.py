"""Analysis of recorded runs: trace from a bag, ``hydro-ftc analyze``, ``compare``, ``replay``.

The trace rebuilt from a bag (:mod:`~hydro_ftc.analysis.trace_from_bag`) has the fields of
:data:`hydro_ftc.core.metrics.TRACE_FIELDS`, so metrics
(:func:`hydro_ftc.core.metrics.compute_metrics`)
and figures (:mod:`hydro_ftc.analysis.plots`) are the simulator's own.
"""
