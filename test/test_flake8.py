"""ament_flake8 with ament's own configuration (99 columns, single quotes, google imports)."""

from ament_flake8.main import main_with_errors
import pytest

PATHS = ['exo_pneumatic', 'test', 'bench', 'launch', 'setup.py']


@pytest.mark.flake8
@pytest.mark.linter
def test_flake8():
    rc, errors = main_with_errors(argv=PATHS)
    assert rc == 0, 'Found %d code style errors / warnings:\n' % len(errors) + '\n'.join(errors)
