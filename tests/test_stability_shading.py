"""Where the shading methods break, and what rasterkern does instead (README, "Where the methods
break", cases 1, 2, 6 and 7).

Each test computes the naive quantity with numpy first, to show what goes wrong, then checks
rasterkern against an independent reference: the analytic ray-cast sphere
(:mod:`rasterkern.analytic`), the numpy reference rasterizer, or a closed-form value.
"""

from __future__ import annotations

import numpy as np
import pytest

import rasterkern as rk
from rasterkern import analytic, primitives
from rasterkern.reflection import pack_lights, pack_material, shade

from conftest import check_against_reference

# ------------------------------------------------------------------ an orthographic unit sphere
W = H = 128
VIEW_HEIGHT = 2.4
ORTHO = rk.OrthographicCamera(eye=(0.0, 0.0, 4.0), target=(0.0, 0.0, 0.0), up=(0.0, 1.0, 0.0),
                              view_height=VIEW_HEIGHT, width=W, height=H, near=1.0, far=10.0)
TO_EYE = np.array([0.0, 0.0, 1.0])            # V, the same at every point (orthographic)
COARSE = primitives.icosphere(1)              # 80 faces, ~0.6 rad between neighbouring vertices
SPECULAR_ONLY = dict(ka=0.0, kd=0.0, ks=1.0)  # the image is the specular term alone


def sphere_mesh(t):
    return rk.Mesh(t.vertices, t.faces, normals=t.normals)


def mirror_direction(normal):
    """L that the unit ``normal`` reflects into V: L = 2 (N·V) N - V."""
    n = np.asarray(normal, dtype=np.float64)
    return 2.0 * (n @ TO_EYE) * n - TO_EYE


def specular_images(tess, normal, n):
    """Gouraud, Phong and analytic images of the specular term alone, with a directional light
    whose mirror direction at the surface point of normal ``normal`` is the view direction."""
    light_dir = mirror_direction(normal)
    mat = rk.Material(shininess=n, **SPECULAR_ONLY)
    lights = [rk.DirectionalLight(tuple(-light_dir), 1.0)]
    mesh = sphere_mesh(tess)
    out = {m: rk.render(mesh, camera=ORTHO, lights=lights, material=mat, shading=m).color[..., 0]
           .astype(np.float64) for m in ("gouraud", "phong")}
    ref = analytic.render_analytic(
        analytic.Sphere(), ORTHO.view_matrix, ORTHO.projection_matrix(), W, H,
        lights=[("directional", tuple(-light_dir), (1.0, 1.0, 1.0))], ambient=(0.0, 0.0, 0.0),
        material=dict(shininess=n, color=(1, 1, 1), specular_color=(1, 1, 1), **SPECULAR_ONLY),
        ortho=True)
    out["analytic"] = ref["color"][..., 0]
    return out


def centre_face(tess):
    """The face whose centroid direction is nearest the view direction, and that direction."""
    cent = tess.vertices[tess.faces].mean(axis=1)
    cdir = cent / np.linalg.norm(cent, axis=1, keepdims=True)
    f = int(np.argmax(cdir @ TO_EYE))
    return f, cdir[f]


def vertex_specular(tess, light_dir, n):
    """The specular term at every vertex (what Gouraud interpolates), float64."""
    nrm = tess.normals
    nl = nrm @ light_dir
    rv = np.minimum(2.0 * nl * (nrm @ TO_EYE) - light_dir @ TO_EYE, 1.0)
    return np.where(nl > 0.0, np.maximum(rv, 0.0) ** n, 0.0)


# ------------------------------------------------------------- 1. highlights inside triangles
@pytest.mark.parametrize("n", [128.0, 1024.0])
def test_gouraud_misses_a_highlight_inside_a_triangle_phong_does_not(n):
    f, normal = centre_face(COARSE)
    light_dir = mirror_direction(normal)
    # naive: Gouraud only ever sees the vertex values, and an interpolation never exceeds them
    at_vertices = vertex_specular(COARSE, light_dir, n)
    assert at_vertices.max() < 1e-6, "the highlight must lie inside the triangle, away from vertices"
    img = specular_images(COARSE, normal, n)
    assert img["analytic"].max() > 0.9            # the true surface has a full highlight there
    assert img["gouraud"].max() <= at_vertices.max() + 1e-6
    # Phong evaluates the model per pixel: the peak is there (measured 0.97 / 0.79 of 1) and the
    # highlight's total energy matches the analytic sphere's (measured 90% at both exponents)
    assert img["phong"].max() > 0.75 * img["analytic"].max()
    assert 0.8 < img["phong"].sum() / img["analytic"].sum() < 1.2


@pytest.mark.parametrize("n", [128.0, 1024.0])
def test_gouraud_spreads_a_highlight_at_a_vertex_over_its_triangles(n):
    f, _ = centre_face(COARSE)
    normal = COARSE.normals[COARSE.faces[f, 0]]
    img = specular_images(COARSE, normal, n)
    area = {k: int((v > 0.5).sum()) for k, v in img.items()}
    energy = {k: float(v.sum()) for k, v in img.items()}
    assert area["analytic"] > 0
    # measured: Gouraud 402 pixels above half the peak against 22 (n = 128) and 3 (n = 1024)
    assert area["gouraud"] > 5 * area["analytic"]
    assert energy["gouraud"] > 5 * energy["analytic"]
    assert 0.5 * area["analytic"] <= area["phong"] <= 2.0 * area["analytic"] + 1
    assert 0.8 < energy["phong"] / energy["analytic"] < 1.2


def projected_edge_mask(tess, distance=1.0):
    """(H, W) bool: pixel centres within ``distance`` pixels of an edge of a front face, from the
    orthographic projection written out in numpy."""
    half = VIEW_HEIGHT / 2.0
    sx = (tess.vertices[:, 0] / half + 1.0) / 2.0 * W
    sy = (1.0 - tess.vertices[:, 1] / half) / 2.0 * H
    front = tess.vertices[tess.faces].mean(axis=1)[:, 2] > 0.0
    jj, ii = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
    mask = np.zeros((H, W), dtype=bool)
    for face in tess.faces[front]:
        for a, b in ((face[0], face[1]), (face[1], face[2]), (face[2], face[0])):
            p = np.array([sx[a], sy[a]])
            d = np.array([sx[b], sy[b]]) - p
            t = np.clip(((jj - p[0]) * d[0] + (ii - p[1]) * d[1]) / (d @ d), 0.0, 1.0)
            mask |= np.hypot(jj - p[0] - t * d[0], ii - p[1] - t * d[1]) <= distance
    return mask


def test_gouraud_slope_changes_only_on_edges_mach_bands():
    """Gouraud's intensity is linear inside every triangle, so its slope changes only across
    edges — the kinks the eye exaggerates into Mach bands. Phong's curves inside triangles."""
    f, _ = centre_face(COARSE)
    light_dir = mirror_direction(COARSE.normals[COARSE.faces[f, 0]])
    mat = rk.Material(shininess=128.0, **SPECULAR_ONLY)
    on_edge = projected_edge_mask(COARSE)
    share = {}
    for mode in ("gouraud", "phong"):
        frame = rk.render(sphere_mesh(COARSE), camera=ORTHO, shading=mode, material=mat,
                          lights=[rk.DirectionalLight(tuple(-light_dir), 1.0)])
        img = frame.color[..., 0].astype(np.float64)
        ok = frame.mask[:, 2:] & frame.mask[:, 1:-1] & frame.mask[:, :-2]
        d2 = np.zeros((H, W))
        d2[:, 1:-1] = np.where(ok, np.abs(img[:, 2:] - 2.0 * img[:, 1:-1] + img[:, :-2]), 0.0)
        share[mode] = d2[on_edge].sum() / d2.sum()
        if mode == "gouraud":
            assert d2[~on_edge].max() < 1e-5         # measured 3e-8: exactly linear inside
            assert d2[on_edge].max() > 1e-2          # and kinked on the edges (measured 0.045)
    assert share["gouraud"] > 0.99
    assert share["phong"] < 0.8                      # measured 0.55 (edge pixels: 34% of the disc)


# ---------------------------------------------------------- 2. zero-length interpolated normal
SW, SH = 64, 32   # a screen-space orthographic camera: world (x, y) is screen (x, SH - y)
SCREEN = rk.OrthographicCamera(eye=(SW / 2, SH / 2, 10.0), target=(SW / 2, SH / 2, 0.0),
                               up=(0.0, 1.0, 0.0), view_height=float(SH), width=SW, height=SH,
                               near=1.0, far=20.0)


def screen_points(xy, z=0.0):
    xy = np.asarray(xy, dtype=np.float64)
    return np.c_[xy[:, 0], SH - xy[:, 1], np.broadcast_to(z, len(xy))]


@pytest.mark.parametrize("side", ["front", "back"])
def test_vanishing_interpolated_normal_falls_back_to_the_face_normal(side):
    """Vertex normals (-1, 0, 0) on the left and (+1, 0, 0) on the right (a thin shell, or a
    flipped normal): the interpolated normal is exactly zero on column 32."""
    v = screen_points([(0.5, 2.5), (0.5, 66.5), (64.5, 2.5)])    # counter-clockwise, faces +z
    nrm = np.array([[-1.0, 0, 0], [-1.0, 0, 0], [1.0, 0, 0]])
    faces = [[0, 1, 2]] if side == "front" else [[0, 2, 1]]       # "back": seen from behind
    # naive: interpolate the normals across the span and divide by their length
    x = np.arange(SW) + 0.5
    nx = -1.0 + 2.0 * (x - 0.5) / 64.0
    with np.errstate(invalid="ignore", divide="ignore"):
        naive = nx / np.abs(nx)
    assert np.isnan(naive[32]) and not np.isnan(np.delete(naive, 32)).any()
    lights = [rk.DirectionalLight((-0.3, -0.5, -0.8), 1.0)]
    mat = rk.Material(ka=0.1, kd=0.6, ks=0.3, shininess=8.0, color=(0.9, 0.6, 0.3))
    frame = rk.render(rk.Mesh(v, faces, normals=nrm), camera=SCREEN, lights=lights, material=mat,
                      shading="phong", cull_backfaces=False, ambient=1.0)
    assert np.isfinite(frame.color).all()
    rows = np.nonzero(frame.mask[:, 32])[0]
    assert len(rows) == 30
    mdict = dict(ka=0.1, kd=0.6, ks=0.3, shininess=8.0, color=(0.9, 0.6, 0.3),
                 specular_color=(1, 1, 1))
    ltuple = [("directional", (-0.3, -0.5, -0.8), (1.0, 1.0, 1.0))]
    pts = np.c_[np.full(len(rows), 32.5), SH - (rows + 0.5), np.zeros(len(rows))]
    # the face normal, towards the camera on either side (a back face is lit flipped)
    expect = analytic.shade(np.tile([0.0, 0.0, 1.0], (len(rows), 1)), pts, None, TO_EYE, ltuple,
                            (1, 1, 1), mdict)
    np.testing.assert_allclose(frame.color[rows, 32], expect, atol=2e-5)
    # one column either side the normal is well defined: (-1, 0, 0) and (+1, 0, 0), flipped for
    # the back face
    sign = 1.0 if side == "front" else -1.0
    for col, normal in ((31, (-sign, 0.0, 0.0)), (33, (sign, 0.0, 0.0))):
        pts_c = pts.copy()
        pts_c[:, 0] = col + 0.5
        exp_c = analytic.shade(np.tile(normal, (len(rows), 1)), pts_c, None, TO_EYE, ltuple,
                               (1, 1, 1), mdict)
        np.testing.assert_allclose(frame.color[rows, col], exp_c, atol=2e-5)


def test_vertex_normals_that_agree_keep_a_direction_everywhere_between_them():
    """Setup marks a Phong triangle NORMALS_AGREE (the raster then skips its per-pixel length
    test and fallback) only when no normal interpolated between its vertex normals can be short:
    none near zero and no two more than 90° apart. Check the rule on its edges, and the bound
    it rests on (|N|² >= min |n_i|² / 3 over every convex combination) on random triples."""
    from rasterkern.triangle_setup import _MIN_AGREE_NORMAL2, _normals_agree
    agree = _normals_agree.py_func

    def tri(*rows):
        return np.array(rows, dtype=np.float32)

    ang = np.radians(89.0)
    assert agree(tri([1, 0, 0], [np.cos(ang), np.sin(ang), 0], [0, 0, 1]), 0, 1, 2)
    ang = np.radians(91.0)
    assert not agree(tri([1, 0, 0], [np.cos(ang), np.sin(ang), 0], [0, 0, 1]), 0, 1, 2)
    assert not agree(tri([1, 0, 0], [0, 0, 0], [0, 0, 1]), 0, 1, 2)           # no direction
    assert not agree(tri([1, 0, 0], [np.nan, 0, 0], [0, 0, 1]), 0, 1, 2)
    assert not agree(tri([-1, 0, 0], [-1, 0, 0], [1, 0, 0]), 0, 1, 2)         # the case above
    rng = np.random.default_rng(7)
    bary = rng.dirichlet([0.3, 0.3, 0.3], size=4000)                          # near the edges too
    found = 0
    for _ in range(400):
        n = rng.normal(size=(3, 3)) * rng.uniform(0.005, 2.0, size=(3, 1))
        n[1:] += 2.0 * n[0] * rng.uniform(0.0, 1.0)                          # some agree
        n = n.astype(np.float32)
        if not agree(n, 0, 1, 2):
            continue
        found += 1
        length2 = ((bary @ n.astype(np.float64)) ** 2).sum(axis=1)
        assert length2.min() >= _MIN_AGREE_NORMAL2 / 3.0
    assert found > 50


def test_one_object_with_agreeing_and_disagreeing_normals_matches_the_reference():
    """Both of Phong's span loops in one object: a sphere whose vertex normals are flipped at
    every fourth vertex, so that some faces have normals more than 90° apart (the checked loop,
    with its per-pixel length test) and the rest agree (the raster defers the division by q).
    Against the float64 reference rasterizer, which has a single path."""
    from rasterkern.triangle_setup import _normals_agree
    t = primitives.icosphere(2)
    normals = np.array(t.normals, dtype=np.float64)
    normals[::4] *= -1.0
    n32 = normals.astype(np.float32)
    agree = np.array([_normals_agree.py_func(n32, a, b, c) for a, b, c in t.faces])
    assert 0.2 < agree.mean() < 0.8, agree.mean()
    sphere = rk.Mesh(t.vertices, t.faces, normals=normals)
    mat = rk.Material(ka=0.1, kd=0.6, ks=0.5, shininess=24.0)
    cam = rk.Camera(eye=(0.6, 0.5, 2.6), target=(0, 0, 0), width=64, height=64, near=0.5, far=10)
    lights = [rk.PointLight((2.0, 2.0, 3.0), 0.8), rk.DirectionalLight((0.4, -0.5, -1.0), 0.4)]
    check_against_reference([rk.SceneObject(sphere, mat, "phong")], cam, lights, (0.3, 0.3, 0.3),
                            cull_backfaces=False, what="agreeing and disagreeing normals")


# --------------------------------------------------------------------- 6. shininess extremes
def sphere_fine():
    return sphere_mesh(primitives.icosphere(4))


def test_shininess_zero_is_full_specular_where_lit_and_none_where_unlit():
    light_dir = np.array([0.6, 0.3, 0.2])
    light_dir /= np.linalg.norm(light_dir)
    mat = rk.Material(shininess=0.0, **SPECULAR_ONLY)
    frame = rk.render(sphere_fine(), camera=ORTHO, material=mat, shading="phong",
                      lights=[rk.DirectionalLight(tuple(-light_dir), 1.0)])
    ref = analytic.render_analytic(
        analytic.Sphere(), ORTHO.view_matrix, ORTHO.projection_matrix(), W, H,
        lights=[("directional", tuple(-light_dir), (1, 1, 1))], ambient=(0, 0, 0),
        material=dict(shininess=0.0, color=(1, 1, 1), specular_color=(1, 1, 1), **SPECULAR_ONLY),
        ortho=True)
    nl = ref["normal"] @ light_dir
    rv = 2.0 * nl * (ref["normal"] @ TO_EYE) - light_dir @ TO_EYE
    both = frame.mask & ref["mask"] & (np.abs(nl) > 0.05)    # away from the terminator's facets
    # naive: max(R·V, 0)^0 = 1 everywhere, the unlit side included, unless N·L gates it
    naive = np.maximum(rv, 0.0) ** 0.0
    assert (naive[both & (nl < 0)] == 1.0).all() and (both & (nl < 0)).sum() > 1000
    assert ((rv <= 0) & (nl > 0) & both).sum() > 100     # lit points where R·V <= 0: 0^0 = 1
    np.testing.assert_array_equal(frame.color[both, 0], ref["color"][both, 0])
    assert set(np.unique(frame.color[both, 0])) == {0.0, 1.0}


def test_r_dot_v_rounded_above_one_is_clamped():
    """A float32-normalised normal is up to ~1.5e-7 longer than 1; with L = V = N the rounded
    R·V = 2|N|^4 - |N|^2 exceeds 1, and (R·V)^n amplifies that without bound."""
    rng = np.random.default_rng(7)
    v = rng.normal(size=(20000, 3)).astype(np.float32)
    inv = np.float32(1.0) / np.sqrt((v * v).sum(axis=1, dtype=np.float32))
    unit = (v * inv[:, None]).astype(np.float32)
    k = int(np.argmax((unit.astype(np.float64) ** 2).sum(axis=1)))
    n = unit[k]
    n64 = n.astype(np.float64)
    rv = 2.0 * (n64 @ n64) ** 2 - n64 @ n64
    assert rv > 1.0 + 2e-7
    shininess = 1e8
    naive = rv ** shininess                       # what pow(R·V, n) gives without the clamp
    assert naive > 1e8
    mat = pack_material(rk.Material(shininess=shininess, **SPECULAR_ONLY), (0.0, 0.0, 0.0))
    lights = pack_lights([rk.DirectionalLight(tuple(-n64), 1.0)])
    lights[0, 1:4] = n                            # L exactly the same float32 vector as N
    r, g, b = shade(n[0], n[1], n[2], np.float32(0), np.float32(0), np.float32(0),
                    n[0], n[1], n[2], lights, mat)
    assert 0.999 <= r <= 1.0 and r == g == b


def highlight_between_pixels(n):
    """Phong and analytic specular images of a fine sphere whose mirror point lies between
    pixel centres (0.3 px right, 0.27 px up of the centre of pixel (50, 70))."""
    half = VIEW_HEIGHT / 2.0
    x = (70 + 0.8) / W * VIEW_HEIGHT - half
    y = half - (50 + 0.23) / H * VIEW_HEIGHT
    normal = np.array([x, y, np.sqrt(1.0 - x * x - y * y)])
    light_dir = mirror_direction(normal)
    mat = rk.Material(shininess=n, **SPECULAR_ONLY)
    rk_img = rk.render(sphere_fine(), camera=ORTHO, material=mat, shading="phong",
                       lights=[rk.DirectionalLight(tuple(-light_dir), 1.0)]).color[..., 0]
    ref = analytic.render_analytic(
        analytic.Sphere(), ORTHO.view_matrix, ORTHO.projection_matrix(), W, H,
        lights=[("directional", tuple(-light_dir), (1, 1, 1))], ambient=(0, 0, 0),
        material=dict(shininess=n, color=(1, 1, 1), specular_color=(1, 1, 1), **SPECULAR_ONLY),
        ortho=True)["color"][..., 0]
    return rk_img, ref


def test_shininess_to_infinity_shrinks_the_highlight_to_nothing():
    """n -> inf is the lecture's perfect mirror; with a point-like light a local model can only
    show the light's mirror image, a single point, which no pixel centre hits: the highlight
    vanishes. rasterkern does the same as the float64 analytic sphere at every exponent."""
    for n in (1e2, 1e4):
        rk_img, ref = highlight_between_pixels(n)
        assert ref.max() > 0.2 and rk_img.max() > 0.2
        assert abs(rk_img.sum() - ref.sum()) <= 0.15 * ref.sum()
    for n in (1e8, 1e20, 1e30):
        rk_img, ref = highlight_between_pixels(n)
        assert ref.max() == 0.0
        assert rk_img.max() == 0.0


def test_whole_powers_are_float32_products_with_small_values_flushed():
    """x^k by repeated squaring as the model forms it — x below flush_below(k) taken as 0
    first, then either form (the branching one of single points, the straight-line one of
    vectorised rows) — for every whole k up to 129 and others up to MAX_SQUARING_EXPONENT,
    x from 1 down to the smallest float32, many of them around flush_below's values: the same
    value as float32 products of the squarings with every partial product at or below 1e-18
    flushed to 0 (numpy, step by step, without taking x as 0 first), within k·2^-22 of
    float64's x^k wherever that is above 1e-16, and with no subnormal partial product."""
    from numba import njit

    from rasterkern import reflection

    @njit
    def powers(x, k, branching, straight):
        small = reflection.flush_below(k)
        for i in range(x.shape[0]):
            xi = x[i] if x[i] >= small else np.float32(0.0)
            branching[i] = reflection.whole_power(xi, k)
            straight[i] = reflection.whole_power_selects(xi, k)

    flush = np.float32(1e-18)
    tiny = np.finfo(np.float32).tiny
    rng = np.random.default_rng(3)
    x = [np.float32(10.0) ** rng.uniform(-45.0, 0.0, 6000).astype(np.float32),
         rng.uniform(0.0, 1.0, 2000).astype(np.float32),
         np.array([0.0, 1.0, flush, np.nextafter(flush, np.float32(1))], np.float32)]
    for c in reflection._FLUSH_BELOW:
        x.append((c * (1.0 + np.linspace(-0.003, 0.003, 601))).astype(np.float32))
    x = np.concatenate(x).astype(np.float32)
    branching = np.empty_like(x)
    straight = np.empty_like(x)
    with np.errstate(under="ignore"):
        top = reflection.MAX_SQUARING_EXPONENT
        for k in [*range(130), *range(131, top, 37), top // 2 - 1, top // 2, top - 1, top]:
            expected = np.ones_like(x)
            base = x.copy()
            for bit in range(reflection._SQUARING_BITS):
                if (k >> bit) & 1:
                    expected = expected * base
                    expected[expected <= flush] = 0.0
                if k >> (bit + 1):
                    base = base * base
            powers(x, k, branching, straight)
            assert np.array_equal(branching, expected), k
            assert np.array_equal(straight, expected), k
            # the partial products of what the model squares: none subnormal
            base = np.where(x >= reflection.flush_below(k), x, 0).astype(np.float32)
            part = np.ones_like(x)
            for bit in range(reflection._SQUARING_BITS):
                if (k >> bit) & 1:
                    part = part * base
                    assert not np.any((part > 0) & (part < tiny)), k
                    part[part <= flush] = 0.0
                if k >> (bit + 1):
                    base = base * base
                    assert not np.any((base > 0) & (base < tiny)), k
            exact = x.astype(np.float64) ** k
            big = exact > 1e-16
            assert np.all(np.abs(expected[big] - exact[big]) <= max(k, 1) * 2.0 ** -22 * exact[big]), k


def test_shininess_beyond_float32_is_refused():
    with pytest.raises(ValueError, match="shininess must be at most 1e\\+30"):
        rk.Material(shininess=1e31)
    with pytest.raises(ValueError, match="shininess must be finite"):
        rk.Material(shininess=np.inf)


def test_tiny_positive_shininess_is_not_flushed_to_zero():
    """1e-46 is 0 in float32, where 0 means 0^0 = 1 on the side facing away from R; it is
    packed as the smallest positive float32 instead, so max(R·V, 0)^n stays 0 there."""
    packed = pack_material(rk.Material(shininess=1e-46, **SPECULAR_ONLY), (0.0, 0.0, 0.0))
    assert packed[3] > 0.0
    assert np.float32(1e-46) == 0.0               # the naive float32 conversion
    lights = pack_lights([rk.DirectionalLight((-0.6, 0.0, -0.8), 1.0)])   # L = (0.6, 0, 0.8)
    one, zero = np.float32(1.0), np.float32(0.0)
    # N = +z: N·L = 0.8, lit; R = 2(N·L)N - L = (-0.6, 0, 0.8); with V = +x, R·V = -0.6, where
    # max(R·V, 0)^n is 0 for any n > 0 (and 1 for n = 0)
    r, _, _ = shade(zero, zero, one, zero, zero, zero, one, zero, zero, lights, packed)
    assert r == 0.0


# -------------------------------------------------------------------------------- 7. lights
def test_point_light_at_the_shaded_point_contributes_nothing():
    p = np.array([0.25, -0.5, 1.0], dtype=np.float32)
    with np.errstate(invalid="ignore"):
        naive_l = (p - p) / np.linalg.norm(p - p)          # L = (light - P) / |light - P|
    assert np.isnan(naive_l).all()
    mat = rk.Material(ka=0.2, kd=0.6, ks=0.4, shininess=0.0, color=(0.5, 0.7, 0.9))
    packed = pack_material(mat, (1.0, 1.0, 1.0))
    lights = pack_lights([rk.PointLight(tuple(float(c) for c in p), 1.0)])
    r, g, b = shade(np.float32(0), np.float32(0), np.float32(1), p[0], p[1], p[2],
                    np.float32(0), np.float32(0), np.float32(1), lights, packed)
    np.testing.assert_array_equal([r, g, b], np.float32(0.2 * np.array([0.5, 0.7, 0.9])))  # ka·Ia·C


@pytest.mark.parametrize("mode,shader", [("flat", None), ("gouraud", None), ("phong", None),
                                         ("phong", "blinn_phong"), ("phong", "toon")])
def test_point_light_lying_in_a_surface_leaves_it_unlit(mode, shader):
    """The light lies in the plane of a tilted floor, so N·L = 0 everywhere and only the ambient
    term may show. In float32 the sign of N·L at such points is rounding noise; a naive N·L > 0
    test lit 10-30% of the pixels in speckles with the full (R·V)^n term. N·L up to MIN_NL
    (1e-5) counts as unlit: that removes the speckles for flat and Gouraud shading; Phong's
    interpolated positions carry more rounding, and a few pixels near the light remain. The
    built-in Blinn-Phong and toon shaders (toon without its outline, which would darken the
    grazing view) follow the same rule."""
    rng = np.random.default_rng(11)
    t = primitives.plane(size=4.0, segments=8)
    mesh = rk.Mesh(t.vertices, t.faces, normals=t.normals)
    mat = rk.Material(ka=0.1, kd=0.6, ks=0.3, shininess=1.0, shader=shader,
                      shader_params=(4.0, -1.0, 0.5) if shader == "toon" else ())
    naive_lit = 0
    for _ in range(4):
        m = rk.transform_matrix(rotate=tuple(rng.uniform(0, 360, 3)),
                                translate=tuple(rng.uniform(-3, 3, 3)))
        rot, origin = m[:3, :3], m[:3, 3]
        eye = origin + rot @ np.array([rng.uniform(-1, 1), 2.0, 2.5])
        cam = rk.Camera(eye=tuple(eye), target=tuple(origin), up=tuple(rot @ [0.0, 1.0, 0.0]),
                        width=96, height=72, near=0.1, far=20.0)
        light = origin + rot @ np.array([rng.uniform(-1.5, 1.5), 0.0, rng.uniform(-1.5, 1.5)])
        scene = rk.Scene([rk.SceneObject(mesh, mat, mode, m)], camera=cam, ambient=1.0,
                         lights=[rk.PointLight(tuple(light), 1.0)])
        frame = rk.render(scene)
        assert frame.mask.sum() > 1000
        # (Gouraud's perspective-correct (I/w)/(1/w) leaves a few ulps on the constant ambient)
        lit = (np.abs(frame.color[frame.mask] - 0.1) > 1e-5).any(axis=1)
        if mode == "phong":
            assert lit.mean() < 0.005, lit.mean()
        else:
            assert not lit.any()
        # naive: N·L in float32 at float32 points of the plane
        u = rng.uniform(-2, 2, (2000, 2))
        pts = (origin + np.c_[u[:, 0], np.zeros(2000), u[:, 1]] @ rot.T).astype(np.float32)
        ldir = light.astype(np.float32) - pts
        ldir /= np.linalg.norm(ldir, axis=1, keepdims=True)
        naive_lit += int((ldir @ (rot @ [0.0, 1.0, 0.0]).astype(np.float32) > 0).sum())
    assert naive_lit > 500


def test_point_light_inside_a_closed_mesh():
    """From outside, every visible point faces away from a light inside the mesh (a local model
    casts no shadows, but here there is nothing to shadow): ambient only. From inside, with
    culling off, the back faces are lit with flipped normals, as the reference does."""
    sphere = sphere_mesh(primitives.icosphere(3))
    mat = rk.Material(ka=0.25, kd=0.6, ks=0.3, shininess=16.0, color=(0.8, 0.5, 0.2))
    inside = [rk.PointLight((0.1, -0.2, 0.15), 1.0)]
    cam = rk.Camera(eye=(0.4, 0.5, 3.0), target=(0, 0, 0), width=64, height=64, near=0.5, far=10)
    for mode in ("flat", "gouraud", "phong"):
        frame = rk.render(sphere, camera=cam, lights=inside, material=mat, shading=mode,
                          ambient=1.0)
        assert frame.mask.sum() > 1000
        c = frame.color[frame.mask]
        np.testing.assert_allclose(c, np.broadcast_to(0.25 * np.array([0.8, 0.5, 0.2]), c.shape),
                                   rtol=1e-5)
    inner = rk.Camera(eye=(0.0, 0.0, 0.3), target=(0.3, 0.2, -1.0), width=48, height=48,
                      near=0.05, far=10)
    for mode in ("flat", "gouraud", "phong"):
        check_against_reference([rk.SceneObject(sphere, mat, mode)], inner, inside, (1.0, 1.0, 1.0),
                                cull_backfaces=False, what=f"light inside, camera inside, {mode}")


@pytest.mark.parametrize("mode", ["flat", "gouraud", "phong"])
def test_point_light_at_the_eye(mode):
    """L = V everywhere: R·V = 2(N·V)^2 - 1. Against the float64 reference rasterizer."""
    sphere = sphere_mesh(primitives.icosphere(3))
    mat = rk.Material(ka=0.1, kd=0.6, ks=0.5, shininess=24.0)
    cam = rk.Camera(eye=(0.5, 0.4, 2.5), target=(0, 0, 0), width=64, height=64, near=0.5, far=10)
    check_against_reference([rk.SceneObject(sphere, mat, mode)], cam,
                            [rk.PointLight(cam.eye, 1.0)], (0.3, 0.3, 0.3), what=f"light at eye, {mode}")


@pytest.mark.parametrize("make,needle", [
    (lambda: rk.PointLight((0, 0, 1), -0.5), "point light intensity must not be negative"),
    (lambda: rk.PointLight((0, 0, 1), (1.0, -1e-9, 1.0)), "point light intensity must not be negative"),
    (lambda: rk.DirectionalLight((0, 0, -1), -1.0), "directional light intensity must not be negative"),
    (lambda: rk.Scene([], ambient=(0.1, -0.1, 0.1)), "scene ambient must not be negative"),
    (lambda: rk.PointLight((0, 0, 1), 1e31), "point light intensity must be at most 1e+30"),
    (lambda: rk.PointLight((0, 0, 1e31)), "point light position must lie within"),
])
def test_bad_lights_are_refused(make, needle):
    with pytest.raises(ValueError) as info:
        make()
    assert needle in str(info.value)


def test_negative_intensity_in_a_scene_file_names_the_key(tmp_path):
    scene = tmp_path / "scene.toml"
    scene.write_text('[[lights]]\ntype = "point"\nposition = [1.0, 2.0, 3.0]\nintensity = -1.0\n\n'
                     '[[objects]]\nprimitive = "icosphere"\n')
    with pytest.raises(ValueError) as info:
        rk.load_scene(scene)
    assert "lights[0]" in str(info.value) and "negative" in str(info.value)


@pytest.mark.parametrize("mode", ["flat", "gouraud", "phong"])
def test_matte_material_skips_the_specular_term_without_changing_a_bit(mode):
    """A matte material (ks·S zero) takes a path without V and the specular sums; since that
    term is exactly zero, the image must be the one a material with a specular term far below
    float32 resolution gives through the full path (ks = 1e-30: ks·S is not zero there)."""
    mesh = sphere_mesh(primitives.icosphere(3))
    cam = rk.Camera(eye=(0.4, 0.3, 3.0), width=96, height=96, fov_y=45.0)
    lights = [rk.PointLight((1.5, 2.0, 2.5), 0.9), rk.DirectionalLight((-0.3, -0.2, -1.0), 0.4)]
    images = []
    for ks in (0.0, 1e-30):
        material = rk.Material(ka=0.2, kd=0.7, ks=ks, shininess=32.0, color=(0.8, 0.6, 0.4))
        scene = rk.Scene(objects=[rk.SceneObject(mesh, material, mode)], lights=lights,
                         ambient=0.3, camera=cam)
        images.append(rk.render(scene).color)
    assert images[0].any(axis=2).sum() > 2000
    np.testing.assert_array_equal(images[0], images[1])
