"""A fast reader for the simplest Wavefront OBJ files: positions and triangles only.

Many scanned and CAD meshes (the Stanford bunny, Fandisk, the Utah teapot) are OBJ files of
``v x y z`` and ``f i j k`` lines and nothing else. Reading those with numpy takes a fraction
of the time of importing trimesh (about 0.3 s here), which dominates a one-frame render of such
a file. Anything richer — texture coordinates or normals (``vt``, ``vn``, ``f a/b/c``),
polygons, points and lines, vertex colours — is left to trimesh: then :func:`read_simple_obj`
returns None. Relative (negative) indices are made absolute first, here, for either reader
(:func:`absolute_indices`).
"""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import numpy as np

# What OBJ allows and trimesh misreads (see plain_lines): indentation, and a comment after a
# line's data.
_INDENT = re.compile(rb"^[ \t\r\f\v]+", re.M)
_END_COMMENT = re.compile(rb"^((?:v|vt|vn|vp|f|l|p) [^#\n]*)#[^\n]*", re.M)
# An index 0 on an "f" line (of a vertex, texture coordinate or normal): OBJ counts from 1, and
# trimesh reads 0 as an index all the same (the face then names some other vertex).
_ZERO_INDEX = re.compile(rb"^[ \t]*f[ \t](?:[^\n]*?[ \t/])?0(?=[ \t/\r\n]|\Z)", re.M)


def _refuse_zero_index(is_zero: np.ndarray) -> None:
    """Raise ValueError naming the first face (counted from 1) whose ``is_zero`` row holds a
    True: it has the index 0."""
    if is_zero.any():
        face = int(np.argwhere(is_zero.any(axis=1))[0, 0]) + 1
        raise ValueError(f"face {face} has the index 0 (OBJ indices count from 1)")


def _refuse_zero_index_line(data: bytes) -> None:
    """Raise ValueError naming the first line whose face holds the index 0 (for a file left
    to trimesh, which would read it as a vertex)."""
    match = _ZERO_INDEX.search(data)
    if match:
        line = data.count(b"\n", 0, match.start()) + 1
        raise ValueError(f"line {line}: a face has the index 0 (OBJ indices count from 1)")


def read_simple_obj(path) -> tuple[np.ndarray, np.ndarray] | None:
    """``(vertices (V, 3) float64, faces (F, 3) int64)`` of a positions-and-triangles OBJ file,
    indices 0-based, vertices that no face uses left out; None when the file holds anything
    else (see the module docstring) or a face refers to a vertex the file does not have
    (trimesh then reads it, or says what is wrong). Raises ValueError for a face with the
    index 0, in any OBJ file (OBJ counts from 1).

    The lines are sorted by their first two bytes with numpy and their numbers parsed by
    numpy, all in C (a Python loop over the bunny's lines took half of its 0.12 s); a file
    with indented lines is sorted once its indentation is taken out (:func:`plain_lines`)."""
    data = without_bom(Path(path).read_bytes())
    mesh = _read_simple(data)
    if mesh is None:  # (left to trimesh: its faces are checked here, from the bytes read)
        data = plain_lines(data)
        _refuse_zero_index_line(data)
        absolute = absolute_indices(data)
        if absolute is not None:  # a negative index: made absolute, the file may be simple
            mesh = _read_simple(absolute)
    return mesh


def without_bom(data: bytes) -> bytes:
    """``data`` without the UTF-8 byte-order mark some editors write first (``data`` itself
    if it has none)."""
    return data[3:] if data.startswith(b"\xef\xbb\xbf") else data


def plain_lines(data: bytes) -> bytes:
    """``data`` with what OBJ allows but trimesh misreads written plainly: tabs as spaces, no
    indentation, and no comment after a line's data (``f 1 2 3  # a note``); ``data`` itself
    if it holds none of these. trimesh takes a keyword only at the start of a line and followed
    by a space: it left out indented lines and ``v<tab>`` lines without a word (the faces after
    such a vertex then named other vertices), and refused a comment after a face."""
    out = data.replace(b"\t", b" ") if b"\t" in data else data
    buf = np.frombuffer(out, np.uint8)
    if len(buf) and np.isin(buf[_line_starts(buf)], _WHITESPACE).any():
        out = _INDENT.sub(b"", out)
        buf = np.frombuffer(out, np.uint8)
    hashes = np.flatnonzero(buf == ord("#"))
    if len(hashes) and not np.all(buf[np.maximum(hashes - 1, 0)][hashes > 0] == ord("\n")):
        out = _END_COMMENT.sub(rb"\1", out)  # (a "#" that does not start a line)
    return out


def _line_starts(buf: np.ndarray) -> np.ndarray:
    """The offsets of the lines' first bytes in the file ``buf`` (uint8, not empty)."""
    starts = np.concatenate(([0], np.flatnonzero(buf == ord("\n")) + 1))
    return starts[starts < len(buf)]


def without_texture(data: bytes) -> bytes:
    """The OBJ file ``data`` without its faces' texture coordinates (``f 1/4/2`` becomes
    ``f 1//2``, ``f 1/4`` ``f 1``) and without material lines; ``data`` itself if it has
    neither. rasterkern reads neither, and for trimesh they change the mesh: it copies a
    vertex wherever its texture coordinates differ (so the normals computed at it crease along
    UV seams, and joining the copies again by position joins vertices the file kept apart: a
    hard edge), and it splits the faces into one mesh per material (a crease along each
    material boundary). Relative indices must be made absolute first."""
    out = _MATERIAL_LINE.sub(b"", data) if b"mtl" in data else data
    if b"/" in out:  # (only face, line and comment lines hold one once the material lines go)
        out = _CORNER_UV_NORMAL.sub(b"//", out)
        out = _CORNER_UV.sub(b"", out)
    return out


_MATERIAL_LINE = re.compile(rb"^(?:usemtl|mtllib)\b[^\n]*", re.M)
_CORNER_UV_NORMAL = re.compile(rb"/\d+/")                  # v/vt/vn: v//vn
_CORNER_UV = re.compile(rb"/(?<=\d/)\d+(?=\s|\Z)")         # v/vt: v (a "/" first: fast)


def absolute_indices(data: bytes) -> bytes | None:
    """The OBJ file ``data`` with its relative indices made absolute, or None if it has none.

    A negative index counts back from the latest vertex (texture coordinate, normal) written
    *before its line*: -1 on a face after the first 8 vertices is vertex 8, even when more
    follow (a file of several objects, each written after its own vertices). trimesh counts
    back from the end of the file instead, and reads such a file as other faces. Raises
    ValueError for one that reaches back before the first."""
    if not _RELATIVE.search(data):
        return None
    written = {b"v": 0, b"vt": 0, b"vn": 0}
    kinds = (b"v", b"vt", b"vn")
    lines = data.split(b"\n")
    for number, line in enumerate(lines):
        words = line.split()
        if not words:
            continue
        if words[0] in written:
            written[words[0]] += 1
        elif words[0] in (b"f", b"l", b"p") and b"-" in line:
            for w, word in enumerate(words[1:], start=1):
                parts = word.split(b"/")
                for k, part in enumerate(parts[:3]):
                    if part.startswith(b"-") and part[1:].isdigit():
                        index = written[kinds[k]] + int(part) + 1
                        if index < 1:
                            raise ValueError(
                                f"line {number + 1}: the relative index {part.decode()} reaches "
                                f"back before the first {_KIND_NAMES[k]} (only "
                                f"{written[kinds[k]]} written before it)")
                        parts[k] = b"%d" % index
                words[w] = b"/".join(parts)
            lines[number] = b" ".join(words)
    return b"\n".join(lines)


# A face, line or point line with a minus sign: a relative index (see absolute_indices).
_RELATIVE = re.compile(rb"^[ \t]*[flp][ \t][^\n]*-", re.M)
_KIND_NAMES = ("vertex", "texture coordinate", "normal")


def _read_simple(data: bytes) -> tuple[np.ndarray, np.ndarray] | None:
    """:func:`read_simple_obj` of the file's bytes, before the check of a file it leaves to
    trimesh."""
    lines = _classify_lines(data)
    if lines is None:  # (indented lines: sorted once they are not)
        lines = _classify_lines(plain_lines(data))
    if not lines:
        return None
    v_text, n_v, f_text, n_f = lines
    # three numbers a line (vertex colours or w, and polygons, give another count)
    vertices = _numbers(v_text, np.float64, 3 * n_v)
    faces = _numbers(f_text, np.int64, 3 * n_f)
    if vertices is None or faces is None:
        return None  # vertex colours / w, polygons, "1/2", or not a number at all
    if not (_three_a_line(v_text, n_v) and _three_a_line(f_text, n_f)):
        return None  # the right count in all, but not on every line (a quad and a 2-index line)
    vertices = vertices.reshape(-1, 3)
    faces = faces.reshape(-1, 3)
    _refuse_zero_index(faces == 0)
    faces = faces - 1
    if faces.min() < 0 or faces.max() >= len(vertices):
        return None  # an index past the end (trimesh then says so)
    used = np.zeros(len(vertices), dtype=bool)
    used[faces.ravel()] = True
    if not used.all():
        # vertices no face uses are dropped, as trimesh drops them (they would still count in
        # the mesh's bounds, and so in the default camera's framing)
        remap = np.cumsum(used) - 1
        vertices = vertices[used]
        faces = remap[faces]
    return vertices, faces


_SPACE = 32
_WHITESPACE = np.frombuffer(b" \t\r\f\v", np.uint8)
_NAMING = np.frombuffer(b"ogs", np.uint8)  # the first bytes of "o ", "g " and "s " lines


def _classify_lines(data: bytes):
    """(the "v" lines' numbers, how many "v" lines, the "f" lines' numbers, how many "f"
    lines): the file's lines of each keyword, one after another, the keyword blanked out;
    False if a line is of another kind or there are no "v" or no "f" lines; None if a line
    starts with whitespace (not sorted here)."""
    buf = np.frombuffer(data, np.uint8)
    n = len(buf)
    if n == 0:
        return False
    starts = _line_starts(buf)
    ends = np.concatenate((starts[1:], [n]))
    first = buf[starts]
    second = np.where(starts + 1 < n, buf[np.minimum(starts + 1, n - 1)], ord("\n"))
    if np.isin(first, _WHITESPACE).any():
        return None
    space = second == _SPACE
    is_v = (first == ord("v")) & space
    is_f = (first == ord("f")) & space
    blank = (first == ord("\n")) | ((first == ord("\r")) & (second == ord("\n")))
    skipped = blank | (first == ord("#")) | (np.isin(first, _NAMING) & space)
    other = ~(is_v | is_f | skipped)
    for i in np.flatnonzero(other):  # (few: material lines)
        if not data[starts[i]:ends[i]].startswith((b"usemtl", b"mtllib")):
            return False
    if not is_v.any() or not is_f.any():
        return False
    lengths = ends - starts
    out = []
    for keep in (is_v, is_f):
        text = buf[np.repeat(keep, lengths)]          # those lines, one after another
        kept = lengths[keep]
        text[np.cumsum(kept) - kept] = _SPACE         # their keywords
        out.append(text.tobytes())
    return out[0], int(is_v.sum()), out[1], int(is_f.sum())


def _three_a_line(text: bytes, lines: int) -> bool:
    """True if each of the ``lines`` lines of ``text`` (those of one keyword, ended by newlines
    but perhaps the last), which hold ``3 * lines`` words in all, holds three:
    line k's third word lies before its newline and word 3k + 3 after it."""
    buf = np.frombuffer(text, np.uint8)
    word = buf > _SPACE                         # (whitespace is at most b" ")
    begins = word.copy()
    begins[1:] &= ~word[:-1]
    first = np.flatnonzero(begins)             # each word's first byte
    newline = np.flatnonzero(buf == ord("\n"))
    if len(first) != 3 * lines or len(newline) > lines:
        return False
    m = len(newline)
    return bool(np.all(first[2::3][:m] < newline) and np.all(first[3::3] > newline[:lines - 1]))


def _numbers(text: bytes, dtype, count: int):
    """The ``count`` whitespace-separated numbers of ``text`` as ``dtype``, or None if it holds
    anything else or another count."""
    with warnings.catch_warnings():
        # (numpy warns, and stops, at the first word that is not a number)
        warnings.simplefilter("error")
        try:
            values = np.fromstring(text, dtype=dtype, sep=" ")
        except (ValueError, DeprecationWarning):
            return None
    return values if len(values) == count else None
