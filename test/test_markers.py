"""The ``slow`` marker holds: a test that starts a child process of its own is marked slow."""

import os
import subprocess
import sys

from conftest import is_own_child
import pytest


def test_own_children_are_told_from_other_programs():
    assert is_own_child([sys.executable, '-c', 'pass'])
    assert is_own_child('{} -m exo_pneumatic session'.format(sys.executable))
    assert is_own_child([os.path.join(sys.prefix, 'bin', 'check_urdf'), 'x.urdf'])
    assert is_own_child(['colcon', 'build'])
    assert not is_own_child(['fc-list', '--format=%{file}'])
    assert not is_own_child([])


def test_a_fast_test_cannot_start_one():
    with pytest.raises(AssertionError, match='mark it @pytest.mark.slow'):
        subprocess.run([sys.executable, '-c', 'pass'], check=True)


@pytest.mark.slow
def test_a_slow_test_can():
    assert subprocess.run([sys.executable, '-c', 'pass'], timeout=60).returncode == 0
