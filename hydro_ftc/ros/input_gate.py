"""The node boundary of a loop node: every callback runs through :class:`InputGuard`."""
from __future__ import annotations

import traceback
from typing import Any, Callable

import rclpy

from ..bag.cdr import ForeignRunToken
from ..core.engine import InvalidRecord

class InputGuard:
    """The node boundary: every subscription (and timer) callback runs through :meth:`wrap`.

    A rejected input (:class:`hydro_ftc.core.engine.InvalidRecord`, a message of another run -
    :class:`hydro_ftc.bag.cdr.ForeignRunToken`, kind ``foreign`` -, a layout or decoding error - any
    ``ValueError``, an ``oversize`` raw message) is counted by ``(topic, kind)`` and logged once
    per kind; any other
    exception in a handler is caught, counted as ``exception`` and logged once with its
    traceback: no message can end the node. After shutdown (Ctrl-C) errors from publishing on a
    dead context are ignored. ``counts`` feeds /diagnostics and the end-of-run summary.
    With ``bus`` (:class:`hydro_ftc.core.intra_process.IntraProcessBus`) each callback is
    bracketed by its ``enter`` / ``leave``.
    """

    def __init__(self, node: Any) -> None:
        self.node = node
        self.counts: dict[tuple[str, str], int] = {}
        self._logged: set = set()
        self.closed = False  # set by the host once it stops the node: every callback dropped
        self.bus: Any = None  # the host's intra-process bus: every callback enters and leaves it
        # called with the topic after each reject (TrafficWatch.poll_topic)
        self.on_reject: Callable[[str], None] | None = None

    def total(self) -> int:
        return sum(self.counts.values())

    def reject(self, topic: str, kind: str, text: str) -> None:
        key = (topic, kind)
        self.counts[key] = self.counts.get(key, 0) + 1
        if key not in self._logged:
            self._logged.add(key)
            self.node.get_logger().warning(
                f'rejected input on {topic} ({kind}): {text} (further {kind} rejects on this '
                'topic are counted, not logged)')
        if self.on_reject is not None:
            self.on_reject(topic)

    def wrap(self, topic: str, handler: Callable, max_bytes: int | None = None) -> Callable:
        """``handler`` guarded (see the class docstring). ``max_bytes``: a serialized (raw)
        message longer than this is rejected as ``oversize`` before anything decodes it."""

        def guarded(*args: Any) -> Any:
            if self.closed:  # stopped by its host (e.g. composed: the others still spin)
                return None
            bus = self.bus
            if bus is None:
                return checked(*args)
            bus.enter()  # its publications delivered once it (the outermost callback) ended
            try:
                return checked(*args)
            finally:
                bus.leave()

        def checked(*args: Any) -> Any:
            try:
                if max_bytes is not None and len(args[0]) > max_bytes:
                    raise InvalidRecord('oversize', f'{len(args[0])} bytes (at most '
                                                    f'{max_bytes} expected)')
                return handler(*args)
            except InvalidRecord as exc:
                self.reject(topic, exc.kind, str(exc))
            except ForeignRunToken as exc:
                self.reject(topic, 'foreign', str(exc))
            except ValueError as exc:
                self.reject(topic, 'layout', f'{type(exc).__name__}: {exc}')
            except Exception as exc:  # noqa: BLE001 - the boundary: nothing may end the node
                if not rclpy.ok():
                    return None  # shutting down: publishers' context is gone
                key = (topic, 'exception')
                first = key not in self._logged
                self.reject(topic, 'exception', f'{type(exc).__name__}: {exc}')
                if first:
                    self.node.get_logger().error(traceback.format_exc())
            return None
        return guarded

    def as_dict(self) -> dict[str, int]:
        """``{'topic kind': count}`` of the rejects so far (summaries, run.json)."""
        return {f'{t} {k}': n for (t, k), n in self.counts.items()}

    def as_text(self) -> str:
        """``topic kind=count, ...`` of the rejects so far ('' if none)."""
        return ', '.join(f'{t} {k}={n}' for (t, k), n in sorted(self.counts.items()))

