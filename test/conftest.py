"""Shared test set-up: every DDS participant a test starts stays on this machine, in a domain
of this test session's own (so parallel runs never cross-talk)."""
import os
import random
from pathlib import Path

import pytest

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('ROS_DOMAIN_ID', str(random.Random(os.getpid()).randint(1, 101)))

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ROOT / 'config' / 'scenarios'


@pytest.fixture(scope='session')
def scenarios_dir():
    return SCENARIOS
