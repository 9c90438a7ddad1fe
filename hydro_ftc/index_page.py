"""One page that links every output of a run or a campaign: ``DIR/index.html`` (no ROS import).

* ``hydro-ftc run --out DIR`` writes it at its end: the bag, run.json, params.yaml,
  graph.yaml, the logs, and the report once ``hydro-ftc analyze`` has written one into
  ``DIR/report``; ``analyze`` writes it again when its ``--out`` lies in a run folder (what
  ``scripts/main.sh`` does), so the page links the report too;
* ``hydro-ftc campaign --out DIR`` writes it at its end: the report, the table and its
  schema, the summary, the session record, the spec as run, every figure.

The page lists what is in the folder when it is written (nothing missing is linked), with
links relative to it, so the folder can be moved or copied whole; each command prints its full
``file://`` address. It is written like every output (:func:`hydro_ftc.output.write_text`:
staged, then renamed into place); an ``index.html`` that hydro-ftc did not write (no
:data:`GENERATOR` mark) is never replaced. ``python -m hydro_ftc.index_page DIR`` rewrites the
page of a run or campaign folder.
"""
from __future__ import annotations

import html
import os
import sys
from pathlib import Path
from typing import Any, Callable, List, Optional, Sequence, Tuple
from urllib.parse import quote

from .output import OutputError, is_run_record, write_text

INDEX = 'index.html'
GENERATOR = 'hydro_ftc.index/1'
"""The ``<meta name="generator">`` of a page this module wrote (what it may replace)."""
MARK = f'<meta name="generator" content="{GENERATOR}">'

Link = Tuple[str, str]                 # (path relative to the folder, what it is)
Section = Tuple[str, List[Link], str]  # (heading, links, a note when there are none)

RUN_LOGS = ('recorder', 'plant', 'controller', 'detector')


def _size(path: Path) -> str:
    try:
        files = path.rglob('*') if path.is_dir() else [path]
        n = float(sum(p.stat().st_size for p in files if p.is_file()))
    except OSError:
        return ''
    unit = 'B'
    for unit in ('B', 'KiB', 'MiB', 'GiB'):
        if n < 1024 or unit == 'GiB':
            break
        n /= 1024
    return f'{n:.0f} B' if unit == 'B' else f'{n:.1f} {unit}'


def _present(root: Path, links: Sequence[Link]) -> List[Link]:
    return [(rel, what) for rel, what in links if (root / rel).exists()]


def _read_json(path: Path) -> Any:
    from .core.loader import load_json
    try:
        return load_json(path, 'JSON file', limit=4 << 20)
    except (OSError, ValueError):
        return None


def run_sections(root: str | os.PathLike[str]) -> Tuple[str, List[str], List[Section]]:
    """(title, summary lines, sections) of the index of the run folder ``root``."""
    d = Path(root)
    record = _read_json(d / 'run.json')
    record = record if isinstance(record, dict) else {}
    name = record.get('scenario') or d.name
    title = f'hydro_ftc run {name}'
    summary = []
    if record:
        status = record.get('final_status', '?')
        ok = record.get('ok')
        summary.append(f'{record.get("mode", "?")} run of {name}: {status}'
                       + ('' if ok is None else f', ok: {str(bool(ok)).lower()}'))
    metrics = _read_json(d / 'report' / 'metrics.json')
    if isinstance(metrics, dict):
        first = metrics.get('first_detection_s')
        summary.append('first detection: ' + ('none' if first is None else f'{first:.3f} s'))
    report = _present(d, [('report/report.html', 'the report: verdict, metrics, figures'),
                          ('report/report.md', 'the report as Markdown'),
                          ('report/metrics.json', 'every metric (JSON)')])
    report += sorted((f'report/{p.name}', 'figure') for p in (d / 'report').glob('*.png'))
    bag = _present(d, [('bag', 'the recorded bag (rosbag2 + MCAP): hydro-ftc bag info, '
                               'Foxglove, PlotJuggler'),
                       ('bag/metadata.yaml', 'its metadata')])
    bag += sorted((f'bag/{p.name}', 'MCAP file') for p in (d / 'bag').glob('*.mcap'))
    run = _present(d, [('run.json', 'the run record: exit codes, timing, warnings, node '
                                    'summaries'),
                       ('params.yaml', 'the parameters every node was given'),
                       ('graph.yaml', 'the graph settings (mode, observers, recorder)')])
    logs = _present(d, [(f'logs/{n}.log', f'{n} output') for n in RUN_LOGS])
    logs += sorted((f'logs/{p.name}', 'output') for p in (d / 'logs').glob('*.log')
                   if p.stem not in RUN_LOGS)
    logs += _present(d, [('logs/ros', 'ROS log files')])
    return title, summary, [
        ('Report', report, f'no report yet: hydro-ftc analyze {d} --out {d / "report"}'),
        ('Recording', bag, 'no bag (run with --no-record)'),
        ('Run', run, 'no run record'),
        ('Logs', logs, 'no logs')]


CAMPAIGN_FILES = (('report.html', 'the report: verdict, tables, figures'),
                  ('report.md', 'the report as Markdown'),
                  ('results.csv', 'one row per run (the table)'),
                  ('results.parquet', 'the table as Parquet'),
                  ('results.schema.json', 'the table\'s columns: meaning and unit'),
                  ('summary.json', 'the summary the report shows'),
                  ('campaign.json', 'one record per session: engine, workers, wall time'),
                  ('spec.yaml', 'the spec as run'))


def campaign_sections(root: str | os.PathLike[str], name: str = '',
                      summary: Sequence[str] = ()) -> Tuple[str, List[str], List[Section]]:
    """(title, summary lines, sections) of the index of the campaign folder ``root``."""
    d = Path(root)
    lines = list(summary)
    files = _present(d, CAMPAIGN_FILES)
    figures = sorted((f'figures/{p.name}', 'figure') for p in (d / 'figures').glob('*.png'))
    return (f'hydro_ftc campaign {name or d.name}', lines,
            [('Report and table', files, 'nothing written yet'),
             ('Figures', figures, 'no figures (--no-report)')])


def render(title: str, summary: Sequence[str], sections: Sequence[Section],
           root: Path) -> str:
    """The page (HTML) of ``sections``; links relative to ``root``, each with its size."""
    esc = html.escape
    out = ['<!DOCTYPE html>', '<html lang="en"><head><meta charset="utf-8">', MARK,
           f'<title>{esc(title)}</title>',
           '<style>body{font-family:sans-serif;max-width:60em;margin:2em auto;padding:0 1em}'
           'td{padding:.15em .8em .15em 0;vertical-align:top}.size{color:#666;'
           'text-align:right}.none{color:#666}img{max-width:18em;border:1px solid #ccc}'
           '</style></head><body>', f'<h1>{esc(title)}</h1>',
           f'<p>Folder: <code>{esc(str(root))}</code></p>']
    out += [f'<p>{esc(line)}</p>' for line in summary]
    for heading, links, none in sections:
        out.append(f'<h2>{esc(heading)}</h2>')
        if not links:
            out.append(f'<p class="none">{esc(none)}</p>')
            continue
        out.append('<table>')
        for rel, what in links:
            href = quote(rel) + ('/' if (root / rel).is_dir() else '')
            shown = (f'<img src="{href}" alt="{esc(rel)}">' if rel.endswith('.png')
                     else esc(rel + ('/' if (root / rel).is_dir() else '')))
            out.append(f'<tr><td><a href="{href}">{shown}</a></td><td>{esc(what)}</td>'
                       f'<td class="size">{esc(_size(root / rel))}</td></tr>')
        out.append('</table>')
    out.append('</body></html>')
    return '\n'.join(out) + '\n'


def is_own(path: str | os.PathLike[str]) -> bool:
    """True if ``path`` is an index page this module wrote (a regular file with the mark)."""
    p = Path(path)
    try:
        if p.is_symlink() or not p.is_file():
            return False
        with open(p, encoding='utf-8', errors='replace') as f:
            return MARK in f.read(4096)
    except OSError:
        return False


def write_index(root: str | os.PathLike[str], title: str, summary: Sequence[str],
                sections: Sequence[Section]) -> Path:
    """Write ``root/index.html``; :class:`~hydro_ftc.output.OutputError` if an index.html
    there is not one of ours (it is left as it is) or it cannot be written."""
    d = Path(root).resolve()
    target = d / INDEX
    if os.path.lexists(target) and not is_own(target):
        raise OutputError(f'{target}: exists and was not written by hydro-ftc; not replaced '
                          f'(no index page written)')
    return write_text(target, render(title, summary, sections, d), force=True)


def write_run_index(root: str | os.PathLike[str]) -> Path:
    """The index of a run folder (:func:`run_sections`), written."""
    return write_index(root, *run_sections(root))


def write_campaign_index(root: str | os.PathLike[str], name: str = '',
                         summary: Sequence[str] = ()) -> Path:
    """The index of a campaign folder (:func:`campaign_sections`), written."""
    return write_index(root, *campaign_sections(root, name, summary))


def announce(write: Callable[[Path], Path], root: str | os.PathLike[str],
             say: Callable[[str], None]) -> Optional[Path]:
    """``write(root)``, then ``index: file:///...`` through ``say``; an error is one
    ``warning: ...`` line and None (the page is an extra: it never fails the command)."""
    try:
        path = write(Path(root))
    except OutputError as exc:
        say(f'warning: {exc}')
        return None
    say(f'index: {path.as_uri()}')
    return path


def main(argv: Optional[Sequence[str]] = None) -> int:
    """``python -m hydro_ftc.index_page DIR``: (re)write the index of a run or campaign
    folder and print its address; 0, or 2 for a folder that is neither."""
    args = list(sys.argv[1:] if argv is None else argv)
    if len(args) != 1 or args[0].startswith('-'):
        print('usage: python -m hydro_ftc.index_page DIR (a run or campaign folder)',
              file=sys.stderr)
        return 2
    root = Path(args[0])
    write: Callable[[Path], Path]
    if is_run_record(root / 'run.json'):
        write = write_run_index
    elif (root / 'results.csv').is_file() or (root / 'campaign.json').is_file():
        write = write_campaign_index
    else:
        print(f'{root}: neither a hydro-ftc run folder (run.json) nor a campaign folder '
              f'(results.csv)', file=sys.stderr)
        return 2
    return 0 if announce(write, root, lambda text: print(text, file=sys.stderr)) else 2


if __name__ == '__main__':
    sys.exit(main())
