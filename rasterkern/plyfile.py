"""Binary PLY files whose faces have different numbers of corners.

A PLY face is a list of vertex indices, and its length may differ from face to face (Blender
writes quads and n-gons among triangles). trimesh's binary PLY reader takes every list to be
as long as the first one: such a file was called damaged, or — where the byte counts happened
to agree — read as other faces without a word. :func:`read_mixed_binary_ply` reads those files
(and only those: it returns None for every other file, which trimesh reads right).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
          "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4",
          "uint32": "u4", "float": "f4", "float32": "f4", "double": "f8", "float64": "f8"}


def _header(data: bytes):
    """(byte order, [(element name, count, [(property, type or (count type, index type))])],
    offset of the body) of a binary PLY file, or None for any other file or a header that
    names a type PLY does not have."""
    end = data.find(b"end_header")
    if not data.startswith(b"ply") or end < 0 or data.find(b"\n", end) < 0:
        return None
    body = data.index(b"\n", end) + 1
    order, elements = None, []
    for line in data[:body].decode("ascii", "replace").splitlines():
        words = line.split()
        if not words:
            continue
        if words[0] == "format" and len(words) > 1:
            order = {"binary_little_endian": "<", "binary_big_endian": ">"}.get(words[1])
        elif words[0] == "element" and len(words) == 3 and words[2].isdigit():
            elements.append((words[1], int(words[2]), []))
        elif words[0] == "property" and elements:
            if len(words) == 5 and words[1] == "list":
                kind = (_TYPES.get(words[2]), _TYPES.get(words[3]))
                if None in kind:
                    return None
                elements[-1][2].append((words[4], kind))
            elif len(words) == 3 and words[1] in _TYPES:
                elements[-1][2].append((words[2], _TYPES[words[1]]))
            else:
                return None
    if order is None:
        return None
    return order, elements, body


def read_mixed_binary_ply(path):
    """A ``trimesh.Trimesh`` (positions, the faces cut into fans of triangles, and the file's
    vertex normals if it has them) of a binary PLY file whose faces are lists of different
    lengths; None for any other file, or one laid out otherwise than as a fixed-size vertex
    element and a face element of one list (and fixed-size properties), which is left to
    trimesh."""
    data = Path(path).read_bytes()
    header = _header(data)
    if header is None:
        return None
    order, elements, offset = header
    vertex = None
    for name, count, props in elements:
        lists = [i for i, (_, kind) in enumerate(props) if isinstance(kind, tuple)]
        if not lists:
            dtype = np.dtype([(p, order + kind) for p, kind in props])
            if offset + dtype.itemsize * count > len(data):
                return None
            block = np.frombuffer(data, dtype, count, offset)
            offset += dtype.itemsize * count
            if name == "vertex":
                vertex = block
            continue
        if name != "face" or len(lists) != 1 or vertex is None or count == 0:
            return None
        faces = _walk_faces(data, offset, count, props, lists[0], order)
        if faces is None:
            return None
        return _trimesh(vertex, faces)
    return None


def _walk_faces(data: bytes, offset: int, count: int, props, at: int, order: str):
    """The triangles of the face element starting at ``offset`` (fans of each face's list), or
    None if every list has the first one's length (trimesh reads the file right) or the file
    ends early."""
    size = lambda kinds: sum(np.dtype(k).itemsize for k in kinds)  # noqa: E731
    before = size(kind for _, kind in props[:at])
    after = size(kind for _, kind in props[at + 1:])
    count_type = np.dtype(order + props[at][1][0])
    index_type = np.dtype(order + props[at][1][1])
    buf = np.frombuffer(data, np.uint8)

    def length(pos):
        return int(np.frombuffer(data, count_type, 1, pos)[0])

    if offset + before + count_type.itemsize > len(data):
        return None
    first = length(offset + before)
    stride = before + count_type.itemsize + first * index_type.itemsize + after
    starts = offset + before + stride * np.arange(count, dtype=np.int64)
    if starts[-1] + count_type.itemsize <= len(data):
        lengths = buf[starts[:, None] + np.arange(count_type.itemsize)].copy().view(count_type)
        if np.all(lengths == first):
            return None  # (every face as long as the first)
    triangles = []
    pos = offset
    for _ in range(count):
        pos += before
        if pos + count_type.itemsize > len(data):
            return None
        n = length(pos)
        pos += count_type.itemsize
        if n < 0 or pos + n * index_type.itemsize > len(data):
            return None
        corners = np.frombuffer(data, index_type, n, pos).astype(np.int64)
        pos += n * index_type.itemsize + after
        if n >= 3:
            fan = np.empty((n - 2, 3), np.int64)
            fan[:, 0] = corners[0]
            fan[:, 1] = corners[1:-1]
            fan[:, 2] = corners[2:]
            triangles.append(fan)
    return np.concatenate(triangles) if triangles else np.zeros((0, 3), np.int64)


def _trimesh(vertex: np.ndarray, faces: np.ndarray):
    import trimesh
    names = vertex.dtype.names
    if not all(axis in names for axis in "xyz"):
        return None
    positions = np.column_stack([vertex[a].astype(np.float64) for a in "xyz"])
    kwargs = {}
    if all(n in names for n in ("nx", "ny", "nz")):
        kwargs["vertex_normals"] = np.column_stack([vertex[n].astype(np.float64)
                                                    for n in ("nx", "ny", "nz")])
    return trimesh.Trimesh(positions, faces, process=False, **kwargs)
