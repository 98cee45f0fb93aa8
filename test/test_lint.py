"""Lint the way ROS packages do: ament_flake8 and ament_pep257 over the package and tests."""
import os

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PATHS = [os.path.join(ROOT, p) for p in ('trajectory_ik', 'test', 'setup.py')]


@pytest.mark.flake8
@pytest.mark.linter
def test_flake8():
    from ament_flake8.main import main_with_errors
    rc, errors = main_with_errors(argv=['--config', os.path.join(ROOT, '.flake8')] + PATHS)
    assert rc == 0, f'{len(errors)} flake8 error(s):\n' + '\n'.join(errors)


@pytest.mark.linter
@pytest.mark.pep257
def test_pep257():
    from ament_pep257.main import main
    # ament's choice (missing docstrings are not errors) with Google-style sections.
    argv = ['--convention', 'google', '--add-ignore'] + [f'D10{i}' for i in range(8)]
    assert main(argv=argv + ['--'] + PATHS) == 0, 'pep257 errors: see above'
