"""Shared test set-up: every DDS participant a test starts stays on this machine, in a domain
of this test session's own (so parallel runs never cross-talk)."""
import signal
from pathlib import Path

import pytest

from hydro_ftc.graph_env import (apply_to_current_process, clean_stale_shm,
                                 reserve_process_domain)
from graph_support import LAYOUTS, probe  # noqa: F401 - the graph tests' probe fixture

# DDS on loopback only (docs/security.md); a domain id reserved on this machine for the
# session (flock'ed lock file held until pytest exits) unless ROS_DOMAIN_ID is set
reserve_process_domain()
apply_to_current_process()  # the confinement and that domain id in os.environ, for every file

GRAPH_FILES = frozenset({
    'test_analysis_ros.py', 'test_bag_recorder.py', 'test_bench_pingpong.py',
    'test_bench_soak.py', 'test_colcon.py', 'test_end_to_end.py', 'test_graph_bag_params.py',
    'test_graph_confinement.py', 'test_graph_dds_repair.py', 'test_graph_fault_life.py',
    'test_graph_hardening.py', 'test_graph_isolation.py', 'test_graph_lockstep.py',
    'test_graph_params.py', 'test_graph_realtime.py', 'test_graph_replay.py',
    'test_graph_shutdown.py', 'test_graph_spin.py', 'test_graph_traffic.py',
})
"""Files whose every test starts ROS 2 processes, DDS participants or a colcon build: marked
``graph`` here, once (a test elsewhere that does is marked ``@pytest.mark.graph`` itself)."""


def pytest_itemcollected(item):
    if item.path.name in GRAPH_FILES:
        item.add_marker(pytest.mark.graph)

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ROOT / 'config' / 'scenarios'


def compiled_core(scenario):
    """simulate_compiled(scenario): (trace, metrics) by the compiled core."""
    from hydro_ftc.core.batch import simulate_compiled
    return simulate_compiled(scenario)


def reference_core(scenario):
    """simulate(scenario) with the Python steps: (trace, metrics) by the reference core."""
    from hydro_ftc.core.simulator import simulate
    return simulate(scenario, compiled=False)


# A long-run claim on both cores: ``@pytest.mark.parametrize('core', BOTH_CORES)``. The
# compiled core (numba, hydro_ftc/core/batch.py: the same functions, equal to simulate() to
# 1e-9 - test_batch.py) in the quick run, ~0.1 s per 30 s scenario once its on-disk cache is
# warm; the reference simulate() at ~0.15 s per simulated second in the full suite (slow).
BOTH_CORES = [pytest.param(compiled_core, id='compiled'),
              pytest.param(reference_core, id='reference', marks=pytest.mark.slow)]


def _unignore_stop_signals():
    for sig, default in ((signal.SIGINT, signal.default_int_handler),
                         (signal.SIGTERM, signal.SIG_DFL)):
        if signal.getsignal(sig) == signal.SIG_IGN:
            signal.signal(sig, default)


@pytest.fixture(autouse=True)
def default_stop_signals():
    """Every test runs with SIGINT/SIGTERM not ignored. An ignored signal is inherited by
    every child a test starts (a supervisor's child then sleeps through its SIGINT into the
    20 s grace): pytest started as a background job of a non-interactive shell ignores SIGINT,
    and a node's main() run in this process ends by ignoring both
    (hydro_ftc.ros.spin.StopSignals.ignore, for the interpreter's exit)."""
    _unignore_stop_signals()
    yield
    _unignore_stop_signals()


@pytest.fixture(autouse=True)
def stale_shm_cleaned(request):
    """Before and after every graph test: the Fast DDS shared-memory files of dead processes
    removed from /dev/shm (``graph_env.clean_stale_shm``: segments and ports whose lock files
    no living process holds, as ``fastdds shm clean`` does). A participant killed by SIGKILL
    (the node-death tests do it on purpose) leaves them behind; Fast DDS 2.14 has reports of
    leftovers of that kind stopping delivery (eProsima/Fast-DDS#5053, #5469)."""
    graph = request.node.get_closest_marker('graph') is not None
    if graph:
        clean_stale_shm()
    yield
    if graph:
        clean_stale_shm()


@pytest.fixture(params=LAYOUTS)
def layout(request):
    """Each node in a process of its own (``separate``) or all in one (``composed``, and
    ``composed-intra-off``: without in-process delivery): a graph test taking this fixture
    runs once with each (graph_support.launch(layout=...))."""
    return request.param


@pytest.fixture(scope='session')
def scenarios_dir():
    return SCENARIOS


# --- the order in which xdist hands out the test files (the quick run, -n auto) ---------------
# setup.cfg: --dist loadfile --no-loadscope-reorder, so the workers take whole files in this
# order (xdist's own reorder sends the files with the most tests first, which left the run
# ending with one worker on test_plots.py and the other idle: 54 vs 45 s busy). The files
# with the most test time first (measured --durations=0 on the 2-core VM, 2026-12-17: each
# 3-10 s), then the rest as collected: the run ends on short files, both workers busy.
# Only the order changes (no file depends on another's); a name not found here is ignored.
LONGEST_FILES_FIRST = (
    'test_analysis_bag.py', 'test_isolation_policy.py', 'test_analysis_replay.py',
    'test_analysis_stream.py', 'test_plots.py', 'test_metrics_episodes.py',
    'test_reports_readable.py', 'test_params_properties.py', 'test_campaign_run.py',
    'test_campaign_figures.py', 'test_bag_repair.py', 'test_isolation.py',
)


def pytest_collection_modifyitems(config, items):
    if not hasattr(config, 'workerinput'):      # a run without xdist keeps the file order
        return
    rank = {name: i for i, name in enumerate(LONGEST_FILES_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))   # stable: within a
    # file, and among the other files, the collection order stays
