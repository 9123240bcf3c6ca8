"""Tests of the OpenGL (Mesa llvmpipe) peer renderer against analytic results and an
independent numpy evaluation of the conventions (ray casting + the reflection model)."""

from __future__ import annotations

import numpy as np
import pytest

from rasterkern.peers import gl

_OK, _WHY = gl.available()
pytestmark = pytest.mark.skipif(not _OK, reason=f"OpenGL peer unavailable: {_WHY}")

W = H = 64


# ----------------------------------------------------------------------------- camera helpers
def look_at(eye, target, up=(0.0, 1.0, 0.0)):
    eye, target, up = (np.asarray(a, dtype=np.float64) for a in (eye, target, up))
    f = target - eye
    f /= np.linalg.norm(f)
    s = np.cross(f, up)
    s /= np.linalg.norm(s)
    u = np.cross(s, f)
    return np.array([[*s, -s @ eye], [*u, -u @ eye], [*-f, f @ eye], [0, 0, 0, 1.0]])


def perspective(fov_y, aspect, near, far):
    t = np.tan(np.radians(fov_y) / 2)
    return np.array([[1 / (aspect * t), 0, 0, 0], [0, 1 / t, 0, 0],
                     [0, 0, (far + near) / (near - far), 2 * far * near / (near - far)],
                     [0, 0, -1, 0.0]])


def orthographic(view_height, aspect, near, far):
    top = view_height / 2
    right = top * aspect
    return np.array([[1 / right, 0, 0, 0], [0, 1 / top, 0, 0],
                     [0, 0, -2 / (far - near), -(far + near) / (far - near)], [0, 0, 0, 1.0]])


# ----------------------------------------------------------------------------- scene helpers
MAT = dict(ka=0.1, kd=0.6, ks=0.3, shininess=32.0, color=(1.0, 0.5, 0.25),
           specular_color=(0.9, 1.0, 0.8))
AMBIENT = (0.5, 0.6, 0.7)
LIGHT_I = (1.0, 0.9, 0.8)


def analytic_facing(mat=MAT, ambient=AMBIENT, li=LIGHT_I):
    """N = L = V (light along the view direction, surface facing the camera)."""
    C, S = np.asarray(mat["color"]), np.asarray(mat["specular_color"])
    return (mat["ka"] * np.asarray(ambient) * C
            + np.asarray(li) * (mat["kd"] * C + mat["ks"] * S))


def square(x0, x1, y0, y1, z=0.0, ccw=True, normal_z=1.0):
    V = np.array([[x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z]], dtype=np.float64)
    F = np.array([[0, 1, 2], [0, 2, 3]]) if ccw else np.array([[0, 2, 1], [0, 3, 2]])
    N = np.tile([0.0, 0.0, normal_z], (4, 1))
    return V, F, N


def shade_np(P, N, eye, to_cam, ortho, lights, ambient, mat):
    """The conventions' reflection model in float64; P, N (k, 3) -> (k, 3)."""
    P, N = np.atleast_2d(P), np.atleast_2d(N)
    C, S = np.asarray(mat["color"], float), np.asarray(mat["specular_color"], float)
    Vd = np.broadcast_to(to_cam, P.shape) if ortho else eye - P
    Vd = Vd / np.linalg.norm(Vd, axis=1, keepdims=True)
    out = np.tile(mat["ka"] * np.asarray(ambient, float) * C, (len(P), 1))
    n = mat["shininess"]
    for kind, vec, li in lights:
        vec = np.asarray(vec, float)
        if kind == "point":
            L = vec - P
            L = L / np.linalg.norm(L, axis=1, keepdims=True)
        else:
            L = np.broadcast_to(-vec / np.linalg.norm(vec), P.shape)
        nl = np.sum(N * L, axis=1)
        R = 2 * nl[:, None] * N - L
        rv = np.clip(np.sum(R * Vd, axis=1), 0.0, 1.0)
        spec = np.where(nl > 0, np.ones_like(rv) if n == 0 else rv ** n, 0.0)
        out += np.asarray(li, float) * (mat["kd"] * C * np.maximum(nl, 0)[:, None]
                                        + mat["ks"] * S * spec[:, None])
    return out


def pixel_rays(view, proj, w, h):
    """Per-pixel-centre rays (origin, unit direction), (h*w, 3) each, row 0 at the top."""
    jj, ii = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    x = jj / w * 2 - 1
    y = 1 - ii / h * 2
    inv = np.linalg.inv(proj @ view)

    def unproject(z):
        p = np.stack([x.ravel(), y.ravel(), np.full(x.size, z), np.ones(x.size)], axis=1) @ inv.T
        return p[:, :3] / p[:, 3:]

    a, b = unproject(-1.0), unproject(1.0)
    d = b - a
    return a, d / np.linalg.norm(d, axis=1, keepdims=True)


def ray_cast(V, F, O, D, cull=True, chunk=256):
    """Nearest hit per ray (Moller-Trumbore): triangle id (-1 = miss) and barycentrics."""
    v0, v1, v2 = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    e1, e2 = v1 - v0, v2 - v0
    fn = np.cross(e1, e2)
    tri = np.full(len(O), -1)
    bary = np.zeros((len(O), 3))
    for s in range(0, len(O), chunk):
        o, d = O[s:s + chunk, None, :], D[s:s + chunk, None, :]
        pv = np.cross(d, e2[None])
        det = np.sum(e1[None] * pv, axis=2)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / det
            tv = o - v0[None]
            u = np.sum(tv * pv, axis=2) * inv
            qv = np.cross(tv, e1[None])
            v = np.sum(d * qv, axis=2) * inv
            t = np.sum(e2[None] * qv, axis=2) * inv
        ok = (np.abs(det) > 1e-14) & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
        if cull:
            ok &= np.sum(fn[None] * d, axis=2) < 0
        t = np.where(ok, t, np.inf)
        k = np.argmin(t, axis=1)
        r = np.arange(len(k))
        hit = np.isfinite(t[r, k])
        tri[s:s + chunk] = np.where(hit, k, -1)
        bary[s:s + chunk] = np.stack([1 - u[r, k] - v[r, k], u[r, k], v[r, k]], axis=1)
    return tri, bary


def eye_of(view):
    inv = np.linalg.inv(view)
    return inv[:3, 3], inv[:3, 2] / np.linalg.norm(inv[:3, 2])


def reference(V, F, N, view, proj, lights, ambient, mat, mode, w, h, affine=False):
    """Numpy image (h, w, 3) and hit mask of the conventions, plus min barycentric per pixel."""
    O, D = pixel_rays(view, proj, w, h)
    tri, bary = ray_cast(V, F, O, D)
    hit = tri >= 0
    t = tri[hit]
    b = bary[hit]
    eye, to_cam = eye_of(view)
    if affine:  # screen-space barycentrics of the pixel centre in the projected triangle
        clip = np.hstack([V, np.ones((len(V), 1))]) @ (proj @ view).T
        scr = np.stack([(clip[:, 0] / clip[:, 3] + 1) / 2 * w,
                        (1 - clip[:, 1] / clip[:, 3]) / 2 * h], axis=1)
        jj, ii = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
        pc = np.stack([jj.ravel(), ii.ravel()], axis=1)[hit]
        a, bb, c = scr[F[t, 0]], scr[F[t, 1]], scr[F[t, 2]]

        def cross2(p, q):
            return p[:, 0] * q[:, 1] - p[:, 1] * q[:, 0]

        area = cross2(bb - a, c - a)
        b = np.stack([cross2(bb - pc, c - pc), cross2(c - pc, a - pc), cross2(a - pc, bb - pc)],
                     axis=1) / area[:, None]
    img = np.zeros((w * h, 3))
    if mode == "flat":
        tv = V[F[t]]
        fn = np.cross(tv[:, 1] - tv[:, 0], tv[:, 2] - tv[:, 0])
        fn /= np.linalg.norm(fn, axis=1, keepdims=True)
        img[hit] = shade_np(tv.mean(axis=1), fn, eye, to_cam, False, lights, ambient, mat)
    elif mode == "gouraud":
        vc = shade_np(V, N, eye, to_cam, False, lights, ambient, mat)
        img[hit] = np.einsum("kj,kjc->kc", b, vc[F[t]])
    else:
        P = np.einsum("kj,kjc->kc", b, V[F[t]])
        n = np.einsum("kj,kjc->kc", b, N[F[t]])
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        img[hit] = shade_np(P, n, eye, to_cam, False, lights, ambient, mat)
    minb = np.full(w * h, -1.0)
    minb[hit] = bary[hit].min(axis=1)
    return img.reshape(h, w, 3), hit.reshape(h, w), minb.reshape(h, w)


def sphere():
    trimesh = pytest.importorskip("trimesh")
    m = trimesh.creation.icosphere(subdivisions=3)
    V = np.asarray(m.vertices, dtype=np.float64)
    return V, np.asarray(m.faces), V / np.linalg.norm(V, axis=1, keepdims=True)


# ----------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def r64():
    r = gl.GLRenderer(W, H)
    yield r
    r.release()


ORTHO_VIEW = look_at((0, 0, 5), (0, 0, 0))
ORTHO_PROJ = orthographic(2.0, 1.0, 0.1, 100.0)
DIR_ALONG_VIEW = [("directional", (0.0, 0.0, -1.0), LIGHT_I)]


# ----------------------------------------------------------------------------- tests
def test_available_reports_llvmpipe():
    assert _OK and "llvmpipe" in _WHY.lower()


def test_depth_attachment_is_float32(r64):
    assert r64.depth_format == "float32"
    assert "llvmpipe" in r64.renderer.lower()


@pytest.mark.parametrize("mode", ["flat", "gouraud", "phong"])
def test_ortho_square_analytic(r64, mode):
    # x in [-0.75, 0.25], y in [0.25, 0.75]; ortho view height 2 -> screen = (ndc + 1) * 32.
    V, F, N = square(-0.75, 0.25, 0.25, 0.75)
    out = r64.render(V, F, N, ORTHO_VIEW, ORTHO_PROJ, lights=DIR_ALONG_VIEW, ambient=AMBIENT,
                     material=MAT, mode=mode, ortho=True)
    color, depth, mask = out["color"], out["depth"], out["mask"]
    assert color.shape == (H, W, 3) and color.dtype == np.float32
    assert depth.shape == (H, W) and depth.dtype == np.float32
    assert mask.shape == (H, W) and mask.dtype == bool
    want = np.zeros((H, W), bool)
    want[8:24, 8:40] = True  # rows from (1 - y) * 32: 8..24 (upper half), cols 8..40
    np.testing.assert_array_equal(mask, want)
    np.testing.assert_allclose(color[mask], np.tile(analytic_facing(), (mask.sum(), 1)),
                               rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(depth[mask], 5.0, rtol=1e-6)
    assert np.all(color[~mask] == 0) and np.all(np.isinf(depth[~mask]))


def test_row0_is_top(r64):
    V, F, N = square(-0.5, 0.5, 0.1, 0.9)  # upper half of NDC
    out = r64.render(V, F, N, ORTHO_VIEW, ORTHO_PROJ, lights=DIR_ALONG_VIEW, ambient=AMBIENT,
                     material=MAT, mode="flat", ortho=True)
    rows = np.nonzero(out["mask"].any(axis=1))[0]
    assert rows.max() < H // 2 and rows.min() > 0


@pytest.mark.parametrize("mode", ["flat", "gouraud", "phong"])
def test_perspective_square_analytic_with_zero_shininess(r64, mode):
    # n = 0: max(R.V, 0)^0 = 1 (0^0 = 1 guarded), so the perspective V does not matter.
    mat = dict(MAT, shininess=0.0)
    view = look_at((0, 0, 5), (0, 0, 0))
    proj = perspective(40.0, 1.0, 0.1, 100.0)
    x0, x1, y0, y1 = -0.6, 0.5, 0.1, 0.7
    V, F, N = square(x0, x1, y0, y1)
    out = r64.render(V, F, N, view, proj, lights=DIR_ALONG_VIEW, ambient=AMBIENT, material=mat,
                     mode=mode)
    k = 1 / (np.tan(np.radians(20.0)) * 5.0)  # ndc per world unit in the z = 0 plane
    sx = (np.array([x0, x1]) * k + 1) / 2 * W
    sy = (1 - np.array([y1, y0]) * k) / 2 * H
    c = np.arange(W) + 0.5
    for edges in (sx, sy):  # no pixel centre on an edge
        assert np.min(np.abs(c[:, None] - edges[None])) > 1e-2
    want = ((c[None, :] > sx[0]) & (c[None, :] < sx[1])
            & (c[:, None] > sy[0]) & (c[:, None] < sy[1]))
    np.testing.assert_array_equal(out["mask"], want)
    np.testing.assert_allclose(out["color"][want], np.tile(analytic_facing(mat), (want.sum(), 1)),
                               rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(out["depth"][want], 5.0, rtol=1e-6)  # view depth, not distance


@pytest.mark.parametrize("mode", ["flat", "gouraud", "phong"])
def test_square_point_light_matches_model(r64, mode):
    view = look_at((0.3, -0.4, 4.0), (0, 0, 0))
    proj = perspective(45.0, 1.0, 0.1, 100.0)
    V, F, N = square(-0.9, 0.9, -0.8, 0.8)
    lights = [("point", (0.4, 0.5, 1.2), (1.0, 0.8, 0.6)),
              ("directional", (0.3, 0.2, -1.0), (0.2, 0.3, 0.4))]
    mat = dict(MAT, shininess=20.0, ks=0.5)
    out = r64.render(V, F, N, view, proj, lights=lights, ambient=AMBIENT, material=mat,
                     mode=mode)
    ref, hit, minb = reference(V, F, N, view, proj, lights, AMBIENT, mat, mode, W, H)
    inner = hit & (minb > 1e-3)
    assert np.count_nonzero(out["mask"] != hit) <= 0.002 * W * H
    if mode == "phong":  # per pixel: exact model at the surface point
        np.testing.assert_allclose(out["color"][inner], ref[inner], atol=1e-5)
    else:
        np.testing.assert_allclose(out["color"][inner], ref[inner], atol=2e-6)
    # view depth of the plane: -z_view of the ray hit
    O, D = pixel_rays(view, proj, W, H)
    t = -O[:, 2] / D[:, 2]
    P = O + t[:, None] * D
    zv = -(np.hstack([P, np.ones((len(P), 1))]) @ view[2]).reshape(H, W)
    np.testing.assert_allclose(out["depth"][inner], zv[inner], rtol=1e-5)


@pytest.mark.parametrize("mode", ["flat", "gouraud", "phong"])
def test_sphere_matches_numpy_reference(mode):
    V, F, N = sphere()
    view = look_at((0, 0, 4), (0, 0, 0))
    proj = perspective(40.0, 1.0, 0.1, 100.0)
    lights = [("directional", (-1.0, -1.0, -1.0), (1.0, 1.0, 1.0))]
    mat = dict(MAT, shininess=40.0)
    with gl.GLRenderer(W, H) as r:
        out = r.render(V, F, N, view, proj, lights=lights, ambient=AMBIENT, material=mat,
                       mode=mode)
    ref, hit, minb = reference(V, F, N, view, proj, lights, AMBIENT, mat, mode, W, H)
    assert np.count_nonzero(out["mask"] != hit) <= 0.01 * hit.sum()
    both = out["mask"] & hit & (minb > (0.02 if mode == "flat" else 0.0))
    err = np.abs(out["color"][both] - ref[both]).max(axis=1)
    assert err.max() < 2e-5, err.max()  # float32 GLSL vs float64 numpy


def test_sphere_phong_vs_gouraud():
    from scipy import ndimage

    V, F, N = sphere()
    view = look_at((0, 0, 4), (0, 0, 0))
    proj = perspective(40.0, 1.0, 0.1, 100.0)
    lights = [("directional", (-0.3, -0.3, -1.0), (1.0, 1.0, 1.0))]
    res = {}
    with gl.GLRenderer(96, 96) as r:
        for n in (128.0, 1.0):
            mat = dict(MAT, shininess=n, ks=0.4)
            res[n] = {m: r.render(V, F, N, view, proj, lights=lights, ambient=AMBIENT,
                                  material=mat, mode=m) for m in ("phong", "gouraud")}
    for n in res:
        np.testing.assert_array_equal(res[n]["phong"]["mask"], res[n]["gouraud"]["mask"])
    interior = ndimage.binary_erosion(res[1.0]["phong"]["mask"], iterations=3)

    def diff(n):
        return np.abs(res[n]["phong"]["color"] - res[n]["gouraud"]["color"]).max(axis=2)[interior]

    # A sharp highlight (n = 128) is smeared/missed by Gouraud on 1280 triangles ...
    assert diff(128.0).max() > 0.1
    # ... while at n = 1 the two differ only by the O(h^2) interpolation error of this
    # icosphere (mean ~4e-3, max ~3e-2 with these coefficients).
    assert diff(1.0).mean() < 6e-3 and diff(1.0).max() < 5e-2
    assert diff(128.0).max() > 3 * diff(1.0).max()


@pytest.mark.parametrize("mode", ["flat", "gouraud", "phong"])
def test_backface_culling_and_two_sided_lighting(r64, mode):
    # Clockwise square seen from the camera, normals pointing away from the camera.
    V, F, N = square(-0.5, 0.5, -0.5, 0.5, ccw=False, normal_z=-1.0)
    kw = dict(lights=DIR_ALONG_VIEW, ambient=AMBIENT, material=MAT, mode=mode, ortho=True)
    culled = r64.render(V, F, N, ORTHO_VIEW, ORTHO_PROJ, **kw)
    assert not culled["mask"].any()
    shown = r64.render(V, F, N, ORTHO_VIEW, ORTHO_PROJ, cull_backfaces=False, **kw)
    m = shown["mask"]
    assert m.sum() == 32 * 32
    # lit with flipped normals -> facing the light and camera
    np.testing.assert_allclose(shown["color"][m], np.tile(analytic_facing(), (m.sum(), 1)),
                               rtol=1e-6, atol=1e-6)
    # the front face is unaffected by the culling switch
    Vf, Ff, Nf = square(-0.5, 0.5, -0.5, 0.5)
    a = r64.render(Vf, Ff, Nf, ORTHO_VIEW, ORTHO_PROJ, **kw)
    b = r64.render(Vf, Ff, Nf, ORTHO_VIEW, ORTHO_PROJ, cull_backfaces=False, **kw)
    np.testing.assert_array_equal(a["color"], b["color"])


def test_depth_test_nearest_wins_and_ties_keep_first(r64):
    kw = dict(lights=DIR_ALONG_VIEW, ambient=AMBIENT, material=MAT, mode="phong", ortho=True)
    # far square (z = 0) submitted first, near square (z = 1) second, overlapping
    Va, Fa, Na = square(-0.8, 0.2, -0.8, 0.2, z=0.0)
    Vb, Fb, Nb = square(-0.2, 0.8, -0.2, 0.8, z=1.0)
    for order in ((Va, Fa, Na, Vb, Fb, Nb), (Vb, Fb, Nb, Va, Fa, Na)):
        V = np.vstack([order[0], order[3]])
        F = np.vstack([order[1], order[4] + 4])
        N = np.vstack([order[2], order[5]])
        out = r64.render(V, F, N, ORTHO_VIEW, ORTHO_PROJ, **kw)
        assert out["depth"][32, 32] == pytest.approx(4.0, rel=1e-6)  # overlap: near one
        assert out["depth"][H - 10, 10] == pytest.approx(5.0, rel=1e-6)  # only far one
    # coincident squares, different normals: the first submitted wins every tie
    Vs, Fs, _ = square(-0.5, 0.5, -0.5, 0.5)
    n1 = np.tile([0.0, 0.0, 1.0], (4, 1))
    n2 = np.tile([0.0, 0.6, 0.8], (4, 1))
    imgs = []
    for na, nb in ((n1, n2), (n2, n1)):
        out = r64.render(np.vstack([Vs, Vs]), np.vstack([Fs, Fs + 4]), np.vstack([na, nb]),
                         ORTHO_VIEW, ORTHO_PROJ, **kw)
        single = r64.render(Vs, Fs, na, ORTHO_VIEW, ORTHO_PROJ, **kw)
        np.testing.assert_array_equal(out["color"], single["color"])
        imgs.append(out["color"])
    assert not np.allclose(imgs[0], imgs[1])


@pytest.mark.parametrize("mode", ["gouraud", "phong"])
def test_affine_vs_perspective_interpolation(r64, mode):
    # A floor receding from the camera with varying normals and a point light.
    V = np.array([[-1.0, -0.5, 1.0], [1.0, -0.5, 1.0], [1.0, -0.5, -6.0], [-1.0, -0.5, -6.0]])
    F = np.array([[0, 1, 2], [0, 2, 3]])
    N = np.array([[-0.3, 1.0, 0.2], [0.3, 1.0, 0.2], [0.3, 1.0, -0.2], [-0.3, 1.0, -0.2]])
    N /= np.linalg.norm(N, axis=1, keepdims=True)
    view = look_at((0, 0.5, 3), (0, -0.3, -2))
    proj = perspective(50.0, 1.0, 0.1, 100.0)
    lights = [("point", (0.0, 1.5, -1.5), (1.0, 1.0, 1.0))]
    mat = dict(MAT, shininess=8.0)
    res = {}
    for interp in ("perspective", "affine"):
        out = r64.render(V, F, N, view, proj, lights=lights, ambient=AMBIENT, material=mat,
                         mode=mode, interpolation=interp)
        ref, hit, minb = reference(V, F, N, view, proj, lights, AMBIENT, mat, mode, W, H,
                                   affine=interp == "affine")
        inner = out["mask"] & hit & (minb > 1e-3)
        assert inner.sum() > 500
        np.testing.assert_allclose(out["color"][inner], ref[inner], atol=1e-5)
        res[interp] = out
    np.testing.assert_array_equal(res["perspective"]["mask"], res["affine"]["mask"])
    # depth is the true view depth in both
    np.testing.assert_allclose(res["affine"]["depth"][inner], res["perspective"]["depth"][inner],
                               rtol=1e-5)
    m = res["affine"]["mask"]
    assert np.abs(res["affine"]["color"][m] - res["perspective"]["color"][m]).max() > 0.02


def test_lights_limit_and_sum(r64):
    V, F, N = square(-0.5, 0.5, -0.5, 0.5)
    kw = dict(ambient=(0, 0, 0), material=dict(MAT, ks=0.0), mode="phong", ortho=True)
    one = r64.render(V, F, N, ORTHO_VIEW, ORTHO_PROJ, lights=DIR_ALONG_VIEW, **kw)
    eight = r64.render(V, F, N, ORTHO_VIEW, ORTHO_PROJ, lights=DIR_ALONG_VIEW * 8, **kw)
    np.testing.assert_allclose(eight["color"], 8 * one["color"], rtol=1e-6)
    with pytest.raises(ValueError):
        r64.render(V, F, N, ORTHO_VIEW, ORTHO_PROJ, lights=DIR_ALONG_VIEW * 9, **kw)
    none = r64.render(V, F, N, ORTHO_VIEW, ORTHO_PROJ, lights=[], **kw)
    assert none["mask"].sum() == 32 * 32 and np.all(none["color"] == 0)


def test_two_renderers_interleaved_and_timing(r64):
    V, F, N = sphere()
    view = look_at((0, 0, 4), (0, 0, 0))
    proj = perspective(40.0, 1.0, 0.1, 100.0)
    kw = dict(lights=[("point", (2.0, 2.0, 3.0), (1.0, 1.0, 1.0))], ambient=AMBIENT,
              material=MAT, mode="phong")
    a = gl.GLRenderer(48, 40)
    b = gl.GLRenderer(48, 40)
    try:
        ra = a.render(V, F, N, view, proj, **kw)
        rb = b.render(V, F, N, view, proj, **kw)
        r64.render(V, F, N, view, proj, **kw)
        ra2 = a.render(V, F, N, view, proj, **kw)
        assert ra["color"].shape == (40, 48, 3) and ra["mask"].any()
        np.testing.assert_array_equal(ra["color"], rb["color"])
        np.testing.assert_array_equal(ra["color"], ra2["color"])
        times = a.time_render(V, F, N, view, proj, repeats=3, warmup=1, **kw)
        assert len(times) == 3 and all(t > 0 for t in times)
    finally:
        a.release()
        b.release()
    with pytest.raises(RuntimeError):
        a.render(V, F, N, view, proj, **kw)


_THREADS_SCRIPT = """
import glob, json, sys
import numpy as np
from rasterkern.peers import gl

def lp_threads():
    n = 0
    for f in glob.glob("/proc/self/task/*/comm"):
        try:
            n += open(f).read().startswith("llvmpipe")
        except OSError:
            pass
    return n

res = {}
V = np.array([[-1.0, -1, 0], [1, -1, 0], [0, 1, 0]]); F = np.array([[0, 1, 2]]); N = np.tile([0, 0, 1.0], (3, 1))
kw = dict(lights=[("directional", (0, 0, -1), (1, 1, 1))], ambient=(0, 0, 0),
          material=dict(ka=0, kd=1, ks=0, shininess=1, color=(1, 1, 1), specular_color=(1, 1, 1)),
          mode="flat", ortho=True)
P = np.diag([0.5, 0.5, -0.1, 1.0])
a = gl.GLRenderer(32, 32, threads=1); b = gl.GLRenderer(32, 32, threads=1)
res["t1"] = lp_threads()
try:
    gl.GLRenderer(8, 8, threads=3)
    res["mismatch"] = "no error"
except RuntimeError:
    res["mismatch"] = "RuntimeError"
img1 = a.render(V, F, N, np.eye(4), P, **kw)["color"]
a.release(); b.release()
c = gl.GLRenderer(32, 32, threads=3)
res["t3"] = lp_threads()
res["same"] = bool(np.array_equal(img1, c.render(V, F, N, np.eye(4), P, **kw)["color"]))
res["covered"] = int((img1 > 0).any(axis=2).sum())
c.release()
print(json.dumps(res))
"""


@pytest.mark.skipif(not __import__("sys").platform.startswith("linux"), reason="uses /proc")
def test_threads_option_sets_llvmpipe_thread_count():
    import json
    import os
    import subprocess
    import sys
    from pathlib import Path

    repo = Path(__file__).resolve().parents[1]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(repo), os.environ.get("PYTHONPATH", "")]))
    env.pop("LP_NUM_THREADS", None)
    proc = subprocess.run([sys.executable, "-c", _THREADS_SCRIPT], cwd=repo, env=env,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    res = json.loads(proc.stdout.strip().splitlines()[-1])
    assert res == {"t1": 1, "mismatch": "RuntimeError", "t3": 3, "same": True,
                   "covered": res["covered"]} and res["covered"] > 100


# ----------------------------------------------------------------------------- wireframe
def test_wireframe_draws_the_edges_in_the_material_colour(r64):
    # the square of test_ortho_square_analytic: rows 8..24, columns 8..40 on screen
    V, F, N = square(-0.75, 0.25, 0.25, 0.75)
    out = r64.render(V, F, N, ORTHO_VIEW, ORTHO_PROJ, lights=DIR_ALONG_VIEW, ambient=AMBIENT,
                     material=MAT, mode="wireframe", ortho=True)
    mask = out["mask"]
    np.testing.assert_array_equal(out["color"][mask], np.tile(np.float32(MAT["color"]),
                                                              (mask.sum(), 1)))
    rows, cols = np.nonzero(mask)
    assert rows.min() >= 7 and rows.max() <= 24 and cols.min() >= 7 and cols.max() <= 40
    # the four sides and the diagonal, and nothing else inside
    for r in range(9, 23):
        assert mask[r, 7:10].any() and mask[r, 38:41].any(), r
        on_diagonal = 40 - (r + 0.5 - 8) * 2   # the shared edge, (x, y) (40, 8) to (8, 24)
        inside = np.nonzero(mask[r, 10:38])[0] + 10
        assert len(inside) and np.all(np.abs(inside + 0.5 - on_diagonal) <= 2.0), (r, inside)
    np.testing.assert_allclose(out["depth"][mask], 5.0, rtol=1e-6)


def test_wireframe_hides_edges_behind_faces(r64):
    front = square(-0.75, 0.25, -0.5, 0.75, z=0.5)
    behind = square(-0.5, 0.0, -0.25, 0.5, z=-0.5)   # wholly behind the front square
    aside = square(0.4, 0.8, -0.5, 0.5, z=-0.5)      # behind it, but off to the side
    kw = dict(lights=DIR_ALONG_VIEW, ambient=AMBIENT, material=MAT, mode="wireframe", ortho=True)
    alone = r64.render(*front, ORTHO_VIEW, ORTHO_PROJ, **kw)["mask"]
    V = np.vstack([front[0], behind[0], aside[0]])
    F = np.vstack([front[1], behind[1] + 4, aside[1] + 8])
    N = np.vstack([front[2], behind[2], aside[2]])
    both = r64.render(V, F, N, ORTHO_VIEW, ORTHO_PROJ, **kw)["mask"]
    left = np.s_[:, :38]   # the front square's columns (screen x < 0.3)
    np.testing.assert_array_equal(both[left], alone[left])
    assert both[:, 44:].sum() > 40, "the edges beside it are drawn"


def test_wireframe_lines_lie_where_rasterkern_draws_them():
    rk = pytest.importorskip("rasterkern")
    from rasterkern.benchmark import _share_near  # the share the bench reports
    from rasterkern.peers.common import peer_inputs
    V, F, N = sphere()
    cam = rk.Camera(eye=(0.3, 0.5, 3.2), target=(0, 0, 0), width=96, height=80)
    obj = rk.SceneObject(rk.Mesh(V, F, normals=N), rk.Material(color=(0.2, 0.9, 0.4)),
                         "wireframe")
    frame = rk.render(rk.Scene(objects=[obj], camera=cam))
    kw = peer_inputs(obj, cam, [rk.PointLight((2, 2, 3), 1.0)], (0.1, 0.1, 0.1))
    kw.pop("ortho")
    with gl.GLRenderer(96, 80) as r:
        out = r.render(**kw, mode="wireframe")
    assert 0.9 < out["mask"].sum() / frame.mask.sum() < 1.1
    assert (_share_near(frame.mask, out["mask"]) > 0.99
            and _share_near(out["mask"], frame.mask) > 0.99)
