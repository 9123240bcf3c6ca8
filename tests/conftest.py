"""Shared helpers for the renderer's tests: real meshes, small cameras, and the comparison of a
rasterkern frame with the plain-numpy reference rasterizer (rasterkern.peers.numpy_raster).

Everything here that computes an expectation (projection of points, depth of a triangle's plane
at a pixel centre, facing of a face) is written from the shared conventions with float64 numpy,
not with the renderer's code.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

import rasterkern as rk
from rasterkern.peers.common import peer_inputs
from rasterkern.peers.numpy_raster import render_reference

MESH_DIR = Path(__file__).resolve().parents[2] / "shared" / "meshes"

MODES = ("flat", "gouraud", "phong")
INTERPOLATIONS = ("perspective", "affine")

# --- tolerances (measured against the float64 reference, then given a margin of about 3x) -----
# Colour: |c - c_ref| <= COLOR_TOL * max(1, |c_ref|) per channel. The kernels are float32
# throughout (vertex attributes, planes, the reflection model, pow(R.V, n)); the largest
# difference measured on the real meshes and random soups was 1.2e-5 (Phong, n = 64), flat and
# Gouraud stay below 6e-6. 4e-5 is ~340 float32 ulps at 1.0.
COLOR_TOL = 4e-5
# Depth: relative, |d - d_ref| <= DEPTH_RTOL * d_ref. The z-buffer key is a float32 1/w (or
# -(z_ndc + 1)) stepped along the span; measured <= 1e-6.
DEPTH_RTOL = 4e-6
# Orthographic depth is resolved as offset + scale * key: an absolute error of a few float32
# ulps of d - near, at most of (far - near) / 2.
ORTHO_DEPTH_ATOL_PER_RANGE = 2e-6
# Two faces whose depths at a pixel centre differ by less than this (relative) are a depth tie
# as far as a float32 z-buffer is concerned: either may win there.
DEPTH_TIE_RTOL = 2e-5


# ----------------------------------------------------------------- work started with the session
def _modules_with(items, name):
    modules = {}
    for item in items:
        module = getattr(item, "module", None)
        if module is not None and hasattr(module, name):
            modules.setdefault(module, []).append(item)
    return modules


def pytest_collection_finish(session):
    """A test module may define ``start_early(items)``, called with its selected tests once the
    session's tests are known: for a run in another process that takes minutes of one core and
    needs nothing from this one (it then overlaps the first tests' compile), and
    ``stop_early()``, called at the session's end."""
    for module, items in _modules_with(session.items, "start_early").items():
        module.start_early(items)


def pytest_sessionfinish(session):
    for module in _modules_with(getattr(session, "items", ()), "stop_early"):
        module.stop_early()


# ------------------------------------------------------------------------------------- meshes
def mesh_path(name: str) -> Path:
    """Path of a shared mesh (e.g. "cow"); skips the test when the shared folder is absent."""
    p = MESH_DIR / f"{name}.obj"
    if not p.is_file():
        pytest.skip(f"shared mesh {p.name} not found in {MESH_DIR}")
    return p


@functools.lru_cache(maxsize=None)
def _load_trimesh(name: str):
    import trimesh
    return trimesh.load(str(MESH_DIR / f"{name}.obj"), process=False)


def load_trimesh(name: str):
    mesh_path(name)
    return _load_trimesh(name)


@functools.lru_cache(maxsize=None)
def _load_mesh(name: str) -> rk.Mesh:
    return rk.as_mesh(_load_trimesh(name))


def load_mesh(name: str) -> rk.Mesh:
    """A shared mesh as an rk.Mesh (vertex normals as trimesh computes them); cached."""
    mesh_path(name)
    return _load_mesh(name)


def icosphere_mesh(subdivisions=2, radius=1.0, center=(0.0, 0.0, 0.0)) -> rk.Mesh:
    from rasterkern import primitives
    t = primitives.icosphere(subdivisions=subdivisions, radius=radius, center=center)
    return rk.Mesh(t.vertices, t.faces, normals=t.normals)


def bounds_sphere(mesh: rk.Mesh, transform=None):
    """Centre and radius of the bounding box's circumscribed sphere (world space)."""
    v = mesh.vertices
    if transform is not None:
        v = v @ np.asarray(transform)[:3, :3].T + np.asarray(transform)[:3, 3]
    lo, hi = v.min(axis=0), v.max(axis=0)
    return (lo + hi) / 2.0, float(np.linalg.norm(hi - lo)) / 2.0


def unit(v):
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


def random_direction(rng):
    return unit(rng.normal(size=3))


def up_for(direction):
    """An up vector not parallel to ``direction``."""
    d = unit(direction)
    return (0.0, 1.0, 0.0) if abs(d[1]) < 0.9 else (1.0, 0.0, 0.0)


# ------------------------------------------------------------------------------------ cameras
def framing_camera(center, radius, direction, width=96, height=80, *, ortho=False, fov_y=40.0,
                   distance=2.8, near=None, far=None):
    """A camera at ``center + direction * distance * radius`` looking at ``center``."""
    d = unit(direction)
    eye = np.asarray(center, dtype=float) + d * distance * radius
    near = radius * 0.3 if near is None else near
    far = radius * (distance + 3.0) if far is None else far
    common = dict(eye=tuple(eye), target=tuple(np.asarray(center, float)), up=up_for(d),
                  width=width, height=height, near=near, far=far)
    if ortho:
        return rk.OrthographicCamera(view_height=2.3 * radius, **common)
    return rk.Camera(fov_y=fov_y, **common)


def camera_for_mesh(mesh, direction=(0.6, 0.4, 1.0), width=96, height=80, **kw):
    c, r = bounds_sphere(mesh)
    return framing_camera(c, r, direction, width, height, **kw)


# ------------------------------------------------------------------------- projection helpers
def to_view(camera, points):
    """World (n, 3) -> view space (n, 3) with the camera's lookAt matrix, float64."""
    V = np.asarray(camera.view_matrix, dtype=np.float64)
    return np.asarray(points, dtype=np.float64) @ V[:3, :3].T + V[:3, 3]


def project(camera, points):
    """World (n, 3) -> screen (n, 2) pixels (x right, y down) and clip w (n,), float64."""
    P = camera.projection_matrix() @ camera.view_matrix
    ph = np.concatenate([np.asarray(points, float), np.ones((len(points), 1))], axis=1) @ P.T
    ndc = ph[:, :3] / ph[:, 3:4]
    sx = (ndc[:, 0] + 1.0) * 0.5 * camera.width
    sy = (1.0 - ndc[:, 1]) * 0.5 * camera.height
    return np.stack([sx, sy], axis=1), ph[:, 3]


def pixel_rays_view(camera, rows, cols):
    """View-space rays through pixel centres: (origins (n, 3), directions (n, 3)), with the
    direction's z = -1 so that the ray parameter is the view depth."""
    P = camera.projection_matrix()
    nx = 2.0 * (np.asarray(cols) + 0.5) / camera.width - 1.0
    ny = 1.0 - 2.0 * (np.asarray(rows) + 0.5) / camera.height
    if camera.orthographic:
        o = np.stack([nx / P[0, 0], ny / P[1, 1], np.zeros_like(nx)], axis=1)
        d = np.tile([0.0, 0.0, -1.0], (len(nx), 1))
    else:
        o = np.zeros((len(nx), 3))
        d = np.stack([nx / P[0, 0], ny / P[1, 1], -np.ones_like(nx)], axis=1)
    return o, d


def plane_depth_at(camera, tri_world, rows, cols):
    """View depth, at pixel centres (rows[k], cols[k]), of the plane of triangle k
    (tri_world: (n, 3, 3) world corners). inf where the ray is parallel to the plane."""
    tv = to_view(camera, np.asarray(tri_world).reshape(-1, 3)).reshape(-1, 3, 3)
    n = np.cross(tv[:, 1] - tv[:, 0], tv[:, 2] - tv[:, 0])
    o, d = pixel_rays_view(camera, rows, cols)
    denom = np.sum(n * d, axis=1)
    num = np.sum(n * (tv[:, 0] - o), axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(denom != 0.0, num / denom, np.inf)
    return t


def front_facing(camera, tri_world):
    """(n,) bool: triangle k is counter-clockwise in NDC (y up), i.e. a front face, computed in
    float64 from projected corners (all corners assumed in front of the camera)."""
    s, _ = project(camera, np.asarray(tri_world).reshape(-1, 3))
    s = s.reshape(-1, 3, 2)
    e1 = s[:, 1] - s[:, 0]
    e2 = s[:, 2] - s[:, 0]
    area_screen = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]   # y down
    return area_screen < 0.0


# ------------------------------------------------------------------------ lights / materials
def random_lights(rng, center=(0.0, 0.0, 0.0), radius=1.0, n=3):
    """n lights mixing point and directional, with RGB intensities; at least one of each."""
    lights = []
    for k in range(n):
        intensity = tuple(rng.uniform(0.2, 1.2, 3))
        if k % 2 == 0:
            pos = np.asarray(center) + random_direction(rng) * radius * rng.uniform(1.5, 4.0)
            lights.append(rk.PointLight(position=tuple(pos), intensity=intensity))
        else:
            lights.append(rk.DirectionalLight(direction=tuple(random_direction(rng)), intensity=intensity))
    return lights


def random_material(rng, shininess=None):
    return rk.Material(ka=float(rng.uniform(0.05, 0.3)), kd=float(rng.uniform(0.3, 0.7)),
                       ks=float(rng.uniform(0.1, 0.6)),
                       shininess=float(rng.uniform(2.0, 64.0) if shininess is None else shininess),
                       color=tuple(rng.uniform(0.2, 1.0, 3)),
                       specular_color=tuple(rng.uniform(0.5, 1.0, 3)))


DEFAULT_MATERIAL = rk.Material(ka=0.2, kd=0.5, ks=0.4, shininess=48.0, color=(0.9, 0.6, 0.3),
                               specular_color=(0.8, 0.9, 1.0))
DEFAULT_AMBIENT = (0.3, 0.2, 0.25)


def default_lights(center=(0.0, 0.0, 0.0), radius=1.0):
    c = np.asarray(center, dtype=float)
    return [rk.PointLight(tuple(c + radius * np.array([2.0, 3.0, 2.0])), (1.0, 0.8, 0.6)),
            rk.DirectionalLight((-1.0, -0.5, -0.2), (0.3, 0.4, 0.5)),
            rk.PointLight(tuple(c + radius * np.array([-3.0, 0.5, 1.5])), 0.5)]


# -------------------------------------------------------------------------------- reference
@dataclass
class Reference:
    """The reference image of a scene (objects composited by depth, ties keep the earlier)."""

    color: np.ndarray      # (H, W, 3) float64
    depth: np.ndarray      # (H, W) float64, inf where empty
    mask: np.ndarray       # (H, W) bool
    face_id: np.ndarray    # (H, W) int64, scene-wide face index, -1 where empty
    edge_tie: np.ndarray   # (H, W) bool: some pixel centre on an edge of some object
    tri_world: np.ndarray  # (F_total, 3, 3) world-space corners of every face, scene order


def render_references(objects, camera, lights, ambient, *, interpolation="perspective",
                      cull_backfaces=True) -> Reference:
    """Render each SceneObject with the numpy reference (world-space inputs from
    rasterkern.peers.common.peer_inputs) and composite them by depth in submission order."""
    W, H = camera.width, camera.height
    color = np.zeros((H, W, 3))
    depth = np.full((H, W), np.inf)
    face_id = np.full((H, W), -1, dtype=np.int64)
    tie = np.zeros((H, W), dtype=bool)
    tris = []
    offset = 0
    for obj in objects:
        kw = peer_inputs(obj, camera, lights, ambient)
        ortho = kw.pop("ortho")
        ref = render_reference(width=W, height=H, mode=obj.shading, interpolation=interpolation,
                               cull_backfaces=cull_backfaces, ortho=ortho, far=camera.far, **kw)
        nearer = ref["mask"] & (ref["depth"] < depth)
        color[nearer] = ref["color"][nearer]
        depth[nearer] = ref["depth"][nearer]
        face_id[nearer] = ref["face_id"][nearer] + offset
        tie |= ref["edge_tie"]
        tris.append(kw["vertices"][kw["faces"]])
        offset += len(kw["faces"])
    return Reference(color, depth, face_id >= 0, face_id, tie, np.concatenate(tris))


def render_rk(objects, camera, lights, ambient, *, interpolation="perspective",
              cull_backfaces=True, **kw):
    scene = rk.Scene(objects=list(objects), lights=lights, ambient=ambient, camera=camera)
    return rk.render(scene, interpolation=interpolation, cull_backfaces=cull_backfaces, **kw)


@dataclass
class Agreement:
    compared: int          # pixels compared for colour and depth
    covered: int           # pixels covered in the reference (excluding ties)
    depth_ties: int        # face-id differences explained by a float32 depth tie
    max_color_err: float   # max |c - c_ref| / max(1, |c_ref|)
    max_depth_err: float   # max |d - d_ref| / d_ref (or the orthographic absolute bound used)


def compare_frames(frame, ref: Reference, camera, *, color_tol=COLOR_TOL, depth_rtol=DEPTH_RTOL,
                   what="") -> Agreement:
    """Assert that a rasterkern frame agrees with the reference:

    * coverage: the same covered pixels, except where the reference reports an edge tie;
    * face_id: the same face wherever both cover a pixel, except a float32 depth tie (the two
      faces' planes, intersected in float64 with the pixel's ray, are within DEPTH_TIE_RTOL);
    * colour within ``color_tol`` (relative to max(1, |c_ref|)) and depth within
      ``depth_rtol`` (relative; orthographic cameras add a small absolute term) wherever the
      same face is seen.
    """
    label = f"{what}: " if what else ""
    tie = ref.edge_tie
    cov_diff = (frame.mask != ref.mask) & ~tie
    if cov_diff.any():
        rr, cc = np.nonzero(cov_diff)
        raise AssertionError(
            f"{label}{cov_diff.sum()} pixels differ in coverage (not edge ties), e.g. "
            f"(row, col) {list(zip(rr[:5].tolist(), cc[:5].tolist()))}: rk mask "
            f"{frame.mask[rr[:5], cc[:5]].tolist()}, ref mask {ref.mask[rr[:5], cc[:5]].tolist()}")
    both = frame.mask & ref.mask & ~tie
    fid = frame.face_id.astype(np.int64)
    differ = both & (fid != ref.face_id)
    n_ties = 0
    if differ.any():
        rr, cc = np.nonzero(differ)
        d_rk = plane_depth_at(camera, ref.tri_world[fid[rr, cc]], rr, cc)
        d_ref = plane_depth_at(camera, ref.tri_world[ref.face_id[rr, cc]], rr, cc)
        ok = np.abs(d_rk - d_ref) <= DEPTH_TIE_RTOL * np.abs(d_ref)
        if not ok.all():
            bad = np.nonzero(~ok)[0][:5]
            raise AssertionError(
                f"{label}{(~ok).sum()} pixels show a different face without a depth tie, e.g. "
                f"(row, col) {list(zip(rr[bad].tolist(), cc[bad].tolist()))}: rk faces "
                f"{fid[rr[bad], cc[bad]].tolist()} (depth {d_rk[bad].tolist()}), ref faces "
                f"{ref.face_id[rr[bad], cc[bad]].tolist()} (depth {d_ref[bad].tolist()})")
        n_ties = int(ok.sum())
    same = both & ~differ
    n = int(same.sum())
    c_err = np.abs(frame.color[same].astype(np.float64) - ref.color[same])
    c_rel = c_err / np.maximum(1.0, np.abs(ref.color[same]))
    max_c = float(c_rel.max()) if n else 0.0
    if max_c > color_tol:
        k = int(np.argmax(c_rel.max(axis=1)))
        rr, cc = np.nonzero(same)
        raise AssertionError(
            f"{label}colour differs by {max_c:.3g} (tolerance {color_tol:g}) at (row, col) "
            f"({rr[k]}, {cc[k]}): rk {frame.color[rr[k], cc[k]].tolist()} ref "
            f"{ref.color[rr[k], cc[k]].tolist()}; {int((c_rel.max(axis=1) > color_tol).sum())} "
            f"of {n} pixels over")
    d = frame.depth[same].astype(np.float64)
    dr = ref.depth[same]
    atol = ORTHO_DEPTH_ATOL_PER_RANGE * (camera.far - camera.near) if camera.orthographic else 0.0
    d_err = np.abs(d - dr) / dr
    bound = depth_rtol + atol / dr
    if n and not np.all(d_err <= bound):
        k = int(np.argmax(d_err - bound))
        raise AssertionError(f"{label}depth differs by {d_err[k]:.3g} relative (bound {bound[k]:.3g}): "
                             f"rk {d[k]} ref {dr[k]}")
    if np.any(np.isfinite(frame.depth[~frame.mask])):
        raise AssertionError(f"{label}finite depth where nothing is drawn")
    return Agreement(n, int((ref.mask & ~tie).sum()), n_ties, max_c,
                     float(d_err.max()) if n else 0.0)


def check_against_reference(objects, camera, lights, ambient=DEFAULT_AMBIENT, *,
                            interpolation="perspective", cull_backfaces=True, min_pixels=50,
                            what="", **compare_kw) -> Agreement:
    """Render with rasterkern and with the reference, compare (see :func:`compare_frames`),
    and make sure the comparison was not vacuous (at least ``min_pixels`` compared)."""
    objects = list(objects)
    frame = render_rk(objects, camera, lights, ambient, interpolation=interpolation,
                      cull_backfaces=cull_backfaces)
    ref = render_references(objects, camera, lights, ambient, interpolation=interpolation,
                            cull_backfaces=cull_backfaces)
    agreement = compare_frames(frame, ref, camera, what=what, **compare_kw)
    assert agreement.compared >= min_pixels, f"{what}: only {agreement.compared} pixels compared"
    return agreement
