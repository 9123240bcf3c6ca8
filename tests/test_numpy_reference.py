"""Analytic checks of the plain-numpy reference rasterizer (rasterkern.peers.numpy_raster)."""

import numpy as np
import pytest

from rasterkern.peers.numpy_raster import render_reference, shade

MODES = ["flat", "gouraud", "phong"]


# ----------------------------------------------------------------------------------------
# camera helpers (written from the shared conventions, independent of the renderer)
# ----------------------------------------------------------------------------------------

def look_at(eye, target, up=(0.0, 1.0, 0.0)):
    eye, target, up = (np.asarray(v, dtype=float) for v in (eye, target, up))
    f = target - eye
    f /= np.linalg.norm(f)
    s = np.cross(f, up)
    s /= np.linalg.norm(s)
    u = np.cross(s, f)
    V = np.eye(4)
    V[0, :3], V[0, 3] = s, -s @ eye
    V[1, :3], V[1, 3] = u, -u @ eye
    V[2, :3], V[2, 3] = -f, f @ eye
    return V


def perspective(fov_y, aspect, near, far):
    t = np.tan(np.radians(fov_y) / 2)
    P = np.zeros((4, 4))
    P[0, 0] = 1 / (aspect * t)
    P[1, 1] = 1 / t
    P[2, 2] = (far + near) / (near - far)
    P[2, 3] = 2 * far * near / (near - far)
    P[3, 2] = -1
    return P


def orthographic(view_height, aspect, near, far):
    top = view_height / 2
    right = top * aspect
    return np.array([[1 / right, 0, 0, 0],
                     [0, 1 / top, 0, 0],
                     [0, 0, -2 / (far - near), -(far + near) / (far - near)],
                     [0, 0, 0, 1.0]])


def view_to_world(view, pts_view):
    """Map view-space points (n, 3) to world space with the rigid view matrix."""
    R, t = view[:3, :3], view[:3, 3]
    return (np.asarray(pts_view, dtype=float) - t) @ R   # R^T (p - t)


def pixel_centres(width, height):
    jj, ii = np.meshgrid(np.arange(width), np.arange(height))
    return jj + 0.5, ii + 0.5


def pixel_rays(view, proj, width, height):
    """Per-pixel world ray (origin (3,), directions (H, W, 3)) through pixel centres.

    Directions have view-space z = -1, so the ray parameter equals the view depth.
    """
    px, py = pixel_centres(width, height)
    ndc_x = 2 * px / width - 1
    ndc_y = 1 - 2 * py / height
    d_view = np.stack([ndc_x / proj[0, 0], ndc_y / proj[1, 1], -np.ones_like(px)], axis=-1)
    R, t = view[:3, :3], view[:3, 3]
    eye = -R.T @ t
    return eye, d_view @ R


def ray_plane(eye, dirs, p0, n):
    """Parameter t (H, W) and point (H, W, 3) where rays hit the plane through p0 normal n."""
    t = ((p0 - eye) @ n) / (dirs @ n)
    return t, eye + t[..., None] * dirs


MATERIAL = dict(ka=0.2, kd=0.6, ks=0.5, shininess=20.0,
                color=(0.9, 0.5, 0.2), specular_color=(0.3, 0.6, 1.0))
AMBIENT = (0.3, 0.25, 0.2)


# ----------------------------------------------------------------------------------------
# (1) + (2) screen-facing rectangle: coverage, intensity and depth
# ----------------------------------------------------------------------------------------

W, H = 64, 48
EYE = np.array([1.3, 0.7, 4.2])
TARGET = np.array([0.2, -0.1, 0.3])
RECT = (10.3, 51.6, 7.2, 39.7)           # screen x0, x1, y0, y1; no pixel centre on an edge


def facing_rectangle(ortho):
    """Two CCW triangles in the plane through TARGET facing the camera, projecting exactly to
    the screen rectangle RECT. Returns vertices, faces, normals, view, proj, distance D."""
    view = look_at(EYE, TARGET)
    D = np.linalg.norm(TARGET - EYE)
    if ortho:
        proj = orthographic(3.0, W / H, 0.5, 20.0)
        sx = 1 / proj[0, 0]
        sy = 1 / proj[1, 1]
    else:
        proj = perspective(50.0, W / H, 0.5, 20.0)
        sx = D / proj[0, 0]
        sy = D / proj[1, 1]
    x0, x1, y0, y1 = RECT
    a0, a1 = (2 * x0 / W - 1) * sx, (2 * x1 / W - 1) * sx
    b1, b0 = (1 - 2 * y0 / H) * sy, (1 - 2 * y1 / H) * sy      # b0 < b1 (y up)
    quad_view = np.array([[a0, b0, -D], [a1, b0, -D], [a1, b1, -D], [a0, b1, -D]])
    verts = view_to_world(view, quad_view)
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    towards_camera = view[2, :3]          # -f
    normals = np.tile(towards_camera, (4, 1))
    return verts, faces, normals, view, proj, D


@pytest.mark.parametrize("ortho", [False, True])
@pytest.mark.parametrize("interpolation", ["perspective", "affine"])
@pytest.mark.parametrize("mode", MODES)
def test_facing_rectangle_coverage_intensity_depth(mode, interpolation, ortho):
    verts, faces, normals, view, proj, D = facing_rectangle(ortho)
    f = -view[2, :3]
    Ii = np.array([0.8, 0.9, 1.1])
    # Light travels along the viewing direction f, so L = -f = N everywhere: N.L = 1.
    # Ortho: V = -f, so R = N = V and R.V = 1. Perspective: V varies, so use n = 0 (factor 1).
    material = dict(MATERIAL, shininess=20.0 if ortho else 0.0)
    out = render_reference(verts, faces, normals, view, proj, W, H,
                           lights=[("directional", f * 2.5, Ii)], ambient=AMBIENT,
                           material=material, mode=mode, interpolation=interpolation,
                           ortho=ortho)
    mask, tie = out["mask"], out["edge_tie"]

    px, py = pixel_centres(W, H)
    x0, x1, y0, y1 = RECT
    expected = (px > x0) & (px < x1) & (py > y0) & (py < y1)
    # Only pixel centres on the shared diagonal may be undecided.
    assert tie.sum() <= 3
    assert not (mask & tie).any()
    assert np.array_equal(mask | tie, expected)
    assert mask.sum() > 900

    C = np.array(material["color"])
    S = np.array(material["specular_color"])
    analytic = (material["ka"] * np.array(AMBIENT) * C
                + Ii * (material["kd"] * C + material["ks"] * S))
    np.testing.assert_allclose(out["color"][mask], np.broadcast_to(analytic, (mask.sum(), 3)),
                               rtol=1e-12, atol=1e-12)
    assert np.all(out["color"][~mask] == 0)

    np.testing.assert_allclose(out["depth"][mask], D, rtol=1e-12)
    assert np.all(np.isinf(out["depth"][~mask]))
    assert set(np.unique(out["face_id"][mask])) == {0, 1}
    assert np.all(out["face_id"][~mask] == -1)


def test_far_plane_discards():
    verts, faces, normals, view, proj, D = facing_rectangle(False)
    kw = dict(lights=[], ambient=AMBIENT, material=MATERIAL, mode="flat")
    assert render_reference(verts, faces, normals, view, proj, W, H, far=D * 0.999,
                            **kw)["mask"].sum() == 0
    assert render_reference(verts, faces, normals, view, proj, W, H, far=D * 1.001,
                            **kw)["mask"].sum() > 900
    # Default far derived from proj (20) keeps the rectangle at distance D ~ 4.1.
    assert render_reference(verts, faces, normals, view, proj, W, H, **kw)["mask"].sum() > 900


def test_nearest_wins_and_exact_tie_keeps_earlier():
    verts, faces, normals, view, proj, D = facing_rectangle(False)
    f = -view[2, :3]
    near_verts = verts - 0.5 * f            # same quad moved towards the camera
    kw = dict(lights=[], ambient=AMBIENT, material=MATERIAL, mode="flat")
    allv = np.concatenate([verts, near_verts])
    alln = np.concatenate([normals, normals])
    for order in ([0, 1], [1, 0]):
        blocks = [faces + 4 * k for k in order]
        out = render_reference(allv, np.concatenate(blocks), alln, view, proj, W, H, **kw)
        # The near copy has faces 2, 3 when submitted second, 0, 1 when first.
        near_ids = {2, 3} if order == [0, 1] else {0, 1}
        assert set(np.unique(out["face_id"][out["mask"]])) <= near_ids
        np.testing.assert_allclose(out["depth"][out["mask"]], D - 0.5, rtol=1e-12)
    # Identical duplicate: the earlier copy wins everywhere.
    out = render_reference(np.concatenate([verts, verts]), np.concatenate([faces, faces + 4]),
                           alln, view, proj, W, H, **kw)
    assert set(np.unique(out["face_id"][out["mask"]])) == {0, 1}


# ----------------------------------------------------------------------------------------
# (3) near plane
# ----------------------------------------------------------------------------------------

def test_triangle_behind_camera_renders_nothing():
    view = look_at(EYE, TARGET)
    proj = perspective(60.0, 1.0, 1.0, 50.0)
    tri_view = np.array([[-1.0, -1.0, 2.0], [1.0, -1.0, 2.0], [0.0, 1.0, 3.0]])   # z > 0
    for tri in (tri_view, tri_view[::-1]):
        verts = view_to_world(view, tri)
        out = render_reference(verts, np.array([[0, 1, 2]]), np.tile(view[2, :3], (3, 1)),
                               view, proj, 48, 48, lights=[], ambient=AMBIENT,
                               material=MATERIAL, mode="phong", cull_backfaces=False)
        assert not out["mask"].any()
        assert not out["edge_tie"].any()


@pytest.mark.parametrize("interpolation", ["perspective", "affine"])
def test_triangle_crossing_near_plane(interpolation):
    """A floor triangle reaching behind the camera: coverage and depth match ray casting."""
    near = 1.0
    n = 64
    view = look_at(EYE, TARGET)
    proj = perspective(60.0, 1.0, near, 50.0)
    # Horizontal (in view space) triangle at y_view = -0.5 from depth 4 to behind the camera.
    tri_view = np.array([[-1.5, -0.5, -4.0], [0.0, -0.5, 2.0], [1.5, -0.5, -4.0]])
    verts = view_to_world(view, tri_view)
    up_view = view[1, :3]
    normals = np.tile(up_view, (3, 1))
    out = render_reference(verts, np.array([[0, 1, 2]]), normals, view, proj, n, n,
                           lights=[("point", verts.mean(axis=0) + 2 * up_view, (1, 1, 1))],
                           ambient=AMBIENT, material=MATERIAL, mode="phong",
                           interpolation=interpolation)
    mask, depth, tie = out["mask"], out["depth"], out["edge_tie"]
    assert mask.sum() > 100
    assert np.all(depth[mask] >= near * (1 - 1e-12))

    # Ray cast every pixel centre onto the triangle's plane.
    eye, dirs = pixel_rays(view, proj, n, n)
    plane_n = np.cross(verts[1] - verts[0], verts[2] - verts[0])
    with np.errstate(divide="ignore", invalid="ignore"):
        t, X = ray_plane(eye, dirs, verts[0], plane_n)
    # World barycentrics of the hit point.
    T = np.column_stack([verts[1] - verts[0], verts[2] - verts[0]])
    uv = np.linalg.lstsq(T, (X - verts[0]).reshape(-1, 3).T, rcond=None)[0].T.reshape(n, n, 2)
    bary = np.stack([1 - uv[..., 0] - uv[..., 1], uv[..., 0], uv[..., 1]], axis=-1)
    hit = np.isfinite(t) & (t >= near) & np.all(bary > 0, axis=-1)
    # Stay away from boundaries (triangle edges and the clipped near edge).
    margin = 1e-6
    clear = np.isfinite(t) & (np.abs(t - near) > margin) & np.all(np.abs(bary) > margin, axis=-1)
    clear &= ~tie
    assert np.array_equal(mask[clear], hit[clear])
    assert np.all(mask <= hit | ~clear)
    np.testing.assert_allclose(depth[mask], t[mask], rtol=1e-9)
    # The near clip is visible: the bottom image rows, where the floor is nearer than `near`,
    # stay empty, and some fragments come close to the near plane.
    assert (clear & (t > 0) & (t < near) & np.all(bary > 0, axis=-1)).sum() > 50
    assert not mask[-3:].any()
    assert depth[mask].min() < 1.1 * near


# ----------------------------------------------------------------------------------------
# (4) back-face culling
# ----------------------------------------------------------------------------------------

@pytest.mark.parametrize("mode", MODES)
def test_backface_culling(mode):
    n = 48
    view = look_at(EYE, TARGET)
    proj = perspective(55.0, 1.0, 0.5, 30.0)
    tri_view = np.array([[-1.2, -0.9, -4.0], [1.4, -0.6, -4.6], [-0.1, 1.1, -3.5]])  # CCW
    verts = view_to_world(view, tri_view)
    rng = np.random.default_rng(3)
    normals = view[2, :3] + 0.3 * rng.standard_normal((3, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    kw = dict(lights=[("point", EYE + np.array([0.5, 1.0, 0.3]), (1.0, 0.9, 0.8)),
                      ("directional", -view[2, :3] + 0.2, (0.3, 0.3, 0.3))],
              ambient=AMBIENT, material=MATERIAL, mode=mode)
    front = render_reference(verts, np.array([[0, 1, 2]]), normals, view, proj, n, n, **kw)
    assert front["mask"].sum() > 200

    back_faces = np.array([[0, 2, 1]])                       # reversed winding
    culled = render_reference(verts, back_faces, normals, view, proj, n, n, **kw)
    assert not culled["mask"].any() and not culled["edge_tie"].any()

    # Culling off: rendered, lit with negated normals. Supplying negated vertex normals
    # therefore reproduces the front-facing image exactly.
    drawn = render_reference(verts, back_faces, -normals, view, proj, n, n,
                             cull_backfaces=False, **kw)
    assert np.array_equal(drawn["mask"], front["mask"])
    assert np.array_equal(drawn["edge_tie"], front["edge_tie"])
    np.testing.assert_allclose(drawn["color"], front["color"], rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(drawn["depth"][drawn["mask"]], front["depth"][front["mask"]],
                               rtol=1e-12)
    # With the original vertex normals the flip makes them point away from the camera-side
    # lights (gouraud/phong). Flat uses the geometric face normal, whose reversal by the winding
    # is undone by the flip, so it matches the front face whatever the vertex normals are.
    unflipped = render_reference(verts, back_faces, normals, view, proj, n, n,
                                 cull_backfaces=False, **kw)
    assert np.array_equal(unflipped["mask"], front["mask"])
    if mode == "flat":
        np.testing.assert_allclose(unflipped["color"], front["color"], rtol=1e-12, atol=1e-13)
    else:
        assert np.abs(unflipped["color"] - front["color"]).max() > 0.05


# ----------------------------------------------------------------------------------------
# (5) perspective-correct interpolation
# ----------------------------------------------------------------------------------------

def slanted_quad(view):
    """A quad receding from depth ~1.6 to ~9 (view space), as world vertices + faces."""
    quad_view = np.array([[-1.0, -1.0, -1.6], [1.0, -1.0, -1.6], [1.6, 1.2, -9.0],
                          [-1.6, 1.2, -9.0]])
    return view_to_world(view, quad_view), np.array([[0, 1, 2], [0, 2, 3]])


@pytest.mark.parametrize("mode", ["gouraud", "phong"])
def test_perspective_and_affine_differ(mode):
    n = 64
    view = look_at(EYE, TARGET)
    proj = perspective(60.0, 1.0, 0.5, 30.0)
    verts, faces = slanted_quad(view)
    normals = np.array([[1.0, 0.2, 0.4], [-0.5, 1.0, 0.3], [0.2, -0.3, 1.0], [0.6, 0.6, 0.6]])
    normals = normals @ view[:3, :3]                      # view-space normals -> world
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    kw = dict(lights=[("directional", -normals.mean(axis=0), (1.0, 1.0, 1.0))],
              ambient=AMBIENT, material=dict(MATERIAL, shininess=4.0), mode=mode)
    pc = render_reference(verts, faces, normals, view, proj, n, n,
                          interpolation="perspective", **kw)
    af = render_reference(verts, faces, normals, view, proj, n, n,
                          interpolation="affine", **kw)
    assert np.array_equal(pc["mask"], af["mask"])
    assert pc["mask"].sum() > 500
    np.testing.assert_array_equal(pc["depth"], af["depth"])   # depth never affine here
    diff = np.abs(pc["color"] - af["color"]).max()
    assert diff > 0.02
    flat_pc = render_reference(verts, faces, normals, view, proj, n, n,
                               interpolation="perspective", **dict(kw, mode="flat"))
    flat_af = render_reference(verts, faces, normals, view, proj, n, n,
                               interpolation="affine", **dict(kw, mode="flat"))
    np.testing.assert_array_equal(flat_pc["color"], flat_af["color"])


def test_gouraud_world_linear_intensity_is_reproduced():
    """Vertex normals chosen so that N.L is an affine function g of world position; with only
    diffuse light, perspective-correct Gouraud must give C * g(X) at the pixel's world point X."""
    n = 64
    view = look_at(EYE, TARGET)
    proj = perspective(60.0, 1.0, 0.5, 30.0)
    verts, faces = slanted_quad(view)

    d = np.array([0.3, -1.0, -0.4])                    # light travel direction
    L = -d / np.linalg.norm(d)
    T = np.cross(L, [1.0, 0.0, 0.0])
    T /= np.linalg.norm(T)                             # unit, perpendicular to L
    a = np.array([0.03, 0.05, -0.02])
    c = 0.5 - a @ verts.mean(axis=0)

    def g(X):
        return X @ a + c

    gv = g(verts)
    assert np.all((gv > 0.05) & (gv < 0.95))
    normals = gv[:, None] * L + np.sqrt(1 - gv ** 2)[:, None] * T   # unit, N.L = g
    material = dict(ka=0.0, kd=1.0, ks=0.0, shininess=10.0,
                    color=(1.0, 0.5, 0.25), specular_color=(1.0, 1.0, 1.0))
    kw = dict(lights=[("directional", d, (1.0, 1.0, 1.0))], ambient=(0.0, 0.0, 0.0),
              material=material, mode="gouraud")
    out = render_reference(verts, faces, normals, view, proj, n, n, **kw)
    mask = out["mask"]
    assert mask.sum() > 500

    eye, dirs = pixel_rays(view, proj, n, n)
    plane_n = np.cross(verts[1] - verts[0], verts[2] - verts[0])
    t, X = ray_plane(eye, dirs, verts[0], plane_n)
    expected = g(X)[..., None] * np.array(material["color"])
    np.testing.assert_allclose(out["color"][mask], expected[mask], rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(out["depth"][mask], t[mask], rtol=1e-10)

    affine = render_reference(verts, faces, normals, view, proj, n, n,
                              interpolation="affine", **kw)
    assert np.abs(affine["color"][mask] - expected[mask]).max() > 5e-3


# ----------------------------------------------------------------------------------------
# the reflection model itself
# ----------------------------------------------------------------------------------------

def test_shade_model_facts():
    mat = dict(ka=0.1, kd=0.7, ks=0.4, shininess=0.0, color=(1.0, 0.5, 0.2),
               specular_color=(0.2, 0.4, 0.8))
    Ia = np.array([0.5, 0.5, 0.5])
    C, S = np.array(mat["color"]), np.array(mat["specular_color"])
    N = np.array([[0.0, 0.0, 1.0]] * 3)
    P = np.zeros((3, 3))
    # Light from grazing-above, exactly tangent, and below the surface.
    Ls = [np.array([1.0, 0.0, 1.0]) / np.sqrt(2), np.array([1.0, 0.0, 0.0]),
          np.array([0.0, 0.6, -0.8])]
    ambient_term = 0.1 * Ia * C
    for L, nl in zip(Ls, [1 / np.sqrt(2), 0.0, -0.8]):
        # n = 0: specular factor is 1 whenever N.L > 0 (0^0 = 1 too), else 0.
        I = shade(N[0], P[0], None, (0.0, -1.0, 0.0), [("directional", -L, (1, 1, 1))], Ia, mat)
        spec = 0.4 * S if nl > 0 else 0.0
        np.testing.assert_allclose(I, ambient_term + 0.7 * C * max(nl, 0) + spec, atol=1e-15)
    # Point light with a perspective eye: mirror configuration gives R.V = 1.
    mat2 = dict(mat, shininess=50.0)
    I = shade(N, P, np.array([-1.0, 0.0, 1.0]), None,
              [("point", np.array([3.0, 0.0, 3.0]), (1.0, 2.0, 3.0))], Ia, mat2)
    Ii = np.array([1.0, 2.0, 3.0])
    np.testing.assert_allclose(I, np.tile(ambient_term + Ii * (0.7 * C / np.sqrt(2) + 0.4 * S),
                                          (3, 1)), rtol=1e-12)
