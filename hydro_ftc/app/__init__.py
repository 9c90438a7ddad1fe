"""``hydro-ftc run``: the launcher of the node graph, in layers.

* :mod:`.run` - the command itself (options, the order of the run, exit status);
* :mod:`.supervisor` - the child processes: start (own session, CPU set, parent-death
  signal), watch (an unexpected exit anywhere fails the run at once), stop order, signals;
* :mod:`.cpu_placement` - which CPUs each process gets (``--cpus``);
* :mod:`.progress` - the launcher's small rclpy node (run status, I_m) and the progress lines;
* :mod:`.run_record` - the run directory: refusing an existing run, ``params.yaml``,
  ``graph.yaml``, ``run.json`` (atomic).
"""
