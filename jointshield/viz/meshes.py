"""Light meshes for the HTML export: triangle arrays read from Pinocchio's geometry, decimated.

A URDF's visual meshes (COLLADA, STL, OBJ) are often far finer than a screen needs, and
COLLADA is verbose text: embedding the files makes a page of megabytes that a browser parses
slowly. The export embeds instead the triangles Pinocchio already loaded (vertices with the
mesh scale applied), simplified by vertex clustering: vertices in one cell of a grid are
merged into their mean and triangles that collapse are dropped.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["CELLS_PER_MESH", "cluster", "mesh_key", "triangles"]

#: Grid cells along the diagonal of a mesh's bounding box used by :func:`cluster`.
CELLS_PER_MESH = 48


def triangles(geometry: Any) -> tuple[NDArray[np.float64], NDArray[np.int64]] | None:
    """The vertices ``(n, 3)`` [m] and triangles ``(m, 3)`` of a mesh geometry (a coal
    ``BVHModel``), or ``None`` for a primitive shape (box, cylinder, sphere, …).
    """
    if not (hasattr(geometry, "num_tris") and hasattr(geometry, "tri_indices") and hasattr(geometry, "vertices")):
        return None
    n = int(geometry.num_tris)
    if n == 0:
        return None
    vertices = np.asarray(geometry.vertices(), dtype=float).reshape(-1, 3)
    faces = np.empty((n, 3), dtype=np.int64)
    for k in range(n):
        tri = geometry.tri_indices(k)
        faces[k] = (tri[0], tri[1], tri[2])
    return vertices, faces


def cluster(
    vertices: NDArray[np.float64], faces: NDArray[np.int64], cells: int = CELLS_PER_MESH
) -> tuple[NDArray[np.float32], NDArray[np.uint32]]:
    """Simplify a triangle mesh by vertex clustering.

    Parameters
    ----------
    vertices:
        ``(n, 3)`` [m].
    faces:
        ``(m, 3)`` vertex indices.
    cells:
        Grid cells along the bounding box's diagonal; the cell's edge is the diagonal over
        ``cells`` (at least 0.1 mm). A finer mesh loses its detail below that size.

    Returns
    -------
    tuple
        The merged vertices ``(n', 3)`` (float32) and the surviving triangles ``(m', 3)``
        (uint32), each once, orientation kept. The inputs are not modified.
    """
    v = np.asarray(vertices, dtype=float)
    f = np.asarray(faces, dtype=np.int64)
    if v.size == 0 or f.size == 0:
        return v.astype(np.float32).reshape(-1, 3), f.astype(np.uint32).reshape(-1, 3)
    lo = v.min(axis=0)
    edge = max(float(np.linalg.norm(v.max(axis=0) - lo)) / max(int(cells), 1), 1e-4)
    keys = np.floor((v - lo) / edge).astype(np.int64)
    _, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.reshape(-1)
    counts = np.bincount(inverse, minlength=first.size).astype(float)
    merged = np.zeros((first.size, 3))
    np.add.at(merged, inverse, v)
    merged /= counts[:, None]
    g = inverse[f]
    keep = (g[:, 0] != g[:, 1]) & (g[:, 1] != g[:, 2]) & (g[:, 0] != g[:, 2])
    g = g[keep]
    if g.size:
        _, once = np.unique(np.sort(g, axis=1), axis=0, return_index=True)
        g = g[np.sort(once)]
    used, remap = np.unique(g.reshape(-1), return_inverse=True)
    return merged[used].astype(np.float32), remap.reshape(-1, 3).astype(np.uint32)


def mesh_key(geometry_object: Any) -> tuple[str, tuple[float, ...]] | None:
    """What makes two visuals the same mesh: the file and the scale (``None`` for primitives)."""
    path = str(getattr(geometry_object, "meshPath", "") or "")
    if not path or triangles(geometry_object.geometry) is None:
        return None
    return path, tuple(float(x) for x in np.asarray(geometry_object.meshScale).ravel())
