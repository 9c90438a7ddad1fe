"""Imported by each worker of the campaign pool (``runner._worker_init``) before its first
task: the compiled core loaded (:func:`hydro_ftc.core.batch.load_compiled`: from numba's
on-disk cache, ~0.3-4 s, or a two-sample run when the campaign's process had loaded it before
it forked the worker). Importing this module does that work; nothing else imports it."""
from ..core.batch import load_compiled

load_compiled()
