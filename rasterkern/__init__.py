"""rasterkern: a CPU software rasterizer with the classic local reflection model.

numpy in, numpy out::

    import rasterkern as rk
    cam = rk.Camera(eye=(0, 0.3, 3), target=(0, 0, 0), up=(0, 1, 0), fov_y=45.0, width=640, height=480)
    frame = rk.render(mesh, camera=cam, lights=[rk.PointLight((2, 2, 3), 1.0)],
                      material=rk.Material(ka=0.1, kd=0.6, ks=0.3, shininess=32.0), shading="phong")
    frame.color   # (H, W, 3) float32
"""

import os as _os

# Numba's OpenMP threads spin while they wait for work (for ~0.3 s by default); on a machine
# whose cores are busy with other processes that makes 2-thread frames hundreds of times slower
# than 1-thread ones. Here they wait passively, but spin first for GOMP_SPINCOUNT = 3000 rounds
# (~0.1 ms): long enough to catch the next kernel of the same frame (waking a sleeping thread
# costs 60-110 us a launch, and a frame runs 8-9 kernels), too short to take much from other
# processes (bench/NOTES.md). Set either yourself to choose otherwise (before the first kernel
# runs; GOMP_SPINCOUNT=0 waits purely passively).
_os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
_os.environ.setdefault("GOMP_SPINCOUNT", "3000")

from ._cache import invalidate_stale as _invalidate_stale_kernels  # noqa: E402

_invalidate_stale_kernels()

from .camera import Camera, OrthographicCamera  # noqa: E402
from .render import Frame, Renderer, render  # noqa: E402
from .shader_kernels import ShaderError  # noqa: E402
from .shaders import shader  # noqa: E402
from .scene import (DirectionalLight, Material, Mesh, PointLight, Scene, SceneObject, as_mesh,
                    camera_for, transform_matrix)

__version__ = "0.1.0"

__all__ = [
    "Camera", "OrthographicCamera", "PointLight", "DirectionalLight", "Material", "Mesh",
    "SceneObject", "Scene", "Renderer", "Frame", "render", "load_scene", "as_mesh", "camera_for",
    "transform_matrix", "shader", "ShaderError", "__version__",
]


def load_scene(path):
    """Load a TOML scene file (see the README's "Scene files"); returns an :class:`rk.Scene`."""
    from .scenefile import load_scene as _load
    return _load(path)
