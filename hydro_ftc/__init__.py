"""hydro_ftc: internal leakage fault detection and fault-tolerant control of a single-rod
hydraulic actuator (Yao et al. 2014), as a pure-Python core plus ROS 2 nodes.

Layers: ``hydro_ftc.core`` (the paper's equations, the closed-loop engine, metrics, the sample
schema; no ROS import), ``hydro_ftc.bag`` (rosbag2/MCAP, CDR), ``hydro_ftc.ros`` (the nodes),
``hydro_ftc.analysis`` (bags -> metrics, figures, reports), ``hydro_ftc.campaign`` (Monte
Carlo campaigns), ``hydro_ftc.app`` (the command line and the run supervisor).
"""
__version__ = '0.1.0'
