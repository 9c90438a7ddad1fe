"""Regenerate docs/screenshots/*.png, the README's pictures of the reports, from a fresh run.

    .venv/bin/python tools/screenshots.py [--run DIR] [--out docs/screenshots]

1. ``simulate_case2.png``: ``hydro-ftc simulate config/scenarios/case2.yaml`` (NRC beside FTC,
   offline) into a temporary folder, then its report;
2. ``analyze_case2.png``: ``hydro-ftc analyze DIR/bag`` of the run folder given with ``--run``
   (e.g. ``out/case2`` of scripts/main.sh), else of a fresh ``hydro-ftc run
   config/scenarios/case2.yaml`` (the node graph: ~1 min and more on a loaded machine);
3. each ``report.html`` is shot by headless Chromium (``chromium`` on PATH: Debian's package)
   1200 px wide. Without it the picture is **rendered from the report** instead: its title,
   the verdict of its ``report.md`` and every figure of the report, on one 1200 px wide image
   whose last line says so. (No Chromium was installed on the development VM and none of the
   project's own files installs one: the pinned requirements hold no browser.)

Each PNG is written through hydro_ftc/output.py (staged beside the target, then renamed; an
existing screenshot is replaced). Prints what it did and how.
"""
from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path
from typing import List, Optional, Sequence

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from hydro_ftc.output import Staged  # noqa: E402

WIDTH_PX = 1200
DPI = 100
SCENARIO = ROOT / 'config' / 'scenarios' / 'case2.yaml'
RENDERED_NOTE = ('Rendered by tools/screenshots.py from the report (its title, the verdict of '
                 'report.md and its figures): no headless Chromium on this machine; open '
                 'report.html for the whole page.')


def hydro_ftc(*args: str) -> None:
    """Run ``hydro-ftc ARGS`` (the venv's, as the README does); exit on a failure."""
    cmd = [sys.executable, '-m', 'hydro_ftc.app.cli', *args]
    print('tools/screenshots.py: ' + ' '.join(['hydro-ftc', *args]), file=sys.stderr)
    res = subprocess.run(cmd, cwd=ROOT)
    if res.returncode != 0:
        sys.exit(f'tools/screenshots.py: hydro-ftc {args[0]} failed (exit {res.returncode})')


def chromium() -> Optional[str]:
    """Debian's headless browser if installed (``chromium``, else ``chromium-browser``)."""
    return shutil.which('chromium') or shutil.which('chromium-browser')


def chromium_cmd(browser: str, page: Path, png: Path, height_px: int = 1900) -> List[str]:
    """The headless shot of ``page`` into ``png``, WIDTH_PX wide."""
    return [browser, '--headless', '--no-sandbox', '--disable-gpu', '--hide-scrollbars',
            f'--window-size={WIDTH_PX},{height_px}', f'--screenshot={png}', page.as_uri()]


def report_parts(report_dir: Path) -> tuple[str, List[str], List[Path]]:
    """(title, verdict lines, figure files) of the report in ``report_dir`` (its report.md)."""
    md = (report_dir / 'report.md').read_text(encoding='utf-8').splitlines()
    title = next((ln[2:].strip() for ln in md if ln.startswith('# ')), report_dir.name)
    verdict: List[str] = []
    inside = False
    for ln in md:
        if ln.startswith('## '):
            inside = ln.strip() == '## Verdict'
            continue
        if inside and ln.strip():
            verdict.append(ln.strip())
    figures = [report_dir / f for f in
               re.findall(r'!\[[^\]]*\]\(([^)\s]+\.png)\)', '\n'.join(md))]
    return title, verdict, [f for f in figures if f.is_file()]


def render_report(report_dir: Path, png: Path, note: str = RENDERED_NOTE) -> Path:
    """The report in ``report_dir`` drawn as one WIDTH_PX wide image (title, verdict,
    figures two by two, ``note`` last), written to ``png`` through hydro_ftc/output.py."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.image as mpimg
    import matplotlib.pyplot as plt

    title, verdict, figures = report_parts(report_dir)
    width_in = WIDTH_PX / DPI
    margin, line_in = 0.35, 0.2
    lines: List[tuple[str, str]] = []          # (text, weight)
    for ln in verdict:
        if ln.startswith('**') and ln.endswith('**'):
            lines.append((ln.strip('*'), 'bold'))
        else:
            body = ln[2:] if ln.startswith('- ') else ln
            wrapped = textwrap.wrap(body, 150) or ['']
            lines += [(('• ' if i == 0 else '   ') + w, 'normal') for i, w in enumerate(wrapped)]
    images = [mpimg.imread(str(f)) for f in figures]
    col_w = (width_in - 3 * margin) / 2
    rows = [images[i:i + 2] for i in range(0, len(images), 2)]
    row_h = [max(col_w * im.shape[0] / im.shape[1] for im in row) for row in rows]
    text_h = 0.8 + line_in * (len(lines) + 1)
    height_in = text_h + sum(h + 0.15 for h in row_h) + 0.6
    fig = plt.figure(figsize=(width_in, height_in), dpi=DPI)
    y = height_in - margin - 0.3
    fig.text(margin / width_in, y / height_in, title, fontsize=18, weight='bold', va='bottom')
    y -= 0.45
    fig.text(margin / width_in, y / height_in, 'Verdict', fontsize=13, weight='bold',
             va='bottom')
    for text, weight in lines:
        y -= line_in
        fig.text(margin / width_in, y / height_in, text, fontsize=9, weight=weight,
                 va='bottom')
    y -= 0.3
    for row, h in zip(rows, row_h):
        y -= h
        for i, im in enumerate(row):     # each figure its column's width, tops aligned
            h_i = col_w * im.shape[0] / im.shape[1]
            ax = fig.add_axes(((margin + i * (col_w + margin)) / width_in,
                               (y + h - h_i) / height_in, col_w / width_in, h_i / height_in))
            ax.imshow(im)
            ax.axis('off')
        y -= 0.15
    fig.text(margin / width_in, 0.2 / height_in, note, fontsize=8, color='0.35', va='bottom')
    with Staged(png, 'file', force=True) as stage:
        fig.savefig(stage.path, format='png', dpi=DPI)
    plt.close(fig)
    return stage.out


def shoot(report_dir: Path, png: Path) -> str:
    """``png`` of the report in ``report_dir``: Chromium's shot, else :func:`render_report`;
    returns how it was made."""
    browser = chromium()
    if browser is None:
        render_report(report_dir, png)
        return 'rendered from the report (no chromium on PATH)'
    with Staged(png, 'file', force=True) as stage:
        shot = stage.path.with_name(stage.path.name + '.png')
        try:
            subprocess.run(chromium_cmd(browser, report_dir / 'report.html', shot),
                           check=True, capture_output=True, timeout=120)
            shot.replace(stage.path)
        finally:
            shot.unlink(missing_ok=True)
    return f'shot by {browser} --headless'


def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--run', type=Path, help='a run folder to analyze (default: a fresh '
                                             'hydro-ftc run of Case 2)')
    ap.add_argument('--out', type=Path, default=ROOT / 'docs' / 'screenshots')
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix='hydro_ftc_screenshots.') as tmp:
        work = Path(tmp)
        hydro_ftc('simulate', str(SCENARIO), '--out', str(work / 'simulate'))
        run = args.run
        if run is None:
            run = work / 'case2'   # analyze names the run after its folder, as main.sh's
            hydro_ftc('run', str(SCENARIO), '--out', str(run))
        hydro_ftc('analyze', str(Path(run) / 'bag'), '--out', str(work / 'analyze'))
        for name, report in (('simulate_case2.png', work / 'simulate'),
                             ('analyze_case2.png', work / 'analyze')):
            how = shoot(report, args.out / name)
            print(f'tools/screenshots.py: {args.out / name}: {how}', file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
