"""
The in-progress lock of a bag directory (``recording.lock``), in one process and across two.

``flock`` locks an open file description, so two opens in one process exclude each other as two
processes do; the stale case (a holder that died) is a lock file nobody holds.
"""

import os
import subprocess
import sys

from exo_pneumatic.bag import lock as bag_lock
from exo_pneumatic.bag.writer import BagWriter
import pytest


def test_a_writer_holds_the_lock_until_the_bag_is_finalised(tmp_path):
    bag = tmp_path / 'run'
    writer = BagWriter(str(bag))
    info = bag_lock.probe(str(bag))
    assert info['held'] is True and info['pid'] == os.getpid()
    assert info['holder'] == 'recording' and info['started_ns'] > 0 and info['started']
    with pytest.raises(bag_lock.BagLockedError, match='being recorded by PID {}'.format(
            os.getpid())):
        bag_lock.take(str(bag))
    writer.close()
    assert bag_lock.probe(str(bag)) is None
    assert sorted(os.listdir(bag)) == ['metadata.yaml', 'run_0.mcap']


@pytest.mark.slow
def test_the_lock_is_seen_held_from_another_process(tmp_path):
    bag = tmp_path / 'run'
    writer = BagWriter(str(bag))
    try:
        probe = subprocess.run(
            [sys.executable, '-c', 'import sys; from exo_pneumatic.bag import lock; '
             'print(lock.probe(sys.argv[1]))', str(bag)],
            stdout=subprocess.PIPE, text=True, timeout=30, check=True)
        assert "'held': True" in probe.stdout and str(os.getpid()) in probe.stdout
    finally:
        writer.close()


def test_a_stale_lock_is_taken_over_and_kept_when_the_repair_fails(tmp_path):
    bag = tmp_path / 'run'
    bag.mkdir()
    stale = 'pid: 4242\nholder: recording\nstarted: 2025-06-01T14:03:07+0200\n'
    (bag / bag_lock.LOCK_FILE).write_text(stale)
    assert bag_lock.probe(str(bag))['held'] is False
    lock = bag_lock.take(str(bag))
    assert lock.previous['pid'] == 4242 and not lock.created
    with pytest.raises(bag_lock.BagLockedError, match='being recovered by PID {}'.format(
            os.getpid())):
        bag_lock.take(str(bag))
    lock.release(remove=False)  # the repair failed: the mark of an unfinished bag stays
    assert (bag / bag_lock.LOCK_FILE).read_text() == stale
    lock = bag_lock.take(str(bag))
    lock.release()
    assert not (bag / bag_lock.LOCK_FILE).exists()


def test_a_lock_taken_on_a_bag_without_one_leaves_nothing_behind(tmp_path):
    lock = bag_lock.take(str(tmp_path))
    assert lock.created and lock.previous == {}
    assert bag_lock.probe(str(tmp_path))['held'] is True
    lock.release(remove=lock.created)
    lock.release()  # idempotent
    assert os.listdir(tmp_path) == []


def test_two_writers_cannot_start_in_one_directory(tmp_path):
    bag = tmp_path / 'run'
    bag.mkdir()
    first = bag_lock.create(str(bag))
    with pytest.raises(bag_lock.BagLockedError, match='PID {}'.format(os.getpid())):
        bag_lock.create(str(bag))
    first.release()
    assert os.listdir(bag) == []
