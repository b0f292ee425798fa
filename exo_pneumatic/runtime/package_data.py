"""
The package's data files (parameter files, hardware profiles, the URDF), wherever it runs from.

From a source tree (a checkout, an editable install) the tree's own files, else those that
``colcon build`` installs under ``share/exo_pneumatic/`` (found through the ament index).
"""

import os

from ament_index_python.packages import get_package_share_directory
from ament_index_python.packages import PackageNotFoundError

SOURCE_ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
"""The repository root when the package runs from its source tree."""


def package_file(folder: str, name: str) -> str | None:
    """
    Return one of the package's data files: the source tree's if run from one, else share/'s.

    :param folder: its folder in the source tree and under ``share/exo_pneumatic/``
        (``config``, ``urdf``, ...).
    :param name: the file name.
    :returns: a path, or None when neither exists.
    """
    source = os.path.join(SOURCE_ROOT, folder, name)
    if os.path.isfile(source):
        return source
    try:
        share = get_package_share_directory('exo_pneumatic')
    except PackageNotFoundError:
        return None
    path = os.path.join(share, folder, name)
    return path if os.path.isfile(path) else None
