"""The pure core (no ROS import): the paper's equations and the closed loop.

``params`` (every parameter, validated), ``plant`` (eqs (1)-(12)), ``trajectory``,
``controller`` (NRC (34), FTC (47)), ``detector`` ((39), (42), (45), (46)), ``sensors`` (the
measurement model), ``engine`` (the closed-loop engine the nodes and the simulator share),
``simulator``, ``batch`` (the compiled core for campaigns), ``metrics``, ``topics`` (the one
sample schema).
"""
