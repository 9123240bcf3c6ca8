"""Slow, plain-numpy reference rasterizer.

This module is the independent reference the fast renderer is tested against. It favours
clarity over speed: a Python loop over triangles, with the per-pixel work of each triangle
vectorised over its screen bounding box. Everything is float64.

Conventions (camera, screen, reflection model, shading algorithms) are the project's shared
ones:

* ``clip = proj @ view @ [x, y, z, 1]``; ``ndc = clip.xyz / clip.w``;
  screen ``x = (ndc.x + 1) / 2 * width``, ``y = (1 - ndc.y) / 2 * height`` (row 0 at the top);
  pixel (row i, column j) is sampled at its centre ``(j + 0.5, i + 0.5)``.
* Triangles are clipped against the near plane ``z_clip >= -w_clip`` only (Sutherland-Hodgman
  in clip space); fragments whose view depth is ``>= far`` are discarded.
* Front faces are counter-clockwise in NDC (y up).
* Local reflection model (see :func:`shade`)::

      I = ka*Ia*C + sum_lights Ii * (kd*C*max(N.L, 0) + ks*S*max(R.V, 0)^n)

Coverage rule: a pixel centre belongs to a triangle when its signed distance to every edge is
strictly positive (beyond a tiny tolerance). Pixel centres lying on an edge (within the
tolerance) are *not* decided; they are reported in the ``edge_tie`` mask so that comparisons
with a renderer using a top-left fill rule can exclude them.
"""

from __future__ import annotations

import numpy as np

__all__ = ["render_reference", "shade", "eye_from_view", "far_from_proj"]

# Relative tolerance for "pixel centre lies on an edge" (see _edge_tolerance).
EDGE_TIE_RTOL = 1e-9


# ----------------------------------------------------------------------------------------
# small helpers
# ----------------------------------------------------------------------------------------

def _normalize(v):
    """Normalize vectors along the last axis; zero vectors stay zero. v: (..., 3)."""
    v = np.asarray(v, dtype=np.float64)
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.divide(v, n, out=np.zeros_like(v), where=n > 0)


def _dot(a, b):
    """Dot product along the last axis, broadcasting. Returns shape (...)."""
    return np.sum(a * b, axis=-1)


def eye_from_view(view):
    """Camera position in world units from a 4x4 rigid view matrix: eye = -R^T t. Returns (3,)."""
    view = np.asarray(view, dtype=np.float64)
    R = view[:3, :3]
    t = view[:3, 3]
    return -R.T @ t


def far_from_proj(proj, ortho):
    """Far-plane view distance implied by a projection matrix of the shared conventions.

    Perspective: far = P[2,3] / (P[2,2] + 1)  (view depth where z_ndc = +1).
    Orthographic: z_ndc = P[2,2]*z_view + P[2,3] equals +1 at z_view = -far,
    so far = (P[2,3] - 1) / P[2,2].
    """
    P = np.asarray(proj, dtype=np.float64)
    if ortho:
        return (P[2, 3] - 1.0) / P[2, 2]
    return P[2, 3] / (P[2, 2] + 1.0)


# ----------------------------------------------------------------------------------------
# reflection model
# ----------------------------------------------------------------------------------------

def shade(N, P, eye_or_None, view_dir, lights, ambient, material):
    """Evaluate the local reflection model, vectorised over points.

    Parameters
    ----------
    N : (..., 3) float
        Unit surface normals (world space). Not renormalized here.
    P : (..., 3) float
        Surface points (world units). Broadcast against N.
    eye_or_None : (3,) float or None
        Perspective camera: eye position; then V = normalize(eye - P).
        None: orthographic camera; then V = normalize(view_dir), constant.
    view_dir : (3,) float or None
        Unit vector towards the camera (= -f) used when ``eye_or_None`` is None.
    lights : list of (kind, vec3, rgb3)
        kind "point": vec3 is the light position, L = normalize(pos - P).
        kind "directional": vec3 is the direction the light travels, L = -normalize(vec3).
        rgb3 is the light intensity Ii.
    ambient : (3,) float
        Ambient intensity Ia.
    material : dict
        ka, kd, ks (scalars), shininess n (scalar), color C (3,), specular_color S (3,).

    Returns
    -------
    (..., 3) float64 linear RGB intensity, unclamped::

        I = ka*Ia*C + sum_i Ii * (kd*C*max(N.L, 0) + ks*S*max(R.V, 0)^n),  R = 2(N.L)N - L,

    with the specular term 0 where N.L <= 0, R.V clamped to <= 1 and 0^0 = 1.
    """
    N = np.asarray(N, dtype=np.float64)
    P = np.asarray(P, dtype=np.float64)
    shape = np.broadcast_shapes(N.shape, P.shape)
    N = np.broadcast_to(N, shape)
    P = np.broadcast_to(P, shape)

    ka = float(material["ka"])
    kd = float(material["kd"])
    ks = float(material["ks"])
    n = float(material["shininess"])
    C = np.asarray(material["color"], dtype=np.float64)
    S = np.asarray(material["specular_color"], dtype=np.float64)
    Ia = np.asarray(ambient, dtype=np.float64)

    if eye_or_None is not None:
        V = _normalize(np.asarray(eye_or_None, dtype=np.float64) - P)
    else:
        V = np.broadcast_to(_normalize(np.asarray(view_dir, dtype=np.float64)), shape)

    I = np.broadcast_to(ka * Ia * C, shape).copy()
    for kind, vec, rgb in lights:
        vec = np.asarray(vec, dtype=np.float64)
        Ii = np.asarray(rgb, dtype=np.float64)
        if kind == "point":
            L = _normalize(vec - P)
        elif kind == "directional":
            L = np.broadcast_to(-_normalize(vec), shape)
        else:
            raise ValueError(f"unknown light kind {kind!r}")
        NL = _dot(N, L)                                   # (...)
        diffuse = kd * C * np.maximum(NL, 0.0)[..., None]  # (..., 3)
        R = 2.0 * NL[..., None] * N - L
        RV = np.minimum(_dot(R, V), 1.0)
        spec_factor = np.where(NL > 0.0, np.power(np.maximum(RV, 0.0), n), 0.0)
        specular = ks * S * spec_factor[..., None]
        I += Ii * (diffuse + specular)
    return I


# ----------------------------------------------------------------------------------------
# geometry: near-plane clipping and rasterization of one screen triangle
# ----------------------------------------------------------------------------------------

def _clip_near(clip, bary):
    """Sutherland-Hodgman clip of a polygon against the near plane z_clip >= -w_clip.

    Parameters
    ----------
    clip : (n, 4) clip-space vertices of a convex polygon.
    bary : (n, 3) barycentric weights of each vertex w.r.t. the ORIGINAL triangle. Every
        per-vertex quantity (world position, normal, Gouraud intensity) is linear in these
        weights, so interpolating the weights linearly in the clip-space parameter is the
        same as interpolating every quantity linearly in that parameter.

    Returns
    -------
    (m, 4) clipped clip-space vertices and (m, 3) their original-triangle weights (m may be 0).
    """
    dist = clip[:, 2] + clip[:, 3]          # signed distance-like value, >= 0 is inside
    out_clip, out_bary = [], []
    n = len(clip)
    for k in range(n):
        a, b = k, (k + 1) % n
        da, db = dist[a], dist[b]
        if da >= 0.0:
            out_clip.append(clip[a])
            out_bary.append(bary[a])
        if (da >= 0.0) != (db >= 0.0):
            t = da / (da - db)              # parameter where dist = 0 on segment a -> b
            out_clip.append(clip[a] + t * (clip[b] - clip[a]))
            out_bary.append(bary[a] + t * (bary[b] - bary[a]))
    if not out_clip:
        return np.zeros((0, 4)), np.zeros((0, 3))
    return np.array(out_clip), np.array(out_bary)


def _to_screen(clip, width, height):
    """Clip-space (m, 4) -> screen (m, 2) in pixels (x right, y down)."""
    ndc = clip[:, :3] / clip[:, 3:4]
    sx = (ndc[:, 0] + 1.0) * 0.5 * width
    sy = (1.0 - ndc[:, 1]) * 0.5 * height
    return np.stack([sx, sy], axis=1)


def _signed_area_ndc(screen, width, height):
    """Shoelace signed area of a screen polygon, expressed with y up (positive = CCW in NDC).

    Screen y points down, so the screen-space shoelace area has the opposite sign; the scale
    factors (width/2, height/2) are positive and do not change the sign.
    """
    x, y = screen[:, 0], screen[:, 1]
    area_screen = 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)
    return -area_screen


def _pixel_bbox(pts, width, height):
    """Inclusive pixel index ranges (i0, i1, j0, j1) whose centres lie in the points' bbox.

    Returns None when the box misses the image.
    """
    xmin, ymin = pts.min(axis=0)
    xmax, ymax = pts.max(axis=0)
    j0 = max(int(np.ceil(xmin - 0.5)), 0)
    j1 = min(int(np.floor(xmax - 0.5)), width - 1)
    i0 = max(int(np.ceil(ymin - 0.5)), 0)
    i1 = min(int(np.floor(ymax - 0.5)), height - 1)
    if j0 > j1 or i0 > i1:
        return None
    return i0, i1, j0, j1


def _edge_tolerance(pts):
    """Absolute distance (pixels) below which a pixel centre counts as lying on an edge.

    EDGE_TIE_RTOL relative to the magnitude of the screen coordinates (at least 1 pixel).
    """
    return EDGE_TIE_RTOL * max(1.0, float(np.max(np.abs(pts))))


def _screen_barycentrics(pts, px, py, orientation):
    """Edge functions of a screen triangle at pixel centres.

    Parameters
    ----------
    pts : (3, 2) screen vertices s0, s1, s2.
    px, py : (h, w) pixel-centre coordinates.
    orientation : +1 or -1, the sign the screen-space edge functions have inside the triangle.

    Returns
    -------
    b : (h, w, 3) screen-space barycentrics (b_i = E_i / sum E, opposite vertex i).
    dist : (h, w, 3) signed distance (pixels) of each pixel centre to edge i, positive inside.
    """
    s0, s1, s2 = pts
    # E_i: edge opposite vertex i, evaluated at p; E_0 + E_1 + E_2 = 2 * signed area.
    edges = [(s1, s2), (s2, s0), (s0, s1)]
    E = np.empty(px.shape + (3,))
    dist = np.empty(px.shape + (3,))
    for i, (a, b) in enumerate(edges):
        ex, ey = b[0] - a[0], b[1] - a[1]
        E[..., i] = ex * (py - a[1]) - ey * (px - a[0])
        dist[..., i] = orientation * E[..., i] / np.hypot(ex, ey)
    total = E.sum(axis=-1, keepdims=True)
    return E / total, dist


# ----------------------------------------------------------------------------------------
# the renderer
# ----------------------------------------------------------------------------------------

def render_reference(vertices, faces, normals, view, proj, width, height, *,
                     lights, ambient, material, mode, interpolation="perspective",
                     cull_backfaces=True, ortho=False, far=None):
    """Render a triangle mesh with the reference rasterizer.

    Parameters
    ----------
    vertices : (V, 3) float, world positions (world units).
    faces : (F, 3) int, vertex indices; counter-clockwise = front as seen by the camera.
    normals : (V, 3) float, unit vertex normals (world space).
    view : (4, 4) float, world -> view (lookAt) matrix.
    proj : (4, 4) float, view -> clip projection matrix (perspective or orthographic).
    width, height : int, image size in pixels.
    lights : list of (kind, vec3, rgb3), see :func:`shade`.
    ambient : (3,) float, ambient intensity Ia.
    material : dict with ka, kd, ks, shininess, color (3,), specular_color (3,).
    mode : "flat" | "gouraud" | "phong".
    interpolation : "perspective" (perspective-correct) | "affine" (screen-space linear).
    cull_backfaces : bool; if False, back faces are drawn lit with negated normals.
    ortho : bool, True when ``proj`` is orthographic (V = constant -f, view depth affine).
    far : float or None, view depth at/after which fragments are discarded; default derived
        from ``proj`` (see :func:`far_from_proj`).

    Returns
    -------
    dict with
      color    : (H, W, 3) float64 linear RGB, 0 where empty.
      depth    : (H, W) float64 view depth (world units along -z_view), inf where empty.
      mask     : (H, W) bool, covered pixels.
      face_id  : (H, W) int64 index into ``faces``, -1 where empty.
      edge_tie : (H, W) bool, pixels whose outcome depends on an undecided edge pixel: some
                 triangle has the pixel centre on one of its edges (within tolerance) with a
                 fragment depth < far and <= the final depth there (so a fill rule that
                 accepts it could change the result).
    """
    if mode not in ("flat", "gouraud", "phong"):
        raise ValueError(f"unknown shading mode {mode!r}")
    if interpolation not in ("perspective", "affine"):
        raise ValueError(f"unknown interpolation {interpolation!r}")

    vertices = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    normals = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
    view = np.asarray(view, dtype=np.float64)
    proj = np.asarray(proj, dtype=np.float64)
    width, height = int(width), int(height)
    if far is None:
        far = far_from_proj(proj, ortho)
    far = float(far)

    # Camera for the V vector.
    if ortho:
        eye = None
        view_dir = _normalize(view[2, :3])      # third row of R = -f, towards the camera
    else:
        eye = eye_from_view(view)
        view_dir = None

    PV = proj @ view
    vh = np.concatenate([vertices, np.ones((len(vertices), 1))], axis=1)   # (V, 4)
    clip_all = vh @ PV.T                                                   # (V, 4)

    color = np.zeros((height, width, 3))
    depth = np.full((height, width), np.inf)
    face_id = np.full((height, width), -1, dtype=np.int64)
    tie_depth = np.full((height, width), np.inf)   # nearest depth of an undecided edge pixel

    identity3 = np.eye(3)

    for f, (i0, i1, i2) in enumerate(faces):
        idx = np.array([i0, i1, i2])
        Pw = vertices[idx]                       # (3, 3) world positions
        Nv = normals[idx]                        # (3, 3) vertex normals

        face_n = np.cross(Pw[1] - Pw[0], Pw[2] - Pw[0])
        if not np.linalg.norm(face_n) > 0.0:
            continue                             # degenerate triangle: covers nothing
        face_n = face_n / np.linalg.norm(face_n)

        # --- near clipping in clip space ---
        poly_clip, poly_bary = _clip_near(clip_all[idx], identity3)
        if len(poly_clip) < 3:
            continue
        poly_screen = _to_screen(poly_clip, width, height)

        # --- facing: CCW in NDC (y up) is front ---
        area_ndc = _signed_area_ndc(poly_screen, width, height)
        if area_ndc == 0.0:
            continue                             # edge-on: covers nothing
        front = area_ndc > 0.0
        if not front and cull_backfaces:
            continue
        sign = 1.0 if front else -1.0            # back faces drawn with negated normals
        # Inside a front triangle the screen-space (y down) edge functions are negative.
        orientation = -1.0 if front else 1.0

        # --- per-triangle shading inputs (original, unclipped triangle) ---
        if mode == "flat":
            centroid = Pw.mean(axis=0)
            flat_rgb = shade(sign * face_n, centroid, eye, view_dir, lights, ambient, material)
        elif mode == "gouraud":
            vert_rgb = shade(sign * Nv, Pw, eye, view_dir, lights, ambient, material)  # (3, 3)
        else:
            N_signed = sign * Nv

        # View depth of each clipped vertex (world -> view, depth = -z_view).
        poly_world = poly_bary @ Pw                                    # (m, 3)
        poly_vdepth = -(poly_world @ view[2, :3] + view[2, 3])          # (m,)
        poly_w = poly_clip[:, 3]

        # --- fan triangulation (0, k, k+1) ---
        for k in range(1, len(poly_clip) - 1):
            tri = [0, k, k + 1]
            pts = poly_screen[tri]                                     # (3, 2)
            B = poly_bary[tri]                                         # (3, 3) original weights
            w = poly_w[tri]
            vd = poly_vdepth[tri]

            e1, e2 = pts[1] - pts[0], pts[2] - pts[0]
            if e1[0] * e2[1] - e1[1] * e2[0] == 0.0:
                continue                         # zero-area sliver of the fan: covers nothing
            bbox = _pixel_bbox(pts, width, height)
            if bbox is None:
                continue
            r0, r1, c0, c1 = bbox
            jj, ii = np.meshgrid(np.arange(c0, c1 + 1), np.arange(r0, r1 + 1))
            px = jj + 0.5
            py = ii + 0.5

            b, dist = _screen_barycentrics(pts, px, py, orientation)
            tol = _edge_tolerance(pts)
            inside = np.all(dist > tol, axis=-1)
            tie = np.all(dist >= -tol, axis=-1) & ~inside
            cand = inside | tie
            if not cand.any():
                continue

            bc = b[cand]                                               # (n, 3)
            ri, ci = ii[cand], jj[cand]

            # Depth: perspective -> 1/w is affine in screen space; ortho -> depth is.
            if ortho:
                frag_depth = bc @ vd
            else:
                frag_depth = 1.0 / (bc @ (1.0 / w))
            keep_far = frag_depth < far

            # Undecided edge pixels: remember their nearest depth.
            t_sel = tie[cand] & keep_far
            np.minimum.at(tie_depth, (ri[t_sel], ci[t_sel]), frag_depth[t_sel])

            # Decided fragments: depth test (strictly nearer wins; ties keep earlier face).
            # Within one triangle no two fragments hit the same pixel, so fancy-indexed
            # reads/writes below are unambiguous.
            sel = inside[cand] & keep_far
            sel &= frag_depth < depth[ri, ci]
            if not sel.any():
                continue
            bs = bc[sel]
            rs, cs = ri[sel], ci[sel]
            depth[rs, cs] = frag_depth[sel]
            face_id[rs, cs] = f

            # Interpolation weights over the fan triangle's vertices.
            if interpolation == "perspective":
                lam = bs / w
                lam = lam / lam.sum(axis=1, keepdims=True)
            else:
                lam = bs
            beta = lam @ B           # (n, 3) weights w.r.t. the original triangle's vertices

            if mode == "flat":
                rgb = np.broadcast_to(flat_rgb, (len(bs), 3))
            elif mode == "gouraud":
                rgb = beta @ vert_rgb
            else:
                Np = _normalize(beta @ N_signed)
                Pp = beta @ Pw
                rgb = shade(Np, Pp, eye, view_dir, lights, ambient, material)
            color[rs, cs] = rgb

    mask = face_id >= 0
    edge_tie = np.isfinite(tie_depth) & (tie_depth <= depth)
    return {
        "color": color,
        "depth": depth,
        "mask": mask,
        "face_id": face_id,
        "edge_tie": edge_tie,
    }
