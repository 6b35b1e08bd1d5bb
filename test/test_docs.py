# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""The documentation matches the tree and points only inside the repository."""

from pathlib import Path
import re

REPO = Path(__file__).resolve().parents[1]
PKG = REPO / 'wrist_fes'


def _tree_listing() -> str:
    text = (REPO / 'docs' / 'architecture.md').read_text(encoding='utf-8')
    return text[text.index('## Layers'):text.index('## Executor')]


def _listed_paths(listing: str) -> set[str]:
    """Return the module paths of the listing's tree (``package/module.py``)."""
    found, package = set(), ''
    for line in listing.splitlines():
        match = re.match(r'^( +)(\S+)', line)
        if match is None:
            continue
        indent, name = len(match.group(1)), match.group(2)
        if indent == 2:
            package = name.rstrip('/') if name.endswith('/') else ''
            if name.endswith('.py'):
                found.add(name)
        elif indent == 4 and name.endswith('.py'):
            found.add(f'{package}/{name}')
    return found


def test_every_module_is_listed_in_architecture_md():
    modules = {str(p.relative_to(PKG)) for p in PKG.rglob('*.py') if p.name != '__init__.py'}
    listed = _listed_paths(_tree_listing())
    assert modules - listed == set(), f'modules missing from docs/architecture.md: ' \
                                      f'{sorted(modules - listed)}'
    assert listed - modules == set(), f'docs/architecture.md lists modules that do not ' \
                                      f'exist: {sorted(listed - modules)}'


def test_code_and_docs_refer_to_nothing_outside_the_repository():
    pattern = re.compile(r'PAPER_NOTES|\.\./shared|\bissue #?\d+', re.IGNORECASE)
    files = [*PKG.rglob('*.py'), *(REPO / 'docs').rglob('*.md'), REPO / 'README.md',
             *(REPO / 'benchmarks').glob('*.py'), *(REPO / 'launch').glob('*.py')]
    hits = [f'{p.relative_to(REPO)}:{n}: {line.strip()}' for p in files
            for n, line in enumerate(p.read_text(encoding='utf-8').splitlines(), 1)
            if pattern.search(line)]
    assert not hits, 'references outside the repository:\n' + '\n'.join(hits)
