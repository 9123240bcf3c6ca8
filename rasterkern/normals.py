"""Vertex normals: angle-weighted averages of the face normals around each vertex (trimesh's
method), optionally kept hard across edges sharper than a crease angle."""

from __future__ import annotations

import numpy as np
import trimesh


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(V, 3) unit vertex normals, each the angle-weighted mean of its faces' normals.

    Args:
        vertices: (V, 3) float positions.
        faces: (F, 3) int indices, counter-clockwise.
    A vertex used by no face gets a zero normal (the kernels never read it).
    """
    mesh = trimesh.Trimesh(vertices=vertices, faces=faces, process=False, validate=False)
    return np.asarray(mesh.vertex_normals, dtype=np.float64)


def crease_split(vertices: np.ndarray, faces: np.ndarray, crease_angle: float):
    """Split vertices along edges sharper than ``crease_angle`` (degrees) so that each smooth
    patch gets its own normals, using ``trimesh.graph.smooth_shade``.

    Returns ``(vertices (V', 3), faces (F, 3), normals (V', 3))`` with the faces in their
    original order (so face ids still refer to the input faces).
    """
    mesh = trimesh.Trimesh(vertices=vertices, faces=faces, process=False, validate=False)
    smooth = trimesh.graph.smooth_shade(mesh, angle=np.radians(crease_angle), facet_minarea=None)
    components = smooth.metadata.get("original_components")
    if components is None or len(smooth.faces) != len(faces):
        # no adjacency at all, so nothing to split: every face keeps its own corners
        return vertices, faces, vertex_normals(vertices, faces)
    order = np.concatenate([np.asarray(c, dtype=np.int64).ravel() for c in components])
    new_faces = np.empty_like(np.asarray(smooth.faces))
    new_faces[order] = smooth.faces
    new_vertices = np.asarray(smooth.vertices, dtype=np.float64)
    return new_vertices, new_faces, vertex_normals(new_vertices, new_faces)
