"""Docs tables generated from their one source (no ROS import).

* ``parameters``: every parameter of :data:`hydro_ftc.core.params.SPECS` and
  :data:`~hydro_ftc.core.params.NODE_SPECS` (key, type, default, allowed, unit, live,
  description) -> docs/parameters.md;
* ``records``: every per-sample record of :data:`hydro_ftc.core.topics.RECORDS` (topic,
  layout, fields) -> docs/architecture.md;
* ``campaigns``: every spec of config/campaigns/ with its number of runs and scenario-seconds
  (:func:`hydro_ftc.campaign.expand.count_runs`, :func:`~hydro_ftc.campaign.expand.
  scenario_seconds`: what ``hydro-ftc campaign SPEC --dry-run`` says) -> docs/campaigns.md.

A generated table sits between ``<!-- BEGIN GENERATED NAME ... -->`` and
``<!-- END GENERATED NAME -->`` in its file. ``python -m hydro_ftc.docs_tables`` rewrites the
tables in place; ``--check`` exits 1 and names the stale tables (test/test_docs_tables.py runs
the check, so docs that disagree with the declaration or the schema fail the suite).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Callable, Dict, List, Optional, Sequence, Tuple

from .core import topics
from .core.params import NODE_SPECS, SPECS, Spec, display_name

ROOT = Path(__file__).resolve().parent.parent


def _cell(text: str) -> str:
    return str(text).replace('|', '\\|').replace('\n', ' ')


def _default_text(spec: Spec) -> str:
    value = spec.default
    if spec.kind == 'bool':
        return 'true' if value else 'false'
    if spec.kind == 'str':
        return f'`{value}`' if value else '`""`'
    return f'{value:g}' if spec.kind == 'float' else str(value)


def _spec_rows(specs: Sequence[Spec]) -> List[str]:
    rows = []
    for s in specs:
        rows.append('| ' + ' | '.join(_cell(c) for c in (
            f'`{s.name}`', s.kind, _default_text(s), s.range_text(), s.unit or '-',
            'yes' if s.live else 'no', display_name(s.name, unit=False), s.description)) + ' |')
    return rows


def parameter_table() -> str:
    """Markdown tables of every declared parameter (physics/run, then graph-node settings)."""
    head = ['| key | type | default | allowed | unit | live | name in reports | meaning |',
            '|---|---|---|---|---|---|---|---|']
    lines = ['Physics and run (`hydro_ftc.core.params.SPECS`; the `/**` block of '
             'config/hydro_ftc.yaml, scenario files, `--set`, campaign specs):', '']
    lines += head + _spec_rows(list(SPECS.values()))
    lines += ['', 'Graph-node settings (`hydro_ftc.core.params.NODE_SPECS`; every graph node, '
              'read-only):', '']
    lines += head + _spec_rows(list(NODE_SPECS.values()))
    return '\n'.join(lines)


def record_table() -> str:
    """Markdown table of the per-sample records of :data:`hydro_ftc.core.topics.RECORDS`."""
    lines = ['| record | topic | layout | fields (in order) |', '|---|---|---|---|']
    for r in topics.RECORDS:
        layout = 'batched rows' if r.batched else '1 row per sample'
        fields = ','.join(r.fields)
        lines.append(f'| {r.name} | `{r.topic}` | {layout} | `{fields}` ({len(r.fields)}) |')
    return '\n'.join(lines)


def campaign_specs(root: Path = ROOT) -> List[Path]:
    """The campaign specs shipped in config/campaigns/, sorted."""
    return sorted((root / 'config' / 'campaigns').glob('*.yaml'))


def campaign_table() -> str:
    """Markdown table of the shipped campaign specs: runs, their breakdown, scenario-seconds."""
    from .campaign.expand import count_runs, scenario_seconds
    from .campaign.spec import load_spec
    lines = ['| spec | runs | = | scenario-seconds |', '|---|---|---|---|']
    for path in campaign_specs():
        spec = load_spec(str(path))
        total, text = count_runs(spec)
        lines.append(f'| `{path.relative_to(ROOT)}` | {total:,} | {text} | '
                     f'{scenario_seconds(spec):,.0f} |')
    return '\n'.join(lines)


TABLES: Dict[str, Tuple[str, Callable[[], str]]] = {
    'parameters': ('docs/parameters.md', parameter_table),
    'records': ('docs/architecture.md', record_table),
    'campaigns': ('docs/campaigns.md', campaign_table),
}
"""name -> (file relative to the repository, generator)."""


def _markers(name: str) -> Tuple[str, str]:
    return (f'<!-- BEGIN GENERATED {name} (python -m hydro_ftc.docs_tables; do not edit) -->',
            f'<!-- END GENERATED {name} -->')


def render(text: str, name: str, table: str) -> str:
    """``text`` with the generated region ``name`` replaced by ``table`` (ValueError if the
    markers are missing)."""
    begin, end = _markers(name)
    i, j = text.find(begin), text.find(end)
    if i < 0 or j < i:
        raise ValueError(f'markers of the generated table {name!r} not found: add\n{begin}\n{end}')
    return text[:i + len(begin)] + '\n' + table + '\n' + text[j:]


def stale(root: Path = ROOT, names: Optional[Sequence[str]] = None) -> List[str]:
    """Names of the generated tables whose file content differs from their generator."""
    out = []
    for name in names or TABLES:
        rel, gen = TABLES[name]
        text = (root / rel).read_text(encoding='utf-8')
        if render(text, name, gen()) != text:
            out.append(f'{name} ({rel})')
    return out


def write(root: Path = ROOT) -> List[str]:
    """Rewrite every generated table; the names of those that changed."""
    changed = []
    for name, (rel, gen) in TABLES.items():
        path = root / rel
        text = path.read_text(encoding='utf-8')
        new = render(text, name, gen())
        if new != text:
            path.write_text(new, encoding='utf-8')
            changed.append(f'{name} ({rel})')
    return changed


def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = argparse.ArgumentParser(description='Regenerate (or --check) the generated docs tables.')
    ap.add_argument('--check', action='store_true', help='exit 1 if a table is stale')
    args = ap.parse_args(argv)
    if args.check:
        bad = stale()
        for b in bad:
            print(f'stale generated table: {b}; run python -m hydro_ftc.docs_tables',
                  file=sys.stderr)
        return 1 if bad else 0
    for c in write():
        print(f'rewrote {c}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
