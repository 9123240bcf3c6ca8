"""Tests of the analytic reference, the primitive tessellations and the image metrics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rasterkern import analytic as A
from rasterkern import metrics as M
from rasterkern import primitives as P

MAT = dict(ka=0.1, kd=0.6, ks=0.4, shininess=24.0, color=(0.9, 0.5, 0.2), specular_color=(1.0, 1.0, 0.9))
LIGHTS = [("point", (2.0, 3.0, 6.0), (1.0, 1.0, 1.0)), ("directional", (1.0, -0.5, -1.0), (0.2, 0.3, 0.4))]
AMBIENT = (0.3, 0.3, 0.3)


def render(surface, view, proj, w, h, **kw):
    return A.render_analytic(surface, view, proj, w, h, lights=LIGHTS, ambient=AMBIENT, material=MAT, **kw)


# --------------------------------------------------------------------------- camera matrices


def test_look_at_matches_spec():
    eye, target, up = np.array([1.0, 2.0, 3.0]), np.array([-0.5, 0.2, 0.1]), np.array([0.0, 1.0, 0.0])
    V = A.look_at(eye, target, up)
    f = (target - eye) / np.linalg.norm(target - eye)
    s = np.cross(f, up)
    s /= np.linalg.norm(s)
    u = np.cross(s, f)
    np.testing.assert_allclose(V[0], [*s, -s @ eye], atol=1e-15)
    np.testing.assert_allclose(V[1], [*u, -u @ eye], atol=1e-15)
    np.testing.assert_allclose(V[2], [*-f, f @ eye], atol=1e-15)
    np.testing.assert_array_equal(V[3], [0, 0, 0, 1])
    # eye maps to the origin, target onto the -Z axis
    np.testing.assert_allclose(V @ [*eye, 1.0], [0, 0, 0, 1], atol=1e-14)
    tv = V @ [*target, 1.0]
    np.testing.assert_allclose(tv[:2], 0.0, atol=1e-14)
    assert tv[2] < 0


def test_perspective_and_orthographic_match_spec():
    fov, a, n, f = 50.0, 1.5, 0.2, 40.0
    t = math.tan(math.radians(fov) / 2)
    Pm = A.perspective(fov, a, n, f)
    ref = np.array(
        [[1 / (a * t), 0, 0, 0], [0, 1 / t, 0, 0], [0, 0, (f + n) / (n - f), 2 * f * n / (n - f)], [0, 0, -1, 0]]
    )
    np.testing.assert_allclose(Pm, ref, rtol=1e-15)
    # near plane -> ndc z = -1, far plane -> +1
    for zv, zn in ((-n, -1.0), (-f, 1.0)):
        c = Pm @ [0.0, 0.0, zv, 1.0]
        assert c[2] / c[3] == pytest.approx(zn, abs=1e-12)
    h = 3.0
    O = A.orthographic(h, a, n, f)
    top, right = h / 2, h / 2 * a
    ref = np.array(
        [[1 / right, 0, 0, 0], [0, 1 / top, 0, 0], [0, 0, -2 / (f - n), -(f + n) / (f - n)], [0, 0, 0, 1]]
    )
    np.testing.assert_allclose(O, ref, rtol=1e-15)


def test_pixel_rays_hit_pixel_centres():
    V = A.look_at((0.3, -0.2, 4.0), (0, 0, 0), (0, 1, 0))
    Pm = A.perspective(45.0, 2.0, 0.5, 20.0)
    w, h = 8, 4
    o, d = A.pixel_rays(V, Pm, w, h)
    for t in (0.0, 0.37, 0.999):
        X = o + t * d
        clip = np.c_[X, np.ones(len(X))] @ (Pm @ V).T
        ndc = clip[:, :3] / clip[:, 3:]
        sx = (ndc[:, 0] + 1) / 2 * w
        sy = (1 - ndc[:, 1]) / 2 * h
        ii, jj = np.divmod(np.arange(w * h), w)
        np.testing.assert_allclose(sx, jj + 0.5, atol=1e-9)
        np.testing.assert_allclose(sy, ii + 0.5, atol=1e-9)
    # origin on the near plane (view depth = near)
    depth0 = -(o @ V[2, :3] + V[2, 3])
    np.testing.assert_allclose(depth0, 0.5, rtol=1e-12)


# --------------------------------------------------------------------------- sphere


def _axis_camera(D=5.0, fov=40.0, size=129, near=0.1, far=100.0):
    V = A.look_at((0.0, 0.0, D), (0.0, 0.0, 0.0), (0.0, 1.0, 0.0))
    Pm = A.perspective(fov, 1.0, near, far)
    return V, Pm


def test_sphere_silhouette_matches_projected_disc():
    D, r, fov, size = 5.0, 1.0, 40.0, 129
    V, Pm = _axis_camera(D, fov, size)
    out = render(A.Sphere((0, 0, 0), r), V, Pm, size, size)
    mask = out["mask"]
    t = math.tan(math.radians(fov) / 2)
    # projected disc: cone half-angle asin(r/D), radius tan(alpha)/t in NDC units
    alpha = math.asin(r / D)
    rho_px = math.tan(alpha) / t * (size / 2)
    area = math.pi * rho_px**2
    assert abs(mask.sum() - area) / area < 0.03
    # exact per-pixel criterion: covered iff the pixel-centre ray's angle to the axis < alpha
    jj, ii = np.meshgrid(np.arange(size), np.arange(size))
    x = 2 * (jj + 0.5) / size - 1
    y = 1 - 2 * (ii + 0.5) / size
    tan_theta = np.hypot(x * t, y * t)
    inside = tan_theta < math.tan(alpha)
    clear = np.abs(tan_theta - math.tan(alpha)) > 1e-9
    np.testing.assert_array_equal(mask[clear], inside[clear])
    # background exactly 0, depth inf where empty
    assert np.all(out["color"][~mask] == 0.0)
    assert np.all(np.isinf(out["depth"][~mask]))
    assert np.all(np.isfinite(out["depth"][mask]))


def test_sphere_centre_pixel_is_model_at_nearest_point():
    D, r, size = 5.0, 1.0, 65  # odd size: the centre pixel's ray is the optical axis
    V, Pm = _axis_camera(D, 40.0, size)
    out = render(A.Sphere((0, 0, 0), r), V, Pm, size, size)
    c = size // 2
    p = np.array([0.0, 0.0, r])
    n = np.array([0.0, 0.0, 1.0])
    expected = A.shade(n, p, (0.0, 0.0, D), None, LIGHTS, AMBIENT, MAT)
    np.testing.assert_allclose(out["color"][c, c], expected, rtol=1e-12, atol=1e-14)
    assert out["depth"][c, c] == pytest.approx(D - r, rel=1e-12)
    np.testing.assert_allclose(out["position"][c, c], p, atol=1e-12)
    # hand-evaluated model at that point (first light only, second is behind the surface?)
    C, S = np.array(MAT["color"]), np.array(MAT["specular_color"])
    I = MAT["ka"] * np.array(AMBIENT) * C
    for kind, vec, rgb in LIGHTS:
        L = np.array(vec) - p if kind == "point" else -np.array(vec)
        L = L / np.linalg.norm(L)
        ndl = n @ L
        Rv = 2 * ndl * n - L
        Vv = np.array([0, 0, D]) - p
        Vv /= np.linalg.norm(Vv)
        spec = MAT["ks"] * S * max(min(Rv @ Vv, 1.0), 0.0) ** MAT["shininess"] if ndl > 0 else 0.0
        I = I + np.array(rgb) * (MAT["kd"] * C * max(ndl, 0.0) + spec)
    np.testing.assert_allclose(out["color"][c, c], I, rtol=1e-12)


def test_sphere_orthographic_disc_and_depth():
    r, size, h = 1.0, 64, 3.0
    V = A.look_at((0.0, 0.0, 6.0), (0, 0, 0), (0, 1, 0))
    O = A.orthographic(h, 1.0, 0.5, 20.0)
    out = render(A.Sphere((0, 0, 0), r), V, O, size, size, ortho=True)
    jj, ii = np.meshgrid(np.arange(size), np.arange(size))
    x = (2 * (jj + 0.5) / size - 1) * h / 2
    y = (1 - 2 * (ii + 0.5) / size) * h / 2
    rr = np.hypot(x, y)
    clear = np.abs(rr - r) > 1e-9
    np.testing.assert_array_equal(out["mask"][clear], (rr < r)[clear])
    m = out["mask"]
    np.testing.assert_allclose(out["depth"][m], 6.0 - np.sqrt(r * r - rr[m] ** 2), rtol=1e-12)
    # auto-detection of the orthographic matrix gives the same image
    out2 = render(A.Sphere((0, 0, 0), r), V, O, size, size, ortho=None)
    np.testing.assert_array_equal(out2["color"], out["color"])
    # orthographic V is constant (+Z here): shade with view_dir reproduces the image
    col = A.shade(out["normal"][m], out["position"][m], None, (0, 0, 1), LIGHTS, AMBIENT, MAT)
    np.testing.assert_allclose(out["color"][m], col, rtol=1e-13)


def test_far_and_near_planes_clip():
    V, _ = _axis_camera()
    s = A.Sphere((0, 0, 0), 1.0)
    # far plane in front of the sphere: nothing visible
    assert not render(s, V, A.perspective(40.0, 1.0, 0.1, 3.9), 32, 32)["mask"].any()
    # near plane beyond the sphere's front point: the first crossing is the exit (inside view)
    out = render(s, V, A.perspective(40.0, 1.0, 4.5, 100.0), 33, 33)
    assert out["depth"][16, 16] == pytest.approx(6.0, rel=1e-12)


# --------------------------------------------------------------------------- torus


def _torus_reference_t(tor, o, d):
    """Nearest non-negative real root by numpy.roots (slow; few rays only)."""
    out = np.full(len(o), np.inf)
    R, r = tor.major_radius, tor.minor_radius
    for i in range(len(o)):
        oc, di = o[i] - tor.center, d[i]
        quad = [di @ di, 2 * oc @ di, oc @ oc + R * R - r * r]
        q = 4 * R * R * np.array([di[0] ** 2 + di[1] ** 2, 2 * (oc[0] * di[0] + oc[1] * di[1]), oc[0] ** 2 + oc[1] ** 2])
        poly = np.polymul(quad, quad) - np.r_[0.0, 0.0, q]
        roots = np.roots(poly)
        real = roots[np.abs(roots.imag) <= 1e-7 * np.abs(roots).max()].real
        real = real[real >= 0]
        if real.size:
            out[i] = real.min()
    return out


def test_torus_hits_are_on_surface_with_unit_normals():
    tor = A.Torus(center=(0.1, -0.2, 0.3), major_radius=1.0, minor_radius=0.35)
    V = A.look_at((0.5, -3.0, 2.0), (0.1, -0.2, 0.3), (0, 0, 1))
    out = render(tor, V, A.perspective(45.0, 1.0, 0.1, 100.0), 96, 96)
    m = out["mask"]
    assert 1000 < m.sum() < 96 * 96
    pts = out["position"][m]
    assert np.abs(tor.implicit(pts)).max() < 1e-12
    assert np.abs(tor.quartic(pts)).max() < 1e-11
    nrm = out["normal"][m]
    np.testing.assert_allclose(np.linalg.norm(nrm, axis=1), 1.0, atol=1e-14)
    # normal = normalized gradient of the quartic
    q = pts - tor.center
    R, r = 1.0, 0.35
    k = (q * q).sum(1) + R * R - r * r
    g = 4 * k[:, None] * q - 8 * R * R * np.c_[q[:, 0], q[:, 1], np.zeros(len(q))]
    g /= np.linalg.norm(g, axis=1, keepdims=True)
    np.testing.assert_allclose(nrm, g, atol=1e-9)
    # front-facing first hits
    eye = np.linalg.inv(V)[:3, 3]
    assert np.all(((eye - pts) * nrm).sum(1) > 0)


def test_torus_first_root_matches_polynomial_roots():
    rng = np.random.default_rng(7)
    tor = A.Torus(center=(0.2, 0.1, -0.3), major_radius=1.3, minor_radius=0.5)
    n = 400
    o = rng.normal(size=(n, 3)) * 3.0
    o[:50] = tor.center + [1.3, 0.0, 0.0] + rng.normal(size=(50, 3)) * 0.1  # starts inside the tube
    d = (rng.normal(size=(n, 3)) - o) * rng.uniform(0.2, 3.0, size=(n, 1))
    t = tor.intersect(o, d)
    ref = _torus_reference_t(tor, o, d)
    assert np.isfinite(t).sum() > 100
    np.testing.assert_array_equal(np.isfinite(t), np.isfinite(ref))
    hit = np.isfinite(t)
    np.testing.assert_allclose(t[hit], ref[hit], rtol=1e-7)
    # residual relative to the scale of the torus
    assert np.abs(tor.implicit(o[hit] + t[hit, None] * d[hit])).max() < 1e-9 * tor.major_radius
    # t_min / t_max window
    t2 = tor.intersect(o, d, t_min=t + 1e-6)
    assert np.all(t2[hit] > t[hit])
    assert np.all(np.isinf(tor.intersect(o, d, t_max=np.where(hit, t, 1.0) * (1 - 1e-9))[hit]))


def test_torus_face_on_view_shows_the_hole():
    tor = A.Torus(major_radius=1.0, minor_radius=0.35)
    V = A.look_at((0.0, 0.0, 5.0), (0, 0, 0), (0, 1, 0))
    out = render(tor, V, A.orthographic(3.0, 1.0, 0.1, 20.0), 65, 65, ortho=True)
    m = out["mask"]
    assert not m[32, 32]  # the hole
    # annulus of radii R - r .. R + r (orthographic, face-on)
    jj, ii = np.meshgrid(np.arange(65), np.arange(65))
    x = (2 * (jj + 0.5) / 65 - 1) * 1.5
    y = (1 - 2 * (ii + 0.5) / 65) * 1.5
    rr = np.hypot(x, y)
    clear = (np.abs(rr - 0.65) > 1e-9) & (np.abs(rr - 1.35) > 1e-9)
    np.testing.assert_array_equal(m[clear], ((rr > 0.65) & (rr < 1.35))[clear])
    # z of the visible top surface
    np.testing.assert_allclose(out["position"][m][:, 2], np.sqrt(0.35**2 - (rr[m] - 1.0) ** 2), atol=1e-12)


# --------------------------------------------------------------------------- ellipsoid


def test_ellipsoid_with_equal_radii_equals_sphere():
    V = A.look_at((0.7, 1.2, 4.0), (0.1, 0.0, 0.0), (0, 1, 0))
    Pm = A.perspective(40.0, 1.25, 0.1, 50.0)
    s = render(A.Sphere((0.1, 0.0, 0.0), 0.8), V, Pm, 80, 64)
    e = render(A.Ellipsoid((0.1, 0.0, 0.0), (0.8, 0.8, 0.8)), V, Pm, 80, 64)
    diff = s["mask"] != e["mask"]
    assert diff.sum() <= 2  # at most pixels exactly on the silhouette
    both = s["mask"] & e["mask"]
    np.testing.assert_allclose(e["color"][both], s["color"][both], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(e["depth"][both], s["depth"][both], rtol=1e-12)


def test_ellipsoid_hits_and_normals():
    ell = A.Ellipsoid((0.0, 0.2, 0.0), (1.0, 0.7, 0.5))
    V = A.look_at((2.0, 1.5, 3.0), (0, 0.2, 0), (0, 1, 0))
    out = render(ell, V, A.perspective(40.0, 1.0, 0.1, 50.0), 64, 64)
    m = out["mask"]
    pts = out["position"][m]
    q = (pts - ell.center) / ell.radii
    np.testing.assert_allclose((q * q).sum(1), 1.0, atol=1e-12)
    g = (pts - ell.center) / ell.radii**2
    g /= np.linalg.norm(g, axis=1, keepdims=True)
    np.testing.assert_allclose(out["normal"][m], g, atol=1e-14)


# --------------------------------------------------------------------------- reflection model


def test_shade_special_cases():
    N = np.array([[0.0, 0.0, 1.0]])
    Pp = np.zeros((1, 3))
    mat = dict(MAT, ka=0.0, kd=0.0, ks=1.0, shininess=0.0)
    # n = 0: specular factor is 1 wherever N.L > 0, even with R.V < 0
    out = A.shade(N, Pp, None, (1.0, 0.0, 0.0), [("directional", (0, -1, -1), (1, 1, 1))], (0, 0, 0), mat)
    np.testing.assert_allclose(out[0], MAT["specular_color"])
    # light below the surface: ambient only
    mat2 = dict(MAT, shininess=0.0)
    out = A.shade(N, Pp, (0, 0, 5), None, [("point", (0, 0, -3), (1, 1, 1))], AMBIENT, mat2)
    np.testing.assert_allclose(out[0], MAT["ka"] * np.array(AMBIENT) * MAT["color"])
    # mirror configuration: R.V = 1 -> full specular
    out = A.shade(N, Pp, (0, 0, 5), None, [("directional", (0, 0, -1), (1, 1, 1))], (0, 0, 0), MAT)
    expected = MAT["kd"] * np.array(MAT["color"]) + MAT["ks"] * np.array(MAT["specular_color"])
    np.testing.assert_allclose(out[0], expected, rtol=1e-14)
    with pytest.raises(ValueError, match="exactly one"):
        A.shade(N, Pp, None, None, [], AMBIENT, MAT)
    with pytest.raises(ValueError, match="missing"):
        A.shade(N, Pp, (0, 0, 1), None, [], AMBIENT, {"ka": 1.0})
    with pytest.raises(ValueError, match="kind"):
        A.shade(N, Pp, (0, 0, 1), None, [("spot", (0, 0, 1), (1, 1, 1))], AMBIENT, MAT)


# --------------------------------------------------------------------------- primitives


def _edges_unique(faces):
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    return np.unique(np.sort(e, axis=1), axis=0)


def _check_closed_oriented(faces):
    """Every directed edge appears once and its reverse once (closed, consistently oriented)."""
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    key = e[:, 0] * (faces.max() + 1) + e[:, 1]
    rkey = e[:, 1] * (faces.max() + 1) + e[:, 0]
    assert np.unique(key).size == key.size
    assert np.array_equal(np.sort(key), np.sort(rkey))


CASES = [
    ("icosphere", dict(subdivisions=0, radius=1.5, center=(1.0, -2.0, 0.5)), 2),
    ("icosphere", dict(subdivisions=3), 2),
    ("uv_sphere", dict(rows=2, cols=3), 2),
    ("uv_sphere", dict(rows=12, cols=20, radius=0.7, center=(0.0, 1.0, 2.0)), 2),
    ("torus", dict(), 0),
    ("torus", dict(major_radius=2.0, minor_radius=0.5, major_segments=7, minor_segments=3, center=(1, 1, 1)), 0),
    ("ellipsoid", dict(), 2),
    ("ellipsoid", dict(radii=(0.3, 2.0, 1.1), subdivisions=2, center=(0.0, 0.0, -1.0)), 2),
]


@pytest.mark.parametrize("name,params", [(n, p) for n, p, _ in CASES]
                         + [("plane", dict()), ("plane", dict(size=3.0, segments=4, center=(1, 1, 1)))])
def test_a_primitive_s_box_holds_its_vertices_and_they_reach_it(name, params):
    """primitives.box, worked out from the parameters alone (what a job or scene file is
    checked with before anything is built), against the vertices built: it holds them, and
    for a fine tessellation they reach its sides (to 1 % of its size), so that a placement is
    refused by the box about where it would be by the vertices."""
    tess = P.make(name, **params)
    v = tess.vertices
    box = P.box(name, **params)
    assert np.all(box[0] <= v.min(axis=0) + 1e-12) and np.all(v.max(axis=0) <= box[1] + 1e-12)
    if len(tess.faces) >= 1000 or name == "plane":
        np.testing.assert_allclose(box, [v.min(axis=0), v.max(axis=0)],
                                   atol=0.01 * float(np.abs(box).max()))


@pytest.mark.parametrize("name,params,euler", CASES)
def test_primitive_topology_orientation_normals(name, params, euler):
    tess = P.make(name, **params)
    v, f, n = tess
    assert v.dtype == np.float64 and n.dtype == np.float64 and f.dtype == np.int64
    assert v.shape == n.shape and v.shape[1] == 3 and f.shape[1] == 3
    assert f.min() == 0 and f.max() == len(v) - 1
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-15)
    assert len(v) - len(_edges_unique(f)) + len(f) == euler
    _check_closed_oriented(f)

    surf = A.surface_for(name, **params)
    # vertices on the true surface, normals exact
    scale = max(np.abs(v - surf.center).max(), 1.0)
    assert np.abs(surf.implicit(v)).max() < 1e-13 * scale
    np.testing.assert_allclose(n, surf.normal(v), atol=1e-14)

    # faces CCW seen from outside: face normal points along the outward direction
    fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    assert np.all(np.linalg.norm(fn, axis=1) > 0)  # no degenerate triangles
    cen = v[f].mean(axis=1)
    if name == "torus":
        q = cen - surf.center
        rho = np.hypot(q[:, 0], q[:, 1])
        core = surf.major_radius * np.c_[q[:, 0] / rho, q[:, 1] / rho, np.zeros(len(q))]
        outward = q - core
    else:
        outward = cen - surf.center
    assert np.all((fn * outward).sum(1) > 0)
    assert np.all((fn * n[f].sum(axis=1)).sum(1) > 0)


@pytest.mark.parametrize("k", [0, 1, 2, 3, 4])
def test_icosphere_face_counts(k):
    v, f, _ = P.icosphere(k)
    assert len(f) == 20 * 4**k
    assert len(v) == 10 * 4**k + 2


def test_uv_sphere_and_torus_counts():
    v, f, n = P.uv_sphere(rows=5, cols=7)
    assert len(v) == 7 * 4 + 2 and len(f) == 2 * 7 * 4
    np.testing.assert_allclose(v[0], [0, 0, 1])
    np.testing.assert_allclose(v[-1], [0, 0, -1])
    v, f, n = P.torus(major_segments=9, minor_segments=5)
    assert len(v) == 45 and len(f) == 90
    np.testing.assert_allclose(v[:, 2].max(), 0.35 * math.sin(2 * math.pi / 5 * 1), rtol=1e-12)  # axis +Z


def test_registry_and_defaults():
    assert set(P.PRIMITIVES) == {"icosphere", "uv_sphere", "torus", "ellipsoid", "plane"}
    assert P.defaults("torus")["minor_radius"] == 0.35
    np.testing.assert_array_equal(P.make("icosphere", subdivisions=1).faces, P.icosphere(1).faces)


@pytest.mark.parametrize(
    "name,params,needle",
    [
        ("cube", {}, "cube"),
        (3, {}, "3"),
        ("torus", {"radius": 1.0}, "radius"),
        ("icosphere", {"subdivisions": 10}, "subdivisions"),
        ("icosphere", {"subdivisions": -1}, "subdivisions"),
        ("icosphere", {"subdivisions": 2.5}, "subdivisions"),
        ("icosphere", {"subdivisions": True}, "subdivisions"),
        ("icosphere", {"radius": 0.0}, "radius"),
        ("icosphere", {"radius": float("inf")}, "radius"),
        ("icosphere", {"radius": "1"}, "radius"),
        ("uv_sphere", {"cols": 2}, "cols"),
        ("uv_sphere", {"rows": 1}, "rows"),
        ("uv_sphere", {"center": (0, 0)}, "center"),
        ("uv_sphere", {"center": (0, float("nan"), 0)}, "center"),
        ("torus", {"major_segments": 2}, "major_segments"),
        ("torus", {"minor_segments": 0}, "minor_segments"),
        ("torus", {"minor_radius": -0.1}, "minor_radius"),
        ("torus", {"minor_radius": 1.5}, "minor_radius"),
        ("ellipsoid", {"radii": (1.0, -1.0, 1.0)}, "radii"),
        ("ellipsoid", {"radii": 1.0}, "radii"),
        ("ellipsoid", {"subdivisions": 12}, "subdivisions"),
        ("uv_sphere", {"rows": 40000, "cols": 40000}, "MAX_FACES"),
        ("icosphere", {"radius": 1e300}, r"reaches 1e\+300 from the origin"),
        ("plane", {"center": (0.0, -1e31, 0.0)}, r"reaches 1e\+31"),
        ("torus", {"major_radius": 6e29, "minor_radius": 5e29}, r"reaches 1.1e\+30"),
    ],
)
def test_make_rejects_bad_input(name, params, needle):
    """And check, which builds nothing, refuses the same with the same message."""
    with pytest.raises(ValueError, match=needle):
        P.make(name, **params)
    with pytest.raises(ValueError, match=needle):
        P.check(name, **params)


# --------------------------------------------------------------------------- metrics


def _disc_image(h=40, w=50, cx=20.0, cy=25.0, rad=12.0):
    jj, ii = np.meshgrid(np.arange(w), np.arange(h))
    d2 = (jj + 0.5 - cx) ** 2 + (ii + 0.5 - cy) ** 2
    mask = d2 < rad * rad
    img = np.zeros((h, w, 3))
    img[mask] = np.exp(-d2[mask] / 30.0)[:, None] * [0.8, 0.9, 1.0]
    return img, mask


def test_metrics_identical():
    img, mask = _disc_image()
    r = M.compare(img, mask, img, mask)
    assert r.psnr == math.inf and r.rmse == 0.0 and r.max_abs == 0.0 and r.mean_abs == 0.0
    assert r.iou == 1.0
    assert r.highlight_peak_error == 0.0 and r.highlight_pos_error == 0.0
    assert r.n_common == r.n_image == r.n_ref == r.n_union == mask.sum()
    assert r.highlight_centroid[0] == pytest.approx(20.0, abs=0.6)
    assert r.highlight_centroid[1] == pytest.approx(25.0, abs=0.6)
    assert M.psnr(img, img) == math.inf


def test_metrics_constant_offset():
    img, mask = _disc_image()
    off = 0.05
    r = M.compare(img + off * mask[..., None], mask, img, mask, peak=1.0)
    assert r.rmse == pytest.approx(off, rel=1e-12)
    assert r.psnr == pytest.approx(20 * math.log10(1.0 / off), rel=1e-12)
    assert r.max_abs == pytest.approx(off) and r.mean_abs == pytest.approx(off)
    assert r.highlight_peak_error == pytest.approx(off * M.LUMA_WEIGHTS.sum(), rel=1e-9)
    r2 = M.compare(img + off, mask, img, mask, peak=2.0)
    assert r2.psnr == pytest.approx(20 * math.log10(2.0 / off), rel=1e-12)
    assert M.psnr(img + off, img, peak=1.0) == pytest.approx(26.0205999, rel=1e-7)
    assert M.rmse(img + off, img) == pytest.approx(off)


def test_metrics_masks_and_highlight_shift():
    img, mask = _disc_image(cx=15.0)
    ref, rmask = _disc_image(cx=35.0, rad=10.0)
    disjoint = M.compare(img, mask & (np.arange(50) < 25)[None, :], ref, rmask & (np.arange(50) >= 25)[None, :])
    assert disjoint.iou == 0.0 and disjoint.n_common == 0
    assert math.isnan(disjoint.rmse) and math.isnan(disjoint.psnr)
    # highlight moved by 3 px along x inside a common mask
    img, mask = _disc_image(cx=23.0, rad=20.0)
    ref, rmask = _disc_image(cx=20.0, rad=20.0)
    r = M.compare(img, mask, ref, rmask)
    assert 0.0 < r.iou < 1.0
    assert r.n_union == r.n_common + r.n_image_only + r.n_ref_only
    assert r.highlight_pos_error == pytest.approx(3.0, abs=0.05)
    assert r.highlight_peak_error < 0.05
    assert M.luminance([1.0, 1.0, 1.0]) == pytest.approx(1.0)
    assert set(r.as_dict()) >= {"rmse", "psnr", "iou", "highlight_pos_error"}
    with pytest.raises(ValueError):
        M.compare(img, mask, ref[:10], rmask)
