"""The convex hull of a point cloud (a collision mesh's vertices), as outward triangles.

Collision meshes are used as their convex hulls (GJK needs convex shapes, and coal's own hull
needs Qhull, which the coal wheel is built without). The hull is built incrementally: start from
a tetrahedron of extreme points, then add the remaining points farthest first; each point that
lies outside removes the faces it sees and closes the hole with a fan of triangles to the
horizon. Run once per mesh when a model is built, so plain NumPy is enough.

Points within a relative tolerance (:data:`RELATIVE_TOLERANCE` of the cloud's size) of a face
count as on it: the hull may leave out points that far outside it. A cloud that is (nearly)
flat or a line has no volume; it is given the box of its principal extents, at least
:data:`MIN_THICKNESS` thick (a conservative stand-in for thin geometry).

Units: whatever the points are in (metres here).
"""
from __future__ import annotations

import numpy as np

from trajectory_ik.core.errors import MeshError

# Points closer than this (relative to the cloud's extent) to a face's plane count as on it.
RELATIVE_TOLERANCE = 1e-9
# A degenerate (flat) cloud becomes a box at least this thick [m].
MIN_THICKNESS = 1e-3


def convex_hull(points: np.ndarray) -> tuple:
    """The convex hull of ``points`` (N×3).

    Returns:
        ``(vertices (V×3), triangles (F×3 int))``: the hull's vertices and its faces as vertex
        indices, counter-clockwise seen from outside (normals point out).

    Raises:
        MeshError: if there are no points or they are not finite.
    """
    cloud = np.asarray(points, dtype=float).reshape(-1, 3)
    if cloud.shape[0] == 0 or not np.all(np.isfinite(cloud)):
        raise MeshError('a collision mesh has no vertices, or vertices that are not finite')
    cloud = np.unique(cloud, axis=0)
    extent = float(np.max(np.ptp(cloud, axis=0))) if cloud.shape[0] > 1 else 0.0
    tolerance = RELATIVE_TOLERANCE * max(extent, 1.0)
    start = _initial_tetrahedron(cloud, max(tolerance, 1e-6 * extent))
    if start is None:
        return _principal_box(cloud)
    faces = _tetrahedron_faces(cloud, start)
    order = np.argsort(-np.linalg.norm(cloud - cloud[list(start)].mean(axis=0), axis=1))
    for index in order:
        if index not in start:
            faces = _add_point(cloud, faces, int(index), tolerance)
    used, triangles = np.unique(np.asarray(faces), return_inverse=True)
    return cloud[used], triangles.reshape(-1, 3)


def _initial_tetrahedron(cloud: np.ndarray, tolerance: float):
    """Four affinely independent extreme points (indices), or None if the cloud is flat."""
    if cloud.shape[0] < 4:
        return None
    a = int(np.argmin(cloud[:, 0]))
    b = int(np.argmax(np.linalg.norm(cloud - cloud[a], axis=1)))
    line = cloud[b] - cloud[a]
    if np.linalg.norm(line) <= tolerance:
        return None
    line = line / np.linalg.norm(line)
    off_line = cloud - cloud[a]
    off_line = off_line - np.outer(off_line @ line, line)
    c = int(np.argmax(np.linalg.norm(off_line, axis=1)))
    if np.linalg.norm(off_line[c]) <= tolerance:
        return None
    normal = np.cross(cloud[b] - cloud[a], cloud[c] - cloud[a])
    normal /= np.linalg.norm(normal)
    heights = (cloud - cloud[a]) @ normal
    d = int(np.argmax(np.abs(heights)))
    if abs(heights[d]) <= tolerance:
        return None
    return (a, b, c, d)


def _tetrahedron_faces(cloud: np.ndarray, corners: tuple) -> list:
    """The four faces of the starting tetrahedron, each turned to face outward."""
    a, b, c, d = corners
    centre = cloud[list(corners)].mean(axis=0)
    faces = []
    for face in ((a, b, c), (a, b, d), (a, c, d), (b, c, d)):
        i, j, k = face
        normal = np.cross(cloud[j] - cloud[i], cloud[k] - cloud[i])
        faces.append(face if normal @ (cloud[i] - centre) > 0.0 else (i, k, j))
    return faces


def _add_point(cloud: np.ndarray, faces: list, index: int, tolerance: float) -> list:
    """The hull of ``faces`` with the point ``index`` added (unchanged if it lies inside)."""
    tri = np.asarray(faces)
    p0, p1, p2 = cloud[tri[:, 0]], cloud[tri[:, 1]], cloud[tri[:, 2]]
    normals = np.cross(p1 - p0, p2 - p0)
    lengths = np.linalg.norm(normals, axis=1)
    safe_lengths = np.where(lengths > 0.0, lengths, 1.0)
    heights = np.einsum('ij,ij->i', normals, cloud[index] - p0) / safe_lengths
    visible = heights > tolerance
    if not np.any(visible):
        return faces
    # The horizon: edges of seen faces whose other side is a face not seen. Each edge (u, v)
    # keeps its direction, so the new triangle (u, v, p) faces outward as the old one did.
    seen_edges = set()
    for i, j, k in tri[visible].tolist():
        seen_edges.update(((i, j), (j, k), (k, i)))
    kept = [tuple(face) for face in tri[~visible].tolist()]
    kept += [(u, v, index) for u, v in seen_edges if (v, u) not in seen_edges]
    return kept


def _principal_box(cloud: np.ndarray) -> tuple:
    """The box of the cloud's principal extents (at least MIN_THICKNESS thick), as a hull."""
    centre = cloud.mean(axis=0)
    if cloud.shape[0] > 1:
        _, _, axes = np.linalg.svd(cloud - centre)
    else:
        axes = np.eye(3)
    if np.linalg.det(axes) < 0.0:
        axes[2] = -axes[2]
    local = (cloud - centre) @ axes.T
    low, high = local.min(axis=0), local.max(axis=0)
    middle = 0.5 * (low + high)
    half = np.maximum(0.5 * (high - low), 0.5 * MIN_THICKNESS)
    signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    vertices = centre + (middle + signs * half) @ axes
    # Corner k has bits (x, y, z) = (k>>2, k>>1, k) & 1; two triangles per face, outward.
    triangles = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                          [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    return vertices, triangles
