"""Pack/unpack the labelled ``std_msgs/Float64MultiArray`` of :mod:`hydro_ftc.topics`.

Layout: ``layout.dim[0].label`` = the comma-separated field names, ``size`` = ``stride`` =
the number of fields, ``data_offset`` = 0. A :class:`Packer` owns one message object whose
layout is built once and whose ``data`` array is overwritten in place for every sample, so the
1 kHz path allocates nothing per message on the Python side (rclpy still converts the message to
its C form in ``publish``).

Also the end-of-run signal: :data:`RUN_STATUS` (``std_msgs/String``, JSON text, latched).
"""
import json
from array import array

from std_msgs.msg import Float64MultiArray, MultiArrayDimension, String

RUN_STATUS = '/hydro/run_status'
"""Run state published by the plant (std_msgs/String with a JSON object, transient local).

``{"state": "waiting"|"running"|"done"|"aborted", "sample": k, "n_samples": n, "t_s": t,
"mode": ...}``; ``done`` also carries ``last_sample`` (n - 1) and the plant's run summary.
Controller and detector exit on ``done``/``aborted`` once they have processed ``last_sample``
(or after a short grace period); the launcher stops when the plant has exited.
"""


def layout_label(fields):
    """The ``dim[0].label`` of a field tuple."""
    return ','.join(fields)


class LayoutError(ValueError):
    """A received Float64MultiArray does not have the expected labelled layout."""


class Packer:
    """One reusable labelled Float64MultiArray for a field tuple.

    >>> p = Packer(('sample', 't_s', 'u_v'))
    >>> m = p.pack(3, 0.003, 1.5)
    >>> list(m.data), m.layout.dim[0].label, m.layout.dim[0].size
    ([3.0, 0.003, 1.5], 'sample,t_s,u_v', 3)
    """

    def __init__(self, fields):
        self.fields = tuple(fields)
        self.n = len(self.fields)
        msg = Float64MultiArray()
        msg.layout.dim = [MultiArrayDimension(label=layout_label(self.fields), size=self.n,
                                              stride=self.n)]
        msg.layout.data_offset = 0
        msg.data = array('d', [0.0] * self.n)
        self.msg = msg
        self._data = msg.data  # the array object itself: written in place

    def pack(self, *values):
        """Write ``values`` (one per field, in order) into the message and return it."""
        if len(values) != self.n:
            raise ValueError(f'expected {self.n} values ({layout_label(self.fields)}), '
                             f'got {len(values)}')
        data = self._data
        for i, v in enumerate(values):
            data[i] = v
        return self.msg


def check_layout(msg, fields):
    """Raise :class:`LayoutError` unless ``msg`` has the labelled layout of ``fields``."""
    dims = msg.layout.dim
    label = layout_label(fields)
    if (len(dims) != 1 or dims[0].label != label or dims[0].size != len(fields)
            or len(msg.data) != len(fields)):
        got = dims[0].label if dims else '<no dim>'
        raise LayoutError(f'layout {got!r} ({len(msg.data)} values) does not match {label!r}')


def unpack(msg, fields=None):
    """The message's values as a dict ``{field: value}`` (fields from its label by default)."""
    if fields is None:
        fields = msg.layout.dim[0].label.split(',') if msg.layout.dim else ()
    else:
        check_layout(msg, fields)
    return dict(zip(fields, msg.data))


def run_status_msg(state, **fields):
    """A ``std_msgs/String`` holding the run-status JSON."""
    return String(data=json.dumps({'state': state, **fields}, sort_keys=True))


def parse_run_status(msg):
    """The dict of a run-status message (``{'state': 'invalid'}`` if it is not JSON)."""
    try:
        out = json.loads(msg.data)
    except ValueError:
        return {'state': 'invalid', 'text': msg.data}
    return out if isinstance(out, dict) else {'state': 'invalid', 'text': msg.data}
