"""Shared test set-up: every DDS participant a test starts stays on this machine, in a domain
of this test session's own (so parallel runs never cross-talk)."""
from pathlib import Path

import pytest

from hydro_ftc.graph_env import confine_current_process, reserve_process_domain

# DDS on loopback only (docs/security.md); a domain id reserved on this machine for the
# session (flock'ed lock file held until pytest exits) unless ROS_DOMAIN_ID is set
confine_current_process()
reserve_process_domain()

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ROOT / 'config' / 'scenarios'


def compiled_core(scenario):
    """simulate_compiled(scenario): (trace, metrics) by the compiled core."""
    from hydro_ftc.core.batch import simulate_compiled
    return simulate_compiled(scenario)


def reference_core(scenario):
    """simulate(scenario): (trace, metrics) by the reference (Python) core."""
    from hydro_ftc.core.simulator import simulate
    return simulate(scenario)


# A long-run claim on both cores: ``@pytest.mark.parametrize('core', BOTH_CORES)``. The
# compiled core (numba, hydro_ftc/core/batch.py: the same functions, equal to simulate() to
# 1e-9 - test_batch.py) in the quick run, ~0.1 s per 30 s scenario once its on-disk cache is
# warm; the reference simulate() at ~0.15 s per simulated second in the full suite (slow).
BOTH_CORES = [pytest.param(compiled_core, id='compiled'),
              pytest.param(reference_core, id='reference', marks=pytest.mark.slow)]


@pytest.fixture(scope='session')
def scenarios_dir():
    return SCENARIOS
