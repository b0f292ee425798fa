"""
``session --from-bag DIR``: the command line that re-runs a recorded session, checked.

A session's bag records its setup (:mod:`exo_pneumatic.bag.provenance`): the command line, the
working directory, every parameter file and the exercise file with their digests and
contents, the package version and commit.  :func:`rerun_argv` turns that into the arguments
of the re-run (the recorded ones, with another ``--out``), and refuses, naming the reason, when
the bag holds no setup, was not recorded by a session, or when a recorded file differs from
the one the re-run would load (a unified diff of the recorded and the current contents).  A
different package commit is only noted: the re-run then shows what the code change does.
"""

import os
from typing import Callable
from typing import Optional
from typing import Sequence

from exo_pneumatic.bag import provenance
from exo_pneumatic.bag.reader import bag_summary
from exo_pneumatic.bag.reader import BagError

DEFAULT_OUT = os.path.join('out', 'session')
PATH_SUFFIXES = ('.yaml', '.yml', '.json')
"""A recorded argument ending so and naming a file of the recorded working directory is made
absolute for the re-run (parameter, hardware and exercise files)."""


class RerunError(ValueError):
    """The bag cannot be re-run as recorded; the message says why."""


def _option_value(argv: Sequence[str], option: str) -> tuple[Optional[str], list[str]]:
    """Return the value of ``option`` in ``argv`` (last one wins) and ``argv`` without it."""
    value = None
    rest: list[str] = []
    index = 0
    while index < len(argv):
        token = argv[index]
        if token == option and index + 1 < len(argv):
            value = argv[index + 1]
            index += 2
            continue
        if token.startswith(option + '='):
            value = token[len(option) + 1:]
        else:
            rest.append(token)
        index += 1
    return value, rest


def _absolute(argv: Sequence[str], cwd: str) -> list[str]:
    """Return ``argv`` with each relative file argument made absolute against ``cwd``."""
    result = []
    for token in argv:
        head, sep, value = token.partition('=') if token.startswith('--') else ('', '', token)
        if not sep and head:
            result.append(token)  # an option without a value of its own
            continue
        if (value.endswith(PATH_SUFFIXES) and not os.path.isabs(value)
                and os.path.isfile(os.path.join(cwd, value))):
            value = os.path.normpath(os.path.join(cwd, value))
        result.append(head + sep + value)
    return result


def rerun_argv(argv: Sequence[str], rclpy_args_of: Callable[[list[str]], list[str]]
               ) -> tuple[list[str], list[str], str]:
    """
    Return the re-run's arguments, notes for the user, and the bag re-run.

    :param argv: the ``session`` arguments given: ``--from-bag DIR`` and at most ``--out DIR``.
    :param rclpy_args_of: the session's ``ros_args`` (arguments -> rclpy init arguments).
    :raises RerunError: naming why the bag cannot be re-run as recorded.
    """
    bag, rest = _option_value(argv, '--from-bag')
    out, rest = _option_value(rest, '--out')
    if bag is None:
        raise RerunError('no bag given')
    if rest:
        raise RerunError('the re-run takes the recorded options; only --out DIR may be given '
                         'with --from-bag, not {}'.format(' '.join(rest)))
    try:
        custom_data = bag_summary(bag)['custom_data']
    except BagError as error:
        raise RerunError(str(error)) from None
    try:
        setup = provenance.read_setup(custom_data)
    except ValueError as error:
        raise RerunError('{}: {}'.format(bag, error)) from None
    if setup is None:
        raise RerunError('{} holds no recorded setup (recorded by an older version or another '
                         'recorder): re-run it by hand'.format(bag))
    if setup.get('program') != 'session':
        raise RerunError('{} was recorded by {!r}, not by a session{}'.format(
            bag, setup.get('program'), '' if setup.get('argv') is None else ': {} {}'.format(
                setup.get('program'), ' '.join(setup['argv']))))
    if setup.get('argv') is None or setup.get('rclpy_args') is None:
        raise RerunError('{}: the session ran through the Python API (run_session); its '
                         'command line and parameter files are not recorded'.format(bag))
    recorded_cwd = str(setup.get('cwd') or os.getcwd())
    _, recorded = _option_value(list(setup['argv']), '--out')
    out = out if out is not None else DEFAULT_OUT
    bag_real = os.path.realpath(bag)
    if os.path.realpath(os.path.join(out, 'bag')) == bag_real or \
            os.path.realpath(out) == bag_real:
        raise RerunError('the re-run would overwrite the bag it re-runs ({}): pass --out DIR '
                         'with another folder'.format(bag))
    new_argv = ['--out', out] + _absolute(recorded, recorded_cwd)
    problems: list[str] = []
    try:
        current = provenance.params_files(rclpy_args_of(list(new_argv)))
    except ValueError as error:
        raise RerunError('{}: {}'.format(bag, error)) from None
    recorded_files = list(setup.get('params_files') or [])
    for index, record in enumerate(recorded_files):
        problems += provenance.file_differences(
            record, current[index] if index < len(current) else None)
    for path in current[len(recorded_files):]:
        problems.append('params file {}: loaded by the re-run, not in the recording'.format(
            os.path.abspath(path)))
    exercise, _ = _option_value(new_argv, '--exercise')
    for record in setup.get('files') or []:
        if record.get('role') == provenance.EXERCISE_ROLE:
            problems += provenance.file_differences(record, exercise)
    if problems:
        raise RerunError('{}: the re-run would not load the recorded files:\n  {}'.format(
            bag, '\n  '.join(problems)))
    notes = []
    then = setup.get('package') or {}
    now = provenance.package_source()
    if (then.get('version'), then.get('git_commit'), then.get('git_dirty')) != (
            now['version'], now['git_commit'], now['git_dirty']):
        notes.append('recorded with exo_pneumatic {}, running {}: the results may differ'.format(
            provenance.commit_text(then), provenance.commit_text(now)))
    notes.append('re-running {} as: session {}'.format(bag, ' '.join(new_argv)))
    return new_argv, notes, os.path.abspath(bag)
