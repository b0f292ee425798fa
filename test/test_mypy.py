"""mypy on the hinted modules, with the configuration of setup.cfg (section ``[mypy]``)."""

import os

from mypy import api
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.mark.linter
@pytest.mark.mypy
def test_mypy(monkeypatch):
    # the config's `files` (the modules checked) are relative to the package root; no cache
    # is written (a cold run takes a few seconds)
    monkeypatch.chdir(ROOT)
    stdout, stderr, rc = api.run(['--config-file', 'setup.cfg', '--cache-dir', os.devnull])
    assert rc == 0, 'mypy found type errors:\n' + stdout + stderr
