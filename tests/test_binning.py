"""Binning (rasterkern.triangle_setup.bin_count, bin_offsets, bin_fill): every triangle lands in
exactly the bands its rows (widened by the margin) touch, in submission order, for band heights
that are powers of two (found with a shift) and ones that are not (a division), on any number
of threads. The reference is a plain Python loop over the bands."""

import numba
import numpy as np
import pytest

from rasterkern import triangle_setup as ts


def _reference_bins(tri_rows, band_height, n_bands, margin):
    """Band b's triangle indices, in increasing order, from the definition: the rows
    [r0 - margin, r1 + margin) of triangle t, clipped to [0, n_bands * band_height), meet the
    band's rows [b * band_height, (b + 1) * band_height)."""
    bands = [[] for _ in range(n_bands)]
    for t, (r0, r1) in enumerate(tri_rows):
        lo = max(int(r0) - margin, 0)
        hi = min(int(r1) + margin, n_bands * band_height)
        for b in range(n_bands):
            if lo < hi and lo < (b + 1) * band_height and hi > b * band_height:
                bands[b].append(t)
    return bands


def _bins(tri_rows, band_height, n_bands, margin, n_chunks):
    counts = np.full((n_chunks, n_bands), 7, np.int64)  # (zeroed by bin_count)
    offsets = np.empty_like(counts)
    band_start = np.empty(n_bands + 1, np.int64)
    ts.bin_count(tri_rows, band_height, n_bands, margin, n_chunks, counts)
    total = ts.bin_offsets(counts, band_start, offsets)
    bins = np.full(total, -1, np.int32)
    ts.bin_fill(tri_rows, band_height, n_bands, margin, n_chunks, offsets, bins)
    return [bins[band_start[b]:band_start[b + 1]].tolist() for b in range(n_bands)]


def _threads():
    return sorted({1, min(2, numba.config.NUMBA_NUM_THREADS)})


@pytest.mark.parametrize("threads", _threads())
@pytest.mark.parametrize("band_height", [1, 8, 32, 24, 7])
@pytest.mark.parametrize("margin", [0, ts.WIRE_BIN_MARGIN])
def test_each_triangle_is_binned_to_the_bands_its_rows_touch(band_height, margin, threads):
    height = 150
    n_bands = -(-height // band_height)
    rng = np.random.default_rng(band_height * 10 + margin)
    r0 = rng.integers(0, height + 1, 400)
    span = rng.choice([0, 1, 2, 5, 40, height], 400)
    tri_rows = np.stack([r0, np.minimum(r0 + span, height)], axis=1).astype(np.int32)
    # the edges of the bands and of the image: a range ending on, starting on or inside one row
    edges = [(0, 0), (0, 1), (band_height - 1, band_height), (band_height, band_height + 1),
             (height - 1, height), (height, height), (0, height)]
    tri_rows = np.concatenate([np.array(edges, np.int32), tri_rows])
    previous = numba.get_num_threads()
    numba.set_num_threads(threads)
    try:
        got = _bins(tri_rows, band_height, n_bands, margin, n_chunks=5)
    finally:
        numba.set_num_threads(previous)
    assert got == _reference_bins(tri_rows, band_height, n_bands, margin)
