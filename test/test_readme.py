"""The docs stay true to the code: the parameter tables are the nodes' declarations."""
import os

from trajectory_ik.ros.parameter_docs import refresh

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
README = os.path.join(ROOT, 'README.md')
PARAMETERS = os.path.join(ROOT, 'docs', 'parameters.md')


def test_parameter_tables_match_the_declarations():
    with open(PARAMETERS, encoding='utf-8') as handle:
        text = handle.read()
    assert refresh(text) == text, (
        'docs/parameters.md is stale: run '
        '`.venv/bin/python -m trajectory_ik.ros.parameter_docs --write docs/parameters.md`')


def test_readme_starts_with_the_two_commands():
    with open(README, encoding='utf-8') as handle:
        head = handle.read().splitlines()[:8]
    assert any(line.startswith('make demo') for line in head)
    assert any(line.startswith('make test') for line in head)
