"""
What the docs and docstrings name exists: module paths and the options of the executables.

* Every dotted path ``exo_pneumatic.x.y`` in the package, ``bench/``, ``launch/``, the tests,
  the README and ``docs/*.md`` (docstrings, comments, prose) resolves to a module or a module
  attribute, imported here.  A file name such as ``exo_pneumatic.yaml`` is not a path, and
  ``test/test_layers.py`` plants modules that do not exist on purpose.
* Every ``--option`` the README and ``docs/*.md`` give an executable exists in that
  executable's argparse parser: in a command (an inline code span or a line of a code block
  that starts with the executable, after ``./exo.sh``, ``ros2 run exo_pneumatic``,
  ``exo-pneumatic`` or ``python -m exo_pneumatic``), in a table row whose first cell is the
  executable, or in an option table (first column ``option``) under a heading that names it.
  The parser is the one the executable's ``main`` builds for ``--help``, captured in-process
  (``exo_pneumatic/executables.py`` and ``test/test_help.py`` run the same ``main``); a
  subcommand's options are read from its own ``--help``.  Options after ``--ros-args`` are
  rcl's, not the executable's.
"""

import argparse
import contextlib
import glob
import importlib
import io
import os
import re
import sys

from exo_pneumatic import cli
from exo_pneumatic.executables import EXECUTABLES
import pytest

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PACKAGE = 'exo_pneumatic'

DOTTED_RE = re.compile(r'(?<![\w/.-])exo_pneumatic(?:\.[A-Za-z_]\w*)+')
FILE_SUFFIXES = {'yaml', 'yml', 'json', 'xml', 'urdf', 'egg', 'py', 'md', 'txt', 'csv', 'launch'}
"""A dotted name ending in one of these is a file name (``exo_pneumatic.yaml``)."""
PLANTING = {os.path.join('test', 'test_layers.py'), os.path.join('test', 'test_doc_references.py')}
"""Files that name modules that do not exist on purpose (planted violations, this list)."""

COMMAND_PREFIXES = (('./exo.sh',), ('ros2', 'run', PACKAGE), ('exo-pneumatic',),
                    ('.venv/bin/exo-pneumatic',), ('python', '-m', PACKAGE),
                    ('python3', '-m', PACKAGE))
OPTION_RE = re.compile(r'(?<![\w-])--[a-z][\w-]*')
ROS_ARGUMENTS = {'--ros-args', '--params-file', '--remap', '--param', '--log-level',
                 '--enclave', '--log-config-file', '--disable-rosout-logs',
                 '--enable-rosout-logs', '--disable-stdout-logs', '--enable-stdout-logs',
                 '--disable-external-lib-logs', '--enable-external-lib-logs'}
"""rcl's command-line arguments (after ``--ros-args``), never an executable's own."""
OPTION_TABLE_PAGES = {'calibration.md': 'calibrate'}
"""The executable of an option table whose heading does not name one, by page."""


def scanned_files():
    """Return the repository paths whose text is scanned for dotted module paths."""
    paths = glob.glob(os.path.join(REPO, PACKAGE, '**', '*.py'), recursive=True)
    for pattern in ('bench/*.py', 'launch/*.py', 'test/*.py', 'docs/*.md', 'README.md'):
        paths += glob.glob(os.path.join(REPO, pattern))
    return sorted(os.path.relpath(p, REPO) for p in paths
                  if os.path.relpath(p, REPO) not in PLANTING)


def resolves(path):
    """
    Return True if ``path`` names a module of the package or an attribute of one.

    :param path: a dotted path such as ``exo_pneumatic.model.chamber.torque_nm``.
    """
    parts = path.split('.')
    for end in range(len(parts), 0, -1):
        try:
            value = importlib.import_module('.'.join(parts[:end]))
        except ImportError:
            continue
        for attribute in parts[end:]:
            if not hasattr(value, attribute):
                return False
            value = getattr(value, attribute)
        return True
    return False


def dotted_paths():
    """Return ``{(file, dotted path): [line numbers]}`` of every dotted path scanned."""
    found = {}
    for path in scanned_files():
        with open(os.path.join(REPO, path), encoding='utf-8') as stream:
            for number, line in enumerate(stream, 1):
                for match in DOTTED_RE.finditer(line):
                    dotted = match.group(0)
                    if dotted.rsplit('.', 1)[1] in FILE_SUFFIXES:
                        continue
                    found.setdefault((path, dotted), []).append(number)
    return found


def test_every_dotted_module_path_resolves():
    broken = {key: lines for key, lines in dotted_paths().items()
              if not resolves(key[1])}
    assert not broken, 'paths that name no module or attribute (file, path): lines\n' + (
        '\n'.join('{}: {}'.format(key, lines) for key, lines in sorted(broken.items())))


def test_the_path_check_catches_a_stale_path():
    assert resolves('exo_pneumatic.model.chamber.torque_nm')
    assert resolves('exo_pneumatic.wire.topics')
    assert not resolves('exo_pneumatic.drive_control.DriveController')
    assert not resolves('exo_pneumatic.model.chamber.no_such_function')


class _Captured(BaseException):
    """Raised by the patched argparse methods to stop ``main`` once it has its parser."""


def parser_of(name):
    """
    Return the :class:`argparse.ArgumentParser` that executable ``name`` builds for --help.

    ``main`` runs in this process with ``sys.argv`` = ``[name, '--help']``; the first parser
    that parses or formats its help is taken and ``main`` stopped there, before it could start
    a node.

    :param name: an executable of :data:`EXECUTABLES`.
    """
    captured = []

    def capture(self, *args, **kwargs):
        captured.append(self)
        raise _Captured()

    methods = ('parse_args', 'parse_known_args', 'format_help')
    saved = {method: getattr(argparse.ArgumentParser, method) for method in methods}
    argv = sys.argv
    try:
        for method in methods:
            setattr(argparse.ArgumentParser, method, capture)
        sys.argv = [name, '--help']
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            try:
                cli.resolve(name)()
            except (_Captured, SystemExit):
                pass
    finally:
        for method, function in saved.items():
            setattr(argparse.ArgumentParser, method, function)
        sys.argv = argv
    assert captured, '{} built no argparse parser for --help'.format(name)
    return captured[0]


_HELP = {}


def options_of(name, subcommand=None):
    """
    Return the options executable ``name`` takes (its --help, and a subcommand's if given).

    :param name: an executable of :data:`EXECUTABLES`.
    :param subcommand: a word after the executable; if the parser has it as a subcommand,
        its own options are included.
    """
    if name not in _HELP:
        _HELP[name] = (parser_of(name), {})
    parser, subhelp = _HELP[name]
    text = parser.format_help()
    if subcommand is not None and not subcommand.startswith('-'):
        if subcommand not in subhelp:
            out = io.StringIO()
            with contextlib.redirect_stdout(out), contextlib.redirect_stderr(io.StringIO()):
                try:
                    parser.parse_args([subcommand, '--help'])
                except SystemExit as stop:
                    subhelp[subcommand] = out.getvalue() if stop.code == 0 else ''
                else:
                    subhelp[subcommand] = ''
        text += subhelp[subcommand]
    return set(OPTION_RE.findall(text))


def _command(tokens):
    """Return ``(executable, rest)`` if ``tokens`` start a command of an executable."""
    for prefix in COMMAND_PREFIXES:
        if tuple(tokens[:len(prefix)]) == prefix:
            tokens = tokens[len(prefix):]
            break
    while tokens and re.match(r'^[A-Z_][A-Z0-9_]*=', tokens[0]):
        tokens = tokens[1:]
    if tokens and tokens[0] in EXECUTABLES:
        return tokens[0], tokens[1:]
    return None


def _options(tokens):
    found = []
    for token in tokens:
        if token == '--ros-args':
            break
        found += [o for o in OPTION_RE.findall(token) if o not in ROS_ARGUMENTS]
    return found


def _executable_in(text):
    """Return the executable a heading names in backticks (``session``, ``./exo.sh x``)."""
    for span in re.findall(r'`([^`]+)`', text):
        command = _command(span.split())
        if command is not None:
            return command[0]
    return None


def documented_options(markdown, page):
    """
    Return ``[(line, executable, subcommand or None, option)]`` that a Markdown page names.

    :param markdown: the page's text.
    :param page: the page's file name (for :data:`OPTION_TABLE_PAGES`).
    """
    found = []
    fence = False
    heading_executable = None
    option_table = None
    for number, line in enumerate(markdown.splitlines(), 1):
        if line.startswith(('```', '~~~')):
            fence = not fence
            continue
        if not fence and line.startswith('#'):
            heading_executable = _executable_in(line)
        cells = [c.strip() for c in line.split('|')] if not fence else []
        if len(cells) > 2 and cells[1] == 'option':
            option_table = heading_executable or OPTION_TABLE_PAGES.get(page)
        elif len(cells) <= 2:
            option_table = None
        if fence:
            segments = [line.split(' #')[0]]
        else:
            segments = [s.replace('\\|', '|') for s in re.findall(r'`([^`]+)`', line)]
        row = None
        if len(cells) > 2:
            match = re.fullmatch(r'`(\w+)`', cells[1])
            if match and match.group(1) in EXECUTABLES:
                row = match.group(1)
            elif option_table and cells[1].startswith('`--'):
                row = option_table
        for segment in segments:
            tokens = segment.split()
            command = _command(tokens)
            if command is not None:
                name, rest = command
            elif row is not None:
                name, rest = row, tokens
            else:
                continue
            subcommand = rest[0] if rest and not rest[0].startswith('-') else None
            found += [(number, name, subcommand, option) for option in _options(rest)]
    return found


def markdown_pages():
    """Return the README and every docs page, as repository paths."""
    return ['README.md'] + sorted(os.path.relpath(p, REPO)
                                  for p in glob.glob(os.path.join(REPO, 'docs', '*.md')))


@pytest.mark.parametrize('page', markdown_pages())
def test_every_documented_option_exists(page):
    with open(os.path.join(REPO, page), encoding='utf-8') as stream:
        named = documented_options(stream.read(), os.path.basename(page))
    missing = ['{}:{}: {} {}{}'.format(page, line, name, subcommand + ' ' if subcommand else '',
                                       option)
               for line, name, subcommand, option in named
               if option not in options_of(name, subcommand)]
    assert not missing, 'options the executable does not take:\n' + '\n'.join(missing)


def test_the_option_check_reads_commands_rows_and_option_tables():
    page = '\n'.join([
        '## The `session`',
        'Run `./exo.sh session --duration 8 --ros-args --params-file f` or `bringup --fast`.',
        '```bash',
        'ros2 run exo_pneumatic bag export --topic /x --csv out.csv  # a comment --nothing',
        '```',
        '| `calibrate` | `--joints J...`, and `--params-file` |',
        '',
        '| option | meaning |',
        '|---|---|',
        '| `--no-bag` | no bag |',
    ])
    assert documented_options(page, 'x.md') == [
        (2, 'session', None, '--duration'), (2, 'bringup', None, '--fast'),
        (4, 'bag', 'export', '--topic'), (4, 'bag', 'export', '--csv'),
        (6, 'calibrate', None, '--joints'), (10, 'session', None, '--no-bag')]


def test_the_parsers_are_the_executables_own():
    assert {'--duration', '--exercise', '--graph'} <= options_of('session')
    assert {'--topic', '--csv'} <= options_of('bag', 'export')
    assert '--no-such-option' not in options_of('bringup')
    assert options_of('joint_drive') == {'--help'}
