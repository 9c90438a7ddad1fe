"""Bag layer: rosbag2-compatible recordings (metadata.yaml version 9 + one MCAP file).

The modules here import no ROS code (the recorder node in ``hydro_ftc.ros`` uses them; CDR
bytes are decoded with :mod:`hydro_ftc.bag.cdr`):

- :mod:`~hydro_ftc.bag.schema`: ``ros2msg`` schema text and type hash from installed ``.msg``.
- :mod:`~hydro_ftc.bag.qos`: QoS profiles in the rosbag2 Jazzy YAML form.
- :mod:`~hydro_ftc.bag.metadata`: the ``metadata.yaml`` document (shared by writer and repair).
- :mod:`~hydro_ftc.bag.writer`: :class:`~hydro_ftc.bag.writer.BagWriter` (background disk thread).
- :mod:`~hydro_ftc.bag.scan`: a truncation-tolerant MCAP record scanner.
- :mod:`~hydro_ftc.bag.repair`: rebuild a bag from a cut-off ``.mcap``; ``bag repair|info`` CLI.
- :mod:`~hydro_ftc.bag.reader`: messages of a bag in log-time order.
"""


class BagNoteWarning(UserWarning):
    """A note on how a bag's parameters were found (``trace_from_bag.load_run``); also in
    ``BagRun.warnings``, which every command prints once, so the command line hides this one."""
