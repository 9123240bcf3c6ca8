"""The fast OBJ reader and the numpy vertex normals, against trimesh (the independent reader and
normal computation they replace on the simple files); what OBJ and binary PLY files allow that
trimesh alone misreads, against plain copies of the same files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from rasterkern.normals import vertex_normals
from rasterkern.objfile import read_simple_obj

MESH_DIR = Path(__file__).resolve().parents[2] / "shared" / "meshes"
SIMPLE = ("stanford-bunny", "fandisk", "teapot", "cow")


def _trimesh(path):
    return trimesh.load(str(path), process=False, force="mesh")


@pytest.mark.parametrize("name", SIMPLE)
def test_simple_obj_files_read_as_trimesh_reads_them(name):
    path = MESH_DIR / f"{name}.obj"
    if not path.is_file():
        pytest.skip(f"{path} not present")
    got = read_simple_obj(path)
    assert got is not None, "a positions-and-triangles file"
    v, f = got
    ref = _trimesh(path)
    np.testing.assert_array_equal(v, np.asarray(ref.vertices))
    np.testing.assert_array_equal(f, np.asarray(ref.faces))


@pytest.mark.parametrize("name", SIMPLE + ("spot",))
def test_vertex_normals_match_trimesh(name):
    path = MESH_DIR / f"{name}.obj"
    if not path.is_file():
        pytest.skip(f"{path} not present")
    ref = _trimesh(path)
    n = vertex_normals(ref.vertices, ref.faces)
    np.testing.assert_allclose(n, np.asarray(ref.vertex_normals), rtol=0, atol=1e-12)


def test_richer_files_are_left_to_trimesh(tmp_path):
    cases = {
        "uv": "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1/1 2/1 3/1\n",
        "normals": "v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nf 1//1 2//1 3//1\n",
        "quad": "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\n",
        "colours": "v 0 0 0 1 0 0\nv 1 0 0 1 0 0\nv 0 1 0 1 0 0\nf 1 2 3\n",
        "line": "v 0 0 0\nv 1 0 0\nl 1 2\n",
        "out_of_range": "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n",
        "no_faces": "v 0 0 0\nv 1 0 0\n",
        "not_a_number": "v 0 0 zero\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",
    }
    for name, text in cases.items():
        path = tmp_path / f"{name}.obj"
        path.write_text(text)
        assert read_simple_obj(path) is None, name


def test_an_index_0_is_refused(tmp_path):
    """OBJ counts from 1: a face with the index 0 is an error (trimesh would read it as a
    vertex), in the simple files read here and in those left to trimesh alike."""
    path = tmp_path / "zero.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\nf 0 1 2\n")
    with pytest.raises(ValueError, match="face 2 has the index 0"):
        read_simple_obj(path)
    for text, line in [("vn 0 0 1\nf 1//1 2//1 3//0\n", 5), ("vt 0 0\nf 1/1 2/0 3/1\n", 5),
                       ("vn 0 0 1\nf 1//1 2//1 3//1\nf 0//1 2//1 3//1\n", 6)]:
        path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n" + text)
        with pytest.raises(ValueError, match=f"line {line}: a face has the index 0"):
            read_simple_obj(path)
    for text in ["vn 0 0 1\nf 1//1 2//1 3//1\n", "v 0 0 10\nf 1 2 3 4\n",
                 "vt 0.0 0\nf 1/1 2/1 3/1\n"]:
        path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n" + text)
        assert read_simple_obj(path) is None  # (left to trimesh, and no error)


def test_comments_groups_and_unused_vertices(tmp_path):
    path = tmp_path / "m.obj"
    path.write_text("# made by hand\nmtllib m.mtl\no thing\ng part\ns 1\nusemtl red\n"
                    "v 9 9 9\nv 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\n\n"
                    "f 2 3 4\nf 2 4 5\n")
    v, f = read_simple_obj(path)
    # the unused first vertex is dropped and the faces renumbered, as trimesh does
    np.testing.assert_array_equal(v, [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    np.testing.assert_array_equal(f, [[0, 1, 2], [0, 2, 3]])
    ref = _trimesh(path)
    np.testing.assert_array_equal(v[f], np.asarray(ref.vertices)[np.asarray(ref.faces)])


def test_line_endings_indentation_and_material_lines_read_alike(tmp_path):
    """The same mesh with LF or CRLF line endings, without a final newline, with indented and
    whitespace-only lines (read by the regular-expression path) and with material lines: the
    same arrays; those trimesh reads where trimesh reads the file (it takes no indented
    lines)."""
    body = ["v 0 0 0", "v 1 0 0", "v 0 1 0", "v 0 0 1.5e-1", "f 1 2 3", "f 1 3 4"]
    variants = {
        "lf": "\n".join(body) + "\n",
        "crlf": "\r\n".join(body) + "\r\n",
        "no_final_newline": "\n".join(body),
        "indented": "\n".join("  " + line for line in body) + "\n",
        "blank_with_spaces": "\n".join(body[:4]) + "\n   \n\t\n" + "\n".join(body[4:]) + "\n",
        "materials": "mtllib m.mtl\n" + "\n".join(body[:4]) + "\nusemtl red\n" + "\n".join(body[4:]),
    }
    want_v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 0.15]])
    want_f = np.array([[0, 1, 2], [0, 2, 3]])
    for name, text in variants.items():
        path = tmp_path / f"{name}.obj"
        path.write_bytes(text.encode())
        got = read_simple_obj(path)
        assert got is not None, name
        np.testing.assert_array_equal(got[0], want_v, err_msg=name)
        np.testing.assert_array_equal(got[1], want_f, err_msg=name)
        if name not in ("indented", "blank_with_spaces"):
            ref = _trimesh(path)
            np.testing.assert_array_equal(got[0][got[1]],
                                          np.asarray(ref.vertices)[np.asarray(ref.faces)],
                                          err_msg=name)


def test_lines_of_other_kinds_are_left_to_trimesh(tmp_path):
    base = "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"
    for name, extra in {"unknown_u": "u 1\n", "tab_after_v": "v\t0 0 1\n", "bare_g": "g\n",
                        "vt_indented": "  vt 0 0\n", "point": "p 1\n",
                        "old_mac_endings": None}.items():
        text = base.replace("\n", "\r") if extra is None else base + extra
        path = tmp_path / f"{name}.obj"
        path.write_bytes(text.encode())
        assert read_simple_obj(path) is None, name


# two triangles, each written after its own three vertices; "{a}" is a face corner's suffix
_TWO_OBJECTS = ("v 0 0 0\nv 1 0 0\nv 0 1 0\n{vt}f {r1}{a} {r2}{b} {r3}{c}\n"
                "v 5 5 5\nv 6 5 5\nv 5 6 5\n{vt}f {s1}{a} {s2}{b} {s3}{c}\n")


@pytest.mark.parametrize("with_uv", [False, True])
def test_relative_indices_count_back_from_the_line_they_are_on(tmp_path, with_uv):
    """OBJ's -1 is the latest vertex written before the face: in a file of several objects
    each after its own vertices, not the file's last vertex (which trimesh takes it for)."""
    from rasterkern.scenefile import load_with_trimesh
    corner = dict(vt="vt 0 0\n" if with_uv else "", a="/-1" if with_uv else "",
                  b="/-1" if with_uv else "", c="/-1" if with_uv else "")
    relative = tmp_path / "relative.obj"
    relative.write_text(_TWO_OBJECTS.format(r1=-3, r2=-2, r3=-1, s1=-3, s2=-2, s3=-1, **corner))
    absolute = tmp_path / "absolute.obj"
    corner.update(a="/1" if with_uv else "", b="/1" if with_uv else "", c="/1" if with_uv else "")
    absolute.write_text(_TWO_OBJECTS.format(r1=1, r2=2, r3=3, s1=4, s2=5, s3=6, **corner)
                        .replace("f 4/1 5/1 6/1", "f 4/2 5/2 6/2"))
    expected = np.array([[0, 1, 2], [3, 4, 5]])
    fast = read_simple_obj(relative)
    if with_uv:
        assert fast is None                      # (texture coordinates: left to trimesh)
    else:
        np.testing.assert_array_equal(fast[1], expected)
        np.testing.assert_array_equal(fast[0], read_simple_obj(absolute)[0])
    for path in (relative, absolute):
        loaded = load_with_trimesh(path)
        tri = np.asarray(loaded.vertices)[np.asarray(loaded.faces)]
        np.testing.assert_array_equal(tri[:, 0], [[0, 0, 0], [5, 5, 5]])
        np.testing.assert_array_equal(tri[:, 2], [[0, 1, 0], [5, 6, 5]])


def test_a_relative_index_before_the_first_vertex_is_refused(tmp_path):
    path = tmp_path / "before.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nf -1 -2 -3\nv 0 1 0\n")
    with pytest.raises(ValueError, match=r"line 3: the relative index -3 reaches back before the "
                                         r"first vertex \(only 2 written before it\)"):
        read_simple_obj(path)


@pytest.mark.parametrize("lines", [
    ["f 1 2 3 4", "f 5 6"],                  # a quad, then a face of two indices
    ["f 1 2 3 4 5 6", "f "],                 # a hexagon, then an empty face
    ["f 1 2", "f 3 4 5 6"],
])
def test_faces_of_other_sizes_are_not_recut_into_triangles(tmp_path, lines):
    """The fast reader counts three indices on every face line, not three a line on average."""
    path = tmp_path / "mixed.obj"
    path.write_text("".join(f"v {i} {i * i} 0\n" for i in range(6)) + "\n".join(lines) + "\n")
    assert read_simple_obj(path) is None


def test_vertices_of_other_sizes_are_not_recut(tmp_path):
    path = tmp_path / "mixed.obj"
    path.write_text("v 0 0 0 1\nv 1 0\nv 0 1 0\nf 1 2 3\n")
    assert read_simple_obj(path) is None
    path.write_text("  v 0 0 0 1\n  v 1 0\n  v 0 1 0\n  f 1 2 3\n")   # (the indented reader)
    assert read_simple_obj(path) is None
    path.write_text("  v 0 0 0\n  v 1 0 0\n  v 0 1 0\n  f 1 2 3")
    np.testing.assert_array_equal(read_simple_obj(path)[1], [[0, 1, 2]])


@pytest.mark.parametrize("uv", [False, True])
def test_a_byte_order_mark_is_not_a_line(tmp_path, uv):
    """Some editors write a UTF-8 byte-order mark first: the first vertex is still read
    (trimesh dropped its line, and a face then named a vertex the file did not have)."""
    from rasterkern.scenefile import load_with_trimesh
    text = "v 0 0 0\nv 1 0 0\nv 0 1 0\n" + ("vt 0 0\nf 1/1 2/1 3/1\n" if uv else "f 1 2 3\n")
    (tmp_path / "plain.obj").write_text(text)
    (tmp_path / "marked.obj").write_bytes(b"\xef\xbb\xbf" + text.encode())
    if not uv:
        np.testing.assert_array_equal(read_simple_obj(tmp_path / "marked.obj")[0],
                                      read_simple_obj(tmp_path / "plain.obj")[0])
    for name in ("plain.obj", "marked.obj"):
        loaded = load_with_trimesh(tmp_path / name)
        np.testing.assert_array_equal(np.asarray(loaded.vertices)[np.asarray(loaded.faces)][0],
                                      [[0, 0, 0], [1, 0, 0], [0, 1, 0]])


# a unit cube of quads (so that the file is left to trimesh), with texture coordinates
_CUBE_V = ["v 0 0 0", "v 1 0 0", "v 1 1 0", "v 0 1 0", "v 0 0 1", "v 1 0 1", "v 1 1 1", "v 0 1 1"]
_CUBE_F = ["f 1 4 3 2", "f 5 6 7 8", "f 1 2 6 5", "f 2 3 7 6", "f 3 4 8 7", "f 4 1 5 8"]


def _triangles(path):
    """The file's triangles' corner positions, read the way a render reads it: each triangle
    turned (its winding kept) to start at its least corner, and the triangles sorted."""
    from rasterkern.scenefile import load_with_trimesh
    loaded = load_with_trimesh(path)
    tri = np.asarray(loaded.vertices)[np.asarray(loaded.faces)]
    for t in range(len(tri)):
        least = min(range(3), key=lambda k: tuple(tri[t, k]))
        tri[t] = np.roll(tri[t], -least, axis=0)
    return tri[np.lexsort(tri.reshape(len(tri), -1).T[::-1])]


@pytest.mark.parametrize("variant", ["indented", "tabs", "comments", "relative_with_comments"])
def test_what_obj_allows_and_trimesh_misread_is_read_as_the_plain_file(tmp_path, variant):
    """Indented lines, a tab after a keyword and a comment after a line's data are OBJ; trimesh
    left indented and "v<tab>" lines out without a word (the faces then named other vertices)
    and refused the comments; a relative index or a 0 in a comment was taken for one."""
    plain = tmp_path / "plain.obj"
    plain.write_text("\n".join(_CUBE_V + _CUBE_F) + "\n")
    lines = _CUBE_V + _CUBE_F
    if variant == "indented":
        lines = [("  " if i % 2 else "\t ") + line for i, line in enumerate(lines)]
    elif variant == "tabs":
        lines = [line.replace(" ", "\t", 1) if i % 3 == 0 else line for i, line in enumerate(lines)]
    elif variant == "comments":
        lines = [line + "  # was 0, -5" for line in lines]
    else:  # every face written as relative indices, after all eight vertices
        lines = _CUBE_V + [" ".join(["f"] + [str(int(i) - 9) for i in line.split()[1:]])
                           + " # was -12" for line in _CUBE_F]
    odd = tmp_path / f"{variant}.obj"
    odd.write_text("\n".join(lines) + "\n")
    assert read_simple_obj(odd) is None            # (quads: left to trimesh)
    np.testing.assert_array_equal(_triangles(odd), _triangles(plain))
    assert len(_triangles(plain)) == 12


def test_an_indented_simple_file_is_read_by_the_fast_reader(tmp_path):
    path = tmp_path / "indented.obj"
    path.write_text("\n".join("\t  " + line for line in
                              ["v 0 0 0", "v 1 0 0", "v 0 1 0", "# note", "f 1 2 3"]) + "\n")
    v, f = read_simple_obj(path)
    np.testing.assert_array_equal(v, [[0, 0, 0], [1, 0, 0], [0, 1, 0]])
    np.testing.assert_array_equal(f, [[0, 1, 2]])


def _loaded_normals(path):
    """(positions, normals) of every face corner of the file's meshes, as a render loads them."""
    from rasterkern import scenefile
    parts = scenefile._load_meshes(scenefile._Context(str(path), path.parent), path, "mesh", None)
    pos = np.concatenate([m.vertices[m.faces].reshape(-1, 3) for m, _, _ in parts])
    nor = np.concatenate([m.normals[m.faces].reshape(-1, 3) for m, _, _ in parts])
    order = np.lexsort(np.column_stack([pos, nor]).T[::-1])
    return pos[order], nor[order], len(parts)


def test_texture_coordinates_and_materials_change_no_normal(tmp_path):
    """Texture coordinates and materials, which rasterkern does not read, changed the normals:
    trimesh copies a vertex at each UV seam, and joining the copies by position also joined
    the vertices a hard-edged file kept apart; it splits the faces by material, creasing the
    surface along each boundary. A cube of four vertices a side (hard edges) and a sphere of
    two materials load with the normals of the same files without either."""
    box = trimesh.creation.box()
    tri = box.vertices[box.faces]
    side = [tuple(n) for n in np.round(box.face_normals, 6)]   # the side each face lies on
    v_lines, uv_faces, plain_faces, index = [], [], [], {}
    for f, t in enumerate(tri):
        corner = []
        for p in t:
            key = (side[f], tuple(p))
            if key not in index:
                index[key] = len(index) + 1
                v_lines.append("v %g %g %g" % tuple(p))
            corner.append(index[key])
        plain_faces.append("f %d %d %d" % tuple(corner))
        uv_faces.append("f " + " ".join(f"{c}/{c}" for c in corner))
    vt_lines = [f"vt {0.1 * i:g} {0.05 * i:g}" for i in range(len(v_lines))]
    (tmp_path / "hard.obj").write_text("\n".join(v_lines + plain_faces) + "\n")
    (tmp_path / "hard_uv.obj").write_text("\n".join(["mtllib none.mtl"] + v_lines + vt_lines
                                                    + uv_faces) + "\n")
    sphere = trimesh.creation.icosphere(2)
    sv = ["v %.9g %.9g %.9g" % tuple(p) for p in sphere.vertices]
    sf = ["f %d/1 %d/1 %d/1" % tuple(f + 1) for f in sphere.faces]
    half = len(sf) // 2
    (tmp_path / "one.obj").write_text("\n".join(sv + ["vt 0 0"] + sf) + "\n")
    (tmp_path / "two.obj").write_text("\n".join(sv + ["vt 0 0", "usemtl a"] + sf[:half]
                                                + ["usemtl b"] + sf[half:]) + "\n")
    for plain, other in (("hard", "hard_uv"), ("one", "two")):
        p_pos, p_nor, _ = _loaded_normals(tmp_path / f"{plain}.obj")
        o_pos, o_nor, parts = _loaded_normals(tmp_path / f"{other}.obj")
        assert parts == 1
        np.testing.assert_array_equal(o_pos, p_pos)
        np.testing.assert_allclose(o_nor, p_nor, atol=1e-6, err_msg=other)
    hard = _loaded_normals(tmp_path / "hard.obj")[1]
    assert np.all(np.isclose(np.abs(hard).max(axis=1), 1.0))   # (the cube's sides: flat)


def _ply(path, vertices, faces, binary, order="<", face_flag=False, normals=None):
    """Write a PLY file of ``vertices`` (V, 3) and ``faces`` (lists of any length), with a
    uchar after each face's list when ``face_flag``, and vertex normals if given."""
    import struct
    fmt = {"<": "binary_little_endian", ">": "binary_big_endian"}[order] if binary else "ascii"
    props = "property float x\nproperty float y\nproperty float z\n"
    if normals is not None:
        props += "property float nx\nproperty float ny\nproperty float nz\n"
    header = (f"ply\nformat {fmt} 1.0\nelement vertex {len(vertices)}\n{props}"
              f"element face {len(faces)}\nproperty list uchar int vertex_indices\n"
              + ("property uchar flag\n" if face_flag else "") + "end_header\n").encode()
    rows = vertices if normals is None else np.hstack([vertices, normals])
    if binary:
        body = np.asarray(rows, np.dtype(order + "f4")).tobytes()
        body += b"".join(struct.pack(f"{order}B{len(f)}i" + ("B" if face_flag else ""), len(f), *f,
                                     *((7,) if face_flag else ())) for f in faces)
    else:
        body = "".join(" ".join(f"{x:.9g}" for x in r) + "\n" for r in rows).encode()
        body += "".join(" ".join(map(str, [len(f), *f, *((7,) if face_flag else ())])) + "\n"
                        for f in faces).encode()
    path.write_bytes(header + body)


@pytest.mark.parametrize("order", ["<", ">"])
@pytest.mark.parametrize("face_flag", [False, True])
@pytest.mark.parametrize("faces", [
    [[5, 6, 7, 8], [9, 10, 11], [0, 1, 2, 3, 4]],       # 4 + 3 + 5 = 3·4 lists: read as others
    [[9, 10, 11], [5, 6, 7, 8], [0, 1, 2, 3, 4]],       # (called damaged)
], ids=["same_bytes", "other_bytes"])
def test_binary_ply_faces_of_different_lengths(tmp_path, order, face_flag, faces):
    """trimesh's binary PLY reader takes every face to have the first one's length: such a file
    was read as other faces without a word, or called damaged. It is read as its text copy."""
    from rasterkern.scenefile import load_with_trimesh
    vertices = np.array([[4, 0, 0], [5, 0, 0], [5.3, 0.8, 0], [4.5, 1.4, 0], [3.7, 0.8, 0],
                         [0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [2, 0, 0], [3, 0, 0],
                         [2.5, 1, 0]])
    normals = np.tile([0.0, 0.0, 1.0], (len(vertices), 1))
    _ply(tmp_path / "text.ply", vertices, faces, False, face_flag=face_flag)
    _ply(tmp_path / "binary.ply", vertices, faces, True, order, face_flag=face_flag)
    _ply(tmp_path / "normals.ply", vertices, faces, True, order, face_flag, normals=normals)
    want = _triangles(tmp_path / "text.ply")
    assert len(want) == 1 + 2 + 3
    np.testing.assert_array_equal(_triangles(tmp_path / "binary.ply"), want)
    held = load_with_trimesh(tmp_path / "normals.ply")
    np.testing.assert_array_equal(_triangles(tmp_path / "normals.ply"), want)
    assert "vertex_normals" in held._cache
    np.testing.assert_array_equal(held.vertex_normals, normals)


def test_binary_ply_faces_of_one_length_are_left_to_trimesh(tmp_path):
    from rasterkern.plyfile import read_mixed_binary_ply
    box = trimesh.creation.box()
    _ply(tmp_path / "box.ply", box.vertices, box.faces.tolist(), True)
    assert read_mixed_binary_ply(tmp_path / "box.ply") is None
    _ply(tmp_path / "box_text.ply", box.vertices, box.faces.tolist(), False)
    assert read_mixed_binary_ply(tmp_path / "box_text.ply") is None
    np.testing.assert_array_equal(_triangles(tmp_path / "box.ply"), _triangles(tmp_path / "box_text.ply"))


def _mixed_ply_bytes(faces, count=None, count_type="B", declared=None, lead=False):
    """A binary PLY of three vertices and ``faces`` (corner lists), the face element declared
    with ``declared`` faces (default: as many as given), its lists' lengths of struct type
    ``count_type``, and a uchar before each list when ``lead``."""
    import struct
    ptype = {"B": "uchar", "i": "int", "H": "ushort"}[count_type]
    header = ("ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\n"
              "property float y\nproperty float z\n"
              f"element face {len(faces) if declared is None else declared}\n"
              + ("property uchar tag\n" if lead else "")
              + f"property list {ptype} uint vertex_indices\nend_header\n").encode()
    body = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], "<f4").tobytes()
    for f in faces:
        n = len(f) if count is None else count
        body += (b"\x07" if lead else b"") + struct.pack(f"<{count_type}{len(f)}I", n, *f)
    return header + body


def test_binary_ply_with_a_property_before_the_face_list(tmp_path):
    faces = [[0, 1, 2], [0, 1, 2, 0], [2, 1, 0]]
    (tmp_path / "lead.ply").write_bytes(_mixed_ply_bytes(faces, lead=True))
    (tmp_path / "plain.ply").write_bytes(_mixed_ply_bytes(faces))
    lead = _triangles(tmp_path / "lead.ply")
    assert len(lead) == 1 + 2 + 1
    np.testing.assert_array_equal(lead, _triangles(tmp_path / "plain.ply"))


@pytest.mark.parametrize("what,data,words", [
    # a 200-byte file that says it holds 3e9 faces: refused before anything is allocated
    ("huge count", _mixed_ply_bytes([[0, 1, 2], [0, 1, 2, 0]], declared=3_000_000_000),
     "faces do not fit"),
    ("negative length", _mixed_ply_bytes([[0, 1, 2]], count=-1_000_000, count_type="i"),
     "-1000000 corners"),
    ("truncated", _mixed_ply_bytes([[0, 1, 2], [0, 1, 2, 0], [2, 1, 0]])[:-3],
     "face 3 of 3"),
])
def test_a_damaged_binary_ply_is_named_so(tmp_path, what, data, words):
    """(a damaged file of mixed face lengths was a MemoryError, an IndexError, or read by
    trimesh as other faces)"""
    from rasterkern.scenefile import load_with_trimesh
    path = tmp_path / "damaged.ply"
    path.write_bytes(data)
    with pytest.raises(ValueError, match=rf"damaged, or not a valid PLY file \(.*{words}"):
        load_with_trimesh(path)
