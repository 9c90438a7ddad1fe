"""hydro_ftc: internal leakage fault detection and fault-tolerant control of a single-rod
hydraulic actuator (Yao et al. 2014), as a pure-Python core plus ROS 2 nodes.

The core modules (``params``, ``plant``, ``trajectory``, ``controller``, ``detector``,
``simulator``, ``metrics``) import no ROS code; ``hydro_ftc.ros`` wraps them in rclpy nodes.
"""
__version__ = '0.1.0'
