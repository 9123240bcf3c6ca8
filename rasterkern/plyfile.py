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
from numba import njit

class DamagedPly(ValueError):
    """A binary PLY file laid out as :func:`read_mixed_binary_ply` reads, whose faces do not
    fit in it (truncated, or a face count or length that is not one)."""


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
    trimesh. Raises :class:`DamagedPly` for a file so laid out whose faces do not fit in it."""
    data = Path(path).read_bytes()
    header = _header(data)
    if header is None:
        return None
    order, elements, offset = header
    vertex = None
    for name, count, props in elements:
        lists = [i for i, (_, kind) in enumerate(props) if isinstance(kind, tuple)]
        if not lists:
            try:
                dtype = np.dtype([(p, order + kind) for p, kind in props])
            except (ValueError, TypeError):  # (a property named twice: left to trimesh)
                return None
            if offset + dtype.itemsize * count > len(data):
                return None
            block = np.frombuffer(data, dtype, count, offset)
            offset += dtype.itemsize * count
            if name == "vertex":
                vertex = block
            continue
        if name != "face" or len(lists) != 1 or vertex is None or count == 0:
            return None
        faces = _faces(data, offset, count, props, lists[0], order)
        if faces is None:
            return None
        return _trimesh(vertex, faces)
    return None


def _faces(data: bytes, offset: int, count: int, props, at: int, order: str):
    """The triangles (T, 3) int64 of the face element of ``count`` faces at ``offset`` (fans
    of each face's list), or None if every list has the first one's length (trimesh reads the
    file right). Raises DamagedPly where the faces do not fit in the file."""
    size = lambda kinds: sum(np.dtype(k).itemsize for k in kinds)  # noqa: E731
    before = size(kind for _, kind in props[:at])
    after = size(kind for _, kind in props[at + 1:])
    count_type = np.dtype(order + props[at][1][0])
    index_type = np.dtype(order + props[at][1][1])
    left = len(data) - offset
    if count * (before + count_type.itemsize + after) > left:  # (before anything is allocated)
        raise DamagedPly(f"its {count} faces do not fit in the {left} bytes after the vertices "
                         "(truncated?)")
    buf = np.frombuffer(data, np.uint8)
    first = int(np.frombuffer(data, count_type, 1, offset + before)[0])
    if first < 0:
        raise DamagedPly(f"its first face has {first} corners")
    stride = before + count_type.itemsize + first * index_type.itemsize + after
    if count * stride <= left:
        starts = offset + before + stride * np.arange(count, dtype=np.int64)
        lengths = buf[starts[:, None] + np.arange(count_type.itemsize)].copy().view(count_type)
        if np.all(lengths == first):
            return None  # (every face as long as the first)
    starts, lengths, bad = _walk(buf, offset, count, before, count_type.itemsize,
                                 order == ">", count_type.kind == "i", index_type.itemsize, after)
    if bad >= 0:
        raise DamagedPly(f"face {bad + 1} of {count} has a negative corner count or ends past "
                         "the end of the file (truncated?)")
    tris = np.maximum(lengths - 2, 0)
    total = int(tris.sum())
    face = np.repeat(np.arange(count, dtype=np.int64), tris)
    within = np.arange(total, dtype=np.int64) - np.repeat(np.cumsum(tris) - tris, tris)
    corner = np.stack([np.zeros(total, np.int64), within + 1, within + 2], axis=1)
    where = starts[face][:, None] + corner * index_type.itemsize
    raw = buf[where[..., None] + np.arange(index_type.itemsize)]
    return raw.copy().view(index_type)[..., 0].astype(np.int64)


@njit(cache=True)
def _walk(buf, offset, count, before, count_size, big, signed, index_size, after):
    """(starts, lengths, bad): each face's first index's offset and its number of corners,
    walked face by face (each one's place depends on the lengths before it); ``bad`` the first
    face (from 0) whose length is negative or that ends past ``buf``, else -1."""
    starts = np.zeros(count, np.int64)
    lengths = np.zeros(count, np.int64)
    pos = np.int64(offset)
    end = buf.shape[0]
    for k in range(count):
        pos += before
        if pos + count_size > end:
            return starts, lengths, k
        n = np.int64(0)
        for j in range(count_size):
            byte = np.int64(buf[pos + (count_size - 1 - j if big else j)])
            n |= byte << (8 * j)
        if signed and n >= (np.int64(1) << (8 * count_size - 1)):
            return starts, lengths, k
        pos += count_size
        if pos + n * index_size > end:
            return starts, lengths, k
        starts[k] = pos
        lengths[k] = n
        pos += n * index_size + after
    return starts, lengths, -1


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
