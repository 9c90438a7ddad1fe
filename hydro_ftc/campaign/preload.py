"""Imported by the campaign pool's forkserver (``runner._Pool``) before it forks any worker:
the compiled core loaded there once (:func:`hydro_ftc.core.batch.load_compiled`, ~1-4 s from
numba's cache), so that every worker forked from it has it at once instead of loading it
itself. Importing this module does that work; nothing else imports it."""
from ..core.batch import load_compiled

load_compiled()
