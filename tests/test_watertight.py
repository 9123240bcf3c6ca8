"""Watertightness of the fill rule: no cracks between triangles sharing an edge, no pixel
written twice.

Per-face coverage is measured with rasterkern itself: the faces are split into layers whose
screen bounding boxes do not overlap, each layer is rendered on its own (culling off), and the
face ids of the layers add up to a per-pixel count of the faces covering the pixel — with no
depth test in between, since no two faces of a layer reach the same pixel.

For a closed, consistently oriented mesh seen from outside, every ray through a pixel centre
enters the solid as often as it leaves it: the number of front faces covering a pixel equals
the number of back faces covering it, exactly, if the fill rule gives every pixel centre on a
shared edge to exactly one of the two faces (a crack makes the count smaller on one side, a
double write larger). For a convex mesh that number is exactly 1 inside the silhouette.
"""

from __future__ import annotations

import numpy as np
import pytest

import rasterkern as rk
from rasterkern import triangle_setup as ts

from conftest import (DEFAULT_MATERIAL, bounds_sphere, framing_camera, front_facing, icosphere_mesh,
                      load_mesh, project, random_direction, render_references, to_view)


def _layers(screen_tri, width, height):
    """Split faces into layers whose pixel bounding boxes (grown by one pixel) are disjoint.
    screen_tri: (F, 3, 2). Returns a list of face-index arrays (faces covering no pixel centre
    of the image are left out)."""
    lo = screen_tri.min(axis=1)
    hi = screen_tri.max(axis=1)
    c0 = np.clip(np.ceil(lo[:, 0] - 0.5).astype(np.int64) - 1, 0, width)
    c1 = np.clip(np.ceil(hi[:, 0] - 0.5).astype(np.int64) + 1, 0, width)
    r0 = np.clip(np.ceil(lo[:, 1] - 0.5).astype(np.int64) - 1, 0, height)
    r1 = np.clip(np.ceil(hi[:, 1] - 0.5).astype(np.int64) + 1, 0, height)
    occupied = np.zeros((0, height, width), dtype=bool)     # layer x pixel
    layer = np.full(len(screen_tri), -1)
    for f in np.nonzero((c0 < c1) & (r0 < r1))[0]:             # first fit
        busy = occupied[:, r0[f]:r1[f], c0[f]:c1[f]].any(axis=(1, 2))
        free = np.nonzero(~busy)[0]
        if len(free):
            k = int(free[0])
        else:
            k = len(occupied)
            occupied = np.concatenate([occupied, np.zeros((8, height, width), dtype=bool)])
        layer[f] = k
        occupied[k, r0[f]:r1[f], c0[f]:c1[f]] = True
    return [np.nonzero(layer == k)[0] for k in range(int(layer.max()) + 1)]


def coverage_counts(mesh, cam, transform=None):
    """(front, back): (H, W) int arrays, the number of front / back faces of ``mesh`` whose
    rasterkern coverage includes each pixel (see the module docstring). Faces are classified
    front/back in float64 from their projected corners (the camera must be outside the mesh)."""
    v = mesh.vertices if transform is None else mesh.vertices @ transform[:3, :3].T + transform[:3, 3]
    tri = v[mesh.faces]
    s, _ = project(cam, v)
    assert np.all(-to_view(cam, v)[:, 2] > cam.near), "all vertices must lie beyond the near plane"
    facing = front_facing(cam, tri)
    H, W = cam.height, cam.width
    front = np.zeros((H, W), dtype=np.int64)
    back = np.zeros((H, W), dtype=np.int64)
    renderer = rk.Renderer(W, H)
    for faces in _layers(s[mesh.faces], W, H):
        sub = rk.Mesh(mesh.vertices, mesh.faces[faces], normals=mesh.normals)
        obj = rk.SceneObject(sub, DEFAULT_MATERIAL, "flat", transform)
        # one thread: these frames are tiny and many (thread hand-off would dominate)
        frame = renderer.render(rk.Scene(objects=[obj], lights=[], camera=cam), cull_backfaces=False,
                                threads=1)
        hit = frame.face_id >= 0
        original = faces[frame.face_id[hit]]
        is_front = facing[original]
        rows, cols = np.nonzero(hit)
        np.add.at(front, (rows[is_front], cols[is_front]), 1)
        np.add.at(back, (rows[~is_front], cols[~is_front]), 1)
    return front, back


def check_closed(mesh, cam, convex, transform=None, with_reference=True):
    """Assert the closed-mesh coverage facts for one view; returns the front-face counts.
    ``with_reference`` adds the comparison of the covered set with the reference's silhouette
    (the slow part)."""
    front, back = coverage_counts(mesh, cam, transform)
    obj = rk.SceneObject(mesh, DEFAULT_MATERIAL, "flat", transform)
    where = lambda m: list(zip(*np.nonzero(m)))[:5]   # noqa: E731
    assert (front > 0).sum() > 200, "mesh barely visible"
    # entries = exits along every pixel ray (exact, including pixel centres on edges)
    unbalanced = front != back
    assert not unbalanced.any(), (f"{unbalanced.sum()} pixels with #front != #back faces "
                                  f"(crack or double write): {where(unbalanced)}, front "
                                  f"{front[unbalanced][:5]}, back {back[unbalanced][:5]}")
    if convex:
        assert front.max() <= 1, f"pixels covered by {front.max()} front faces: {where(front > 1)}"
    # the full render (culling on) covers exactly the pixels some front face covers
    frame = rk.render(rk.Scene(objects=[obj], lights=[], camera=cam))
    assert np.array_equal(frame.mask, front > 0)
    if with_reference:
        ref = render_references([obj], cam, [], 0.5)
        decided = ~ref.edge_tie
        # no holes: every pixel whose centre is strictly inside a front face is covered
        holes = ref.mask & decided & (front == 0)
        assert not holes.any(), f"{holes.sum()} pixels inside the silhouette not covered: {where(holes)}"
        stray = ~ref.mask & decided & ((front > 0) | (back > 0))
        assert not stray.any(), f"{stray.sum()} pixels covered outside the silhouette: {where(stray)}"
    return front


VIEWS_ICO = 20
VIEWS_MESH = 8


@pytest.mark.parametrize("ortho", [False, True], ids=["persp", "ortho"])
def test_icosphere_many_views(ortho):
    rng = np.random.default_rng(11)
    mesh = icosphere_mesh(3)
    for k in range(VIEWS_ICO // 2):
        cam = framing_camera((0.0, 0.0, 0.0), 1.0, random_direction(rng), 64, 48, ortho=ortho,
                             distance=float(rng.uniform(1.8, 4.0)))
        front = check_closed(mesh, cam, convex=True)
        assert front.sum() > 500
        assert front.max() == 1


@pytest.mark.parametrize("name", ["fandisk", "cow"])
def test_closed_mesh_many_views(name):
    rng = np.random.default_rng(12 if name == "cow" else 13)
    mesh = load_mesh(name)
    c, r = bounds_sphere(mesh)
    for k in range(VIEWS_MESH):
        cam = framing_camera(c, r, random_direction(rng), 80, 64, ortho=bool(k % 3 == 2),
                             distance=float(rng.uniform(1.5, 3.0)))
        front = check_closed(mesh, cam, convex=False, with_reference=k % 4 == 0)
        assert front.max() >= 2, "a non-convex mesh should show overlapping front faces"


def test_icosphere_with_transform_close_up():
    """Large triangles (subdivision 1) seen close up, under a rotation and non-uniform scale."""
    mesh = icosphere_mesh(1)
    m = rk.transform_matrix(translate=(0.2, -0.1, 0.3), rotate=(30.0, 45.0, 10.0), scale=(1.3, 0.7, 1.0))
    rng = np.random.default_rng(14)
    for k in range(4):
        cam = framing_camera((0.2, -0.1, 0.3), 1.3, random_direction(rng), 96, 80, distance=1.6)
        check_closed(mesh, cam, convex=True, transform=m)


# ------------------------------------------------------------- exact edges through pixel centres
W = H = 64


def exact_camera():
    """Orthographic camera whose screen coordinates are exact: world (x, y, 0) maps to screen
    (x + W/2, H/2 - y) with no rounding (powers of two throughout)."""
    return rk.OrthographicCamera(eye=(0.0, 0.0, 5.0), target=(0.0, 0.0, 0.0), up=(0.0, 1.0, 0.0),
                                 view_height=float(H), width=W, height=H, near=1.0, far=10.0)


def world_of_screen(points):
    p = np.asarray(points, dtype=np.float64)
    return np.stack([p[:, 0] - W / 2, H / 2 - p[:, 1], np.zeros(len(p))], axis=1)


def ccw(tri):
    """Order three screen points counter-clockwise in NDC (y up), i.e. clockwise on screen."""
    (x0, y0), (x1, y1), (x2, y2) = tri
    area_screen = (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0)
    return [tri[0], tri[2], tri[1]] if area_screen > 0 else list(tri)


def per_triangle_coverage(triangles):
    """(count (H, W), list of masks): coverage of each screen triangle rendered alone."""
    cam = exact_camera()
    masks = []
    for tri in triangles:
        mesh = rk.Mesh(world_of_screen(ccw(tri)), [[0, 1, 2]], normals=np.tile([0.0, 0.0, 1.0], (3, 1)))
        masks.append(rk.render(mesh, camera=cam, lights=[], shading="flat", threads=1).mask.copy())
    return np.sum(masks, axis=0), masks


def test_exact_camera_maps_as_stated():
    s, _ = project(exact_camera(), world_of_screen([[10.5, 20.5], [0.0, 0.0], [63.5, 1.25]]))
    np.testing.assert_array_equal(s, [[10.5, 20.5], [0.0, 0.0], [63.5, 1.25]])


def test_vertical_edge_through_centres_goes_to_the_right_triangle():
    left = [(10.5, 5.5), (10.5, 25.5), (3.2, 15.1)]
    right = [(10.5, 5.5), (18.7, 14.3), (10.5, 25.5)]
    count, (m_left, m_right) = per_triangle_coverage([left, right])
    assert count.max() == 1, "a pixel covered twice"
    rows = np.arange(6, 25)                 # centres strictly between the end points
    assert np.all(m_right[rows, 10]) and not np.any(m_left[rows, 10])
    assert m_left[10:21, 9].all() and m_right[10:21, 11].all()


def test_horizontal_edge_through_centres_goes_to_the_lower_triangle():
    upper = [(4.5, 12.5), (30.5, 12.5), (17.3, 2.2)]
    lower = [(4.5, 12.5), (30.5, 12.5), (16.1, 27.9)]
    count, (m_upper, m_lower) = per_triangle_coverage([upper, lower])
    assert count.max() == 1
    cols = np.arange(5, 30)
    assert np.all(m_lower[12, cols]) and not np.any(m_upper[12, cols])


@pytest.mark.parametrize("a,b", [((4.5, 4.5), (24.5, 24.5)),      # slope 1
                                 ((4.5, 2.5), (14.5, 22.5)),      # dx/dy = 1/2
                                 ((2.5, 4.5), (42.5, 24.5)),      # dx/dy = 2
                                 ((40.5, 3.5), (20.5, 23.5)),     # slope -1
                                 ((5.5, 3.5), (11.5, 30.5)),      # dx/dy = 2/9 (inexact)
                                 # dx/dy = 29/14 and -15/11: the rounded slope put a centre
                                 # on the edge a few ulps to its right, or left
                                 ((2.5, 3.5), (60.5, 31.5)),
                                 ((50.5, 2.5), (5.5, 35.5))])
def test_diagonal_edge_through_centres_is_covered_once(a, b):
    check_shared_edge_ties(a, b)


def _span_of(tri, row):
    """The raster's columns [xs, xe) on ``row`` of the screen triangle ``tri`` (corners sorted
    by y as setup sorts them, the spans from its own helpers)."""
    (x0, y0), (x1, y1), (x2, y2) = sorted(tri, key=lambda p: p[1])
    s02, s01, s12, long_left = ts.edge_slopes(x0, y0, x1, y1, x2, y2)
    return ts.row_span(row, x0, y0, x1, y1, s02, s01, s12, long_left, 1 << 14)


def test_random_lattice_edges_give_their_centres_to_the_right_triangle():
    """Edges between random pixel centres whose slopes dx/dy are not whole numbers (so the
    edge's x at a row is rounded): every centre exactly on one is in the span of the
    triangle to its right (a left edge covers it) and not of the one to its left."""
    rng = np.random.default_rng(11)
    ties = 0
    for _ in range(3000):
        q = int(rng.integers(2, 40))
        p = int(rng.integers(-3 * q, 3 * q + 1))
        if np.gcd(p, q) != 1 or p % q == 0:
            continue
        k = int(rng.integers(2, 6))
        a = rng.integers(600, 4000, 2) + 0.5
        b = a + k * np.array([p, q])
        for m in range(1, k):  # the centres on the edge, strictly between its ends
            cx, cy = a + m * np.array([p, q])
            row, col = int(cy - 0.5), int(cx - 0.5)
            right = [tuple(a), tuple(b), (max(a[0], b[0]) + 5.0, (a[1] + b[1]) / 2)]
            left = [tuple(a), tuple(b), (min(a[0], b[0]) - 5.0, (a[1] + b[1]) / 2)]
            xs, xe = _span_of(right, row)
            assert xs <= col < xe, f"centre {(cx, cy)} on the edge {tuple(a)}-{tuple(b)} not " \
                                   f"in the span [{xs}, {xe}) of the triangle right of it"
            xs, xe = _span_of(left, row)
            assert not xs <= col < xe, f"centre {(cx, cy)} in the left triangle's [{xs}, {xe})"
            ties += 1
    assert ties > 3000


def check_shared_edge_ties(a, b, spread=9.0):
    """Two triangles sharing the edge a-b (pixel centres): no pixel covered twice, each
    centre exactly on the edge covered once, by the triangle to its right. Returns 1."""
    a, b = np.array(a), np.array(b)
    d = b - a
    normal = np.array([d[1], -d[0]]) / np.linalg.norm(d)
    mid = (a + b) / 2
    side1 = [tuple(a), tuple(b), tuple(np.clip(mid + (spread + 0.3) * normal, 0.2, W - 0.2))]
    side2 = [tuple(a), tuple(b), tuple(np.clip(mid - (spread - 0.3) * normal, 0.2, W - 0.2))]
    count, (m1, m2) = per_triangle_coverage([side1, side2])
    assert count.max() == 1, "a pixel covered twice"
    # pixel centres exactly on the edge, strictly between its end points
    on_edge = []
    for i in range(H):
        for j in range(W):
            p = np.array([j + 0.5, i + 0.5]) - a
            if p[0] * d[1] - p[1] * d[0] == 0.0 and 0.0 < (p @ d) < (d @ d):
                on_edge.append((i, j))
    assert on_edge
    for i, j in on_edge:
        assert count[i, j] == 1, f"pixel {(i, j)} on the shared edge covered {count[i, j]} times"
    # left edge rule: the triangle lying to the right of the edge (larger x) takes the centres
    right = m1 if normal[0] > 0 else m2
    for i, j in on_edge:
        assert right[i, j], f"pixel {(i, j)} on the edge {a}-{b} went to the left triangle"
    return 1


def test_fan_around_a_pixel_centre_vertex():
    """Eight triangles around a vertex at a pixel centre, spokes along a row, a column and
    diagonals of centres: the vertex pixel and every spoke pixel are covered exactly once."""
    cx, cy = 30.5, 30.5
    rim = [(cx + 12, cy), (cx + 12, cy - 12), (cx, cy - 12), (cx - 12, cy - 12),
           (cx - 12, cy), (cx - 12, cy + 12), (cx, cy + 12), (cx + 12, cy + 12)]
    tris = [[(cx, cy), rim[k], rim[(k + 1) % 8]] for k in range(8)]
    count, _ = per_triangle_coverage(tris)
    assert count.max() == 1
    # the half-open square of pixels [18, 42) x [18, 42): inside, left and top edges covered
    expected = np.zeros((H, W), dtype=np.int64)
    expected[18:42, 18:42] = 1
    np.testing.assert_array_equal(count, expected)


def test_grid_of_pixel_centre_vertices_is_tiled_exactly_once():
    """A grid whose vertices sit at pixel centres, interior vertices jittered by whole pixels and
    random diagonals: the triangles tile the half-open pixel rectangle exactly once (top-left
    rule on the outer boundary: top and left rows/columns in, bottom and right out)."""
    rng = np.random.default_rng(5)
    n = 6
    step = 9
    x0 = y0 = 4
    grid = np.zeros((n + 1, n + 1, 2))
    for i in range(n + 1):
        for j in range(n + 1):
            x, y = x0 + j * step + 0.5, y0 + i * step + 0.5
            if 0 < i < n and 0 < j < n:
                x += rng.integers(-3, 4)
                y += rng.integers(-3, 4)
            grid[i, j] = (x, y)
    tris = []
    for i in range(n):
        for j in range(n):
            p00, p01, p10, p11 = grid[i, j], grid[i, j + 1], grid[i + 1, j], grid[i + 1, j + 1]
            if rng.random() < 0.5:
                tris += [[p00, p01, p11], [p00, p11, p10]]
            else:
                tris += [[p00, p01, p10], [p01, p11, p10]]
    count, _ = per_triangle_coverage([[tuple(p) for p in t] for t in tris])
    expected = np.zeros((H, W), dtype=np.int64)
    expected[y0:y0 + n * step, x0:x0 + n * step] = 1
    bad = count != expected
    assert not bad.any(), (f"{bad.sum()} pixels wrong, e.g. {list(zip(*np.nonzero(bad)))[:5]} "
                           f"counts {count[bad][:5]}")
    # and the whole grid as one mesh covers the same pixels with no depth test surprises
    v = world_of_screen(grid.reshape(-1, 2))
    index = {tuple(p): k for k, p in enumerate(grid.reshape(-1, 2).tolist())}
    faces = [[index[tuple(p)] for p in ccw([tuple(q) for q in t])] for t in tris]
    frame = rk.render(rk.Mesh(v, faces, normals=np.tile([0.0, 0.0, 1.0], (len(v), 1))),
                      camera=exact_camera(), lights=[], shading="flat")
    np.testing.assert_array_equal(frame.mask, expected == 1)
