"""Environment for every DDS process the project starts (no ROS import).

Discovery must stay on this machine: ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` unless the
user set it, and a ``ROS_DOMAIN_ID`` of the run's own unless the user set it, so that parallel
runs (tests, CI, demos) never cross-talk.
"""
import os
import random


def graph_environment(base=None, domain_id=None):
    """Return a copy of ``base`` (default ``os.environ``) ready for a hydro_ftc DDS process.

    ``ROS_AUTOMATIC_DISCOVERY_RANGE`` defaults to ``LOCALHOST``; ``ROS_DOMAIN_ID`` to
    ``domain_id`` or, if None, a random id in [1, 101] (valid for any participant count on
    Linux). Values the user already set are kept.
    """
    env = dict(os.environ if base is None else base)
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    if 'ROS_DOMAIN_ID' not in env:
        env['ROS_DOMAIN_ID'] = str(domain_id if domain_id is not None else random.randint(1, 101))
    return env


def apply_to_current_process(domain_id=None):
    """Set the defaults of :func:`graph_environment` in ``os.environ`` (before rclpy.init)."""
    env = graph_environment(domain_id=domain_id)
    for key in ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_DOMAIN_ID'):
        os.environ[key] = env[key]
    return env
