"""``hydro-ftc``: the project's command line. Each subcommand lives in its own module with a
``main(argv) -> int``; this file only dispatches (lazy imports keep ``simulate`` ROS-free).

    hydro-ftc simulate SCENARIO.yaml [--controller nrc|ftc] [--out DIR] [--set KEY=VALUE ...]
    hydro-ftc run SCENARIO.yaml [--mode lockstep|realtime] [--controller nrc|ftc] [--out DIR]
    hydro-ftc analyze BAG [--out DIR]
    hydro-ftc compare BAG_A BAG_B [--out DIR]
    hydro-ftc replay BAG (--set detector.KEY=VALUE ... | --publish [--rate R])
    hydro-ftc monitor [--domain-id N | --run DIR]
    hydro-ftc plot-bridge [--every N]
    hydro-ftc node NAME [--ros-args ...]   (as ros2 run hydro_ftc NAME)
    hydro-ftc param set NODE NAME VALUE | fault set CT [--mu MU] | fault clear | fault ack
    hydro-ftc flag [--once]
    hydro-ftc bag repair DIR | hydro-ftc bag info DIR
    hydro-ftc bag export DIR --format parquet|csv --out FILE
    hydro-ftc campaign SPEC.yaml [--workers N | --scheduler ADDRESS] [--out DIR]
    hydro-ftc design-threshold --leak-lpm L [--noise KEY=VALUE ...]
"""
import importlib
import os
import sys

EXIT_BROKEN_PIPE = 141
"""Exit status when the reader of stdout went away (128 + SIGPIPE, as a shell tool's)."""

COMMANDS = {
    'simulate': ('hydro_ftc.app.simulate', 'main', 'offline simulation of a scenario (no ROS)'),
    'run': ('hydro_ftc.app.run', 'main', 'run a scenario through the real node graph'),
    'analyze': ('hydro_ftc.analysis.analyze', 'main', 'metrics, figures and report of a bag'),
    'compare': ('hydro_ftc.analysis.compare', 'main', 'compare two bags (e.g. NRC vs FTC)'),
    'replay': ('hydro_ftc.app.replay', 'main',
               're-run the detector over a bag, or publish a bag'),
    'monitor': ('hydro_ftc.ros.monitor_node', 'main', 'live terminal view of a running graph'),
    'plot-bridge': ('hydro_ftc.ros.plot_bridge_node', 'main',
                    'republish the samples as named series for Foxglove / PlotJuggler'),
    'campaign': ('hydro_ftc.campaign.cli', 'main',
                 'Monte Carlo campaign of a spec: results table, figures, report'),
    'design-threshold': ('hydro_ftc.campaign.design_threshold', 'main',
                         'delta_q / eps3 / persistence that detect a leak of L L/min'),
    'node': ('hydro_ftc.app.live', 'node_main',
             'start a node as `ros2 run hydro_ftc NAME` would (plant, controller, ...)'),
    'param': ('hydro_ftc.app.live', 'param_main', 'param set NODE NAME VALUE (= ros2 param set)'),
    'fault': ('hydro_ftc.app.live', 'fault_main',
              'fault set CT [--mu MU] / clear (repair) / ack: a live leak on a running '
              'graph'),
    'flag': ('hydro_ftc.app.live', 'flag_main', 'watch the latched fault flag I_m [--once]'),
    'bag': (None, None, 'bag tools: repair DIR, info DIR, export DIR --out F'),
}
BAG_COMMANDS = {'repair': ('hydro_ftc.bag.repair', 'repair_main'),
                'info': ('hydro_ftc.bag.repair', 'info_main'),
                'export': ('hydro_ftc.analysis.export', 'main')}


def _usage() -> str:
    lines = ['usage: hydro-ftc COMMAND [ARGS]', '', 'commands:']
    lines += [f'  {name:<10} {desc}' for name, (_, _, desc) in COMMANDS.items()]
    return '\n'.join(lines)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``hydro-ftc`` console script."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ('-h', '--help'):
        print(_usage())
        return 0
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        from .hints import command_hint
        print(f'hydro-ftc: unknown command {name!r}{command_hint(name, COMMANDS)}\n\n'
              f'{_usage()}', file=sys.stderr)
        return 2
    if name == 'bag':
        if not rest or rest[0] not in BAG_COMMANDS:
            from .hints import command_hint
            hint = command_hint(rest[0], BAG_COMMANDS) if rest else ''
            print(f'usage: hydro-ftc bag {{{",".join(BAG_COMMANDS)}}} DIR'
                  f'{" (" + repr(rest[0]) + hint.replace("; ", ": ") + ")" if hint else ""}',
                  file=sys.stderr)
            return 2
        module, func = BAG_COMMANDS[rest[0]]
        rest = rest[1:]
    else:
        module, func, _ = COMMANDS[name]  # type: ignore[assignment]  # None only for 'bag'
    import warnings
    with warnings.catch_warnings():
        # a bag's parameter notes are printed by the command itself, once, as "warning: ..."
        from ..bag import BagNoteWarning
        warnings.simplefilter('ignore', BagNoteWarning)
        try:
            return int(getattr(importlib.import_module(module), func)(rest) or 0)
        except BrokenPipeError:  # `hydro-ftc bag info DIR | head`: the reader left, as for cat
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())  # no second error when Python flushes at exit
            return EXIT_BROKEN_PIPE


if __name__ == '__main__':
    sys.exit(main())
