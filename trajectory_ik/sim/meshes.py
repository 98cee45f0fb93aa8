"""The meshes of a URDF, made loadable by PyBullet: resolved to files, converted where needed.

Real robot descriptions name their meshes ``package://pkg/meshes/...`` (found through the ament
index, ``AMENT_PREFIX_PATH``), sometimes ``file:///...`` or a path relative to the URDF file,
and ship them as COLLADA (.dae), STL (binary or ASCII), OBJ and now and then PLY or glTF.
:func:`prepare_for_pybullet` turns such a URDF into one PyBullet loads as its authors meant:
every mesh filename an absolute path to a file PyBullet reads correctly.

What PyBullet 3.2.7 reads, as checked by loading each into a link and reading back its
collision shape and bounding box:

* OBJ and binary STL: correctly, with the URDF ``scale``.
* COLLADA: simple files correctly (node matrices and ``<unit meter>`` applied, ``up_axis``
  ignored, as RViz does), but a file whose geometry sits under an ``<instance_node>`` (common
  in CAD exports) loads with no geometry at all, silently.
* ASCII STL: no geometry, silently.
* PLY, glTF/GLB and the rest: refused ("invalid mesh filename extension"), so the whole URDF
  fails to load.

So OBJ and binary STL are used as they are, and every other mesh is converted to OBJ with
trimesh (which yourdfpy already brings; pycollada reads COLLADA for it) into a cache
directory, under a name made from a hash of the file's content, so each file is converted
once and the result reused by every later load. Filenames are resolved, and a COLLADA file's
``<unit meter>`` folded into the URDF's ``scale``, as for the controller's collision model
(:func:`~trajectory_ik.core.description.with_resolved_meshes`): the converted file holds the
vertices as written (its ``up_axis`` ignored, as by RViz and PyBullet), and PyBullet applies
the scale to it. Converted files hold
geometry only (no colours or textures: the URDF ``<material>`` still colours them in the GUI).

``<gazebo>``, ``<transmission>`` and ``<ros2_control>`` elements are removed from the result:
neither PyBullet nor yourdfpy minds them, but they mean nothing to PyBullet and name files of
their own (plugin libraries, controller parameters) that are no meshes.

Pure Python, no rclpy; the ament index is read through ``ament_index_python``.
"""
from __future__ import annotations

import hashlib
import os
import re
import struct
import tempfile
from typing import Dict, Optional
import xml.etree.ElementTree as ElementTree

from trajectory_ik.core.description import with_resolved_meshes
from trajectory_ik.core.errors import MeshError
from trajectory_ik.core.resources import resolve_uri

#: Elements of a URDF that PyBullet has no use for; removed from what it is given.
IGNORED_ELEMENTS = ('gazebo', 'transmission', 'ros2_control')
#: Part of every cache key: bump it when the conversion changes, so old files are not reused.
CONVERSION_VERSION = b'trajectory_ik-meshes-2'


def _is_binary_stl(path: str) -> bool:
    """Whether an STL file is binary: 80-byte header, triangle count, 50 bytes a triangle."""
    size = os.path.getsize(path)
    if size < 84:
        return False
    with open(path, 'rb') as handle:
        count = struct.unpack('<I', handle.read(84)[80:84])[0]
    return count > 0 and size == 84 + 50 * count


def needs_conversion(path: str) -> bool:
    """Whether PyBullet needs the mesh file ``path`` converted to OBJ (see the module notes)."""
    extension = os.path.splitext(path)[1].lower()
    if extension == '.obj':
        return False
    if extension == '.stl':
        return not _is_binary_stl(path)
    return True


def convert_to_obj(path: str, cache_dir: Optional[str] = None, *,
                   what: str = 'the mesh') -> str:
    """Convert a mesh file to an OBJ file PyBullet reads, once; return the OBJ's path.

    The OBJ goes into ``cache_dir`` (default: see :func:`_usable_cache_dir`) under a name made from
    the file name and a SHA-256 of its content, and is reused when it is already there. All
    the file's triangle meshes are joined, each placed by its scene transform; a COLLADA
    file's unit is applied, so the OBJ is in metres.

    Raises:
        MeshError: if trimesh cannot read the file or it holds no triangles (one sentence,
            naming ``what``).
    """
    import trimesh

    with open(path, 'rb') as handle:
        content = handle.read()
    extension = os.path.splitext(path)[1].lower()
    digest = hashlib.sha256(CONVERSION_VERSION + extension.encode() + b'\0' + content)
    stem = re.sub(r'[^A-Za-z0-9_.-]', '_', os.path.splitext(os.path.basename(path))[0])
    directory = _usable_cache_dir(cache_dir)
    target = os.path.join(directory, f'{stem}-{digest.hexdigest()[:24]}.obj')
    if os.path.isfile(target):
        return target
    try:   # every triangle mesh of the file's scene, placed and joined
        mesh = trimesh.load_mesh(path, file_type=extension.lstrip('.'), process=False)
    except Exception as exc:  # trimesh and its readers raise many types; all mean "unreadable"
        raise MeshError(f'cannot convert {what} for PyBullet: trimesh cannot read {path} '
                        f'({type(exc).__name__}: {exc})') from None
    if not len(mesh.faces):
        raise MeshError(f'{what} has no triangles for PyBullet to load ({path})')
    text = trimesh.exchange.obj.export_obj(mesh, include_normals=False, include_color=False,
                                           include_texture=False)
    # Written under a temporary name and renamed: another process converting the same file at
    # the same time never sees half a file.
    handle, temporary = tempfile.mkstemp(dir=directory, prefix=f'.{stem}-', suffix='.obj')
    try:
        with os.fdopen(handle, 'w', encoding='utf-8') as stream:
            stream.write(text)
        os.chmod(temporary, 0o644)   # mkstemp makes it private; a cache file need not be
        os.replace(temporary, target)
    except BaseException:
        try:
            os.remove(temporary)
        except OSError:
            pass
        raise
    return target


def _usable_cache_dir(cache_dir: Optional[str]) -> str:
    """``cache_dir`` created; a per-user temporary one if that fails.

    By default converted meshes are kept in ``$XDG_CACHE_HOME/trajectory_ik/meshes``
    (``~/.cache`` when ``XDG_CACHE_HOME`` is not set).
    """
    base = os.environ.get('XDG_CACHE_HOME') or os.path.join(os.path.expanduser('~'), '.cache')
    directory = cache_dir or os.path.join(base, 'trajectory_ik', 'meshes')
    try:
        os.makedirs(directory, exist_ok=True)
        if os.access(directory, os.W_OK):
            return directory
    except OSError:
        if cache_dir:
            raise MeshError(f"cannot create the mesh cache directory '{cache_dir}'") from None
    fallback = os.path.join(tempfile.gettempdir(), f'trajectory_ik_meshes_{os.getuid()}')
    os.makedirs(fallback, exist_ok=True)
    return fallback


def prepare_for_pybullet(urdf_xml: str, urdf_directory: Optional[str] = None,
                         cache_dir: Optional[str] = None) -> str:
    """URDF XML whose meshes PyBullet loads as they are meant (see the module notes).

    Every ``<mesh filename>`` becomes an absolute path (:func:`resolve_uri`), to the file
    itself when PyBullet reads it correctly (OBJ, binary STL) and else to an OBJ converted
    from it (:func:`convert_to_obj`, kept in ``cache_dir``). Textures are resolved too (and
    dropped if they cannot be found: they only colour the GUI). ``<gazebo>``,
    ``<transmission>`` and ``<ros2_control>`` elements are removed. Applied to its own result
    it changes nothing.

    Args:
        urdf_xml: the URDF text.
        urdf_directory: the directory of the URDF file, where relative filenames start
            (default: the current working directory).
        cache_dir: where converted meshes are kept (default: see :func:`convert_to_obj`).

    Returns:
        The URDF text for PyBullet.

    Raises:
        MeshError: one sentence, naming the mesh, its link and its package, for a package
            that is not in the ament index, a missing file or a file that cannot be
            converted; or if the text is not URDF XML.
    """
    root = ElementTree.fromstring(with_resolved_meshes(urdf_xml, urdf_directory))
    for element in [child for child in root if child.tag in IGNORED_ELEMENTS]:
        root.remove(element)
    converted: Dict[str, str] = {}
    for link in root.iter('link'):
        for role in ('visual', 'collision'):
            for mesh in link.iterfind(f'{role}/geometry/mesh'):
                path = mesh.get('filename')
                if path not in converted:
                    what = f"the {role} mesh of link '{link.get('name')}'"
                    converted[path] = (convert_to_obj(path, cache_dir, what=what)
                                       if needs_conversion(path) else path)
                mesh.set('filename', converted[path])
    for material in root.iter('material'):
        for texture in material.findall('texture'):
            try:
                texture.set('filename', resolve_uri(texture.get('filename') or '',
                                                    urdf_directory, error=MeshError))
            except MeshError:
                material.remove(texture)
    return ElementTree.tostring(root, encoding='unicode')
