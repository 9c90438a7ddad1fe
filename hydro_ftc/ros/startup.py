"""The start-up wait of a loop node (phase "await peers" of :class:`hydro_ftc.ros.loop_node.
LoopNode`): wait until every node that must hear it is subscribed, refuse to start beside
another node of the same name."""
from __future__ import annotations

import os
import time
from typing import Any, Callable

from .peers import duplicate_nodes, steady_clock

SETTLE_S = 0.2
"""How long the handshake must stay complete before a node connects (see StartupWait)."""
DUPLICATE_WINDOW_S = 3.0
"""A node looks for another node of its name during its first seconds only: the newcomer
refuses, the graph already running is left alone (two nodes started within this window of
each other both refuse)."""


class StartupWait:
    """The start-up handshake loop: poll ``missing()`` (a list of what is not yet matched)
    every 20 ms on the steady clock; when it is empty call ``on_connected()``. Waiting is
    logged every 5 s; after ``timeout_s`` it logs what is missing and calls ``on_timeout()``.

    Duplicate check: while another node of this name is on the domain during the first
    :data:`DUPLICATE_WINDOW_S`, it refuses: ``on_refused()`` (default ``on_timeout``) - which
    must not publish anything, so the graph already running is not touched. ``on_unique()``
    is called once, when the window passed without a duplicate or just before
    ``on_connected()``: the place for a node's first publications. ``busy()`` (optional)
    returns why another graph is evidently running (the plant: commands arrive before its run
    started) or None: it refuses the same way, at any time before it connects. Once nothing is
    missing it waits :data:`SETTLE_S` more before connecting, still checking both (discovery
    of the other node's name can lag behind the endpoints that complete the handshake).
    """

    def __init__(self, node: Any, missing: Callable[[], list[str]],
                 on_connected: Callable[[], None], on_timeout: Callable[[], None],
                 timeout_s: float,
                 on_refused: Callable[[], None] | None = None,
                 on_unique: Callable[[], None] | None = None,
                 busy: Callable[[], str | None] | None = None) -> None:
        self.node, self.missing = node, missing
        self.on_connected, self.on_timeout = on_connected, on_timeout
        self.on_refused = on_refused or on_timeout
        self.on_unique = on_unique
        self.busy = busy
        self.complete_at: float | None = None  # monotonic time nothing was missing any more
        self.timeout_s = timeout_s
        self.t0 = time.monotonic()
        self.next_log_s = 5.0
        self.timer = node.create_timer(0.02, self._poll, clock=steady_clock())

    def _unique(self) -> None:
        if self.on_unique is not None:
            callback, self.on_unique = self.on_unique, None
            callback()

    def _refuse(self, why: str) -> None:
        self.timer.cancel()
        self.on_unique = None
        self.node.get_logger().error(
            f'{why} on ROS_DOMAIN_ID={os.environ.get("ROS_DOMAIN_ID", "0")}: two graphs on one '
            'domain would mix their samples; refusing to start, publishing nothing (use '
            'another ROS_DOMAIN_ID, or stop the other graph)')
        self.on_refused()

    def _poll(self) -> None:
        now = time.monotonic()
        if now - self.t0 < DUPLICATE_WINDOW_S or self.complete_at is not None:
            if duplicate_nodes(self.node):
                self._refuse(f'another node named {self.node.get_fully_qualified_name()} is '
                             'already')
                return
        if now - self.t0 >= DUPLICATE_WINDOW_S:
            self._unique()
        busy = self.busy() if self.busy is not None else None
        if busy:
            self._refuse(busy)
            return
        missing = self.missing()
        if not missing:
            self.complete_at = self.complete_at or now
            if now - self.complete_at < SETTLE_S:
                return
            self.timer.cancel()
            self._unique()
            self.on_connected()
            return
        self.complete_at = None
        waited = time.monotonic() - self.t0
        if waited > self.next_log_s:
            self.next_log_s += 5.0
            self.node.get_logger().info('waiting for: ' + ', '.join(missing))
        if waited > self.timeout_s:
            self.timer.cancel()
            self.node.get_logger().error(f'graph not connected after {self.timeout_s:g} s; '
                                         'missing: ' + ', '.join(missing))
            self.on_timeout()

