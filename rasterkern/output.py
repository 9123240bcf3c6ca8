"""Writing frames to files; the format follows the extension."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

IMAGE_FORMATS = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".gif", ".webp")
FLOAT_FORMATS = (".npy", ".exr")
FORMATS = IMAGE_FORMATS + FLOAT_FORMATS


def to_uint8(color: np.ndarray) -> np.ndarray:
    """(H, W, 3) linear float colour to 8-bit, clamped to [0, 1] and rounded (no gamma). One
    float32 temporary (a 1080p frame: 25 MB), worked on in place."""
    scaled = np.clip(np.asarray(color, dtype=np.float32), 0.0, 1.0)
    scaled *= np.float32(255.0)
    scaled += np.float32(0.5)
    return scaled.astype(np.uint8)


def check_output_path(path) -> Path:
    p = Path(path)
    if p.suffix.lower() not in FORMATS:
        raise ValueError(f"output {str(p)!r}: unknown format {p.suffix!r} (use one of {', '.join(FORMATS)})")
    if p.parent != Path("") and not p.parent.is_dir():
        raise ValueError(f"output {str(p)!r}: folder {str(p.parent)!r} does not exist")
    return p


def save_image(path, color: np.ndarray) -> Path:
    """Write (H, W, 3) float colour: 8-bit clamped for image formats, float32 for .npy and .exr.

    The file is written next to its destination and renamed into place, so a reader never sees
    a half-written image.
    """
    p = check_output_path(path)
    ext = p.suffix.lower()
    tmp = p.with_name(f".{p.name}.{os.getpid()}.tmp{ext}")
    try:
        if ext == ".npy":
            with open(tmp, "wb") as fh:
                np.save(fh, np.asarray(color, dtype=np.float32))
        else:
            import imageio.v3 as iio
            data = np.asarray(color, dtype=np.float32) if ext == ".exr" else to_uint8(color)
            iio.imwrite(tmp, data, extension=ext)
        os.replace(tmp, p)
    finally:
        if tmp.exists():
            tmp.unlink()
    return p
