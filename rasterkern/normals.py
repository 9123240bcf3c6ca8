"""Vertex normals: angle-weighted averages of the face normals around each vertex (trimesh's
method), optionally kept hard across edges sharper than a crease angle. numpy only."""

from __future__ import annotations

import numpy as np

from .scene import _unit_or_zero


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(V, 3) unit vertex normals, each the mean of its faces' unit normals weighted by the
    face's angle at that vertex (trimesh's method, in numpy: no trimesh import needed).

    Args:
        vertices: (V, 3) float positions.
        faces: (F, 3) int indices, counter-clockwise.
    A vertex used by no face gets a zero normal (the kernels never read it).
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    tri = v[f]                                   # (F, 3 corners, 3)
    face_n = _unit_or_zero(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]))
    weighted = np.zeros((len(v), 3))
    # edge k runs from corner k to corner k + 1; the corner's angle is between its outgoing
    # edge and the reversed incoming one (negating a unit vector is exact)
    edge = [_unit_or_zero(tri[:, (k + 1) % 3] - tri[:, k]) for k in range(3)]
    for k in range(3):
        e1, e2 = edge[k], -edge[(k + 2) % 3]
        angle = np.arccos(np.clip(np.einsum("ij,ij->i", e1, e2), -1.0, 1.0))
        for axis in range(3):
            weighted[:, axis] += np.bincount(f[:, k], weights=face_n[:, axis] * angle,
                                             minlength=len(v))
    return _unit_or_zero(weighted)


def crease_split(vertices: np.ndarray, faces: np.ndarray, crease_angle: float):
    """Split vertices along edges sharper than ``crease_angle`` (degrees) so that each smooth
    patch gets its own normals (trimesh's ``graph.smooth_shade``, in numpy).

    Two faces are joined when they share an edge that no third face uses and their normals are
    less than ``crease_angle`` apart (a degenerate face's zero normal counts as 90° from every
    other); a *patch* is a connected set of joined faces, and every patch gets its own copy of
    the vertices it uses. Patches touching only at a vertex or across a crease no longer share
    it.

    Returns ``(vertices (V', 3), faces (F, 3), normals (V', 3))`` with the faces in their
    original order (so face ids still refer to the input faces); the vertices are ordered by
    patch, then by original index.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    nv, nf = len(v), len(f)
    patch = _patches(v, f, np.radians(float(crease_angle)))
    corner_key = np.repeat(patch, 3) * nv + f.ravel()     # (patch, vertex) of every corner
    keys, new_index = np.unique(corner_key, return_inverse=True)
    new_faces = new_index.reshape(nf, 3).astype(f.dtype)
    new_vertices = v[keys % nv]
    return new_vertices, new_faces, vertex_normals(new_vertices, new_faces)


def _patches(v: np.ndarray, f: np.ndarray, max_angle: float) -> np.ndarray:
    """(F,) int64: for every face, the smallest face index of its patch (see crease_split)."""
    nv, nf = len(v), len(f)
    edges = np.sort(f[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)   # face k's: rows 3k..3k+2
    key = edges[:, 0] * nv + edges[:, 1]
    order = np.argsort(key, kind="stable")
    sorted_key = key[order]
    starts = np.flatnonzero(np.r_[True, sorted_key[1:] != sorted_key[:-1]])
    uses = np.diff(np.r_[starts, len(sorted_key)])
    shared = starts[uses == 2]                       # edges of exactly two faces
    fa = order[shared] // 3
    fb = order[shared + 1] // 3
    tri = v[f]
    normal = _unit_or_zero(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]))
    cos = np.clip(np.einsum("ij,ij->i", normal[fa], normal[fb]), -1.0, 1.0)
    joined = np.arccos(cos) < max_angle
    fa, fb = fa[joined], fb[joined]
    # connected components: hook the larger root of every joined pair under the smaller one,
    # then shorten every path to its root; repeat until every pair shares a root
    label = np.arange(nf, dtype=np.int64)
    while True:
        ra, rb = label[fa], label[fb]
        apart = ra != rb
        if not apart.any():
            return label
        ra, rb = ra[apart], rb[apart]
        low = np.minimum(ra, rb)
        np.minimum.at(label, np.maximum(ra, rb), low)
        while True:
            up = label[label]
            if np.array_equal(up, label):
                break
            label = up
