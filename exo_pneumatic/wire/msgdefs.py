"""
Message definitions and type hashes of installed ROS 2 interfaces, as rosbag2 stores them.

No rclpy: the files are found through ``ament_index_python`` (``share/<pkg>/msg/<Type>.msg`` and
the ``.json`` type description that rosidl installs next to it).

- :func:`full_definition` returns the ``ros2msg`` schema text rosbag2 Jazzy writes into an MCAP
  schema record: the type's ``.msg`` text, then for each nested type (depth first, each type
  once, dependencies of one file in sorted order) a line of 80 ``=``, a line ``MSG: pkg/Type``
  and that type's ``.msg`` text.
- :func:`type_hash` returns the REP-2011 ``RIHS01_...`` hash recorded in the installed type
  description (``type_hashes`` of ``<Type>.json``), or ``''`` when it is not installed.

Type names are accepted as ``pkg/msg/Type`` or ``pkg/Type``.
"""

import functools
import json
import os
import re

SEPARATOR = '=' * 80

PRIMITIVE_TYPES = frozenset((
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
    'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring'))

_TYPE_NAME = re.compile(r'^([A-Za-z0-9_]+)/(?:msg/)?([A-Za-z0-9_]+)$')
# First token of a field line: the type, optionally with an array suffix or a string bound.
_FIELD_TYPE = re.compile(r'^([A-Za-z0-9_/]+)(?:\[[^\]]*\]|<=\d+)*(?:\s|$)')


class DefinitionNotFoundError(LookupError):
    """An interface's ``.msg`` file is not installed (or the type name is malformed)."""


def split_type_name(type_name: str | None) -> tuple[str, str]:
    """
    Split a message type name into ``(package, Type)``.

    :param type_name: ``pkg/msg/Type`` or ``pkg/Type``.
    :returns: the tuple ``(package, Type)``.
    :raises ValueError: when ``type_name`` is not a message type name.
    """
    match = _TYPE_NAME.match(type_name or '')
    if match is None:
        raise ValueError('type_name must look like pkg/msg/Type, got {!r}'.format(type_name))
    return match.group(1), match.group(2)


def full_type_name(type_name: str) -> str:
    """Return ``type_name`` in the ``pkg/msg/Type`` form."""
    package, name = split_type_name(type_name)
    return '{}/msg/{}'.format(package, name)


def _interface_path(type_name: str, extension: str) -> str:
    from ament_index_python.packages import get_package_share_directory
    from ament_index_python.packages import PackageNotFoundError
    package, name = split_type_name(type_name)
    try:
        share = get_package_share_directory(package)
    except (PackageNotFoundError, LookupError, ValueError) as error:
        raise DefinitionNotFoundError(
            'package {!r} of type {!r} is not installed'.format(package, type_name)) from error
    path: str = os.path.join(share, 'msg', name + extension)
    if not os.path.isfile(path):
        raise DefinitionNotFoundError('no {} for type {!r}: {} does not exist'.format(
            extension, type_name, path))
    return path


@functools.lru_cache(maxsize=None)
def msg_text(type_name: str) -> str:
    """
    Return the installed ``.msg`` text of a message type, unchanged.

    :param type_name: ``pkg/msg/Type`` or ``pkg/Type``.
    :raises DefinitionNotFoundError: when the ``.msg`` file is not installed.
    """
    with open(_interface_path(type_name, '.msg'), encoding='utf-8') as stream:
        return stream.read()


def dependencies(text: str, package: str) -> list[str]:
    """
    Return the sorted nested (non-primitive) types a ``.msg`` text refers to.

    :param text: ``.msg`` file contents.
    :param package: the package of that file (for unqualified type names).
    :returns: sorted list of ``pkg/Type`` names.
    """
    found: set[str] = set()
    for line in text.splitlines():
        line = line.strip()
        if not line or line.startswith('#'):
            continue
        match = _FIELD_TYPE.match(line)
        if match is None:
            continue
        type_token = match.group(1)
        if type_token in PRIMITIVE_TYPES:
            continue
        if '/' not in type_token:
            type_token = package + '/' + type_token
        else:
            # A field type may be spelt pkg/msg/Type; rosbag2 names it pkg/Type after MSG:.
            type_token = '/'.join(split_type_name(type_token))
        found.add(type_token)
    return sorted(found)


@functools.lru_cache(maxsize=None)
def full_definition(type_name: str) -> str:
    """
    Return the full ``ros2msg`` definition text of a type, with all nested definitions.

    :param type_name: ``pkg/msg/Type`` or ``pkg/Type``.
    :raises DefinitionNotFoundError: when the type or a nested type is not installed.
    """
    seen: set[str] = set()

    def expand(name: str) -> str:
        package, _ = split_type_name(name)
        text = msg_text(name)
        parts = [text]
        for dependency in dependencies(text, package):
            if dependency in seen:
                continue
            seen.add(dependency)
            parts.append('\n{}\nMSG: {}\n'.format(SEPARATOR, dependency))
            parts.append(expand(dependency))
        return ''.join(parts)

    return expand(type_name)


@functools.lru_cache(maxsize=None)
def type_hash(type_name: str) -> str:
    """
    Return the ``RIHS01_<sha256 hex>`` type description hash of an installed type.

    Read from the ``type_hashes`` list of the installed ``<Type>.json`` type description
    (rosidl computes it per REP-2011 at build time).

    :param type_name: ``pkg/msg/Type`` or ``pkg/Type``.
    :returns: the hash string, or ``''`` when the type description is not installed.
    """
    wanted = full_type_name(type_name)
    try:
        path = _interface_path(type_name, '.json')
    except DefinitionNotFoundError:
        return ''
    with open(path, encoding='utf-8') as stream:
        description = json.load(stream)
    for entry in description.get('type_hashes', []):
        if entry.get('type_name') == wanted:
            return str(entry.get('hash_string', ''))
    return ''
