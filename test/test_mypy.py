"""mypy on the package and bench/, with the configuration of setup.cfg (section ``[mypy]``)."""

import configparser
import os

import pytest

api = pytest.importorskip('mypy.api', reason='mypy is not installed (rosdep key python3-mypy, '
                          'or the test extra of setup.py)')

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.mark.linter
@pytest.mark.mypy
@pytest.mark.slow
def test_mypy(monkeypatch):
    # the config's `files` (the modules checked) are relative to the package root; no cache
    # is written (a cold run takes about 30 s on the 2-core VM)
    monkeypatch.chdir(ROOT)
    stdout, stderr, rc = api.run(['--config-file', 'setup.cfg', '--cache-dir', os.devnull])
    assert rc == 0, 'mypy found type errors:\n' + stdout + stderr


@pytest.mark.linter
@pytest.mark.mypy
def test_mypy_checks_everything():
    # the whole package and bench/, every def annotated: no module left out of the check
    config = configparser.ConfigParser()
    config.read(os.path.join(ROOT, 'setup.cfg'))
    mypy = config['mypy']
    assert {path.strip().rstrip('/') for path in mypy['files'].split(',')} == {
        'exo_pneumatic', 'bench'}
    for flag in ('disallow_untyped_defs', 'disallow_incomplete_defs', 'check_untyped_defs'):
        assert mypy.getboolean(flag), flag
