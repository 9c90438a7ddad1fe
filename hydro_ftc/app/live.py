"""Work with a running graph from the pip set-up, where no ``ros2`` command exists.

    hydro-ftc node NAME [--ros-args ...]        # = ros2 run hydro_ftc NAME [--ros-args ...]
    hydro-ftc param set NODE NAME VALUE         # = ros2 param set NODE NAME VALUE
    hydro-ftc fault set CT [--mu MU]            # a leak now: fault.ct (and fault.mu) on /plant
    hydro-ftc fault clear                       # repair: C_t := 0, theta_hat and bound restarted
    hydro-ftc fault ack                         # acknowledge: I_m := 0 only (/detector/clear)
    hydro-ftc flag [--once] [--timeout S]       # the latched /hydro/fault_flag (I_m)

``node`` runs the node's ``main`` in this process exactly as its ``lib/hydro_ftc/NAME``
executable does under ``ros2 run`` (same arguments, same parameter files). The others join
the graph's domain as the monitor finds it (``--domain-id``, else ``ROS_DOMAIN_ID``, else
the live ``hydro-ftc run`` lease, else 0; :func:`hydro_ftc.graph_env.choose_domain`)
and print what they did; exit code 0 on success, 1 when the node or service did not answer
within ``--timeout`` (default 5 s), 2 on bad arguments. The arguments are checked before the
graph is joined (:func:`checked_value`): a parameter of plant, controller or detector must be
one the node declares ("did you mean" hint), live, and of its declared type and range (the
value converted: ``fault.ct 5`` is 5.0, refused with the range); a negative number such as
``fault set -1e-7`` is a value, not an option (:func:`negative_numbers_as_values`).

``fault set`` prints the onset the plant applied (its ``/diagnostics`` ``fault_t_f_s``).
``fault clear`` is a *repair* (:data:`REPAIR_SERVICES`, in this order: the leak removed, then the
FTC's theta_hat restarted, then the detector's I_m cleared and its bound (42) restarted from the
state after both, docs/architecture.md "Repair and acknowledgement"); ``fault ack`` only
acknowledges (:data:`ACK_SERVICES`: I_m := 0, the adaptation and the bound go on, so with V3 > Vr
the alarm comes back at once). Both read the latched flag back :data:`READBACK_S` after the calls
and say what it is.
"""
from __future__ import annotations

import argparse
import importlib
import os
import sys
from typing import Any, Callable, TextIO

NODES = {
    'plant': 'hydro_ftc.ros.plant_node',
    'controller': 'hydro_ftc.ros.controller_node',
    'detector': 'hydro_ftc.ros.detector_node',
    'recorder': 'hydro_ftc.ros.recorder_node',
    'graph': 'hydro_ftc.ros.host',
    'monitor': 'hydro_ftc.ros.monitor_node',
    'plot_bridge': 'hydro_ftc.ros.plot_bridge_node',
    'adapter': 'hydro_ftc.ros.adapter_node',
}
"""The package's executables (``ros2 run hydro_ftc NAME``) and their modules."""

REPAIR_SERVICES = ('/plant/clear_fault', '/controller/reset_adaptation', '/detector/repair')
"""``hydro-ftc fault clear``: the std_srvs/Trigger services of a repair, called in this order."""
ACK_SERVICES = ('/detector/clear',)
"""``hydro-ftc fault ack``: acknowledge the alarm only."""
READBACK_S = 0.5
"""Seconds after a clear or an acknowledgement at which the CLI reads the latched flag back."""


def node_main(argv: list[str] | None = None) -> int:
    """``hydro-ftc node NAME [ARGS]``: run one node as ``ros2 run hydro_ftc NAME`` would."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ('-h', '--help') or argv[0] not in NODES:
        bad = f'unknown node {argv[0]!r}; ' if argv and argv[0] not in ('-h', '--help') else ''
        print(f'usage: hydro-ftc node {{{",".join(NODES)}}} [--ros-args ...]\n{bad}'
              f'the nodes are: {", ".join(NODES)}', file=sys.stderr if bad else sys.stdout)
        return 2 if bad else 0
    name, rest = argv[0], argv[1:]
    sys.argv = [name] + rest        # what the console script of NAME sees
    module = importlib.import_module(NODES[name])
    try:
        return int(module.main() or 0)
    except SystemExit as exc:
        return int(exc.code or 0) if not isinstance(exc.code, str) else 1


def _join(args: argparse.Namespace) -> tuple[int, str]:
    """The graph's domain (and how it was chosen), set for this process."""
    from ..graph_env import apply_to_current_process
    from ..graph_env import choose_domain
    domain, how = choose_domain(argparse.Namespace(domain_id=args.domain_id, run=None))
    os.environ['ROS_DOMAIN_ID'] = str(domain)
    apply_to_current_process(domain_id=0)
    return domain, how


def _value(text: str) -> Any:
    """A parameter value from text as ``ros2 param set`` reads it (YAML scalars; 2e-3 too)."""
    import yaml

    from ..core.loader import yaml_document
    try:
        value = yaml_document(text)
    except yaml.YAMLError:
        return text
    if isinstance(value, str):
        try:
            return float(value)          # YAML 1.1 reads 2e-3 as a string; a number is meant
        except ValueError:
            return value
    return value


def checked_value(target: str, name: str, value: Any) -> Any:
    """``value`` for parameter ``name`` of node ``target`` (e.g. '/plant'), checked before the
    graph is asked: for one of the graph's nodes the name must be one it declares (else the
    "did you mean" hint, or the node that has it), live (the others are read-only while it
    runs) and the value of its declared type and range, converted (``5`` for a float
    parameter is 5.0: rclpy would refuse an integer as a type error). Any other node's
    parameter passes unchecked. :class:`~hydro_ftc.core.params.ParameterError` otherwise."""
    from ..core.loader import describe_key
    from ..core.params import ParameterError, did_you_mean, spec_of
    from ..core.node_params import NODE_GROUPS, ROS_BUILTIN, WRITABLE, node_parameter_names
    node = target.lstrip('/')
    if node not in NODE_GROUPS or name in ROS_BUILTIN:
        return value
    live = sorted(WRITABLE[node])
    if name not in node_parameter_names(node):
        owners = [f'/{n}' for n in NODE_GROUPS if name in node_parameter_names(n)]
        where = (f'; it is a parameter of {", ".join(owners)}' if owners else
                 did_you_mean(name, node_parameter_names(node)))
        raise ParameterError(f'{target} has no parameter {describe_key(name)}{where}; the live '
                             f'parameters of {target}: {", ".join(live)}')
    if name not in live:
        raise ParameterError(f'{target}: {name!r} is read-only while the graph runs (set it in '
                             f'the scenario or with --set before the run); the live parameters '
                             f'of {target}: {", ".join(live)}')
    return spec_of(name).check(value, target)


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def negative_numbers_as_values(argv: list[str], options: tuple[str, ...]) -> list[str]:
    """``argv`` with negative numbers kept as values: argparse takes ``-1e-7`` for an option
    (its negative-number rule knows no exponent) and then says "arguments are required".
    After one of ``options`` such a number becomes ``--opt=-1e-7``; elsewhere it is moved
    behind ``--`` (positional)."""
    out: list[str] = []
    tail: list[str] = []
    i = 0
    while i < len(argv):
        token = argv[i]
        if token in options and i + 1 < len(argv) and argv[i + 1].startswith('-') \
                and _is_number(argv[i + 1]):
            out.append(f'{token}={argv[i + 1]}')
            i += 2
            continue
        (tail if token.startswith('-') and _is_number(token) else out).append(token)
        i += 1
    return out + (['--', *tail] if tail else [])


def set_parameters(node: Any, target: str, values: dict[str, Any], timeout_s: float
                   ) -> list[tuple[str, bool, str]]:
    """Set ``{name: value}`` on node ``target`` (e.g. '/plant'); returns [(name, ok, reason)]."""
    import rclpy
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient
    client = AsyncParameterClient(node, target)
    if not client.wait_for_services(timeout_sec=timeout_s):
        raise TimeoutError(f'node {target} does not answer (is the graph running on this '
                           'domain?)')
    params = [Parameter(k, value=v) for k, v in values.items()]
    future = client.set_parameters(params)
    rclpy.spin_until_future_complete(node, future, timeout_sec=timeout_s)
    if not future.done():
        raise TimeoutError(f'{target}: no answer to set_parameters within {timeout_s:g} s')
    return [(p.name, r.successful, r.reason) for p, r in zip(params, future.result().results)]


def call_trigger(node: Any, service: str, timeout_s: float) -> tuple[bool, str]:
    """Call a std_srvs/Trigger service; returns (success, message)."""
    import rclpy
    from std_srvs.srv import Trigger
    client = node.create_client(Trigger, service)
    if not client.wait_for_service(timeout_sec=timeout_s):
        raise TimeoutError(f'service {service} is not offered (is the graph running on this '
                           'domain?)')
    future = client.call_async(Trigger.Request())
    rclpy.spin_until_future_complete(node, future, timeout_sec=timeout_s)
    if not future.done():
        raise TimeoutError(f'{service}: no answer within {timeout_s:g} s')
    return future.result().success, future.result().message


def flag_reader(node: Any) -> list[bool]:
    """A latched subscription to /hydro/fault_flag; the list the received values go into."""
    from std_msgs.msg import Bool

    from ..core.topics import FAULT_FLAG
    from ..ros.qos import LATCHED
    got: list[bool] = []
    node.create_subscription(Bool, FAULT_FLAG, lambda m: got.append(bool(m.data)), LATCHED)
    return got


def _stopped(node: Any) -> bool:
    """A stop signal came (``node.stop_signals``, the host's flag; :func:`_run`)."""
    return bool(getattr(node, 'stop_signals', None))


def spin_for(node: Any, seconds: float) -> None:
    """Spin ``node`` for ``seconds`` (wall clock)."""
    import time

    import rclpy
    end = time.monotonic() + seconds
    while rclpy.ok() and time.monotonic() < end and not _stopped(node):
        rclpy.spin_once(node, timeout_sec=min(0.05, max(end - time.monotonic(), 0.0)))


def flag_readback(got: list[bool], action: str, after_s: float) -> str:
    """What the flag read back ``after_s`` after ``action`` ('repair' | 'acknowledgement') says,
    in one line."""
    from ..core.topics import FAULT_FLAG
    if not got:
        return f'{FAULT_FLAG}: nothing received {after_s:g} s after the {action}'
    if not got[-1]:
        return (f'{FAULT_FLAG}: I_m = 0 {after_s:g} s after the {action}: no alarm' +
                (' (the bound (42) restarted; a leak still there is found again)'
                 if action == 'repair' else ''))
    if action == 'repair':
        return (f'{FAULT_FLAG}: I_m = 1 {after_s:g} s after the repair: V3 > Vr again - a fault '
                'is still there (another leak, or another fault class: hydro-ftc monitor)')
    return (f'{FAULT_FLAG}: I_m = 1 {after_s:g} s after the acknowledgement: V3 > Vr still holds '
            '(the adaptation and the bound went on); after a repair use hydro-ftc fault clear')


def wait_onset(node: Any, ct: float, timeout_s: float) -> float | None:
    """The onset T_f (s) the plant reports on /diagnostics (``fault_t_f_s``) once its
    ``fault_ct`` is ``ct``; None if none came within ``timeout_s``."""
    import time

    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray

    from ..core.topics import DIAGNOSTICS
    from ..ros.qos import DIAGNOSTICS as DIAG_QOS
    found: list[float] = []

    def on_diag(msg: Any) -> None:
        for st in msg.status:
            if st.name != 'hydro_ftc/plant':
                continue
            kv = {v.key: v.value for v in st.values}
            try:
                if abs(float(kv['fault_ct']) - ct) <= 1e-6 * abs(ct):
                    found.append(float(kv['fault_t_f_s']))
            except (KeyError, ValueError):
                pass
    sub = node.create_subscription(DiagnosticArray, DIAGNOSTICS, on_diag, DIAG_QOS)
    end = time.monotonic() + timeout_s
    while rclpy.ok() and not found and time.monotonic() < end and not _stopped(node):
        rclpy.spin_once(node, timeout_sec=0.05)
    node.destroy_subscription(sub)
    return found[0] if found else None


def watch_flag(node: Any, once: bool, timeout_s: float, out: TextIO = sys.stdout) -> int:
    """Print the latched /hydro/fault_flag (and every change unless ``once``)."""
    import time

    import rclpy
    from std_msgs.msg import Bool

    from ..core.topics import FAULT_FLAG
    from ..ros.qos import LATCHED
    got = []
    node.create_subscription(Bool, FAULT_FLAG, lambda m: got.append(bool(m.data)), LATCHED)
    start = time.monotonic()
    shown = 0
    while rclpy.ok() and not _stopped(node):  # until Ctrl-C (exit 0)
        rclpy.spin_once(node, timeout_sec=0.1)
        while shown < len(got):
            out.write(f'{FAULT_FLAG}: I_m = {int(got[shown])}\n')
            out.flush()
            shown += 1
            if once:
                return 0
        if once and time.monotonic() - start > timeout_s:
            raise TimeoutError(f'no {FAULT_FLAG} within {timeout_s:g} s (is a detector '
                               'running on this domain?)')
    return 0


def _common(ap: argparse.ArgumentParser) -> None:
    ap.add_argument('--domain-id', type=int, default=None,
                    help='ROS_DOMAIN_ID (default: ROS_DOMAIN_ID, else the running hydro-ftc run, '
                         'else 0)')
    ap.add_argument('--timeout', type=float, default=5.0, help='seconds to wait for an answer')


def _run(prog: str, argv: list[str] | None,
         build: Callable[[argparse.ArgumentParser], None],
         act: Callable[[Any, argparse.Namespace], int],
         check: Callable[[argparse.Namespace], None] | None = None) -> int:
    from ..core.params import ParameterError
    ap = argparse.ArgumentParser(prog=prog)
    build(ap)
    _common(ap)
    args = ap.parse_args(negative_numbers_as_values(
        list(sys.argv[1:] if argv is None else argv), ('--mu', '--timeout', '--domain-id')))
    try:
        if check is not None:
            check(args)       # bad arguments: exit 2 before the graph is joined
    except ParameterError as exc:
        print(f'{prog}: {exc}', file=sys.stderr)
        return 2
    domain, how = _join(args)
    print(f'{prog}: ROS_DOMAIN_ID {domain} ({how})', file=sys.stderr)
    import rclpy

    from ..ros.host import rclpy_process
    nodes: list = []
    with rclpy_process([], nodes, restore=True) as stop:  # Ctrl-C: ``stop``, read by the loops
        node: Any = rclpy.create_node(f'hydro_ftc_cli_{os.getpid()}')
        nodes.append(node)
        node.stop_signals = stop
        try:
            return act(node, args)
        except TimeoutError as exc:
            print(f'{prog}: {exc}', file=sys.stderr)
            return 1


def _print_results(prog: str, target: str, results: list[tuple[str, bool, str]]) -> int:
    ok = True
    for name, success, reason in results:
        print(f'{target} {name}: {"set" if success else "refused: " + reason}')
        ok = ok and success
    return 0 if ok else 1


def param_main(argv: list[str] | None = None) -> int:
    """``hydro-ftc param set NODE NAME VALUE``."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] != 'set':
        print('usage: hydro-ftc param set NODE NAME VALUE', file=sys.stderr)
        return 2

    def build(ap: argparse.ArgumentParser) -> None:
        ap.add_argument('node', help='node name, e.g. /plant')
        ap.add_argument('name', help='parameter, e.g. fault.ct')
        ap.add_argument('value', help='value (YAML scalar: 4.5e-7, true, 10)')

    def check(args: argparse.Namespace) -> None:
        args.node = args.node if args.node.startswith('/') else '/' + args.node
        args.value = checked_value(args.node, args.name, _value(args.value))

    def act(node: Any, args: argparse.Namespace) -> int:
        return _print_results('hydro-ftc param', args.node, set_parameters(
            node, args.node, {args.name: args.value}, args.timeout))
    return _run('hydro-ftc param set', argv[1:], build, act, check)


FAULT_USAGE = ('usage: hydro-ftc fault set CT [--mu MU] | hydro-ftc fault clear | '
               'hydro-ftc fault ack\n'
               '  set: a leak now; clear: the leak repaired (C_t := 0, the FTC\'s theta_hat and '
               'the detector\'s bound restarted, I_m := 0); ack: acknowledge the alarm only '
               '(I_m := 0)')


def fault_main(argv: list[str] | None = None) -> int:
    """``hydro-ftc fault set CT [--mu MU]`` / ``hydro-ftc fault clear`` / ``hydro-ftc fault
    ack``."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] not in ('set', 'clear', 'ack'):
        print(FAULT_USAGE, file=sys.stderr)
        return 2
    if argv[0] == 'set':
        def build(ap: argparse.ArgumentParser) -> None:
            ap.add_argument('ct', help='fault coefficient C_t, m^3/(s sqrt(Pa)) (e.g. 4.5e-7 = '
                                       'the paper\'s Case 1)')
            ap.add_argument('--mu', default=None, help='growth rate mu (1/s)')

        def check(args: argparse.Namespace) -> None:
            args.values = {'fault.ct': checked_value('/plant', 'fault.ct', _value(args.ct))}
            if args.mu is not None:
                args.values['fault.mu'] = checked_value('/plant', 'fault.mu', _value(args.mu))

        def act(node: Any, args: argparse.Namespace) -> int:
            code = _print_results('hydro-ftc fault', '/plant',
                                  set_parameters(node, '/plant', args.values, args.timeout))
            if code == 0:
                onset = wait_onset(node, args.values['fault.ct'], args.timeout)
                print('/plant fault onset: ' + (
                    f'T_f = {onset:.3f} s (simulated time)' if onset is not None else
                    f'not reported on /diagnostics within {args.timeout:g} s'))
            return code
        return _run('hydro-ftc fault set', argv[1:], build, act, check)

    services, action = ((REPAIR_SERVICES, 'repair') if argv[0] == 'clear'
                        else (ACK_SERVICES, 'acknowledgement'))

    def act_clear(node: Any, args: argparse.Namespace) -> int:
        code = 0
        got = flag_reader(node)
        for service in services:
            success, message = call_trigger(node, service, args.timeout)
            print(f'{service}: {message}')
            code = code or (0 if success else 1)
        spin_for(node, READBACK_S)
        print(flag_readback(got, action, READBACK_S))
        return code
    return _run(f'hydro-ftc fault {argv[0]}', argv[1:], lambda ap: None, act_clear)


def flag_main(argv: list[str] | None = None) -> int:
    """``hydro-ftc flag [--once]``: the latched fault flag I_m."""
    def build(ap: argparse.ArgumentParser) -> None:
        ap.add_argument('--once', action='store_true', help='print the current flag and exit')
    return _run('hydro-ftc flag', argv, build,
                lambda node, args: watch_flag(node, args.once, args.timeout))
