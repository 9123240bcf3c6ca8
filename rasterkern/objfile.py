"""A fast reader for the simplest Wavefront OBJ files: positions and triangles only.

Many scanned and CAD meshes (the Stanford bunny, Fandisk, the Utah teapot) are OBJ files of
``v x y z`` and ``f i j k`` lines and nothing else. Reading those with numpy takes a fraction
of the time of importing trimesh (about 0.3 s here), which dominates a one-frame render of such
a file. Anything richer — texture coordinates or normals (``vt``, ``vn``, ``f a/b/c``),
polygons, negative indices, points and lines, vertex colours — is left to trimesh: then
:func:`read_simple_obj` returns None.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

# Lines that carry nothing a positions-and-triangles mesh needs (names, groups, smoothing
# groups, materials) and may be skipped.
_IGNORED = (b"#", b"o ", b"g ", b"s ", b"usemtl", b"mtllib")


def read_simple_obj(path) -> tuple[np.ndarray, np.ndarray] | None:
    """``(vertices (V, 3) float64, faces (F, 3) int64)`` of a positions-and-triangles OBJ file,
    indices 0-based, vertices that no face uses left out; None when the file holds anything else (see the module docstring) or a
    face refers to a vertex the file does not have (trimesh then reads it, or says what is
    wrong)."""
    data = Path(path).read_bytes()
    v_lines = []
    f_lines = []
    for line in data.splitlines():
        line = line.strip()
        if line.startswith(b"v "):
            v_lines.append(line[2:])
        elif line.startswith(b"f "):
            f_lines.append(line[2:])
        elif line and not line.startswith(_IGNORED):
            return None
    if not v_lines or not f_lines:
        return None
    v_tokens = b" ".join(v_lines).split()
    f_tokens = b" ".join(f_lines).split()
    if len(v_tokens) != 3 * len(v_lines) or len(f_tokens) != 3 * len(f_lines):
        return None  # vertex colours / w, or polygons
    try:
        vertices = np.array(v_tokens, dtype=np.float64).reshape(-1, 3)
        faces = np.array(f_tokens, dtype=np.int64).reshape(-1, 3) - 1
    except ValueError:  # "1/2", "-1", or not a number at all
        return None
    if faces.min() < 0 or faces.max() >= len(vertices):
        return None
    used = np.zeros(len(vertices), dtype=bool)
    used[faces.ravel()] = True
    if not used.all():
        # vertices no face uses are dropped, as trimesh drops them (they would still count in
        # the mesh's bounds, and so in the default camera's framing)
        remap = np.cumsum(used) - 1
        vertices = vertices[used]
        faces = remap[faces]
    return vertices, faces
