"""tools/screenshots.py (issue 28 section 3): docs/screenshots/*.png are made by a script from
a fresh run; with headless Chromium it shoots report.html, without it it renders the report's
title, verdict and figures on one 1200 px wide image that says so, through hydro_ftc/output.py."""
import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope='module')
def tool():
    spec = importlib.util.spec_from_file_location('screenshots', ROOT / 'tools' / 'screenshots.py')
    module = importlib.util.module_from_spec(spec)
    sys.modules['screenshots'] = module
    spec.loader.exec_module(module)
    return module


@pytest.fixture
def report(tmp_path):
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    d = tmp_path / 'report'
    d.mkdir()
    for name in ('tracking', 'detection_ftc', 'theta_ftc'):
        fig, ax = plt.subplots(figsize=(6, 3))
        ax.plot([0, 1], [0, 1])
        fig.savefig(d / f'{name}.png')
        plt.close(fig)
    (d / 'report.md').write_text(
        '# hydro_ftc analyze: case2 (bag)\n\n## Verdict\n\n'
        '- Leak C_t = 1e-07: detected at 6.631 s.\n- False alarms: none.\n\n'
        '## Results\n\n| a | b |\n\n## Figures\n\n![tracking](tracking.png)\n\n'
        '![detection_ftc](detection_ftc.png)\n\n![theta_ftc](theta_ftc.png)\n\n'
        '![gone](missing.png)\n')
    (d / 'report.html').write_text('<html></html>')
    return d


def test_report_parts_are_the_verdict_and_the_figures(tool, report):
    title, verdict, figures = tool.report_parts(report)
    assert title == 'hydro_ftc analyze: case2 (bag)'
    assert verdict == ['- Leak C_t = 1e-07: detected at 6.631 s.', '- False alarms: none.']
    assert [f.name for f in figures] == ['tracking.png', 'detection_ftc.png', 'theta_ftc.png']


def test_without_chromium_the_report_is_rendered_and_says_so(tool, report, tmp_path,
                                                             monkeypatch):
    import matplotlib.image as mpimg
    monkeypatch.setattr(tool.shutil, 'which', lambda name: None)
    out = tmp_path / 'shots'
    out.mkdir()
    (out / 'analyze_case2.png').write_bytes(b'old')
    how = tool.shoot(report, out / 'analyze_case2.png')
    assert how == 'rendered from the report (no chromium on PATH)'
    img = mpimg.imread(str(out / 'analyze_case2.png'))
    assert img.shape[1] == tool.WIDTH_PX and img.shape[0] > 600
    assert np.std(img[..., :3]) > 0.05                       # not a blank page
    assert sorted(p.name for p in out.iterdir()) == ['analyze_case2.png']   # nothing staged
    assert 'no headless Chromium' in tool.RENDERED_NOTE


def test_with_chromium_report_html_is_shot_headless(tool, report, tmp_path, monkeypatch):
    calls = []

    def fake_run(cmd, **kw):
        calls.append(cmd)
        shot = next(a for a in cmd if a.startswith('--screenshot='))[len('--screenshot='):]
        Path(shot).write_bytes(b'\x89PNG shot')

    monkeypatch.setattr(tool.shutil, 'which', lambda name: '/usr/bin/chromium'
                        if name == 'chromium' else None)
    monkeypatch.setattr(tool.subprocess, 'run', fake_run)
    png = tmp_path / 'simulate_case2.png'
    assert tool.shoot(report, png) == 'shot by /usr/bin/chromium --headless'
    (cmd,) = calls
    assert cmd[0] == '/usr/bin/chromium' and '--headless' in cmd
    assert f'--window-size={tool.WIDTH_PX},1900' in cmd
    assert cmd[-1] == (report / 'report.html').as_uri()
    assert png.read_bytes() == b'\x89PNG shot'
    assert sorted(p.name for p in tmp_path.iterdir()) == ['report', 'simulate_case2.png']


def test_the_readme_screenshots_are_the_tools():
    readme = (ROOT / 'README.md').read_text(encoding='utf-8')
    tool_text = (ROOT / 'tools' / 'screenshots.py').read_text(encoding='utf-8')
    for name in ('analyze_case2.png', 'simulate_case2.png'):
        assert f'(docs/screenshots/{name})' in readme and f"'{name}'" in tool_text
        assert (ROOT / 'docs' / 'screenshots' / name).is_file()
    assert 'tools/screenshots.py' in readme
