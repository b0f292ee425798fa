"""ament_flake8 with ament's own configuration (99 columns, single quotes, google imports)."""

import importlib.util
import os
import subprocess
import sys

import pytest

PATHS = ['exo_pneumatic', 'test', 'bench', 'launch', 'setup.py']
REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# In a fresh interpreter: flake8 forks worker processes, and a fork of this process, which
# earlier tests left with DDS threads, can deadlock on a lock one of them held.
RUN = ('import sys; from ament_flake8.main import main_with_errors; '
       'rc, errors = main_with_errors(argv=sys.argv[1:]); '
       'print("\\n".join(errors)); sys.exit(rc)')


@pytest.mark.flake8
@pytest.mark.linter
@pytest.mark.slow
def test_flake8():
    if importlib.util.find_spec('ament_flake8') is None:
        pytest.skip('ament_flake8 is not installed')
    done = subprocess.run([sys.executable, '-c', RUN] + PATHS, cwd=REPO, capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, 'code style errors / warnings:\n' + done.stdout + done.stderr
