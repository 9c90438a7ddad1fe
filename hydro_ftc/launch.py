"""Compatibility shim: ``hydro-ftc run`` lives in :mod:`hydro_ftc.app` now.

``python -m hydro_ftc.launch ...`` (used by some tests) still runs it; new code imports from
:mod:`hydro_ftc.app.run`, :mod:`hydro_ftc.app.cpu_placement`, :mod:`hydro_ftc.app.run_record`.
"""
import sys

from .app.cpu_placement import CONTROLLER_RT_PRIORITY, LOOP_NODES, cpu_placement  # noqa: F401
from .app.run import NODE_ORDER, main  # noqa: F401
from .app.run_record import SUMMARY_TAG, plant_summary_from_log, write_params  # noqa: F401
from .app.supervisor import GRACE_S, RECORDER_GRACE_S  # noqa: F401

if __name__ == '__main__':
    sys.exit(main())
