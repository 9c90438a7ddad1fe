"""The README's first screen takes a newcomer from zero to a report (issue 28 section 3): the two
commands first, then what they give and where the report is; every link into the project
(README and docs/) names a file that exists, every ``#anchor`` a heading."""
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / 'README.md'
FIRST_SCREEN = 40
LINK = re.compile(r'\[[^\]]*\]\(([^)\s]+)\)')


def _lines():
    return README.read_text(encoding='utf-8').splitlines()


def test_readme_begins_with_the_two_commands():
    lines = _lines()
    body = [ln for ln in lines[1:] if ln.strip()]      # after the title
    assert lines[0].startswith('# '), lines[0]
    assert body[0] == '```bash', body[:3]
    assert body[1].startswith('./scripts/main.sh '), body[1]
    assert body[2].startswith('./scripts/test.sh '), body[2]
    assert body[3] == '```', body[3]


def test_first_screen_says_what_you_get_and_where_the_report_is():
    screen = '\n'.join(_lines()[:FIRST_SCREEN])
    assert '**What you get.**' in screen
    # the report main.sh writes: its default output folder, then analyze's report.html
    main = (ROOT / 'scripts' / 'main.sh').read_text(encoding='utf-8')
    assert 'out="${1:-out/case2}"' in main and '--out "$out/report"' in main
    assert '**`out/case2/report/report.html`**' in screen
    assert '(docs/screenshots/analyze_case2.png)' in screen
    # and how to go on: a first command beyond main.sh, and the docs
    assert '.venv/bin/hydro-ftc simulate ' in screen and '](docs/architecture.md)' in screen


def _links(path):
    return [m.group(1) for m in LINK.finditer(path.read_text(encoding='utf-8'))]


def _anchors(path):
    heads = [ln.lstrip('#').strip() for ln in path.read_text(encoding='utf-8').splitlines()
             if ln.startswith('#')]
    return {re.sub(r'[^\w\- ]', '', h.lower()).replace(' ', '-') for h in heads}


def _broken(path):
    bad = []
    for target in _links(path):
        if re.match(r'[a-z]+:', target):        # http:, https:, file:, mailto:
            continue
        file, _, anchor = target.partition('#')
        dest = (path.parent / file).resolve() if file else path
        if not dest.exists():
            bad.append(target)
        elif anchor and dest.suffix == '.md' and anchor not in _anchors(dest):
            bad.append(target)
    return bad


def test_every_docs_link_of_the_readme_resolves():
    links = _links(README)
    docs = [t for t in links if t.startswith('docs/')]
    # the reference material moved out of the README is linked from it
    for moved in ('docs/ros2.md', 'docs/topics.md', 'docs/benchmarks.md'):
        assert moved in docs, moved
    assert _broken(README) == []


def test_every_link_in_docs_resolves():
    bad = {p.name: _broken(p) for p in sorted((ROOT / 'docs').glob('*.md'))}
    assert {k: v for k, v in bad.items() if v} == {}


def test_a_broken_link_is_found(tmp_path):
    page = tmp_path / 'page.md'
    (tmp_path / 'there.md').write_text('# A heading\n')
    page.write_text('[ok](there.md) [ok](there.md#a-heading) [web](https://x.org/y)\n'
                    '[gone](docs/gone.md) [no anchor](there.md#nope)\n')
    assert _broken(page) == ['docs/gone.md', 'there.md#nope']
