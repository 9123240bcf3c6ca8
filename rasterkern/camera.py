"""Cameras: where the eye is, what it looks at, and how the view is projected onto the image.

Conventions are OpenGL's: a right-handed world, the camera looks down -Z in view space, ``fov_y``
is the vertical field of view in degrees, and clip space is mapped to an image whose row 0 is the
top and whose pixel (row i, column j) has its centre at screen position (j + 0.5, i + 0.5).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .validate import (MAX_MAGNITUDE, MIN_NEAR, at_most, coordinate, finite_vector, positive_int,
                       positive_number)

# A frame buffer larger than this is refused before anything is allocated (colour, depth and
# face-id buffers cost 20 bytes a pixel): 16384 x 16384 is about 5 GiB.
MAX_PIXELS = 16384 * 16384
MAX_SIDE = 32768


def _look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray) -> np.ndarray:
    forward = target - eye
    dist = float(np.linalg.norm(forward))
    if not dist > 0.0:
        raise ValueError(f"camera: eye {_fmt(eye)} and target {_fmt(target)} are the same point")
    f = forward / dist
    if not np.any(up != 0.0):
        raise ValueError("camera: up must not be the zero vector")
    up = up / float(np.max(np.abs(up)))  # (its length is free: 1e-200 and 1e200 would not square)
    side = _cross(f, up)
    side_len = float(np.linalg.norm(side))
    if not side_len > 1e-9 * float(np.linalg.norm(up)):
        raise ValueError(f"camera: up {_fmt(up)} is parallel to the view direction {_fmt(f)}")
    s = side / side_len
    u = _cross(s, f)
    m = np.eye(4)
    m[0, :3], m[1, :3], m[2, :3] = s, u, -f
    m[0, 3], m[1, 3], m[2, 3] = -s @ eye, -u @ eye, f @ eye
    return m


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(3,) a × b, as np.cross computes it (the same products and differences) at a fraction
    of its cost on two vectors: cameras are made at every frame of a turntable."""
    (a0, a1, a2), (b0, b1, b2) = a.tolist(), b.tolist()
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def _fmt(v) -> tuple:
    return tuple(float(x) for x in v)


@dataclass(frozen=True)
class _CameraBase:
    eye: tuple
    target: tuple
    up: tuple
    width: int
    height: int
    near: float
    far: float
    view_matrix: np.ndarray = field(init=False, repr=False, compare=False)

    def _validate_common(self) -> None:
        for name in ("eye", "target"):
            object.__setattr__(self, name, _fmt(coordinate(getattr(self, name), f"camera {name}")))
        object.__setattr__(self, "up", _fmt(finite_vector(self.up, "camera up")))
        object.__setattr__(self, "width", positive_int(self.width, "camera width"))
        object.__setattr__(self, "height", positive_int(self.height, "camera height"))
        if self.width > MAX_SIDE or self.height > MAX_SIDE or self.width * self.height > MAX_PIXELS:
            raise ValueError(
                f"camera: image size {self.width}x{self.height} is too large "
                f"(at most {MAX_SIDE} a side and {MAX_PIXELS} pixels)")
        near = positive_number(self.near, "camera near")
        far = positive_number(self.far, "camera far")
        if not far > near:
            raise ValueError(f"camera: far ({far}) must be greater than near ({near})")
        if near < MIN_NEAR:
            raise ValueError(f"camera: near must be at least {MIN_NEAR:g} (its inverse is the "
                             f"nearest depth key, a float32), got {near!r}")
        if far > MAX_MAGNITUDE:
            raise ValueError(f"camera: far must be at most {MAX_MAGNITUDE:g} (depth is float32), "
                             f"got {far!r}")
        object.__setattr__(self, "near", near)
        object.__setattr__(self, "far", far)
        eye, target, up = (np.asarray(v, dtype=np.float64) for v in (self.eye, self.target, self.up))
        object.__setattr__(self, "view_matrix", _look_at(eye, target, up))

    @property
    def aspect(self) -> float:
        """Width over height of the image."""
        return self.width / self.height

    @property
    def forward(self) -> np.ndarray:
        """(3,) unit vector the camera looks along, in world space."""
        return -self.view_matrix[2, :3]

    def clip_matrix(self) -> np.ndarray:
        """(4, 4) world-to-clip matrix, projection @ view."""
        return self.projection_matrix() @ self.view_matrix

    def with_size(self, width: int, height: int):
        """The same camera rendering an image of another size."""
        from dataclasses import replace
        return replace(self, width=width, height=height)


@dataclass(frozen=True)
class Camera(_CameraBase):
    """A perspective camera.

    Args:
        eye: (3,) camera position, world units.
        target: (3,) point the camera looks at.
        up: (3,) approximate up direction; must not be parallel to target - eye.
        fov_y: vertical field of view in degrees, in (0, 180).
        width, height: image size in pixels.
        near, far: distances of the clip planes along the view direction, 0 < near < far.
    """

    eye: tuple = (0.0, 0.0, 3.0)
    target: tuple = (0.0, 0.0, 0.0)
    up: tuple = (0.0, 1.0, 0.0)
    fov_y: float = 45.0
    width: int = 640
    height: int = 480
    near: float = 0.1
    far: float = 100.0

    orthographic = False

    def __post_init__(self) -> None:
        fov = positive_number(self.fov_y, "camera fov_y")
        if not fov < 180.0:
            raise ValueError(f"camera: fov_y must be below 180 degrees, got {fov}")
        object.__setattr__(self, "fov_y", fov)
        self._validate_common()

    def projection_matrix(self) -> np.ndarray:
        """(4, 4) OpenGL perspective matrix (view space to clip space)."""
        t = math.tan(math.radians(self.fov_y) / 2.0)
        n, f = self.near, self.far
        p = np.zeros((4, 4))
        p[0, 0] = 1.0 / (self.aspect * t)
        p[1, 1] = 1.0 / t
        p[2, 2] = (f + n) / (n - f)
        p[2, 3] = 2.0 * f * n / (n - f)
        p[3, 2] = -1.0
        return p


# An orthographic depth key is summed from the float64 clip-space z (see triangle_setup), which
# resolves ~1.1e-16 of far - near: at this limit 1.1e-7 of the view's height, far below a pixel.
MAX_ORTHO_DEPTH_RANGE = 1e9


@dataclass(frozen=True)
class OrthographicCamera(_CameraBase):
    """An orthographic (parallel) camera.

    Args:
        eye, target, up: as for :class:`Camera`.
        view_height: height of the visible region in world units.
        width, height: image size in pixels.
        near, far: clip plane distances along the view direction, 0 < near < far, and
            far − near at most 1e9 × view_height (:data:`MAX_ORTHO_DEPTH_RANGE`).
    """

    eye: tuple = (0.0, 0.0, 3.0)
    target: tuple = (0.0, 0.0, 0.0)
    up: tuple = (0.0, 1.0, 0.0)
    view_height: float = 2.0
    width: int = 640
    height: int = 480
    near: float = 0.1
    far: float = 100.0

    orthographic = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "view_height", at_most(
            positive_number(self.view_height, "camera view_height"), "camera view_height"))
        self._validate_common()
        if self.far - self.near > MAX_ORTHO_DEPTH_RANGE * self.view_height:
            raise ValueError(
                f"camera: an orthographic camera's far - near may be at most "
                f"{MAX_ORTHO_DEPTH_RANGE:g} x its view_height ({self.view_height:g}), got "
                f"{self.far - self.near:g}: its depth is found from a float64 clip-space z, which "
                f"resolves only ~1e-16 of far - near (bring far nearer)")

    def projection_matrix(self) -> np.ndarray:
        """(4, 4) OpenGL orthographic matrix (view space to clip space)."""
        top = self.view_height / 2.0
        right = top * self.aspect
        n, f = self.near, self.far
        p = np.zeros((4, 4))
        p[0, 0] = 1.0 / right
        p[1, 1] = 1.0 / top
        p[2, 2] = -2.0 / (f - n)
        p[2, 3] = -(f + n) / (f - n)
        p[3, 3] = 1.0
        return p
