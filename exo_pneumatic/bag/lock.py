"""
The in-progress lock of a bag directory: ``recording.lock``, held while a bag is written.

A :class:`~exo_pneumatic.bag.writer.BagWriter` creates ``<bag>/recording.lock`` next to its
first file, holds an exclusive ``flock`` on it for as long as it writes, and deletes it once the
bag is finalised (summary sections and ``metadata.yaml`` written). The file holds who locked it,
as ``key: value`` lines::

    pid: 12345
    holder: recording
    host: lab-pc
    command: record
    started: 2025-06-01T14:03:07+0200
    started_ns: 1748779387123456789

So, for any bag directory:

- no lock file: nobody is writing it (finalised, or written by another tool);
- lock file held: a live process is writing it (``bag recover`` refuses it, ``session`` does not
  delete it): :func:`probe` says so;
- lock file present but not held: the writer died without finalising (SIGKILL, power loss):
  the bag is recoverable, and :func:`take` lets ``bag recover`` take the lock over.

The lock is released by the kernel when the process dies, whatever kills it. ``flock`` locks an
open file description: two writers in one process exclude each other too. Linux (and any POSIX
system with ``flock``) only; on a network file system the lock is only as good as the server's.
"""

from collections.abc import Mapping
import errno
import fcntl
import os
import socket
import sys
import time
from typing import Any

LOCK_FILE = 'recording.lock'


class BagLockedError(Exception):
    """
    The bag directory is locked by a live process (a recorder, or a ``bag recover``).

    :param bag_dir: the bag directory.
    :param info: the lock file's fields (``pid``, ``holder``, ``started`` ...), maybe empty.
    """

    def __init__(self, bag_dir: str, info: Mapping[str, Any]) -> None:
        self.bag_dir = bag_dir
        self.info = dict(info)
        self.pid = info.get('pid')
        details = ' '.join(text for text in (
            info.get('command'), info.get('host') and 'on ' + info['host'],
            info.get('started') and 'since ' + info['started']) if text)
        who = 'PID {}'.format(self.pid) if self.pid else 'a live process'
        where = '{}lock {}'.format(details + '; ' if details else '', lock_path(bag_dir))
        if info.get('holder') == 'recovering':
            text = 'bag {} is being recovered by {} ({}): wait for it to finish'
        else:
            text = ('bag {} is being recorded by {} ({}): stop the recorder first (Ctrl-C, '
                    'SIGTERM or SIGHUP); it finalises the bag itself, nothing to recover')
        super().__init__(text.format(bag_dir, who, where))


def lock_path(bag_dir: str) -> str:
    """Return the path of the lock file of ``bag_dir``."""
    return os.path.join(bag_dir, LOCK_FILE)


def parse(text: str) -> dict[str, Any]:
    """
    Return the fields of a lock file's text as a dict (``pid`` and ``started_ns`` as ints).

    :param text: the file's content; malformed lines are ignored.
    """
    info: dict[str, Any] = {}  # str values, but for the ints
    for line in text.splitlines():
        key, sep, value = line.partition(':')
        if sep and key.strip():
            info[key.strip()] = value.strip()
    for key in ('pid', 'started_ns'):
        try:
            info[key] = int(info[key])
        except (KeyError, ValueError):
            info.pop(key, None)
    return info


def _content(holder: str) -> str:
    now_ns = time.time_ns()
    return ''.join('{}: {}\n'.format(key, value) for key, value in (
        ('pid', os.getpid()),
        ('holder', holder),
        ('host', socket.gethostname()),
        ('command', os.path.basename(sys.argv[0]) if sys.argv and sys.argv[0] else 'python'),
        ('started', time.strftime('%Y-%m-%dT%H:%M:%S%z', time.localtime(now_ns // 10 ** 9))),
        ('started_ns', now_ns),
    ))


def _read_text(fd: int) -> str:
    os.lseek(fd, 0, os.SEEK_SET)
    chunks = []
    while True:
        chunk = os.read(fd, 4096)
        if not chunk:
            break
        chunks.append(chunk)
    return b''.join(chunks).decode('utf-8', 'replace')


def _read_fd(fd: int) -> dict[str, Any]:
    return parse(_read_text(fd))


def _write_fd(fd: int, text: str) -> None:
    os.ftruncate(fd, 0)
    os.lseek(fd, 0, os.SEEK_SET)
    os.write(fd, text.encode('utf-8'))


def _try_flock(fd: int) -> bool:
    """Return True if the exclusive lock was taken, False if another holder has it."""
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as error:
        if error.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
            return False
        raise
    return True


class BagLock:
    """
    A held lock on a bag directory; :meth:`release` (or the process's death) gives it up.

    Use :func:`create` (a new bag) or :func:`take` (an existing one), not the constructor.

    :param bag_dir: the bag directory.
    :param fd: the open, ``flock``-ed lock file descriptor.
    :param previous: fields of a stale lock that was taken over (empty when none).
    :param created: whether this lock created the lock file (a bag that had none).
    """

    def __init__(self, bag_dir: str, fd: int, previous: Mapping[str, Any] | None = None,
                 created: bool = True) -> None:
        self.bag_dir = bag_dir
        self.path = lock_path(bag_dir)
        self.previous = dict(previous or {})
        self.created = created
        self._fd: int | None = fd
        self._previous_text: str | None = None

    @property
    def held(self) -> bool:
        """Return whether this object still holds the lock."""
        return self._fd is not None

    def _write(self, text: str) -> None:
        assert self._fd is not None  # written only while held (at construction)
        _write_fd(self._fd, text)

    def release(self, remove: bool = True) -> None:
        """
        Give the lock up; idempotent.

        :param remove: delete the lock file (the bag is finalised, or, for a lock that created
            its file, left as it was); ``False`` leaves it as the mark of an unfinished bag,
            with the fields of the stale lock that was taken over, if any.
        """
        if self._fd is None:
            return
        fd, self._fd = self._fd, None
        try:
            if remove:
                try:
                    os.unlink(self.path)
                except FileNotFoundError:
                    pass
            elif self._previous_text is not None:
                try:
                    _write_fd(fd, self._previous_text)
                except OSError:
                    pass
        finally:
            os.close(fd)  # unlocks; after the unlink, so nobody locks a file still in use


def create(bag_dir: str, holder: str = 'recording') -> BagLock:
    """
    Create and lock ``bag_dir/recording.lock`` (a bag being started: the file must not exist).

    :param bag_dir: an existing directory.
    :param holder: what the holder does, written in the file.
    :returns: the held :class:`BagLock`.
    :raises BagLockedError: when another writer created it first.
    :raises OSError: when the file cannot be created or locked.
    """
    path = lock_path(bag_dir)
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o644)
    except FileExistsError:
        info = probe(bag_dir)
        raise BagLockedError(bag_dir, info if info is not None else {})
    locked = False
    try:
        if not _try_flock(fd):  # only a racing taker that opened the new file can hold it
            raise BagLockedError(bag_dir, _read_fd(fd))
        locked = True
        lock = BagLock(bag_dir, fd)
        lock._write(_content(holder))
    except BaseException:
        if locked:
            try:
                os.unlink(path)
            except OSError:
                pass
        os.close(fd)
        raise
    return lock


def probe(bag_dir: str) -> dict[str, Any] | None:
    """
    Return the state of the lock of ``bag_dir`` without taking it.

    :returns: ``None`` when there is no lock file, else a dict of its fields plus ``held``
        (True: a live process holds it; False: stale, the writer died).
    :raises OSError: when the lock file exists but cannot be opened or tested.
    """
    try:
        fd = os.open(lock_path(bag_dir), os.O_RDONLY | os.O_CLOEXEC)
    except FileNotFoundError:
        return None
    try:
        info = _read_fd(fd)
        if _try_flock(fd):
            fcntl.flock(fd, fcntl.LOCK_UN)
            info['held'] = False
        else:
            info['held'] = True
    finally:
        os.close(fd)
    return info


def take(bag_dir: str, holder: str = 'recovering') -> BagLock:
    """
    Lock an existing bag directory for a tool that rewrites it (``bag recover``).

    A stale lock file is taken over (its old fields are kept in :attr:`BagLock.previous`);
    without one, a lock file is created (and :meth:`BagLock.release` removes it again).

    :param bag_dir: the bag directory.
    :param holder: what the holder does, written in the file.
    :returns: the held :class:`BagLock`.
    :raises BagLockedError: when a live process holds the lock.
    :raises OSError: when the lock file cannot be created, opened or locked.
    """
    path = lock_path(bag_dir)
    for _ in range(100):
        try:
            fd = os.open(path, os.O_RDWR | os.O_CLOEXEC)
            created = False
        except FileNotFoundError:
            try:
                fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o644)
                created = True
            except FileExistsError:
                continue
        locked = False
        try:
            if not _try_flock(fd):
                raise BagLockedError(bag_dir, _read_fd(fd))
            locked = True
            try:
                same = os.stat(path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if not same:  # the holder released and removed it between our open and flock
                os.close(fd)
                continue
            text = '' if created else _read_text(fd)
            lock = BagLock(bag_dir, fd, previous=parse(text), created=created)
            if not created:
                lock._previous_text = text
            lock._write(_content(holder))
        except BaseException:
            if created and locked:
                try:
                    os.unlink(path)
                except OSError:
                    pass
            os.close(fd)
            raise
        return lock
    raise OSError(errno.EAGAIN, 'the lock file keeps changing', path)
