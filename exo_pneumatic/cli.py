"""
The prefixed dispatcher: ``exo-pneumatic <exe> [args]`` or ``python -m exo_pneumatic``.

It runs the same ``main()`` that ``ros2 run exo_pneumatic <exe>`` runs after ``colcon build``,
with ``sys.argv`` set as if the executable had been started directly, so ``--ros-args`` works.
"""

from collections.abc import Callable
from collections.abc import Sequence
import importlib
import sys

from exo_pneumatic.executables import EXECUTABLES
from exo_pneumatic.executables import PREFIXED_ENTRY


def usage() -> str:
    """Return the usage text listing every executable."""
    lines = ['usage: {} <executable> [args...]'.format(PREFIXED_ENTRY), '', 'executables:']
    lines += ['  ' + name for name in sorted(EXECUTABLES)]
    return '\n'.join(lines)


def resolve(name: str) -> Callable[[], object]:
    """
    Return the ``main`` callable of executable ``name``.

    :param name: an executable name from :data:`EXECUTABLES`.
    :raises KeyError: when ``name`` is not an executable of this package.
    """
    target = EXECUTABLES[name]
    module_name, func_name = target.split(':')
    main: Callable[[], object] = getattr(importlib.import_module(module_name), func_name)
    return main


def main(argv: Sequence[str] | None = None) -> int:
    """Dispatch to the named executable and return its exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ('-h', '--help', 'help'):
        print(usage())
        return 0
    name, rest = argv[0], argv[1:]
    if name not in EXECUTABLES:
        print('{}: unknown executable {!r}\n\n{}'.format(PREFIXED_ENTRY, name, usage()),
              file=sys.stderr)
        return 2
    sys.argv = [name] + rest
    result = resolve(name)()
    return result if isinstance(result, int) else 0
