"""rasterkern against the plain-numpy float64 reference rasterizer, pixel by pixel.

Random triangle soups and perturbed spheres (random normals, cameras, lights, transforms), the
shared real meshes, mixed-mode multi-object scenes, and wireframe checked against the projected
mesh edges. Tolerances are those of conftest.compare_frames (float32 colour, relative depth).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage
from hypothesis import HealthCheck, example, given, settings, strategies as st

import rasterkern as rk
from rasterkern import primitives

from conftest import (COLOR_TOL, DEFAULT_AMBIENT, DEFAULT_MATERIAL, INTERPOLATIONS, MODES, bounds_sphere,
                      camera_for_mesh, check_against_reference, default_lights, framing_camera,
                      front_facing, icosphere_mesh, load_mesh, plane_depth_at, project,
                      random_direction, random_lights, random_material, render_references)

SIZES = [(64, 48), (80, 64), (96, 80), (71, 53)]


# ------------------------------------------------------------------------------ random scenes
def random_soup(rng, n=40, spread=1.0, size=0.5):
    """n independent random triangles (random winding, so about half face each way) with random
    unit vertex normals; triangles intersect each other freely."""
    centres = rng.uniform(-spread, spread, (n, 1, 3))
    v = (centres + rng.normal(0.0, size, (n, 3, 3))).reshape(-1, 3)
    f = np.arange(3 * n).reshape(-1, 3)
    normals = rng.normal(size=v.shape)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    return rk.Mesh(v, f, normals=normals)


def random_blob(rng, subdivisions=2):
    """A connected closed mesh: an icosphere with jittered vertices and random-ish normals (the
    exact normal plus noise), so Gouraud/Phong interpolate across shared edges."""
    t = primitives.icosphere(subdivisions=subdivisions)
    v = t.vertices * rng.uniform(0.7, 1.3, (len(t.vertices), 1))
    n = t.normals + rng.normal(0.0, 0.4, t.normals.shape)
    return rk.Mesh(v, t.faces, normals=n)


def random_transform(rng):
    return rk.transform_matrix(translate=tuple(rng.uniform(-0.3, 0.3, 3)),
                               rotate=tuple(rng.uniform(-180, 180, 3)),
                               scale=tuple(rng.uniform(0.6, 1.5, 3)))   # non-uniform scale


def random_camera(rng, center, radius, ortho, size=None):
    w, h = SIZES[rng.integers(len(SIZES))] if size is None else size
    return framing_camera(center, radius, random_direction(rng), w, h, ortho=ortho,
                          fov_y=float(rng.uniform(30.0, 70.0)), distance=float(rng.uniform(2.2, 3.5)))


@pytest.mark.parametrize("ortho", [False, True], ids=["persp", "ortho"])
@pytest.mark.parametrize("interpolation", INTERPOLATIONS)
@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("seed", range(6))
def test_random_soup(seed, mode, interpolation, ortho):
    rng = np.random.default_rng(1000 + seed)
    mesh = random_soup(rng, n=int(rng.integers(20, 60)))
    transform = random_transform(rng) if seed % 2 else None
    cull = seed % 3 != 0
    c, r = bounds_sphere(mesh, transform)
    cam = random_camera(rng, c, r, ortho)
    lights = random_lights(rng, c, r, n=int(rng.integers(1, 5)))
    obj = rk.SceneObject(mesh, random_material(rng), mode, transform)
    ambient = tuple(rng.uniform(0.0, 0.5, 3))
    check_against_reference([obj], cam, lights, ambient, interpolation=interpolation,
                            cull_backfaces=cull, what=f"soup seed {seed}")


@pytest.mark.parametrize("ortho", [False, True], ids=["persp", "ortho"])
@pytest.mark.parametrize("interpolation", INTERPOLATIONS)
@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("seed", range(3))
def test_random_blob(seed, mode, interpolation, ortho):
    rng = np.random.default_rng(2000 + seed)
    mesh = random_blob(rng)
    transform = random_transform(rng)
    c, r = bounds_sphere(mesh, transform)
    cam = random_camera(rng, c, r, ortho)
    lights = random_lights(rng, c, r, n=3)
    obj = rk.SceneObject(mesh, random_material(rng), mode, transform)
    agreement = check_against_reference([obj], cam, lights, (0.2, 0.3, 0.1),
                                        interpolation=interpolation, cull_backfaces=seed != 1,
                                        what=f"blob seed {seed}", min_pixels=250)
    # a closed mesh seen from outside has no depth ties between faces
    assert agreement.depth_ties == 0


_coord = st.floats(-1.5, 1.5, allow_nan=False, allow_infinity=False, width=32)


@settings(max_examples=40, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(corners=st.lists(st.tuples(_coord, _coord, _coord), min_size=6, max_size=12),
       normal_seed=st.integers(0, 2**16), mode=st.sampled_from(MODES),
       interpolation=st.sampled_from(INTERPOLATIONS), ortho=st.booleans(),
       eye_z=st.floats(0.3, 4.0))
# found here: a triangle cut by the near plane, its planes seeded at the cut's corner far
# outside the image (depth off by 5.6e-6 relative; test_near_plane.py has the fix's own test)
@example(corners=[(0.0, 0.0, 0.0)] * 4 + [(0.0, 1.0, 1.5), (-1.0, 0.0, -1.0)], normal_seed=0,
         mode="flat", interpolation="perspective", ortho=False, eye_z=0.5)
def test_hypothesis_small_meshes(corners, normal_seed, mode, interpolation, ortho, eye_z):
    """A few arbitrary triangles, including ones crossing the near plane or behind the eye
    (the camera sits at z = eye_z inside the coordinate box), degenerate and sliver ones."""
    n_tri = len(corners) // 3
    v = np.asarray(corners[:3 * n_tri], dtype=np.float64)
    f = np.arange(3 * n_tri).reshape(-1, 3)
    rng = np.random.default_rng(normal_seed)
    nrm = rng.normal(size=v.shape)
    mesh = rk.Mesh(v, f, normals=nrm)
    common = dict(eye=(0.2, 0.1, eye_z), target=(0.0, 0.0, -1.0), up=(0.0, 1.0, 0.0), width=48,
                  height=40, near=0.1, far=10.0)
    cam = rk.OrthographicCamera(view_height=3.0, **common) if ortho else rk.Camera(fov_y=60.0, **common)
    lights = [rk.PointLight((1.0, 2.0, 3.0), (1.0, 0.7, 0.5)), rk.DirectionalLight((0.3, -1.0, -0.5), 0.4)]
    obj = rk.SceneObject(mesh, DEFAULT_MATERIAL, mode)
    check_against_reference([obj], cam, lights, DEFAULT_AMBIENT, interpolation=interpolation,
                            cull_backfaces=bool(normal_seed % 2), min_pixels=0, what="hypothesis")


# -------------------------------------------------------------------------------- real meshes
# (mesh, mode, interpolation, orthographic, cull, direction, size): every mode on every mesh,
# both interpolations, both projections and culling off each appear; the reference costs about
# a second per real-mesh frame, so the grid is sparse.
REAL_CASES = [
    ("suzanne", mode, interp, ortho, True, (0.6, 0.4, 1.0), (96, 80))
    for mode in MODES for interp in INTERPOLATIONS for ortho in (False, True)
] + [
    ("suzanne", mode, "perspective", False, False, (-0.3, 0.2, -1.0), (80, 64)) for mode in MODES
] + [
    ("spot", "flat", "perspective", False, True, (1.0, 0.3, 0.4), (96, 80)),
    ("spot", "gouraud", "perspective", True, True, (1.0, 0.3, 0.4), (80, 64)),
    ("spot", "phong", "affine", False, False, (0.2, -0.6, 1.0), (64, 48)),
    ("cow", "flat", "affine", True, True, (0.3, 0.4, 1.0), (64, 48)),
    ("cow", "gouraud", "perspective", False, False, (1.0, 0.2, -0.3), (80, 64)),
    ("cow", "phong", "perspective", False, True, (-0.7, 0.5, 0.6), (80, 64)),
    ("fandisk", "flat", "perspective", False, True, (0.5, 0.6, 1.0), (80, 64)),
    ("fandisk", "phong", "affine", True, True, (0.4, -0.5, 1.0), (80, 64)),
]


@pytest.mark.parametrize("name,mode,interpolation,ortho,cull,direction,size", REAL_CASES,
                         ids=[f"{c[0]}-{c[1]}-{c[2][:5]}-{'ortho' if c[3] else 'persp'}"
                              f"{'' if c[4] else '-nocull'}" for c in REAL_CASES])
def test_real_mesh(name, mode, interpolation, ortho, cull, direction, size):
    mesh = load_mesh(name)
    c, r = bounds_sphere(mesh)
    cam = framing_camera(c, r, direction, *size, ortho=ortho)
    obj = rk.SceneObject(mesh, DEFAULT_MATERIAL, mode)
    check_against_reference([obj], cam, default_lights(c, r), DEFAULT_AMBIENT,
                            interpolation=interpolation, cull_backfaces=cull,
                            min_pixels=int(0.08 * size[0] * size[1]), what=name)


def test_real_mesh_with_transform_and_high_shininess():
    """Spot under a non-uniform scale and rotation (normals go through the inverse transpose),
    n = 200 to stress the specular term."""
    mesh = load_mesh("spot")
    m = rk.transform_matrix(translate=(0.3, -0.2, 0.1), rotate=(20.0, 130.0, -10.0), scale=(1.4, 0.8, 1.0))
    c, r = bounds_sphere(mesh, m)
    cam = framing_camera(c, r, (0.3, 0.3, 1.0), 64, 48)
    mat = rk.Material(ka=0.1, kd=0.4, ks=0.8, shininess=200.0, color=(0.3, 0.8, 0.5))
    obj = rk.SceneObject(mesh, mat, "phong", m)
    check_against_reference([obj], cam, default_lights(c, r), 0.2, min_pixels=250, what="spot")


# --------------------------------------------------------------------------- multi-object scenes
def _mixed_scene():
    """Matte, glossy and faceted objects that intersect and occlude each other (one z-buffer)."""
    sphere = icosphere_mesh(3, radius=0.8)
    tor = primitives.torus(major_radius=0.9, minor_radius=0.25, major_segments=32, minor_segments=12)
    torus = rk.Mesh(tor.vertices, tor.faces, normals=tor.normals)
    pl = primitives.plane(size=4.0, segments=4, center=(0.0, -0.8, 0.0))
    floor = rk.Mesh(pl.vertices, pl.faces, normals=pl.normals)
    matte = rk.Material(ka=0.2, kd=0.8, ks=0.0, shininess=1.0, color=(0.55, 0.6, 0.65))
    glossy = rk.Material(ka=0.1, kd=0.5, ks=0.5, shininess=60.0, color=(0.9, 0.3, 0.2))
    return [
        rk.SceneObject(floor, matte, "gouraud", name="floor"),
        rk.SceneObject(sphere, glossy, "phong", rk.transform_matrix(translate=(-0.5, 0.0, 0.0)), name="ball"),
        rk.SceneObject(torus, DEFAULT_MATERIAL, "flat",
                       rk.transform_matrix(translate=(0.4, 0.0, 0.2), rotate=(70.0, 20.0, 0.0)), name="ring"),
    ]


@pytest.mark.parametrize("ortho", [False, True], ids=["persp", "ortho"])
@pytest.mark.parametrize("interpolation", INTERPOLATIONS)
def test_mixed_modes_one_zbuffer(interpolation, ortho):
    objects = _mixed_scene()
    cam = framing_camera((0.0, 0.0, 0.0), 1.6, (0.5, 0.6, 1.0), 96, 80, ortho=ortho)
    lights = default_lights((0.0, 0.0, 0.0), 1.5)
    check_against_reference(objects, cam, lights, (0.25, 0.25, 0.3), interpolation=interpolation,
                            min_pixels=2000, what="mixed scene")


def test_mixed_scene_face_ids_are_offset_per_object():
    objects = _mixed_scene()
    cam = framing_camera((0.0, 0.0, 0.0), 1.6, (0.5, 0.6, 1.0), 96, 80)
    scene = rk.Scene(objects=objects, lights=default_lights(), ambient=0.2, camera=cam)
    frame = rk.render(scene)
    sizes = [len(o.mesh.faces) for o in objects]
    starts = np.cumsum([0] + sizes)
    for k in range(len(objects)):
        seen = (frame.face_id >= starts[k]) & (frame.face_id < starts[k + 1])
        assert seen.sum() > 100, f"object {k} barely visible"
    assert frame.face_id.max() < starts[-1]
    assert frame.info["faces"] == starts[-1]


def test_scene_order_only_matters_for_ties():
    """Swapping the objects of a scene without coplanar surfaces changes only face ids (by the
    offset) — a z-buffer composites independently of order."""
    objects = _mixed_scene()
    cam = framing_camera((0.0, 0.0, 0.0), 1.6, (0.5, 0.6, 1.0), 80, 64)
    lights = default_lights()
    a = rk.render(rk.Scene(objects=objects, lights=lights, ambient=0.2, camera=cam))
    b = rk.render(rk.Scene(objects=objects[::-1], lights=lights, ambient=0.2, camera=cam))
    np.testing.assert_array_equal(a.color, b.color)
    np.testing.assert_array_equal(a.depth, b.depth)
    np.testing.assert_array_equal(a.mask, b.mask)


# ---------------------------------------------------------------------------------- wireframe
def _segment_distance(p, a, b):
    """Distance from points p (n, 2) to segments a-b (n, 2)."""
    ab = b - a
    t = np.clip(np.sum((p - a) * ab, axis=1) / np.maximum(np.sum(ab * ab, axis=1), 1e-300), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=1)


def _face_edge_distance(cam, tri_world, rows, cols):
    """Distance (pixels) from pixel centres to the nearest of the three projected edges of the
    face given per pixel (tri_world: (n, 3, 3))."""
    s, _ = project(cam, tri_world.reshape(-1, 3))
    s = s.reshape(-1, 3, 2)
    p = np.stack([cols + 0.5, rows + 0.5], axis=1)
    return np.min([_segment_distance(p, s[:, i], s[:, (i + 1) % 3]) for i in range(3)], axis=0)


# A one-pixel line: each drawn pixel's square meets the segment, so its centre is within half a
# pixel along the minor axis; 0.75 px of Euclidean distance leaves room for any such algorithm.
LINE_DISTANCE = 0.75


def _wire_checks(frame, mesh, cam, transform=None):
    """Line pixels lie on projected edges of the face they name, in the material's colour."""
    v = mesh.vertices if transform is None else mesh.vertices @ transform[:3, :3].T + transform[:3, 3]
    tri = v[mesh.faces]
    rows, cols = np.nonzero(frame.mask)
    assert len(rows) > 50
    dist = _face_edge_distance(cam, tri[frame.face_id[rows, cols]], rows, cols)
    assert dist.max() <= LINE_DISTANCE, f"line pixel {dist.max():.3f} px from its face's edges"
    return tri, v


def _edge_samples(s, a, b):
    """Pixels (rows, cols) a one-pixel line along screen segment s[a]-s[b] must touch: at each
    row centre (steep edge) or column centre (shallow edge) more than half a pixel inside the
    segment, the pixel holding the edge's position there."""
    (xa, ya), (xb, yb) = s[a], s[b]
    if abs(yb - ya) >= abs(xb - xa):
        lo, hi = sorted((ya, yb))
        centres = np.arange(np.ceil(lo - 0.5) + 0.5, hi - 0.5, 1.0)
        centres = centres[centres > lo + 0.5]
        x = xa + (centres - ya) * (xb - xa) / (yb - ya)
        return (centres - 0.5).astype(int), np.floor(x).astype(int)
    lo, hi = sorted((xa, xb))
    centres = np.arange(np.ceil(lo - 0.5) + 0.5, hi - 0.5, 1.0)
    centres = centres[centres > lo + 0.5]
    y = ya + (centres - xa) * (yb - ya) / (xb - xa)
    return np.floor(y).astype(int), (centres - 0.5).astype(int)


def _assert_edges_drawn(frame, cam, v, edges, what, visible=None):
    """Every projected edge is drawn without gaps: each sample of :func:`_edge_samples` inside
    the image has a line pixel within one pixel. ``visible(k, i, j)``, if given, selects the
    samples to check (edge k at pixel (i, j))."""
    s, _ = project(cam, v)
    mask = frame.mask
    H, W = mask.shape
    missing = checked = 0
    for k, (a, b) in enumerate(edges):
        r, c = _edge_samples(s, a, b)
        inside = (r >= 1) & (r < H - 1) & (c >= 1) & (c < W - 1)
        for i, j in zip(r[inside], c[inside]):
            if visible is not None and not visible(k, i, j):
                continue
            checked += 1
            if not mask[i - 1:i + 2, j - 1:j + 2].any():
                missing += 1
    assert checked > 100, f"{what}: too few edge samples ({checked})"
    assert missing == 0, f"{what}: {missing} of {checked} edge samples have no line pixel nearby"


def _edge_faces(faces):
    """(unique sorted edges (E, 2), dict edge -> set of faces having it)."""
    adj = {}
    for f, (a, b, c) in enumerate(faces):
        for e in ((a, b), (b, c), (c, a)):
            adj.setdefault(tuple(sorted((int(e[0]), int(e[1])))), set()).add(f)
    edges = np.array(sorted(adj), dtype=np.int64)
    return edges, adj


@pytest.mark.parametrize("ortho", [False, True], ids=["persp", "ortho"])
def test_wireframe_all_draws_every_edge_and_nothing_else(ortho):
    rng = np.random.default_rng(7)
    mesh = random_blob(rng, subdivisions=1)
    cam = camera_for_mesh(mesh, (0.3, 0.5, 1.0), 96, 80, ortho=ortho)
    mat = rk.Material(color=(0.2, 0.9, 0.4))
    frame = rk.render(mesh, camera=cam, material=mat, shading="wireframe", wireframe="all")
    tri, v = _wire_checks(frame, mesh, cam)
    np.testing.assert_array_equal(frame.color[frame.mask], np.float32(np.tile(mat.color, (frame.mask.sum(), 1))))
    assert not frame.color[~frame.mask].any(), "background must stay 0"
    _assert_edges_drawn(frame, cam, v, _edge_faces(mesh.faces)[0], "all edges")


def _line_pixels(xa, ya, xb, yb):
    """The pixels the documented line rule plots for screen segment (xa, ya)-(xb, yb), each with
    the distance of its sample from the nearest pixel boundary (tiny: rounding may decide)."""
    out = []
    if abs(yb - ya) >= abs(xb - xa):
        if ya > yb:
            xa, ya, xb, yb = xb, yb, xa, ya
        for row in range(int(np.ceil(ya - 0.5)), int(np.ceil(yb - 0.5))):
            x = xa + (row + 0.5 - ya) * (xb - xa) / (yb - ya)
            out.append((row, int(np.floor(x)), abs(x - round(x))))
    else:
        if xa > xb:
            xa, ya, xb, yb = xb, yb, xa, ya
        for col in range(int(np.ceil(xa - 0.5)), int(np.ceil(xb - 0.5))):
            y = ya + (col + 0.5 - xa) * (yb - ya) / (xb - xa)
            out.append((int(np.floor(y)), col, abs(y - round(y))))
    return out


def _screen_mesh(tris, cam, W, H):
    """A mesh of screen-space triangles ((n, 3, 2) pixels) for the orthographic ``cam`` whose
    view plane z = 0 maps screen (sx, sy) to world (sx - W/2, H/2 - sy, 0), each
    counter-clockwise as the camera sees it (so "hidden" sees front faces)."""
    s = np.asarray(tris, float)
    world = np.concatenate([s[..., :1] - W / 2, H / 2 - s[..., 1:], np.zeros(s.shape[:2] + (1,))],
                           axis=2)
    faces = np.arange(3 * len(s)).reshape(-1, 3)
    v = world.reshape(-1, 3)
    area = np.cross(v[faces[:, 1]] - v[faces[:, 0]], v[faces[:, 2]] - v[faces[:, 0]])[:, 2]
    faces[area < 0] = faces[area < 0][:, ::-1]
    return rk.Mesh(v, faces)


def _missing_line_pixels(frame, cam, mesh):
    """(line pixels the documented rule plots for every edge of ``mesh`` inside the image, how
    many of them the frame does not show); samples within 1e-6 of a pixel boundary are left out
    (rounding may decide them)."""
    H, W = frame.mask.shape
    screen, _ = project(cam, mesh.vertices)
    expected = missing = 0
    for a, b, c in mesh.faces:
        for i, j in ((a, b), (b, c), (c, a)):
            for row, col, margin in _line_pixels(*screen[i], *screen[j]):
                if margin < 1e-6 or not (0 <= row < H and 0 <= col < W):
                    continue
                expected += 1
                missing += not frame.mask[row, col]
    return expected, missing


@pytest.mark.parametrize("style", ["all", "hidden"])
def test_wireframe_lines_do_not_depend_on_the_bands(style):
    """A shallow edge plots, at each column centre, the row holding its y, which can be a row
    past the first or last row centre its triangle spans. Triangles whose top or bottom lies
    within half a pixel of row 8k (where a band of any height that is a multiple of 8 begins):
    every pixel of every edge is drawn."""
    W, H = 200, 136
    # orthographic, view plane z = 0: screen (sx, sy) is world (sx - W/2, H/2 - sy, 0)
    cam = rk.OrthographicCamera(eye=(0.0, 0.0, 5.0), view_height=float(H), width=W, height=H)
    rng = np.random.default_rng(11)
    tris = []
    for k in range(1, H // 8):
        for j, x in enumerate(range(4, W - 40, 48)):
            f = rng.uniform(0.1, 0.4)
            down = (k + j) % 2 == 0          # the edge runs past the last row or the first
            if down:   # y_max in [8k, 8k + 0.5): its last row centre is 8k - 0.5
                tris.append([(x, 8 * k - 3.2 + f), (x + 6, 8 * k - 1.4), (x + 31, 8 * k + f)])
            else:      # y_min in [8k - 0.5, 8k): its first row centre is 8k + 0.5
                tris.append([(x, 8 * k + 3.2 - f), (x + 31, 8 * k - f), (x + 6, 8 * k + 1.4)])
    mesh = _screen_mesh(tris, cam, W, H)
    frame = rk.render(mesh, camera=cam, shading="wireframe", wireframe=style)
    expected, missing = _missing_line_pixels(frame, cam, mesh)
    assert expected > 1000
    assert missing == 0, f"{missing} of {expected} line pixels not drawn"


@pytest.mark.parametrize("style", ["all", "hidden"])
def test_wireframe_draws_slivers_that_hold_no_pixel_centre(style):
    """A sliver lying between two rows of pixel centres covers no pixel, but its long edges
    still plot a pixel at every column centre they pass (and one between two columns of
    centres, at every row centre): every such pixel is drawn, also along the image's edges."""
    W, H = 120, 96
    cam = rk.OrthographicCamera(eye=(0.0, 0.0, 5.0), view_height=float(H), width=W, height=H)
    rng = np.random.default_rng(5)
    tris = []
    for k in range(0, H - 2, 6):                 # shallow: y within (k + 0.5, k + 1.5)
        x = rng.uniform(-8.0, W - 30.0)
        a, b, c = rng.uniform(0.55, 1.45, 3)
        tris.append([(x, k + a), (x + 31.3, k + b), (x + 12.7, k + c)])
    for k in range(0, W - 2, 6):                 # steep: x within (k + 0.5, k + 1.5)
        y = rng.uniform(-8.0, H - 30.0)
        a, b, c = rng.uniform(0.55, 1.45, 3)
        tris.append([(k + a, y), (k + b, y + 29.1), (k + c, y + 9.4)])
    # slivers along the image's top row and left column: their lines' pixels are row 0, col 0
    tris.append([(10.0, 0.1), (60.3, 0.45), (30.0, 0.3)])
    tris.append([(0.05, 20.0), (0.4, 70.3), (0.2, 44.0)])
    mesh = _screen_mesh(tris, cam, W, H)
    frame = rk.render(mesh, camera=cam, shading="wireframe", wireframe=style)
    expected, missing = _missing_line_pixels(frame, cam, mesh)
    assert expected > 1000
    assert missing == 0, f"{missing} of {expected} line pixels not drawn"


def _two_spheres():
    """One mesh made of two spheres, the second partly behind the first as seen from +Z, so
    front faces of the second are hidden by the first."""
    t = primitives.icosphere(subdivisions=2)
    v = np.concatenate([t.vertices * 0.7 + (-0.25, 0.0, 0.6), t.vertices + (0.4, 0.1, -0.6)])
    f = np.concatenate([t.faces, t.faces + len(t.vertices)])
    n = np.concatenate([t.normals, t.normals])
    return rk.Mesh(v, f, normals=n), len(t.faces)


@pytest.mark.parametrize("name", ["spheres", "suzanne", "cow"])
def test_wireframe_hidden_lines(name):
    """Hidden-line mode: every line pixel belongs to a front face whose plane at that pixel is
    not behind the reference's visible surface; edges the reference shows unoccluded are drawn;
    and the scene does have edges that "all" mode draws behind the surface."""
    size = (96, 80)
    if name == "cow":
        mesh = load_mesh("cow")
        direction = (1.0, 0.25, 0.15)           # side view: far legs behind near legs
        size = (256, 192)                       # its edges are ~1 px long at 96x80
    elif name == "suzanne":
        mesh = load_mesh("suzanne")
        direction = (1.0, 0.3, 0.5)             # ears and brows occlude parts of the head
        size = (128, 96)
    else:
        mesh, _ = _two_spheres()
        direction = (0.05, 0.1, 1.0)
    cam = camera_for_mesh(mesh, direction, *size)
    hidden = rk.render(mesh, camera=cam, shading="wireframe", wireframe="hidden")
    everything = rk.render(mesh, camera=cam, shading="wireframe", wireframe="all")
    tri, v = _wire_checks(hidden, mesh, cam)
    _wire_checks(everything, mesh, cam)
    ref = render_references([rk.SceneObject(mesh, DEFAULT_MATERIAL, "flat")], cam, default_lights(),
                            0.2)
    rows, cols = np.nonzero(hidden.mask)
    faces = hidden.face_id[rows, cols]
    facing = front_facing(cam, tri)
    assert facing[faces].all(), "hidden-line mode drew an edge of a back face"
    d_face = plane_depth_at(cam, tri[faces], rows, cols)
    behind = d_face > ref.depth[rows, cols] * (1.0 + 5e-4)
    assert not behind.any(), (f"{behind.sum()} line pixels lie behind the visible surface, e.g. "
                              f"{list(zip(rows[behind][:3], cols[behind][:3]))}")
    # the test has teeth: "all" draws many edge pixels clearly behind the surface
    r2, c2 = np.nonzero(everything.mask)
    d2 = plane_depth_at(cam, tri[everything.face_id[r2, c2]], r2, c2)
    assert (d2 > ref.depth[r2, c2] * 1.01).sum() > 30, "too few occluded edges to test removal"
    # an edge sample is visible when the reference shows around it only faces touching the
    # edge's end points (no occluder nearby; background allowed at a silhouette), one of them a
    # front face having the edge: then hidden-line mode must draw it
    edges, adj = _edge_faces(mesh.faces)
    ring = [set() for _ in range(len(v))]
    for f, corners in enumerate(mesh.faces):
        for corner in corners:
            ring[corner].add(f)
    ref_fid = ref.face_id

    def visible(k, i, j):
        a, b = edges[k]
        around = set(np.unique(ref_fid[i - 1:i + 2, j - 1:j + 2]).tolist())
        return (around <= (ring[a] | ring[b] | {-1})
                and any(f in around and facing[f] for f in adj[(a, b)]))

    _assert_edges_drawn(hidden, cam, v, edges, f"{name} visible edges", visible)


def test_wireframe_hidden_back_faces_need_culling_off():
    """With culling off, hidden mode still removes the far side of a sphere: the lines drawn are
    those of faces whose plane is not behind the reference surface (front faces)."""
    mesh = icosphere_mesh(2)
    cam = camera_for_mesh(mesh, (0.2, 0.3, 1.0), 80, 64)
    frame = rk.render(mesh, camera=cam, shading="wireframe", wireframe="hidden", cull_backfaces=False)
    tri, _ = _wire_checks(frame, mesh, cam)
    rows, cols = np.nonzero(frame.mask)
    faces = frame.face_id[rows, cols]
    facing = front_facing(cam, tri)
    # a back face's edge can coincide with a silhouette edge; away from the silhouette none shows
    back = ~facing[faces]
    solid = rk.render(mesh, camera=cam, shading="flat").mask
    interior = ndimage.binary_erosion(solid, iterations=2)[rows, cols]
    assert interior.sum() > 100
    assert not (back & interior).any(), "an edge of the far side shows through the sphere"
    # and the silhouette is outlined
    outline = solid & ~ndimage.binary_erosion(solid)
    assert frame.mask[outline].mean() > 0.5


def _wire_and_solid():
    """A Phong sphere and, in front of part of it, a square drawn as hidden-line wireframe."""
    sphere = icosphere_mesh(2)
    q = primitives.plane(size=1.5, segments=2)
    square = rk.Mesh(q.vertices, q.faces, normals=q.normals)
    solid = rk.SceneObject(sphere, rk.Material(), "phong", name="sphere")
    wire = rk.SceneObject(square, rk.Material(color=(0.0, 1.0, 0.0)), "wireframe",
                          rk.transform_matrix(translate=(0.4, 0.0, 1.3), rotate=(90.0, 0.0, 0.0)),
                          name="square")
    cam = rk.Camera(eye=(0.0, 0.0, 4.0), width=64, height=48)
    return solid, wire, cam


def test_hidden_wireframe_over_solid_draws_its_lines():
    solid, wire, cam = _wire_and_solid()
    lights = [rk.PointLight((2.0, 2.0, 3.0), 1.0)]
    for objects in ([solid, wire], [wire, solid]):
        frame = rk.render(rk.Scene(objects=objects, lights=lights, ambient=0.2, camera=cam))
        start = len(solid.mesh.faces) if objects[0] is solid else 0
        wire_ids = (frame.face_id >= start) & (frame.face_id < start + len(wire.mesh.faces))
        assert wire_ids.sum() > 40, "the square's edges are in front and must show"
        assert (frame.color[wire_ids] == np.float32([0.0, 1.0, 0.0])).all()


def test_hidden_wireframe_and_solid_frame_is_consistent_and_order_free():
    solid, wire, cam = _wire_and_solid()
    lights = [rk.PointLight((2.0, 2.0, 3.0), 1.0)]
    a = rk.render(rk.Scene(objects=[solid, wire], lights=lights, ambient=0.2, camera=cam))
    b = rk.render(rk.Scene(objects=[wire, solid], lights=lights, ambient=0.2, camera=cam))
    for frame in (a, b):
        drawn = frame.color.any(axis=2)
        assert not (drawn & ~frame.mask).any(), "colour drawn where the mask says nothing is"
        assert np.isfinite(frame.depth[drawn]).all()
    np.testing.assert_array_equal(a.color, b.color)


# ------------------------------------------------------------------- affine and the guard band
def _wide_affine_triangle(corner_y):
    """A 1024 x 16 image and one triangle over all of it whose third corner lies ``corner_y``
    pixels down (the clipper's guard band reaches 8192 px beyond the image on every side)."""
    W, H = 1024, 16
    cam = rk.Camera(eye=(0.0, 0.0, 0.0), target=(0.0, 0.0, -1.0), fov_y=4.0, width=W, height=H,
                    near=0.5, far=50.0)
    P = cam.projection_matrix()
    screen = [(-100.0, -10.0), (2.03 * W, -10.0), (-100.0, corner_y)]
    v = np.array([[(2 * sx / W - 1) * d / P[0, 0], (1 - 2 * sy / H) * d / P[1, 1], -d]
                  for (sx, sy), d in zip(screen, (2.0, 6.0, 3.0))])
    if not front_facing(cam, v[None])[0]:
        v = v[[0, 2, 1]]
    n = np.array([[0.3, 0.2, 1.0], [-0.5, 0.4, 1.0], [0.1, -0.6, 1.0]])
    return rk.Mesh(v, [[0, 1, 2]], normals=n), cam


# spans of ~1024 px drift by up to N * 2**-24 in colour and 2 * N * 2**-24 in relative depth
# (see test_incremental); plus the direct-evaluation tolerance
SPAN_1024_TOL = dict(color_tol=COLOR_TOL + 1024 * 2.0 ** -24, depth_rtol=2 * 1024 * 2.0 ** -24)


@pytest.mark.parametrize("mode", ["gouraud", "phong"])
def test_affine_large_triangle_inside_the_guard_band(mode):
    mesh, cam = _wide_affine_triangle(64.0)
    obj = rk.SceneObject(mesh, rk.Material(ka=0.1, kd=0.6, ks=0.3, shininess=20.0), mode)
    check_against_reference([obj], cam, [rk.DirectionalLight((0.1, -0.2, -1.0), 1.0)], 0.2,
                            interpolation="affine", min_pixels=16000, what="affine inside guard",
                            **SPAN_1024_TOL)


@pytest.mark.parametrize("mode", ["gouraud", "phong"])
def test_affine_large_triangle_beyond_the_guard_band(mode):
    # the clipper cuts this triangle at the guard band: its new corners must take screen-space
    # weights for affine interpolation to stay over the whole screen-space triangle
    mesh, cam = _wide_affine_triangle(3 * 8192.0)
    obj = rk.SceneObject(mesh, rk.Material(ka=0.1, kd=0.6, ks=0.3, shininess=20.0), mode)
    check_against_reference([obj], cam, [rk.DirectionalLight((0.1, -0.2, -1.0), 1.0)], 0.2,
                            interpolation="affine", min_pixels=16000, what="affine beyond guard",
                            **SPAN_1024_TOL)
