"""What ``ros2 topic echo`` of ros2cli 0.32.2 (ROS 2 Jazzy) subscribes with, re-expressed for
the tests: ros2cli cannot be installed here (no wheel), so its option parsing and QoS choice
are restated from its source, read with the search tools in the ros2/ros2cli repository
(docs/notes.md §1c lists what was and was not checked against the real tool):

* ``ros2topic/ros2topic/verb/echo.py`` (stored version at commit fc5b2214b4e1):
  L50 the node-strategy options (``--spin-time``, ``--no-daemon``); L60
  ``add_qos_arguments(parser, 'subscribe', 'sensor_data')``; L102-106 ``--once``,
  ``--timeout``; L111-170 ``choose_qos``: L113-127 any of ``--qos-reliability/-durability/
  -depth/-history/-liveliness/-liveliness-lease-duration-seconds`` given -> that profile from
  ``qos_profile_from_short_keys(args.qos_profile, ...)``, no look at the graph; L129-136
  otherwise the ``--qos-profile`` preset (``sensor_data``: best effort, volatile, depth 5) and,
  when ``get_publishers_info_by_topic`` lists no publisher yet, that preset as it is; L138-168
  with publishers: reliable only if all are, transient local only if all are. ``main``: L194
  ``--once`` (or ``--timeout``) makes a future; L199 ``NodeStrategy(args)``; L201
  ``choose_qos`` *before* the type is looked up; L203-214 the type from the command line, or
  from discovery ("Could not determine the type for the passed topic"); L242-249 one
  subscription with that profile; L259-260 ``spin_until_future_complete`` - without
  ``--timeout`` it waits for the first message however long discovery takes.
* ``ros2topic/ros2topic/api/__init__.py`` (stored version at commit ef5f23a96b96):
  L162-183 ``profile_configure_short_keys`` (history, durability, reliability, liveliness,
  lease replaced when given; ``depth`` when > 0, else depth 1 for transient local with depth
  0); L186-196 ``qos_profile_from_short_keys`` (the preset, then those overrides); L199-206
  ``--qos-profile`` defaults to the verb's preset, the other ``--qos-*`` options to None.
* ``ros2cli/ros2cli/node/strategy.py`` (commit 216c1d79f9e4): L28-38 with ``--no-daemon``, or
  no daemon running yet (the first command on a domain: it spawns one, L36-37), a
  ``DirectNode``; L64-67 graph queries the daemon does not serve go to a (lazily created)
  DirectNode.
* ``ros2cli/ros2cli/node/direct.py`` (commit 048791c531da): L20 ``DEFAULT_TIMEOUT = 0.5``;
  L45-49 the DirectNode spins for ``--spin-time`` seconds before the verb runs - the only
  discovery time ``choose_qos`` gets.

The same decision logic is in the later ``ros2cli/ros2cli/qos.py`` (2025, where these helpers
moved), so the Jazzy release between the two versions read has it too. This module is a
restatement of that logic, not a copy of ros2cli's code.
"""
from __future__ import annotations

import argparse
import copy
import shlex


def echo_parser():
    """The options of ``ros2 topic echo`` (echo.py L49-109, api L199-, strategy/direct
    add_arguments): an unknown or misspelt option, or a policy name rclpy does not know, is
    an error, as it is for ros2cli."""
    from rclpy.qos import (QoSDurabilityPolicy, QoSHistoryPolicy, QoSLivelinessPolicy,
                           QoSPresetProfiles, QoSReliabilityPolicy)

    class Parser(argparse.ArgumentParser):
        def error(self, message):
            raise ValueError(message)

    p = Parser(prog='ros2 topic echo', add_help=False)
    p.add_argument('--spin-time', type=float, default=0.5)          # direct.py L20, add_arguments
    p.add_argument('--no-daemon', action='store_true')               # strategy.py add_arguments
    p.add_argument('topic_name')
    p.add_argument('message_type', nargs='?')
    p.add_argument('--qos-profile', choices=QoSPresetProfiles.short_keys(),
                   default='sensor_data')                            # echo.py L60, api L201-206
    p.add_argument('--qos-depth', type=int)
    p.add_argument('--qos-history', choices=QoSHistoryPolicy.short_keys())
    p.add_argument('--qos-reliability', choices=QoSReliabilityPolicy.short_keys())
    p.add_argument('--qos-durability', choices=QoSDurabilityPolicy.short_keys())
    p.add_argument('--qos-liveliness', choices=QoSLivelinessPolicy.short_keys())
    p.add_argument('--qos-liveliness-lease-duration-seconds', type=float)
    for flag in ('--csv', '--no-arr', '--no-str', '--flow-style', '--no-lost-messages', '--raw',
                 '--once'):
        p.add_argument(flag, action='store_true')
    p.add_argument('--full-length', '-f', action='store_true')
    p.add_argument('--include-message-info', '-i', action='store_true')
    p.add_argument('--field')
    p.add_argument('--truncate-length', '-l', type=int, default=128)
    p.add_argument('--filter', dest='filter_expr')
    p.add_argument('--timeout', type=float)
    return p


def parse(command: str):
    """The parsed options of a ``ros2 topic echo ...`` command line."""
    words = shlex.split(command)
    if words[:3] != ['ros2', 'topic', 'echo']:
        raise ValueError(f'not a ros2 topic echo command: {command!r}')
    return echo_parser().parse_args(words[3:])


def profile_from_short_keys(preset, reliability=None, durability=None, depth=None,
                            history=None, liveliness=None, lease_s=None):
    """The preset with the given policies replacing its own (api L162-196)."""
    from rclpy.duration import Duration
    from rclpy.qos import (QoSDurabilityPolicy, QoSHistoryPolicy, QoSLivelinessPolicy,
                           QoSPresetProfiles, QoSReliabilityPolicy)
    # a copy: ros2cli changes rclpy's preset object itself (one process, one use)
    profile = copy.copy(QoSPresetProfiles.get_from_short_key(preset))
    if history:
        profile.history = QoSHistoryPolicy.get_from_short_key(history)
    if durability:
        profile.durability = QoSDurabilityPolicy.get_from_short_key(durability)
    if reliability:
        profile.reliability = QoSReliabilityPolicy.get_from_short_key(reliability)
    if liveliness:
        profile.liveliness = QoSLivelinessPolicy.get_from_short_key(liveliness)
    if lease_s and lease_s >= 0:
        profile.liveliness_lease_duration = Duration(seconds=lease_s)
    if depth and depth >= 0:
        profile.depth = depth
    elif profile.durability == QoSDurabilityPolicy.TRANSIENT_LOCAL and profile.depth == 0:
        profile.depth = 1
    return profile


def choose_qos(args, publishers):
    """The subscription profile ``echo`` picks (echo.py L111-170); ``publishers``: the QoS
    profiles ``get_publishers_info_by_topic`` returned at that moment (empty when discovery
    has not seen the publisher yet)."""
    from rclpy.qos import QoSDurabilityPolicy, QoSReliabilityPolicy
    given = (args.qos_reliability, args.qos_durability, args.qos_depth, args.qos_history,
             args.qos_liveliness, args.qos_liveliness_lease_duration_seconds)
    if any(v is not None for v in given):
        return profile_from_short_keys(args.qos_profile, args.qos_reliability,
                                       args.qos_durability, args.qos_depth, args.qos_history,
                                       args.qos_liveliness,
                                       args.qos_liveliness_lease_duration_seconds)
    profile = profile_from_short_keys(args.qos_profile)
    if not publishers:
        return profile
    reliable = all(p.reliability == QoSReliabilityPolicy.RELIABLE for p in publishers)
    latched = all(p.durability == QoSDurabilityPolicy.TRANSIENT_LOCAL for p in publishers)
    profile.reliability = (QoSReliabilityPolicy.RELIABLE if reliable
                           else QoSReliabilityPolicy.BEST_EFFORT)
    profile.durability = (QoSDurabilityPolicy.TRANSIENT_LOCAL if latched
                          else QoSDurabilityPolicy.VOLATILE)
    return profile


def gets_latched_sample(profile):
    """Whether a subscription with ``profile`` is sent a transient-local publisher's stored
    sample when it matches (DDS: the reader must be transient local itself, and reliable for
    the history to be resent)."""
    from rclpy.qos import QoSDurabilityPolicy, QoSReliabilityPolicy
    return (profile.durability == QoSDurabilityPolicy.TRANSIENT_LOCAL
            and profile.reliability == QoSReliabilityPolicy.RELIABLE and profile.depth >= 1)


def echo_once(command, timeout_s=15.0, unseen=False):
    """Run ``command`` the way echo's ``main`` does, in this process, as a fresh participant:
    a DirectNode spun for ``--spin-time`` (the first command on a domain has no daemon to ask),
    ``choose_qos`` from what discovery has shown by then, the type from the command line (or
    from discovery), one subscription, and the wait for the first message (``--timeout`` or
    ``timeout_s``). ``unseen``: choose as if discovery had shown no publisher yet (what made a
    plain echo miss the flag). Returns (message data or None, the profile used, the publishers
    seen)."""
    import time

    import rclpy
    from rclpy.task import Future
    from hydro_ftc.bag.reader import message_class as get_message   # rosidl_runtime_py's, or
    from hydro_ftc.ros.spin import spin                              # the same by import

    args = parse(command)
    rclpy.init()
    try:
        node = rclpy.create_node(f'_ros2cli_echo_{time.monotonic_ns()}')
        end = time.monotonic() + args.spin_time                 # direct.py L45-49
        while time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=max(end - time.monotonic(), 0.0))
        seen = [i.qos_profile for i in node.get_publishers_info_by_topic(args.topic_name)]
        profile = choose_qos(args, [] if unseen else seen)      # echo.py L201
        if args.message_type:                                   # echo.py L203-214
            msg_type = get_message(args.message_type)
        else:
            types = dict(node.get_topic_names_and_types()).get(args.topic_name)
            if not types:
                raise RuntimeError('Could not determine the type for the passed topic')
            msg_type = get_message(types[0])
        got = Future()
        node.create_subscription(msg_type, args.topic_name,
                                 lambda m: got.done() or got.set_result(m.data), profile)
        node.create_timer(args.timeout or timeout_s,
                          lambda: got.done() or got.set_result(None))
        spin(node, stop_future=got)                             # echo.py L259-260
        node.destroy_node()
        return got.result(), profile, seen
    finally:
        rclpy.try_shutdown()
