"""Batched simulation core: the metrics of many scenarios at once.

PLACEHOLDER: this is the reference implementation (one :func:`hydro_ftc.simulator.simulate`
per scenario). The lead replaces it with the compiled, batched core, which must give the same
metrics as :func:`simulate` to 1e-9 for every scenario; callers (``hydro_ftc.campaign``) only
rely on the signature below.
"""
from __future__ import annotations

from typing import Sequence

from .params import Scenario
from .simulator import simulate


def simulate_batch(scenarios: Sequence[Scenario]) -> list[dict]:
    """Metrics dict per scenario (same keys as :func:`simulate`'s metrics), in input order.

    Reference placeholder, replaced by the lead's batched core: ``[simulate(s)[1] for s in
    scenarios]``.
    """
    return [simulate(s)[1] for s in scenarios]
