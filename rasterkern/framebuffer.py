"""The frame buffer: colour, depth keys and face ids, allocated once and reused frame after frame."""

from __future__ import annotations

import numpy as np
from numba import njit

from .camera import MAX_PIXELS, MAX_SIDE
from .parallel import KERNEL_OPTIONS, run_parts, share
from .raster import CLEAR_ALL, CLEAR_WRITTEN, clear_buffers


class Framebuffer:
    """Buffers for one image size.

    Attributes:
        color: (H, W, 3) float32 linear colour.
        zbuf: (H, W) float32 depth keys — 1/w for perspective, −(z_ndc + 1) for orthographic
            (see :mod:`rasterkern.triangle_setup`); larger is nearer; cleared to the far
            plane's key.
        face_id: (H, W) int32 face index (scene-wide), −1 where empty.
        depth: (H, W) float32 view-space depth, filled by :meth:`resolve`; inf where empty.
        dirty: (H, 2) int32 per row, the columns [lo, hi) written since the last clear: a clear
            resets only those (the rest still holds the background), unless the background or
            the far plane changed.
    """

    def __init__(self, width: int, height: int) -> None:
        if width > MAX_SIDE or height > MAX_SIDE or width * height > MAX_PIXELS:
            raise ValueError(f"image size {width}x{height} is too large (at most {MAX_SIDE} a side "
                             f"and {MAX_PIXELS} pixels)")
        self.width = width
        self.height = height
        self.color = np.zeros((height, width, 3), dtype=np.float32)
        self.zbuf = np.zeros((height, width), dtype=np.float32)
        self.face_id = np.full((height, width), -1, dtype=np.int32)
        self.depth = np.full((height, width), np.inf, dtype=np.float32)
        self.dirty = np.zeros((height, 2), dtype=np.int32)
        self._cleared_with = None

    def clear(self, background, far_key: float) -> None:
        """Reset colour, depth keys and face ids for a new frame."""
        kind = self.clear_kind(background, far_key)
        clear_buffers(self.color, self.zbuf, self.face_id, np.asarray(background, np.float32),
                      np.float32(far_key), self.dirty, kind == CLEAR_ALL)
        self.mark_cleared(background, far_key)

    def clear_kind(self, background, far_key: float) -> int:
        """How much a clear to ``background`` (3,) and ``far_key`` must reset: CLEAR_ALL when
        either differs from the last clear's, else CLEAR_WRITTEN (the ``dirty`` columns)."""
        return CLEAR_ALL if self._state(background, far_key) != self._cleared_with else CLEAR_WRITTEN

    def mark_cleared(self, background, far_key: float) -> None:
        """Record a clear to these values, done (by :meth:`clear` or by the raster kernels, band
        by band): what the next :meth:`clear_kind` compares with. Only once it is done: a frame
        that fails before clearing leaves the record as it was."""
        self._cleared_with = self._state(background, far_key)

    @staticmethod
    def _state(background, far_key: float) -> tuple:
        return (tuple(np.asarray(background, dtype=np.float32).tolist()), float(np.float32(far_key)))

    def resolve(self, camera) -> None:
        """Turn depth keys into view-space depth (inf where no face was drawn)."""
        if camera.orthographic:
            n, f = camera.near, camera.far
            _resolve_depth(self.zbuf, self.face_id, np.float32(1.0), np.float32(n),
                           np.float32(-(f - n) / 2.0), self.depth)
        else:
            _resolve_depth(self.zbuf, self.face_id, np.float32(0.0), np.float32(0.0),
                           np.float32(0.0), self.depth)


def _resolve_depth(zbuf, face_id, ortho, offset, scale, depth) -> None:
    """Perspective (ortho == 0): depth = 1/key. Orthographic: depth = offset + scale·key."""
    run_parts(_resolve_part, zbuf, face_id, ortho, offset, scale, depth)


@njit(**KERNEL_OPTIONS)
def _resolve_part(part, parts, zbuf, face_id, ortho, offset, scale, depth):
    """:func:`_resolve_depth` for the rows ``share`` gives part ``part`` of ``parts``."""
    inf = np.float32(np.inf)
    one = np.float32(1.0)
    lo, hi = share(part, parts, zbuf.shape[0])
    for row in range(np.uint64(lo), np.uint64(hi)):  # (unsigned: see share)
        for x in range(zbuf.shape[1]):
            if face_id[row, x] < 0:
                depth[row, x] = inf
            elif ortho != 0:
                depth[row, x] = offset + scale * zbuf[row, x]
            else:
                depth[row, x] = one / zbuf[row, x]
