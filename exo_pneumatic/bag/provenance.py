"""
The setup a bag was made with: package version and commit, parameter files, command, options.

No rclpy.  :func:`make_setup` describes the process that records (the ``session`` or the
``record`` executable): the package's version, its git commit where it runs from a source
checkout (an installed package has no ``.git``: the record says so), the command line, the
working directory, the rclpy arguments and every ``--params-file`` in them (path, role,
SHA-256 and contents), other input files (an exercise file), and the parsed options.  The
recorder stores it as JSON under ``custom_data['setup']`` of the bag
(:data:`exo_pneumatic.bag.metadata.SETUP_KEY`); ``bag info`` prints it
(:func:`format_setup`) and ``session --from-bag DIR`` re-runs a session from it, refusing when
a recorded file changed (:func:`file_differences` says what differs).
"""

import datetime
import difflib
import hashlib
import json
import os
import subprocess
import sys
from typing import Any
from typing import Iterable
from typing import Mapping
from typing import Optional
from typing import Sequence

import exo_pneumatic

SETUP_VERSION = 1
"""Version of the setup record's layout."""
MAX_CONTENTS_BYTES = 256 * 1024
"""A file larger than this is recorded by its digest only, not its contents."""
PACKAGE_ROLE = 'package'
HARDWARE_ROLE = 'hardware profile'
USER_ROLE = 'user'
EXERCISE_ROLE = 'exercise'
GIT_TIMEOUT_S = 5.0


def package_source(root: Optional[str] = None) -> dict[str, Any]:
    """
    Return the package's version and, from a source checkout, its git commit.

    :param root: the folder above the package (default: where ``exo_pneumatic`` is imported
        from: the checkout, ``site-packages`` or colcon's ``install/`` tree).
    :returns: ``version``, ``path`` (the folder above the package), ``git_commit`` (None when
        unknown), ``git_dirty`` (uncommitted changes to tracked files; None when unknown) and
        ``source``, a sentence (``git checkout``, or why the commit is unknown).
    """
    if root is None:
        root = os.path.dirname(os.path.dirname(os.path.abspath(exo_pneumatic.__file__)))
    info: dict[str, Any] = {'version': exo_pneumatic.__version__, 'path': root,
                            'git_commit': None, 'git_dirty': None}
    if not os.path.exists(os.path.join(root, '.git')):
        info['source'] = 'installed package, no git checkout: commit unknown'
        return info
    try:
        commit = subprocess.run(
            ['git', '-C', root, 'rev-parse', 'HEAD'], capture_output=True, text=True,
            timeout=GIT_TIMEOUT_S, check=True).stdout.strip()
        status = subprocess.run(
            ['git', '-C', root, 'status', '--porcelain', '--untracked-files=no'],
            capture_output=True, text=True, timeout=GIT_TIMEOUT_S, check=True).stdout
    except subprocess.CalledProcessError as error:
        info['source'] = 'git checkout, but git failed: {}'.format(
            (error.stderr or '').strip() or error)
        return info
    except (OSError, subprocess.SubprocessError) as error:
        info['source'] = 'git checkout, but git could not run: {}'.format(error)
        return info
    info.update(git_commit=commit, git_dirty=bool(status.strip()), source='git checkout')
    return info


def split_ros_args(args: Optional[Sequence[str]]) -> tuple[list[str], list[str]]:
    """
    Split rclpy arguments into the program's own and the ``--ros-args`` blocks' tokens.

    Pure text, as rcl reads them (a block ends at ``--`` or at the end); unlike
    ``rclpy.utilities.remove_ros_args`` it opens no parameter file, so it serves to read
    options before a file named on the command line is known to exist.

    :param args: the arguments given to ``rclpy.init`` (program name first), or None.
    :returns: ``(own, ros)``: the program's arguments in order, and the blocks' tokens without
        the ``--ros-args`` and ``--`` markers.
    """
    own: list[str] = []
    ros: list[str] = []
    in_ros_args = False
    for token in args or []:
        if token == '--ros-args':
            in_ros_args = True
        elif token == '--' and in_ros_args:
            in_ros_args = False
        elif in_ros_args:
            ros.append(token)
        else:
            own.append(token)
    return own, ros


def params_files(args: Optional[Sequence[str]]) -> list[str]:
    """
    Return the ``--params-file`` paths of rclpy arguments, in their order (rcl's precedence).

    :param args: the arguments given to ``rclpy.init`` (program name first), or None.
    """
    ros = split_ros_args(args)[1]
    return [ros[index + 1] for index in range(len(ros) - 1) if ros[index] == '--params-file']


def params_file_role(path: str, package_params_file: Optional[str]) -> str:
    """
    Return the role of a parameter file: the package's, a hardware profile, or the user's.

    :param path: the file.
    :param package_params_file: the package parameter file (None: not known).
    """
    real = os.path.realpath(path)
    if package_params_file and real == os.path.realpath(package_params_file):
        return PACKAGE_ROLE
    parent = os.path.dirname(real)
    if os.path.basename(parent) == 'hardware' and \
            os.path.basename(os.path.dirname(parent)) == 'config':
        return HARDWARE_ROLE
    return USER_ROLE


def file_record(path: str, role: str, cwd: Optional[str] = None) -> dict[str, Any]:
    """
    Return the record of one input file: absolute path, role, size, SHA-256 and contents.

    :param path: the file, relative to ``cwd`` (default the current folder) or absolute.
    :param role: what it is (:data:`PACKAGE_ROLE`, :data:`HARDWARE_ROLE`, ...).
    :returns: ``path``, ``role``, ``size_bytes``, ``sha256`` and ``contents`` (the text, or
        None for a file over :data:`MAX_CONTENTS_BYTES` or not UTF-8); ``error`` instead of
        the last three when the file cannot be read.
    """
    absolute = os.path.abspath(os.path.join(cwd or os.getcwd(), path))
    record: dict[str, Any] = {'path': absolute, 'role': role}
    try:
        with open(absolute, 'rb') as stream:
            data = stream.read()
    except OSError as error:
        record['error'] = error.strerror or str(error)
        return record
    record['size_bytes'] = len(data)
    record['sha256'] = hashlib.sha256(data).hexdigest()
    contents = None
    if len(data) <= MAX_CONTENTS_BYTES:
        try:
            contents = data.decode('utf-8')
        except UnicodeDecodeError:
            contents = None
    record['contents'] = contents
    return record


def _plain(value: Any) -> Any:
    """Return ``value`` as JSON data (tuples as lists, anything else unknown as its text)."""
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return str(value)


def make_setup(program: str, argv: Optional[Sequence[str]],
               rclpy_args: Optional[Sequence[str]], *,
               options: Optional[Mapping[str, Any]] = None,
               package_params_file: Optional[str] = None,
               files: Iterable[tuple[str, Optional[str]]] = ()) -> dict[str, Any]:
    """
    Return the setup of this process, as plain data (JSON-ready).

    :param program: the executable (``session``, ``record``).
    :param argv: its arguments as given, without the program name (None: not known, e.g. a
        session run through the Python API).
    :param rclpy_args: the arguments given to ``rclpy.init`` (None: not known); every
        ``--params-file`` in them is recorded with its contents.
    :param options: the parsed options (``vars(namespace)``).
    :param package_params_file: the package parameter file, to tell its role.
    :param files: ``(role, path)`` of other input files (a None path is left out).
    """
    cwd = os.getcwd()
    seed = options.get('seed') if options else None
    return {
        'setup_version': SETUP_VERSION,
        'program': program,
        'argv': list(argv) if argv is not None else None,
        'cwd': cwd,
        'rclpy_args': list(rclpy_args) if rclpy_args is not None else None,
        'options': _plain(dict(options)) if options is not None else None,
        'seed': seed,
        'package': package_source(),
        'python': sys.version.split()[0],
        'created': datetime.datetime.now(datetime.timezone.utc).isoformat(timespec='seconds'),
        'params_files': [file_record(path, params_file_role(path, package_params_file), cwd)
                         for path in params_files(rclpy_args)],
        'files': [file_record(path, role, cwd) for role, path in files if path],
    }


def setup_json(setup: Mapping[str, Any]) -> str:
    """Return the setup as the one-line JSON text stored in a bag's ``custom_data``."""
    return json.dumps(setup, sort_keys=True, separators=(',', ':'), allow_nan=False)


def read_setup(custom_data: Mapping[str, str]) -> Optional[dict[str, Any]]:
    """
    Return the setup stored in a bag's ``custom_data``, or None when it holds none.

    :raises ValueError: when the stored text is not a setup record.
    """
    from exo_pneumatic.bag.metadata import SETUP_KEY
    text = custom_data.get(SETUP_KEY)
    if text is None:
        return None
    try:
        setup = json.loads(text)
    except ValueError as error:
        raise ValueError('the recorded setup is not JSON: {}'.format(error)) from None
    if not isinstance(setup, dict) or 'program' not in setup:
        raise ValueError('the recorded setup has no program')
    return setup


def commit_text(package: Mapping[str, Any]) -> str:
    """Return the version and commit of a recorded ``package`` entry as one phrase."""
    commit = package.get('git_commit')
    if not commit:
        return '{} ({})'.format(package.get('version', '?'), package.get('source', 'unknown'))
    return '{}, git {}{}'.format(package.get('version', '?'), commit[:12],
                                 ' with uncommitted changes' if package.get('git_dirty') else '')


def _size_text(size: Optional[int]) -> str:
    if size is None:
        return '?'
    return '{} B'.format(size) if size < 1024 else '{:.1f} KiB'.format(size / 1024.0)


def _file_line(record: Mapping[str, Any], params: bool) -> str:
    head = '{} ({})'.format('params file' if params else 'file', record.get('role'))
    if 'error' in record:
        return '{}: {} (unreadable when recorded: {})'.format(
            head, record.get('path'), record['error'])
    return '{}: {} sha256 {} ({})'.format(head, record.get('path'),
                                          str(record.get('sha256', ''))[:16],
                                          _size_text(record.get('size_bytes')))


def format_setup(setup: Mapping[str, Any], contents: bool = False) -> list[str]:
    """
    Return the lines ``bag info`` prints for a setup.

    :param contents: also print the recorded contents of every file.
    """
    lines = ['program: {} {}'.format(setup.get('program'),
                                     commit_text(setup.get('package') or {}))]
    argv = setup.get('argv')
    if argv is not None:
        lines.append('command: {}'.format(' '.join([str(setup.get('program'))] + [
            _quoted(a) for a in argv])))
    lines.append('working directory: {}'.format(setup.get('cwd')))
    if setup.get('seed') is not None:
        lines.append('seed: {}'.format(setup['seed']))
    records = [(True, r) for r in setup.get('params_files') or []] + [
        (False, r) for r in setup.get('files') or []]
    if setup.get('rclpy_args') is None:
        lines.append('params files: not known (run through the Python API)')
    elif not setup.get('params_files'):
        lines.append('params files: none (every parameter at its declared default)')
    for params, record in records:
        lines.append(_file_line(record, params))
        if contents and record.get('contents') is not None:
            lines += ['  | ' + line for line in record['contents'].splitlines()]
    options = setup.get('options')
    if options:
        lines.append('options: ' + ', '.join('{}={}'.format(k, json.dumps(v)) for k, v in
                                             sorted(options.items())))
    if setup.get('rerun_of'):
        lines.append('re-run of: {}'.format(setup['rerun_of']))
    return lines


def _quoted(argument: str) -> str:
    import shlex
    return shlex.quote(argument)


def file_differences(recorded: Mapping[str, Any], path: Optional[str],
                     context_lines: int = 2, max_lines: int = 40) -> list[str]:
    """
    Return how the file at ``path`` differs from its record (empty: the same bytes).

    :param recorded: a :func:`file_record` from the bag.
    :param path: the file the re-run would use (None: it has none in that place).
    :param max_lines: at most this many lines of unified diff.
    """
    what = '{} {}'.format(recorded.get('role'), recorded.get('path'))
    if path is None:
        return ['{}: recorded, but the re-run has no such file'.format(what)]
    current = file_record(path, str(recorded.get('role')))
    if 'error' in current:
        return ['{}: {}: {}'.format(what, current['path'], current['error'])]
    if current.get('sha256') == recorded.get('sha256'):
        return []
    lines = ['{}: changed since the recording (sha256 {} recorded, {} now at {})'.format(
        what, str(recorded.get('sha256'))[:16], str(current['sha256'])[:16], current['path'])]
    if recorded.get('contents') is not None and current.get('contents') is not None:
        diff = list(difflib.unified_diff(
            recorded['contents'].splitlines(), current['contents'].splitlines(),
            'recorded', 'now', n=context_lines, lineterm=''))
        lines += ['  ' + line for line in diff[:max_lines]]
        if len(diff) > max_lines:
            lines.append('  ... ({} more lines of diff)'.format(len(diff) - max_lines))
    return lines
