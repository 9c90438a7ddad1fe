"""Foxglove and PlotJuggler layouts of the paper's figures, generated from the schema.

:data:`PANELS` declares the six plots once - V3 vs Vr with I_m (Figs 4, 8, 12), y vs y_ref,
theta_hat vs C_t (Figs 5, 9, 13), P1/P2, the valve command u (Figs 6, 10, 14) and the leak
flows in L/min - as (record, field, label) series; :func:`foxglove_layout` and
:func:`plotjuggler_layout` turn them into the two tools' layout files, addressing the named
per-sample series of :mod:`hydro_ftc.bag.plot_series` (``/hydro/plot/<record>``,
``sensor_msgs/JointState``). The shipped files (``docs/layouts/hydro_ftc.foxglove.json``,
``docs/layouts/hydro_ftc.plotjuggler.xml``, installed to ``share/hydro_ftc/layouts``) are
this module's output: ``python -m hydro_ftc.analysis.layouts DIR`` rewrites them, and a test
checks that they are current and that every reference names a field of the schema.

Data for them: ``hydro-ftc bag export BAG --format mcap --out DIR`` (a recorded run), or the
live ``plot_bridge`` node next to a running graph.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any, NamedTuple, Tuple
from xml.sax.saxutils import quoteattr

from ..bag.plot_series import SERIES_BY_RECORD


class Series(NamedTuple):
    record: str      # record type name ('state', 'detector_status', ...)
    field: str       # its field (core/topics.py)
    label: str       # what the tools show
    color: str


class Panel(NamedTuple):
    key: str
    title: str
    series: Tuple[Series, ...]
    log_y: bool = False


PANELS = (
    Panel('detection', 'Fault detection: V3 (39) vs Vr (42), flag I_m (45)', (
        Series('detector_status', 'v3', 'V3 (39)', '#1f77b4'),
        Series('detector_status', 'vr', 'Vr (42)', '#2ca02c'),
        Series('detector_status', 'i_m', 'I_m (45)', '#d62728')), True),
    Panel('tracking', 'Tracking: y vs y_ref (m), z1 (m)', (
        Series('state', 'y_m', 'y measured (m)', '#1f77b4'),
        Series('controller_status', 'y_ref_m', 'y_ref = x_1d (m)', '#000000'),
        Series('controller_status', 'z1_m', 'z1 = y - y_ref (m)', '#ff7f0e'))),
    Panel('theta', 'Fault estimate: theta_hat (47) vs C_t (m^3/(s sqrt(Pa)))', (
        Series('controller_status', 'theta_hat', 'theta_hat (47)', '#1f77b4'),
        Series('plant_truth', 'ct_true', 'true C_t', '#000000'))),
    Panel('pressures', 'Chamber pressures P1, P2 (Pa)', (
        Series('state', 'p1_pa', 'P1 (Pa)', '#9467bd'),
        Series('state', 'p2_pa', 'P2 (Pa)', '#8c564b'))),
    Panel('input', 'Valve command u (V)', (
        Series('command', 'u_v', 'u (V)', '#1f77b4'),)),
    Panel('leak', 'Internal leakage (L/min)', (
        Series('plant_truth', 'fault_leak_lpm', 'fault leak (L/min)', '#d62728'),
        Series('plant_truth', 'q_leak_lpm', 'total leak (L/min)', '#7f7f7f'),
        Series('controller_status', 'leak_lpm_est', 'estimate theta_hat sqrt|P_L| (L/min)',
               '#1f77b4'))),
)
"""The plots of both layouts (the paper's figures, live)."""

FOXGLOVE_FILE = 'hydro_ftc.foxglove.json'
PLOTJUGGLER_FILE = 'hydro_ftc.plotjuggler.xml'


def foxglove_path(s: Series) -> str:
    """Foxglove message path of a series (``/hydro/plot/state.position[5]``)."""
    return SERIES_BY_RECORD[s.record].foxglove_path(s.field)


def plotjuggler_path(s: Series) -> str:
    """PlotJuggler series name (``/hydro/plot/state/p1_pa/position``)."""
    return SERIES_BY_RECORD[s.record].plotjuggler_path(s.field)


def _split(ids: list[str], direction: str = 'column') -> Any:
    """A Foxglove mosaic tree of panel ids (balanced binary splits)."""
    if len(ids) == 1:
        return ids[0]
    mid = len(ids) // 2
    nxt = 'row' if direction == 'column' else 'column'
    return {'first': _split(ids[:mid], nxt), 'second': _split(ids[mid:], nxt),
            'direction': direction, 'splitPercentage': 100.0 * mid / len(ids)}


def foxglove_layout() -> dict:
    """The Foxglove layout (Plot panels; x = the header stamp, i.e. simulated time)."""
    config = {}
    ids = []
    for p in PANELS:
        pid = f'Plot!hydro_{p.key}'
        ids.append(pid)
        config[pid] = {
            'title': p.title, 'foxglovePanelTitle': p.title,
            'paths': [{'value': foxglove_path(s), 'enabled': True, 'label': s.label,
                       'color': s.color, 'timestampMethod': 'headerStamp'}
                      for s in p.series],
            'showXAxisLabels': True, 'showYAxisLabels': True, 'showLegend': True,
            'legendDisplay': 'floating', 'showPlotValuesInLegend': True,
            'isSynced': True, 'xAxisVal': 'timestamp', 'sidebarDimension': 240,
            **({'yAxisScale': 'log'} if p.log_y else {}),
        }
    return {'configById': config, 'globalVariables': {}, 'userNodes': {},
            'playbackConfig': {'speed': 1.0}, 'layout': _split(ids, 'row')}


def plotjuggler_layout() -> str:
    """The PlotJuggler layout XML (one tab, the panels stacked in two columns)."""
    def area(p: Any) -> str:
        curves = '\n'.join(f'       <curve name={quoteattr(plotjuggler_path(s))} '
                           f'color="{s.color}"/>' for s in p.series)
        return (f'     <DockArea name={quoteattr(p.title)}>\n'
                f'      <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">\n'
                f'       <range left="0" right="1" top="1" bottom="0"/>\n'
                f'       <limitY/>\n{curves}\n      </plot>\n     </DockArea>')
    half = (len(PANELS) + 1) // 2
    cols = [PANELS[:half], PANELS[half:]]
    splitters = []
    for col in cols:
        sizes = ';'.join([f'{1.0 / len(col):.6f}'] * len(col))
        splitters.append(f'    <DockSplitter orientation="|" count="{len(col)}" '
                         f'sizes="{sizes}">\n' + '\n'.join(area(p) for p in col)
                         + '\n    </DockSplitter>')
    return ('<?xml version=\'1.0\' encoding=\'UTF-8\'?>\n<root>\n'
            ' <tabbed_widget name="Main Window" parent="main_window">\n'
            '  <Tab containers="1" tab_name="hydro_ftc">\n   <Container>\n'
            '   <DockSplitter orientation="-" count="2" sizes="0.5;0.5">\n'
            + '\n'.join(splitters) + '\n   </DockSplitter>\n   </Container>\n  </Tab>\n'
            '  <currentTabIndex index="0"/>\n </tabbed_widget>\n'
            ' <use_relative_time_offset enabled="1"/>\n'
            ' <!-- data: the /hydro/plot/* series (sensor_msgs/JointState), live with the ROS2 '
            'topic subscriber or from the .mcap that hydro-ftc bag export writes in its mcap '
            'format; tick "use header.stamp" for simulated time -->\n'
            ' <previouslyLoaded_Datafiles/>\n <customMathEquations/>\n <snippets/>\n</root>\n')


def write_layouts(out_dir: str | Path) -> list:
    """Write both layout files into ``out_dir``; returns their paths."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    fox = out_dir / FOXGLOVE_FILE
    fox.write_text(json.dumps(foxglove_layout(), indent=2) + '\n')
    pj = out_dir / PLOTJUGGLER_FILE
    pj.write_text(plotjuggler_layout())
    return [fox, pj]


if __name__ == '__main__':
    for path in write_layouts(sys.argv[1] if len(sys.argv) > 1 else 'docs/layouts'):
        print(path)
