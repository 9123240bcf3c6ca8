"""shading="auto": the per-triangle choice of flat, Gouraud or Phong within a tolerance tau.

The references are independent of the classifier: Phong as rasterkern draws it (the algorithm
auto must stay within tau of), and the reflection model evaluated in float64 numpy
(rasterkern.analytic.shade) on a dense grid of barycentric points of each triangle — the exact
Phong value (interpolated normal renormalised, interpolated position) next to the exact flat and
Gouraud values there. Choices are read from the frame (show_choice colours) or from
rasterkern.auto.classify, which the first test checks against the frame.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import rasterkern as rk
from rasterkern import auto, primitives
from rasterkern.analytic import shade as shade64
from rasterkern.peers.common import light_tuples, material_dict
from rasterkern.reflection import pack_lights, pack_material, pack_view
from rasterkern.render import CHOICE_COLORS

from conftest import (camera_for_mesh, icosphere_mesh, load_mesh, random_direction, random_lights,
                      random_material)

TAU = auto.DEFAULT_TAU
FLAT, GOURAUD, PHONG = auto.CHOSE_FLAT, auto.CHOSE_GOURAUD, auto.CHOSE_PHONG


# ------------------------------------------------------------------------ float64 reference
def barycentric_grid(k: int) -> np.ndarray:
    """(M, 3) barycentric points i/k, j/k, 1 - i/k - j/k: corners, edges and interior."""
    return np.array([(i / k, j / k, 1.0 - (i + j) / k) for i in range(k + 1) for j in range(k + 1 - i)])


def _rgb(v):
    return (float(v),) * 3 if np.ndim(v) == 0 else tuple(float(x) for x in v)


def face_errors64(obj, faces, camera, lights, ambient, k=12):
    """(len(faces), 2): largest per-channel |flat − Phong| and |Gouraud − Phong| over the grid
    of each face, in float64, from the world-space triangle and vertex normals (flipped for a
    face seen from behind, as the renderer lights it)."""
    faces = np.asarray(faces, dtype=np.int64)
    M = np.asarray(obj.transform, dtype=np.float64)
    v = obj.mesh.vertices @ M[:3, :3].T + M[:3, 3]
    n = obj.mesh.normals @ np.linalg.inv(M[:3, :3])
    n = n / np.linalg.norm(n, axis=1, keepdims=True)
    B = barycentric_grid(k)
    lt, amb, mat = light_tuples(lights), _rgb(ambient), material_dict(obj.material)
    eye, vdir = (None, -np.asarray(camera.forward)) if camera.orthographic else (camera.eye, None)
    out = np.zeros((len(faces), 2))
    for s in range(0, len(faces), 4000):
        F = obj.mesh.faces[faces[s:s + 4000]]
        P3, N3 = v[F], n[F].copy()
        fn = np.cross(P3[:, 1] - P3[:, 0], P3[:, 2] - P3[:, 0])
        fn /= np.linalg.norm(fn, axis=1, keepdims=True)
        toward_eye = vdir if camera.orthographic else np.asarray(eye) - P3.mean(axis=1)
        sign = np.where(np.sum(fn * toward_eye, axis=-1) < 0.0, -1.0, 1.0)
        N3 *= sign[:, None, None]
        fn *= sign[:, None]
        P = np.einsum("kc,mcd->mkd", B, P3)
        Nm = np.einsum("kc,mcd->mkd", B, N3)
        phong = shade64(Nm / np.linalg.norm(Nm, axis=2, keepdims=True), P, eye, vdir, lt, amb, mat)
        gouraud = np.einsum("kc,mcd->mkd", B, shade64(N3, P3, eye, vdir, lt, amb, mat))
        flat = shade64(fn, P3.mean(axis=1), eye, vdir, lt, amb, mat)[:, None, :]
        out[s:s + 4000, 0] = np.abs(flat - phong).max(axis=(1, 2))
        out[s:s + 4000, 1] = np.abs(gouraud - phong).max(axis=(1, 2))
    return out


def visible_faces(frame, lo=0, hi=None):
    ids = np.unique(frame.face_id[frame.mask])
    return ids[(ids >= lo) & (ids < (hi if hi is not None else ids.max() + 1))]


def plane_mesh(size, segments, center):
    t = primitives.plane(size=size, segments=segments, center=center)
    return rk.Mesh(t.vertices, t.faces, normals=t.normals)


def scene_of(*objects, lights, camera, ambient=0.4):
    return rk.Scene(objects=list(objects), lights=lights, ambient=ambient, camera=camera)


STUDY_LIGHTS = [rk.PointLight((2.0, 3.0, 4.0), 0.8), rk.DirectionalLight((0.6, -0.4, -1.0), 0.3)]
GLOSSY = rk.Material(ka=0.1, kd=0.6, ks=0.3, shininess=32.0, color=(1.0, 0.7, 0.4))


def _default_scene(width=128, height=96):
    sc = rk.load_scene(os.path.join(os.path.dirname(rk.__file__), "data", "default.toml"))
    return rk.Scene(objects=[rk.SceneObject(o.mesh, o.material, "auto", o.transform, o.name)
                             for o in sc.objects],
                    lights=sc.lights, ambient=sc.ambient, camera=sc.camera.with_size(width, height),
                    background=sc.background)


# ---------------------------------------------------------------- the frame and classify()
@pytest.mark.parametrize("mirrored", [False, True], ids=["plain", "mirrored"])
def test_frame_shows_the_classified_choice_and_counts_it(mirrored):
    """show_choice paints every pixel in its face's algorithm colour; classify() gives the same
    choice per face (under a mirroring transform too, which draws the faces wound the other
    way); frame.info counts every drawn face once."""
    mirror = rk.transform_matrix(scale=(-1.0, 1.0, 1.0) if mirrored else 1.0)
    sc = scene_of(rk.SceneObject(icosphere_mesh(3), GLOSSY, "auto", mirror),
                  rk.SceneObject(icosphere_mesh(1, 0.4, (1.2, 0.0, 0.0)), GLOSSY, "phong"),
                  lights=STUDY_LIGHTS, camera=rk.Camera(eye=(0.5, 0.3, 4.0), width=96, height=80))
    frame = rk.render(sc)
    painted = rk.render(sc, show_choice=True)
    choice = auto.classify(sc)
    assert choice.shape == (len(sc.objects[0].mesh.faces) + len(sc.objects[1].mesh.faces),)
    m = painted.mask
    assert np.array_equal(m, frame.mask) and np.array_equal(painted.face_id, frame.face_id)
    got = painted.color[m] / painted.color[m].max(axis=1, keepdims=True)
    want = CHOICE_COLORS[choice[painted.face_id[m]]]
    want = want / want.max(axis=1, keepdims=True)
    np.testing.assert_allclose(got, want, atol=1e-5)
    # the second object is Phong throughout, the first a mix of all three
    nf0 = len(sc.objects[0].mesh.faces)
    assert set(np.unique(choice[nf0:])) == {PHONG}
    seen = choice[visible_faces(frame, 0, nf0)]
    assert {FLAT, GOURAUD, PHONG} <= set(np.unique(seen).tolist())
    a = frame.info["auto"]
    # nothing is clipped: every drawn face is one triangle, counted once
    assert frame.info["objects"][0]["auto"]["flat"] == a["flat"]
    assert a["flat"] + a["gouraud"] + a["phong"] == frame.info["objects"][0]["triangles"]
    for k, name in ((FLAT, "flat"), (GOURAUD, "gouraud"), (PHONG, "phong")):
        assert np.count_nonzero(seen == k) <= a[name]
    assert a["tau"] == TAU


def _tilted_quad(degrees):
    """Two triangles in z = 0 whose vertex normals lean ``degrees`` outwards from +z."""
    t = np.sin(np.radians(degrees))
    v = np.array([[-1.0, -1.0, 0.0], [1.0, -1.0, 0.0], [1.0, 1.0, 0.0], [-1.0, 1.0, 0.0]])
    n = np.array([[-t, -t, 1.0], [t, -t, 1.0], [t, t, 1.0], [-t, t, 1.0]])
    return rk.Mesh(v, np.array([[0, 1, 2], [0, 2, 3]]), normals=n / np.linalg.norm(n, axis=1,
                                                                                   keepdims=True))


@pytest.mark.parametrize("case", ["phong", "flat", "gouraud"])
def test_one_choice_for_every_face_draws_as_that_algorithm(case):
    """Where auto gives every drawn face the same algorithm, that algorithm's own kernels draw
    the object: the frame is the plain algorithm's, bit for bit, and is still counted (and
    painted by show_choice) as auto's choice."""
    cam = rk.Camera(eye=(0.3, 0.2, 3.0), width=64, height=48)
    if case == "gouraud":  # matte, normals leaning 2 degrees: too curved for flat, near-linear
        sc = scene_of(rk.SceneObject(_tilted_quad(2.0), rk.Material(ka=0.1, kd=0.7, ks=0.0), "auto"),
                      lights=[rk.DirectionalLight((0.3, -0.2, -1.0), 1.0)], camera=cam)
        tau = TAU
    else:  # a coarse glossy sphere: Phong everywhere at the default tau, flat at a huge one
        sc = scene_of(rk.SceneObject(icosphere_mesh(1), GLOSSY, "auto"), lights=STUDY_LIGHTS,
                      camera=cam)
        tau = TAU if case == "phong" else 0.5
    frame = rk.render(sc, tau=tau)
    counts = frame.info["auto"]
    assert counts[case] == frame.info["triangles"] > 0
    plain = rk.render(sc, shading=case)
    for key in ("color", "face_id", "depth"):
        assert np.array_equal(getattr(frame, key), getattr(plain, key)), key
    painted = rk.render(sc, tau=tau, show_choice=True)
    m = painted.mask
    want = CHOICE_COLORS[{"flat": FLAT, "gouraud": GOURAUD, "phong": PHONG}[case]]
    got = painted.color[m] / painted.color[m].max(axis=1, keepdims=True)
    np.testing.assert_allclose(got, np.broadcast_to(want / want.max(), got.shape), atol=1e-5)


# ------------------------------------------------------------------------------ matte scenes
def test_matte_scene_within_the_bound_has_no_phong():
    """Matte (ks = 0), finely tessellated sphere on a fine floor, lit from the camera's side (no
    terminator in view): auto needs no Phong triangle, and the frame is within tau of Phong."""
    floor = plane_mesh(6.0, 48, (0.0, -1.0, 0.0))
    matte = rk.Material(ka=0.2, kd=0.7, ks=0.0, color=(0.8, 0.7, 0.6))
    cam = rk.Camera(eye=(0.0, 1.2, 4.0), target=(0.0, -0.2, 0.0), width=128, height=96)
    lights = [rk.DirectionalLight((0.0, -1.2, -4.0), 0.6), rk.PointLight((0.0, 2.4, 8.0), 0.6)]
    sc = scene_of(rk.SceneObject(icosphere_mesh(5), matte, "auto"),
                  rk.SceneObject(floor, matte, "auto"), lights=lights, camera=cam)
    frame = rk.render(sc)
    phong = rk.render(sc, shading="phong")
    a = frame.info["auto"]
    assert a["phong"] == 0, a
    assert a["gouraud"] > 5000 and a["flat"] + a["gouraud"] == frame.info["triangles"]
    assert np.abs(frame.color - phong.color).max() <= TAU


MATTE_CASES = {
    # a coarse sphere: Gouraud's renormalisation error exceeds tau on most faces
    "ico3": (lambda: icosphere_mesh(3), (0.3, 0.4, 1.0)),
    "bunny": (lambda: load_mesh("stanford-bunny"), (0.3, 0.4, 1.0)),
    "teapot": (lambda: load_mesh("teapot"), (0.6, 0.5, 1.0)),
    "fandisk": (lambda: load_mesh("fandisk"), (0.4, 0.6, 1.0)),
}


@pytest.mark.parametrize("name", MATTE_CASES)
def test_phong_on_a_matte_scene_only_where_gouraud_misses(name):
    """Matte meshes with a point light and a directional light (terminators in view): auto
    does choose Phong, but only on faces where Gouraud's own error against Phong (float64,
    sampled) is a sizeable part of tau — at least tau/5 on every one, above tau on a good part
    of them. The bound is conservative, not wasteful."""
    make, direction = MATTE_CASES[name]
    mesh = make()
    c = mesh.bounds.mean(axis=0)
    r = float(np.linalg.norm(mesh.bounds[1] - mesh.bounds[0])) / 2
    lights = [rk.PointLight(tuple(c + r * np.array([1.5, 2.0, 4.0])), 0.8),
              rk.DirectionalLight((-0.7, -0.3, -0.5), 0.5)]
    matte = rk.Material(ka=0.1, kd=0.6, ks=0.0, color=(1.0, 0.8, 0.6))
    cam = camera_for_mesh(mesh, direction=direction, width=128, height=128)
    obj = rk.SceneObject(mesh, matte, "auto")
    sc = scene_of(obj, lights=lights, camera=cam, ambient=0.5)
    frame = rk.render(sc)
    choice = auto.classify(sc)
    vis = visible_faces(frame)
    phong_faces = vis[choice[vis] == PHONG]
    assert len(phong_faces) > 0  # a matte scene does need Phong somewhere: see the docstring
    err = face_errors64(obj, phong_faces, cam, lights, 0.5)[:, 1]
    assert err.min() >= TAU / 5, (err.min() / TAU, int(np.argmin(err)))
    assert np.mean(err > TAU) >= 0.2
    # and everything auto did not give to Phong stays within tau of Phong (float64)
    rest = vis[choice[vis] != PHONG]
    e = face_errors64(obj, rest, cam, lights, 0.5)
    assert np.where(choice[rest] == FLAT, e[:, 0], e[:, 1]).max() <= TAU


# ------------------------------------------------------------------------- glossy, coarse
# With the point light at the default tau half of this sphere's faces need Phong for the diffuse
# term alone (renormalisation and the light's direction across ~0.2-unit triangles: Gouraud is
# more than tau/2 off on every one of them, see the matte test), so that case uses 2/255.
@pytest.mark.parametrize("light, tau, far_share", [
    (rk.DirectionalLight((-0.3, -0.4, -1.0), 1.0), TAU, 0.75),
    (rk.PointLight((1.5, 2.0, 4.0), 1.0), 2.0 / 255.0, 0.85),
])
@pytest.mark.parametrize("shininess", [16.0, 64.0])
def test_glossy_coarse_sphere_phong_under_the_highlight(light, tau, far_share, shininess):
    """A glossy sphere of 1280 triangles: every face under the highlight's peak is Phong; the
    faces far from the highlight (no pixel with a specular term above 1e-4) are mostly flat or
    Gouraud. The specular term is measured as Phong(glossy) − Phong(matte)."""
    mesh = icosphere_mesh(3)
    cam = rk.Camera(eye=(0.0, 0.0, 3.2), width=128, height=128)
    glossy = rk.Material(ka=0.1, kd=0.5, ks=0.4, shininess=shininess)
    matte = rk.Material(ka=0.1, kd=0.5, ks=0.0, shininess=shininess)
    sc = scene_of(rk.SceneObject(mesh, glossy, "auto"), lights=[light], camera=cam, ambient=0.5)
    spec_img = rk.render(sc, shading="phong")
    spec = (spec_img.color - rk.render(sc, shading="phong", material=matte).color).max(axis=2)
    choice = auto.classify(sc, tau=tau)
    peak = spec >= 0.5 * spec.max()
    assert peak.sum() >= 3
    assert np.all(choice[np.unique(spec_img.face_id[peak])] == PHONG)
    lit = np.unique(spec_img.face_id[spec_img.mask & (spec >= 1e-4)])
    far = np.setdiff1d(visible_faces(spec_img), lit)
    assert len(far) > 200
    assert np.mean(choice[far] != PHONG) >= far_share
    assert np.any(choice[far] == GOURAUD)


# ------------------------------------------------------------------- within tau of Phong
def _study_scene(surface, level, shininess, size=128):
    from rasterkern import accuracy as acc
    case = acc.SURFACES[surface]
    t = case.tessellation(level)
    mesh = rk.Mesh(t.vertices, t.faces, normals=t.normals)
    return scene_of(rk.SceneObject(mesh, acc.material(shininess), "auto"), lights=acc.lights(),
                    camera=case.camera(size, size), ambient=acc.AMBIENT)


def _mesh_scene(name, material, direction, ortho=False):
    mesh = load_mesh(name)
    cam = camera_for_mesh(mesh, direction=direction, width=128, height=112, ortho=ortho)
    return scene_of(rk.SceneObject(mesh, material, "auto"),
                    lights=rk.scene.default_lights_for(mesh.bounds), camera=cam, ambient=1.0)


def _far_floor(offset, ortho):
    """A finely cut matte floor at world position (offset, 0, offset), a point light 0.05 above
    it and the camera 0.2 away: in world-space float32 Phong's surface point (eye + its ray, or
    stepped) was rounded by ~offset·6e-8, and Phong was 5 tau from the Gouraud auto drew."""
    c = np.array([offset, 0.0, offset])
    t = primitives.plane(size=0.1, segments=32, center=tuple(c))
    common = dict(eye=tuple(c + 0.2 * np.array([0.3, 1.0, 0.2])), target=tuple(c), width=64,
                  height=64)
    cam = (rk.OrthographicCamera(view_height=0.12, near=0.01, far=1.0, **common) if ortho
           else rk.Camera(fov_y=40.0, near=0.02, far=2.0, **common))
    return scene_of(rk.SceneObject(rk.Mesh(t.vertices, t.faces, normals=t.normals),
                                   rk.Material(ka=0.0, kd=1.0, ks=0.0), "auto"),
                    lights=[rk.PointLight(tuple(c + [1e-4, 0.05, 0.0]), 1.0)], camera=cam,
                    ambient=0.0)


def _far_sphere(offset):
    """A glossy unit sphere at (offset, 0, 0), a point light 0.27 from its surface, the camera 3
    away (in world-space float32, 3.7 tau between auto and Phong at 1e5)."""
    c = np.array([offset, 0.0, 0.0])
    t = primitives.icosphere(5, center=tuple(c))
    return scene_of(rk.SceneObject(rk.Mesh(t.vertices, t.faces, normals=t.normals),
                                   rk.Material(ka=0.1, kd=0.7, ks=0.3, shininess=32.0), "auto"),
                    lights=[rk.PointLight(tuple(c + [0.4, 1.1, 0.5]), 1.0)],
                    camera=rk.Camera(eye=tuple(c + [0.5, 1.0, 2.8]), target=tuple(c),
                                     width=128, height=128), ambient=0.3)


WITHIN_TAU_CASES = {
    "sphere ico3 n=32": lambda: _study_scene("sphere", 2, 32.0),
    "sphere ico5 n=128": lambda: _study_scene("sphere", 4, 128.0),
    "torus 72x24 n=8": lambda: _study_scene("torus", 2, 8.0),
    "torus 144x48 n=1024": lambda: _study_scene("torus", 3, 1024.0),
    "bunny glossy": lambda: _mesh_scene("stanford-bunny", GLOSSY, (0.3, 0.3, 1.0)),
    "teapot matte ortho": lambda: _mesh_scene(
        "teapot", rk.Material(ka=0.1, kd=0.7, ks=0.0), (0.5, 0.6, 1.0), ortho=True),
    "fandisk n=200": lambda: _mesh_scene(
        "fandisk", rk.Material(ka=0.1, kd=0.5, ks=0.5, shininess=200.0), (0.4, 0.6, 1.0)),
    "default scene": _default_scene,
    "floor at 1e4": lambda: _far_floor(1e4, False),
    "floor at 1e5 ortho": lambda: _far_floor(1e5, True),
    "sphere at 1e5": lambda: _far_sphere(1e5),
}


@pytest.mark.parametrize("interpolation, cull", [("perspective", True), ("affine", False)])
@pytest.mark.parametrize("name", WITHIN_TAU_CASES)
def test_auto_within_tau_of_phong(name, interpolation, cull):
    """Pixel by pixel: where auto drew a flat or Gouraud triangle (every such choice rests on the
    bound) it is within tau of Phong; where it drew Phong it is Phong, bit for bit."""
    sc = WITHIN_TAU_CASES[name]()
    frame = rk.render(sc, interpolation=interpolation, cull_backfaces=cull)
    phong = rk.render(sc, shading="phong", interpolation=interpolation, cull_backfaces=cull)
    choice = auto.classify(sc)
    assert np.array_equal(frame.face_id, phong.face_id)
    m = frame.mask
    algo = np.zeros(m.shape, np.int8)
    algo[m] = choice[frame.face_id[m]]
    diff = np.abs(frame.color.astype(np.float64) - phong.color).max(axis=2)
    cheap = m & (algo != PHONG)
    assert cheap.sum() > 0.05 * m.sum()
    assert diff[cheap].max() <= TAU, f"{diff[cheap].max() / TAU:.3f} tau"
    assert np.array_equal(frame.color[m & (algo == PHONG)], phong.color[m & (algo == PHONG)])


def test_the_bound_holds_on_random_triangles():
    """Single triangles with corners, tilted vertex normals, nearby point lights, directional
    lights, eyes and materials at random: wherever the classifier picks flat or Gouraud, the
    float64 model on a fine barycentric grid keeps that algorithm within tau of Phong."""
    rng = np.random.default_rng(20241212)
    B = barycentric_grid(20)
    faces = np.array([[0, 1, 2]], np.int32)
    cheap = 0
    for trial in range(600):
        P = rng.normal(size=(3, 3))
        f = np.cross(P[1] - P[0], P[2] - P[0])
        f /= np.linalg.norm(f)
        n = f + rng.choice([0.0, 0.02, 0.1, 0.3, 0.6]) * rng.normal(size=(3, 3))
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        c = P.mean(axis=0)
        r = float(np.linalg.norm(P - c, axis=1).max())
        eye = c + f * r * rng.uniform(1.5, 20.0) + rng.normal(size=3) * r
        lights = []
        for _ in range(int(rng.integers(1, 3))):
            d = random_direction(rng)
            if rng.random() < 0.7:
                if d @ f < 0 and rng.random() < 0.7:
                    d = -d
                lights.append(rk.PointLight(tuple(c + d * r * rng.uniform(1.05, 8.0)),
                                            float(rng.uniform(0.3, 1.5))))
            else:
                lights.append(rk.DirectionalLight(tuple(d), float(rng.uniform(0.3, 1.5))))
        mat = rk.Material(ka=0.1, kd=0.6, ks=float(rng.choice([0.0, 0.3])),
                          shininess=float(rng.choice([0.0, 1.0, 5.0, 40.0, 200.0])))
        tau = float(rng.choice([TAU, 2.0 / 255.0, 0.02, 0.1]))
        cam = rk.Camera(eye=tuple(eye), target=tuple(c), width=32, height=32,
                        up=(0.0, 1.0, 0.0) if abs(f[1]) < 0.9 else (1.0, 0.0, 0.0))
        world = P.astype(np.float32)
        normals = n.astype(np.float32)
        choice = np.zeros(1, np.int8)
        auto.classify_faces(faces, np.ones(1, np.int32), world, normals, pack_lights(lights),
                            pack_material(mat, 0.5), pack_view(cam), np.float64(tau),
                            auto.classify_scratch(), choice)
        if choice[0] == PHONG:
            continue
        cheap += 1
        Pw = world.astype(np.float64)
        Nw = normals / np.linalg.norm(normals.astype(np.float64), axis=1, keepdims=True)
        fw = np.cross(Pw[1] - Pw[0], Pw[2] - Pw[0])
        fw /= np.linalg.norm(fw)
        if fw @ (eye - Pw.mean(axis=0)) < 0:
            Nw, fw = -Nw, -fw
        lt, md, amb = light_tuples(lights), material_dict(mat), (0.5, 0.5, 0.5)
        Nm = B @ Nw
        phong = shade64(Nm / np.linalg.norm(Nm, axis=1, keepdims=True), B @ Pw, eye, None, lt, amb, md)
        if choice[0] == FLAT:
            value = shade64(fw[None], Pw.mean(axis=0)[None], eye, None, lt, amb, md)
        else:
            value = B @ shade64(Nw, Pw, eye, None, lt, amb, md)
        err = np.abs(value - phong).max()
        assert err <= tau, (trial, int(choice[0]), err / tau)
    assert cheap >= 80


def test_random_scenes_within_tau_float64():
    """Shared meshes and random lights, materials, cameras and tau: every face auto gives to flat
    or Gouraud is within tau of Phong over its float64 grid."""
    rng = np.random.default_rng(7)
    names = ["stanford-bunny", "spot", "suzanne", "cow"]
    cheap = 0
    for trial, name in enumerate(names * 2):
        mesh = load_mesh(name)
        c = mesh.bounds.mean(axis=0)
        r = float(np.linalg.norm(mesh.bounds[1] - mesh.bounds[0])) / 2
        lights = random_lights(rng, c, r * rng.uniform(0.5, 1.5), n=int(rng.integers(1, 4)))
        mat = random_material(rng, shininess=float(rng.choice([1.0, 8.0, 40.0, 300.0])))
        if trial % 3 == 0:
            mat = rk.Material(ka=mat.ka, kd=mat.kd, ks=0.0, color=mat.color)
        cam = camera_for_mesh(mesh, direction=random_direction(rng), width=64, height=64,
                              ortho=trial % 4 == 1)
        tau = float(rng.choice([TAU, 4.0 * TAU, 0.02]))
        obj = rk.SceneObject(mesh, mat, "auto")
        choice = auto.classify(scene_of(obj, lights=lights, camera=cam, ambient=0.5), tau=tau)
        idx = np.nonzero(choice != PHONG)[0]
        e = face_errors64(obj, idx, cam, lights, 0.5, k=8)
        err = np.where(choice[idx] == FLAT, e[:, 0], e[:, 1])
        cheap += len(idx)
        assert err.max() <= tau, (name, err.max() / tau)
    assert cheap > 10000


# --------------------------------------------------------------------------------- tau
def test_larger_tau_fewer_phong():
    """The choice is monotone in tau: a larger tau keeps every flat face flat, never turns a
    flat or Gouraud face into Phong, and on these scenes strictly lowers the Phong count."""
    for sc in (_study_scene("sphere", 3, 32.0), _mesh_scene("stanford-bunny", GLOSSY, (0.3, 0.3, 1.0))):
        previous = None
        phong_counts = []
        for tau in (0.25 / 255, 0.5 / 255, 1.0 / 255, 2.0 / 255, 8.0 / 255):
            choice = auto.classify(sc, tau=tau)
            frame = rk.render(sc, tau=tau)
            assert frame.info["auto"]["tau"] == tau
            phong_counts.append(frame.info["auto"]["phong"])
            if previous is not None:
                assert not np.any((previous != PHONG) & (choice == PHONG))
                assert not np.any((previous == FLAT) & (choice != FLAT))
            previous = choice
        assert all(a > b for a, b in zip(phong_counts, phong_counts[1:])), phong_counts


def test_invalid_uses_are_errors():
    mesh = icosphere_mesh(1)
    cam = rk.Camera(eye=(0.0, 0.0, 3.0), width=16, height=16)
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="tau"):
            rk.render(mesh, cam, shading="auto", tau=bad)
        with pytest.raises(ValueError, match="tau"):
            auto.classify(mesh, cam, shading="auto", tau=bad)
    with pytest.raises(ValueError, match="auto"):
        rk.render(mesh, cam, shading="auto", shader="toon")
    shaded = rk.Material(shader="toon")
    with pytest.raises(ValueError, match="auto"):
        auto.classify(scene_of(rk.SceneObject(mesh, shaded, "auto"), lights=STUDY_LIGHTS, camera=cam))


# -------------------------------------------------------------------------- determinism
SCRIPT = textwrap.dedent('''
    import sys
    import numpy as np
    import rasterkern as rk
    from rasterkern import auto, primitives

    out = sys.argv[1]
    t = primitives.icosphere(subdivisions=4)
    ball = rk.Mesh(t.vertices, t.faces, normals=t.normals)
    p = primitives.plane(size=6.0, segments=8, center=(0.0, -1.0, 0.0))
    floor = rk.Mesh(p.vertices, p.faces, normals=p.normals)
    lights = [rk.PointLight((2.0, 3.0, 4.0), (1.0, 0.9, 0.8)),
              rk.DirectionalLight((-0.5, -1.0, -0.3), (0.2, 0.3, 0.4))]
    sc = rk.Scene(objects=[rk.SceneObject(ball, rk.Material(ka=0.1, kd=0.6, ks=0.3, shininess=40.0), "auto"),
                           rk.SceneObject(floor, rk.Material(ka=0.2, kd=0.8, ks=0.0), "auto")],
                  lights=lights, ambient=0.3,
                  camera=rk.Camera(eye=(0.5, 1.0, 3.5), target=(0.0, -0.3, 0.0), width=160, height=120))
    keep = {}
    for name, kw in (("auto", {}), ("choice", {"show_choice": True}), ("affine", {"interpolation": "affine"}),
                     ("tau", {"tau": 4.0 / 255.0})):
        f = rk.render(sc, **kw)
        keep[name + ".color"] = f.color
        keep[name + ".face_id"] = f.face_id
        keep[name + ".counts"] = np.array([f.info["auto"][k] for k in ("flat", "gouraud", "phong")])
        keep[name + ".threads"] = np.array(f.info["threads"])
    keep["classify"] = auto.classify(sc)
    np.savez(out, **keep)
''')


def test_same_bytes_for_one_and_two_threads(tmp_path):
    results = {}
    for threads in (1, 2):
        path = tmp_path / f"t{threads}.npz"
        env = dict(os.environ, NUMBA_NUM_THREADS=str(threads))
        proc = subprocess.run([sys.executable, "-c", SCRIPT, str(path)], env=env,
                              capture_output=True, text=True, timeout=900)
        assert proc.returncode == 0, proc.stderr[-3000:]
        results[threads] = dict(np.load(path))
    one, two = results[1], results[2]
    assert int(one["auto.threads"]) == 1 and int(two["auto.threads"]) == 2
    assert set(np.unique(one["classify"])) >= {FLAT, GOURAUD, PHONG}
    for key in one:
        if key.endswith(".threads"):
            continue
        assert one[key].tobytes() == two[key].tobytes(), key


# --------------------------------------------------------------------------------- CLI
def test_cli_show_choice_and_stats(tmp_path, capsys):
    from rasterkern.cli import main as cli_main
    out = tmp_path / "choice.png"
    code = cli_main(["render", "--shading", "auto", "--show-choice", "--stats", "--size", "96x72",
                     "--tau", str(2.0 / 255.0), "-o", str(out)])
    assert code == 0
    err = capsys.readouterr().err
    assert "auto:" in err and "Phong faces" in err and "tau 0.00784" in err
    import imageio.v3 as iio
    img = iio.imread(out)[..., :3].astype(np.float64)
    lit = img.max(axis=2) > 60
    hue = img[lit] / img[lit].max(axis=1, keepdims=True)
    colours = CHOICE_COLORS[1:] / CHOICE_COLORS[1:].max(axis=1, keepdims=True)
    nearest = np.abs(hue[:, None, :] - colours[None]).max(axis=2).min(axis=1)
    assert np.mean(nearest < 0.08) > 0.97   # covered pixels are flat blue, Gouraud green, Phong red
    for k in range(3):
        assert np.any(np.abs(hue - colours[k]).max(axis=1) < 0.08)
    assert "note" not in err
    # --tau where nothing is shaded automatically: the image as without it, and a note
    assert cli_main(["render", "--size", "32x24", "--tau", "0.01", "-o", str(tmp_path / "a.npy")]) == 0
    err = capsys.readouterr().err
    assert "rasterkern: note: --tau is for automatic shading" in err
    # --show-choice where nothing is shaded automatically paints each object's one algorithm
    # (the default scene: Spot Phong, the floor Gouraud), and says so; --wireframe all where
    # nothing uses it: a note
    assert cli_main(["render", "--size", "32x24", "--show-choice", "--wireframe", "all",
                     "-o", str(tmp_path / "b.npy")]) == 0
    err = capsys.readouterr().err
    assert ("note: this scene has no automatic shading (--shading auto, or objects with shading "
            "= \"auto\"): --show-choice colours each object by its one algorithm") in err
    painted = np.load(tmp_path / "b.npy")
    lit = painted.max(axis=2) > 0.05
    hue = painted[lit] / painted[lit].max(axis=1, keepdims=True)
    assert np.any(hue[:, 0] > 0.99) and np.any(hue[:, 1] > 0.99)   # Phong red, Gouraud green
    assert "note: --wireframe all is for wireframe shading" in err
    assert cli_main(["render", "--size", "32x24", "--shading", "wireframe", "--wireframe", "all",
                     "-o", str(tmp_path / "c.npy")]) == 0
    assert "note" not in capsys.readouterr().err
