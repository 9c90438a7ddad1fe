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


@pytest.fixture(scope='session')
def scenarios_dir():
    return SCENARIOS
