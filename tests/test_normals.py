"""Vertex normals and crease splitting (rasterkern.normals) against trimesh and against cases
whose answer is known by construction."""

from __future__ import annotations

import numpy as np
import pytest

import rasterkern as rk
from rasterkern import primitives
from rasterkern.normals import crease_split, vertex_normals

from conftest import MESH_DIR

# a unit cube, 12 faces counter-clockwise seen from outside
CUBE_V = np.array([[x, y, z] for x in (0.0, 1.0) for y in (0.0, 1.0) for z in (0.0, 1.0)])
CUBE_F = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                   [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])


def _corner_partition_same(fa, fb) -> bool:
    """Whether two face arrays over the same faces join the same corners into vertices."""
    a, b = np.asarray(fa).ravel(), np.asarray(fb).ravel()
    pairs = np.unique(a * (int(b.max()) + 1) + b)
    return len(pairs) == len(np.unique(a)) == len(np.unique(b))


def _trimesh_smooth_shade(v, f, angle_deg):
    """trimesh.graph.smooth_shade, its faces put back in the input order."""
    trimesh = pytest.importorskip("trimesh")
    pytest.importorskip("scipy")
    mesh = trimesh.Trimesh(vertices=v, faces=f, process=False, validate=False)
    smooth = trimesh.graph.smooth_shade(mesh, angle=np.radians(angle_deg), facet_minarea=None)
    order = np.concatenate([np.asarray(c).ravel() for c in smooth.metadata["original_components"]])
    faces = np.empty_like(np.asarray(smooth.faces))
    faces[order] = smooth.faces
    return np.asarray(smooth.vertices), faces


def _real_meshes():
    out = []
    for name in ("fandisk.obj", "teapot.obj", "spot.obj", "suzanne.obj"):
        path = MESH_DIR / name
        if path.is_file():
            out.append(pytest.param(path, id=name))
    return out


@pytest.mark.parametrize("angle", [10.0, 30.0, 60.0, 179.0])
@pytest.mark.parametrize("path", _real_meshes() or [pytest.param(None, marks=pytest.mark.skip("no meshes"))])
def test_crease_split_matches_trimesh_smooth_shade(path, angle):
    from rasterkern.objfile import read_simple_obj
    loaded = read_simple_obj(path)
    if loaded is None:
        trimesh = pytest.importorskip("trimesh")
        m = trimesh.load(path, process=False, force="mesh")
        loaded = (np.asarray(m.vertices), np.asarray(m.faces))
    v, f = loaded
    nv, nf, nn = crease_split(v, f, angle)
    tv, tf = _trimesh_smooth_shade(v, f, angle)
    assert len(nv) == len(tv)
    assert _corner_partition_same(nf, tf)
    np.testing.assert_array_equal(nv[nf], tv[tf])
    # the same corners joined, so the same normals (computed the same way on either mesh)
    np.testing.assert_array_equal(nn[nf], vertex_normals(tv, tf)[tf])


def test_cube_splits_at_its_edges_only():
    v, f, n = crease_split(CUBE_V, CUBE_F, 30.0)
    assert len(v) == 24 and len(f) == 12                 # 6 sides x 4 corners
    face_n = rk.Mesh(CUBE_V, CUBE_F).face_normals
    np.testing.assert_allclose(n[f], np.repeat(face_n[:, None, :], 3, axis=1), atol=1e-12)
    np.testing.assert_array_equal(v[f], CUBE_V[CUBE_F])   # same corner positions, same face order
    # 90-degree edges are joined by a larger angle: nothing split, the smooth normals back
    v2, f2, n2 = crease_split(CUBE_V, CUBE_F, 100.0)
    assert len(v2) == 8
    np.testing.assert_allclose(n2[f2], vertex_normals(CUBE_V, CUBE_F)[CUBE_F], atol=1e-12)


def test_zero_angle_makes_every_face_hard():
    # trimesh's smooth_shade leaves the mesh unsplit when no pair of faces qualifies;
    # a crease angle of 0 here means every edge is a crease
    ico = primitives.icosphere(subdivisions=1)
    v, f, n = crease_split(ico.vertices, ico.faces, 0.0)
    assert len(v) == 3 * len(ico.faces)
    face_n = rk.Mesh(ico.vertices, ico.faces).face_normals
    np.testing.assert_allclose(n[f], np.repeat(face_n[:, None, :], 3, axis=1), atol=1e-12)
    # even the two coplanar triangles of each side of a cube (0 degrees apart) are split
    v, f, _ = crease_split(CUBE_V, CUBE_F, 0.0)
    assert len(v) == 36


def test_faces_touching_at_a_vertex_or_a_nonmanifold_edge_are_not_joined():
    # two triangles sharing only vertex 0, both in the plane z = 0
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0]], float)
    _, f, _ = crease_split(v, [[0, 1, 2], [0, 3, 4]], 179.0)
    assert f[0, 0] != f[1, 0]
    # three coplanar-ish faces on one edge (0, 1): an edge of three faces joins none of them
    v = np.array([[0, 0, 0], [1, 0, 0], [0.5, 1, 0], [0.5, -1, 0], [0.5, 1, 0.01]], float)
    faces = [[0, 1, 2], [1, 0, 3], [0, 1, 4]]
    _, f, _ = crease_split(v, faces, 179.0)
    assert len({f[0, 0], f[1, 1], f[2, 0]}) == 3
    # the same two faces without the third are joined
    _, f, _ = crease_split(v, faces[:2], 179.0)
    assert f[0, 0] == f[1, 1] and f[0, 1] == f[1, 0]


def test_patch_labels_join_a_long_chain():
    # a strip of 2000 faces joined edge to edge, listed in reverse: one patch, nothing split
    n = 1000
    xs = np.arange(n + 1, dtype=float)
    v = np.concatenate([np.stack([xs, np.zeros_like(xs), np.zeros_like(xs)], 1),
                        np.stack([xs, np.ones_like(xs), np.zeros_like(xs)], 1)])
    faces = []
    for i in range(n):
        a, b, c, d = i, i + 1, n + 1 + i + 1, n + 1 + i
        faces += [[a, b, c], [a, c, d]]
    faces = np.array(faces[::-1])
    v2, f2, _ = crease_split(v, faces, 1.0)
    assert len(v2) == len(v)


def test_mesh_crease_angle_uses_the_split():
    v, f, n = crease_split(CUBE_V, CUBE_F, 30.0)
    mesh = rk.Mesh(CUBE_V, CUBE_F, crease_angle=30.0)
    np.testing.assert_array_equal(mesh.vertices, v)
    np.testing.assert_array_equal(mesh.faces, f)
    np.testing.assert_allclose(mesh.normals, n, atol=1e-7)


def _obj_text(vertices, faces, uv_of_corner=None) -> str:
    """An OBJ file of the mesh; with ``uv_of_corner`` (F, 3) texture-coordinate indices, each
    face corner written as v/vt."""
    lines = [f"v {x:.17g} {y:.17g} {z:.17g}" for x, y, z in vertices]
    if uv_of_corner is None:
        lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces]
    else:
        lines += [f"vt {k * 0.01:.6g} 0.5" for k in range(int(uv_of_corner.max()) + 1)]
        lines += ["f " + " ".join(f"{v + 1}/{t + 1}" for v, t in zip(face, uv))
                  for face, uv in zip(faces, uv_of_corner)]
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize("crease_angle", [None, 45.0])
def test_a_uv_seam_does_not_crease_the_computed_normals(tmp_path, crease_angle):
    """An OBJ with texture coordinates and no normals: trimesh's loader copies a vertex
    wherever its coordinates differ. The normals computed for the copies of a trimesh mesh so
    loaded are those of the surface as if they were not copied (rasterkern reads no texture),
    so a seam is not drawn. (A file rasterkern loads itself is read without its faces'
    texture coordinates: no copies.)"""
    import trimesh
    from rasterkern.scenefile import load_with_trimesh
    sphere = primitives.icosphere(subdivisions=2)
    v, f = sphere.vertices, sphere.faces
    # texture coordinates: one per vertex, but the faces with x > 0 use a second set, so that
    # every vertex on the seam between the halves is written with two
    east = v[f].mean(axis=1)[:, 0] > 0.0
    uv = np.where(east[:, None], f + len(v), f)
    (tmp_path / "plain.obj").write_text(_obj_text(v, f))
    (tmp_path / "seamed.obj").write_text(_obj_text(v, f, uv))
    plain = rk.Mesh.from_trimesh(load_with_trimesh(tmp_path / "plain.obj"), crease_angle=crease_angle)
    seamed = rk.Mesh.from_trimesh(trimesh.load(str(tmp_path / "seamed.obj"), process=False),
                                  crease_angle=crease_angle)
    assert len(load_with_trimesh(tmp_path / "seamed.obj").vertices) == len(v)
    if crease_angle is None:
        assert len(seamed.vertices) > len(plain.vertices)      # the loader did copy the seam
    np.testing.assert_array_equal(seamed.faces.shape, plain.faces.shape)
    np.testing.assert_allclose(seamed.vertices[seamed.faces], plain.vertices[plain.faces], atol=1e-12)
    np.testing.assert_allclose(seamed.normals[seamed.faces], plain.normals[plain.faces], atol=1e-9)
    cam = rk.Camera(eye=(2.5, 0.5, 0.0), width=48, height=48)
    a = rk.render(plain, cam, shading="gouraud")
    b = rk.render(seamed, cam, shading="gouraud")
    assert np.abs(a.color - b.color).max() < 1e-5
