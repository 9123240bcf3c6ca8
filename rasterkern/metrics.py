"""Image-accuracy metrics shared by the tests and the accuracy chart.

Images are linear RGB float arrays (H, W, 3); masks are bool (H, W) coverage. Errors are
measured over the pixels covered in BOTH images, on all three channels (every channel of
every common pixel is one sample). Coverage agreement is the intersection-over-union of
the two masks.

Highlight metrics use Rec. 709 / sRGB-primaries linear luminance
``Y = 0.2126 R + 0.7152 G + 0.0722 B``:

* ``highlight_peak_error = |max Y(image) - max Y(ref)|``, both maxima over the common mask;
* ``highlight_pos_error``: distance in pixels between the highlight centroids of the two
  images. An image's highlight centroid is the luminance-weighted centroid (in screen
  coordinates, pixel (i, j) at (x, y) = (j + 0.5, i + 0.5)) of the common-mask pixels whose
  luminance is >= 90 % of that image's own peak (over the common mask). NaN when a peak
  is <= 0 or there is no common pixel.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

__all__ = ["Metrics", "compare", "psnr", "rmse", "luminance", "LUMA_WEIGHTS", "HIGHLIGHT_FRACTION"]

#: Rec. 709 luminance weights for linear RGB.
LUMA_WEIGHTS: np.ndarray = np.array([0.2126, 0.7152, 0.0722])
#: Pixels at or above this fraction of an image's peak luminance form its highlight.
HIGHLIGHT_FRACTION: float = 0.9


@dataclass(frozen=True)
class Metrics:
    """Result of :func:`compare`. Intensity errors are in image units (linear RGB).

    Attributes:
        rmse: root-mean-square difference over common pixels x 3 channels (NaN if none).
        psnr: 20 log10(peak / rmse) in dB; inf when rmse == 0, NaN if no common pixel.
        max_abs: largest absolute channel difference over common pixels.
        mean_abs: mean absolute channel difference over common pixels.
        iou: |mask & ref_mask| / |mask | ref_mask|; 1.0 when both masks are empty.
        peak_luminance: max luminance of ``image`` over the common mask.
        ref_peak_luminance: max luminance of ``ref_image`` over the common mask.
        highlight_peak_error: |peak_luminance - ref_peak_luminance|.
        highlight_centroid: (x, y) screen position of the image's highlight centroid (px).
        ref_highlight_centroid: same for the reference.
        highlight_pos_error: Euclidean distance between the two centroids (px).
        n_common, n_image, n_ref, n_union: pixel counts of mask & ref_mask, mask,
            ref_mask, mask | ref_mask.
        n_image_only, n_ref_only: pixels covered only by the image / only by the reference.
    """

    rmse: float
    psnr: float
    max_abs: float
    mean_abs: float
    iou: float
    peak_luminance: float
    ref_peak_luminance: float
    highlight_peak_error: float
    highlight_centroid: tuple[float, float]
    ref_highlight_centroid: tuple[float, float]
    highlight_pos_error: float
    n_common: int
    n_image: int
    n_ref: int
    n_union: int
    n_image_only: int
    n_ref_only: int

    def as_dict(self) -> dict[str, Any]:
        """Plain dict of all fields (for JSON / charts)."""
        return asdict(self)


def luminance(rgb: Any) -> np.ndarray:
    """Linear Rec. 709 luminance of ``rgb`` (..., 3) -> (...)."""
    rgb = np.asarray(rgb, dtype=np.float64)
    if rgb.shape[-1:] != (3,):
        raise ValueError(f"rgb must have shape (..., 3), got {rgb.shape}")
    return rgb @ LUMA_WEIGHTS


def rmse(a: Any, b: Any, mask: Any = None) -> float:
    """Root-mean-square difference of ``a`` and ``b`` (same shape), over ``mask`` (the
    leading dims of a) if given; NaN when there is nothing to compare."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.shape != b.shape:
        raise ValueError(f"shape mismatch: {a.shape} vs {b.shape}")
    d = a - b
    if mask is not None:
        d = d[np.asarray(mask, dtype=bool)]
    if d.size == 0:
        return math.nan
    return float(np.sqrt(np.mean(d * d)))


def psnr(a: Any, b: Any, peak: float = 1.0, mask: Any = None) -> float:
    """Peak signal-to-noise ratio 20 log10(peak / rmse) in dB; inf for identical inputs."""
    e = rmse(a, b, mask)
    return _psnr_from_rmse(e, peak)


def _psnr_from_rmse(e: float, peak: float) -> float:
    if math.isnan(e):
        return math.nan
    if e == 0.0:
        return math.inf
    return 20.0 * math.log10(peak / e)


def _highlight_centroid(lum: np.ndarray, ys: np.ndarray, xs: np.ndarray) -> tuple[float, float]:
    if lum.size == 0:
        return (math.nan, math.nan)
    peak = float(lum.max())
    if not peak > 0.0:
        return (math.nan, math.nan)
    sel = lum >= HIGHLIGHT_FRACTION * peak
    w = lum[sel]
    ws = float(w.sum())
    return (float((w * xs[sel]).sum() / ws), float((w * ys[sel]).sum() / ws))


def compare(image: Any, mask: Any, ref_image: Any, ref_mask: Any, *, peak: float = 1.0) -> Metrics:
    """Compare a rendered image with a reference.

    Args:
        image: (H, W, 3) float image under test (linear RGB).
        mask: (H, W) bool coverage of ``image``.
        ref_image: (H, W, 3) reference image.
        ref_mask: (H, W) bool coverage of the reference.
        peak: signal peak for PSNR (1.0 for images in [0, 1]).

    Returns:
        :class:`Metrics` (see the module docstring for the highlight definitions).
    """
    img = np.asarray(image, dtype=np.float64)
    ref = np.asarray(ref_image, dtype=np.float64)
    m = np.asarray(mask)
    rm = np.asarray(ref_mask)
    if img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"image must have shape (H, W, 3), got {img.shape}")
    if ref.shape != img.shape:
        raise ValueError(f"ref_image shape {ref.shape} != image shape {img.shape}")
    if m.shape != img.shape[:2] or rm.shape != img.shape[:2]:
        raise ValueError(f"masks must have shape {img.shape[:2]}, got {m.shape} and {rm.shape}")
    if not (math.isfinite(peak) and peak > 0):
        raise ValueError(f"peak must be finite and > 0, got {peak!r}")
    m = m.astype(bool)
    rm = rm.astype(bool)

    common = m & rm
    union = m | rm
    n_common = int(common.sum())
    n_union = int(union.sum())

    d = img[common] - ref[common]  # (n_common, 3)
    if n_common:
        e = float(np.sqrt(np.mean(d * d)))
        max_abs = float(np.abs(d).max())
        mean_abs = float(np.abs(d).mean())
    else:
        e = max_abs = mean_abs = math.nan

    ys, xs = np.nonzero(common)
    ys = ys + 0.5
    xs = xs + 0.5
    lum = luminance(img[common])
    rlum = luminance(ref[common])
    pk = float(lum.max()) if n_common else math.nan
    rpk = float(rlum.max()) if n_common else math.nan
    c_img = _highlight_centroid(lum, ys, xs)
    c_ref = _highlight_centroid(rlum, ys, xs)
    pos_err = math.hypot(c_img[0] - c_ref[0], c_img[1] - c_ref[1])

    return Metrics(
        rmse=e,
        psnr=_psnr_from_rmse(e, peak),
        max_abs=max_abs,
        mean_abs=mean_abs,
        iou=(n_common / n_union) if n_union else 1.0,
        peak_luminance=pk,
        ref_peak_luminance=rpk,
        highlight_peak_error=abs(pk - rpk),
        highlight_centroid=c_img,
        ref_highlight_centroid=c_ref,
        highlight_pos_error=pos_err,
        n_common=n_common,
        n_image=int(m.sum()),
        n_ref=int(rm.sum()),
        n_union=n_union,
        n_image_only=int((m & ~rm).sum()),
        n_ref_only=int((rm & ~m).sum()),
    )
