"""Publisher of the node's parameters on ``/hydro/run_config`` (see
:mod:`hydro_ftc.core.run_config`): latched, at start and after every accepted change."""
from __future__ import annotations

from typing import Any

from std_msgs.msg import String

from ..core import topics
from ..core.run_config import encode_run_config
from . import qos
from .params import current_values


class RunConfigPublisher:
    """Publishes ``current_values(node, node_name)`` as JSON; republishes after each set.

    ``start=False`` defers the first publication to :meth:`publish` (the plant publishes
    nothing before it knows it is the only /plant on the domain); a parameter set before that
    publishes nothing either. ``run_id``: the run the node belongs to (the plant's own; a
    follower's once it knows it, :meth:`set_run`), carried in every message so that the
    analysis keeps only its run's (issue 27).
    """

    def __init__(self, node: Any, node_name: str, start: bool = True,
                 run_id: str | None = None) -> None:
        self.node = node
        self.node_name = node_name
        self.run_id = run_id
        self.active = False
        self.pub = node.create_publisher(String, topics.RUN_CONFIG, qos.LATCHED)
        node.add_post_set_parameters_callback(self._after_set)
        if start:
            self.publish()

    def publish(self) -> None:
        self.active = True
        self.pub.publish(String(data=encode_run_config(
            self.node_name, current_values(self.node, self.node_name), self.run_id)))

    def set_run(self, run_id: str) -> None:
        """The node follows run ``run_id`` from now on: published (again) with it - a
        follower's first publication (``start=False``), so every message of a graph names its
        run."""
        if run_id != self.run_id or not self.active:
            self.run_id = run_id
            self.publish()

    def _after_set(self, _parameters: Any) -> None:
        if self.active:
            self.publish()
