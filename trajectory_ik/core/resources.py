"""Files a robot description names: ``package://`` URIs and paths, resolved in one place.

``package://pkg/rest`` is ``<share directory of pkg>/rest``, found through the ament index
(``AMENT_PREFIX_PATH``, as ROS does); this package's own files are found even when it is not
installed the ROS way (an editable install, a source checkout). ``file:///path`` is
``/path``; an absolute path stays; a relative path starts at the description file's
directory, or the working directory when there is none. A ``package://pkg/rest`` whose package
the ament index does not know is looked for as ``pkg/rest`` beside the description file, as
PyBullet and Pinocchio look for it (PyBullet's own robots name their meshes so).
"""
from __future__ import annotations

import os
import sys
from typing import Optional, Type
import xml.etree.ElementTree as ElementTree

from trajectory_ik.core.errors import RobotModelError

PACKAGE = 'trajectory_ik'


def own_share_directory() -> str:
    """This package's share directory: the ament index if it knows us, else the source tree."""
    share = _ament_share_directory(PACKAGE)
    if share is not None:
        return share
    installed = os.path.join(sys.prefix, 'share', PACKAGE)
    if os.path.isdir(os.path.join(installed, 'urdf')):
        return installed
    return os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def _ament_share_directory(package: str) -> Optional[str]:
    try:
        from ament_index_python.packages import get_package_share_directory
    except ImportError:   # ament_index_python is a ROS package: absent outside ROS
        return None
    try:
        return get_package_share_directory(package, print_warning=False)
    except Exception:  # PackageNotFoundError, ValueError (a bad name): not in the index
        return None


def package_share_directory(package: str) -> Optional[str]:
    """A ROS package's share directory, or None if the ament index does not know it."""
    return own_share_directory() if package == PACKAGE else _ament_share_directory(package)


def resolve_uri(uri: str, base_directory: Optional[str] = None, *, what: str = 'the file',
                error: Type[Exception] = RobotModelError) -> str:
    """The absolute path of the file ``uri`` names, checked to exist.

    Args:
        uri: a ``filename`` attribute, a ``urdf_path`` parameter, ...
        base_directory: where relative paths start (default: the working directory).
        what: what the file is, for the error sentence ("the visual mesh of link 'x'").
        error: the exception type to raise (a subclass of TrajectoryIKError).

    Raises:
        error: one sentence naming the URI, ``what`` and, for package:// URIs, the package,
            when the package is unknown, the file does not exist or the URI is of a kind that
            cannot be read (http://, an unexpanded xacro expression).
    """
    uri = uri.strip()
    if not uri:
        raise error(f'{what} has an empty filename')
    if '$(' in uri:
        raise error(f"cannot resolve '{uri}' ({what}): it is an unexpanded xacro "
                    'expression; give the nodes the output of xacro')
    package = None
    base = os.path.abspath(base_directory) if base_directory else os.getcwd()
    if uri.startswith('package://'):
        package, _, rest = uri[len('package://'):].partition('/')
        share = package_share_directory(package)
        beside = os.path.join(base, package, rest)
        if share is None and base_directory and os.path.isfile(beside):
            # Not a ROS package: PyBullet and Pinocchio look beside the description, as here.
            return os.path.normpath(beside)
        if share is None:
            raise error(f"cannot resolve {uri} ({what}): package '{package}' is not in the "
                        'ament index (is its workspace sourced, so that it is on '
                        'AMENT_PREFIX_PATH?)')
        path = os.path.join(share, rest)
    elif uri.startswith('file://'):
        path = os.path.join(base, uri[len('file://'):])
    elif '://' in uri:
        raise error(f"cannot fetch '{uri}' ({what}): only package://, file:// and file paths "
                    'are supported')
    else:
        path = os.path.join(base, os.path.expanduser(uri))
    path = os.path.normpath(path)
    if not os.path.isfile(path):
        where = f", package '{package}'" if package else ''
        resolved = '' if path == uri else f' is {path}'
        raise error(f'file missing: {uri} ({what}{where}){resolved}, which does not exist')
    return path


def collada_unit(path: str) -> float:
    """The ``<asset><unit meter="...">`` of a COLLADA file (1.0 when it gives none).

    Mesh loaders read COLLADA vertices as written; RViz, and this package, scale them by it.
    """
    try:
        for _, element in ElementTree.iterparse(path, events=('end',)):
            if isinstance(element.tag, str) and element.tag.rsplit('}', 1)[-1] == 'unit':
                meter = float(element.get('meter', '1'))
                return meter if meter > 0.0 else 1.0
    except (ElementTree.ParseError, ValueError, OSError):
        pass
    return 1.0
