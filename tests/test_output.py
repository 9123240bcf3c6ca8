"""Writing frames: the 8-bit conversion (done a few rows at a time) and the file formats."""

import io
import struct
import zlib

import imageio.v3 as iio
import numpy as np
import pytest
from PIL import Image

import rasterkern as rk
from rasterkern import output, primitives
from rasterkern.output import (IMAGE_FORMATS, _PILLOW_FORMATS, _ROWS_AT_A_TIME, encode_image,
                               save_image, to_uint8)


def one_piece(color):
    """The conversion written out for the whole array at once, in float32."""
    c = np.clip(np.asarray(color, dtype=np.float32), np.float32(0), np.float32(1))
    return (c * np.float32(255) + np.float32(0.5)).astype(np.uint8)


@pytest.mark.parametrize("rows", [1, _ROWS_AT_A_TIME - 1, _ROWS_AT_A_TIME, _ROWS_AT_A_TIME + 1,
                                  3 * _ROWS_AT_A_TIME + 7])
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_to_uint8_clamps_and_rounds_every_row(rows, dtype):
    rng = np.random.default_rng(rows)
    color = (rng.random((rows, 13, 3)) * 1.6 - 0.3).astype(dtype)
    color[0, 0] = (0.0, 1.0, 0.5 / 255)        # the ends and a value half way between levels
    color[-1, -1] = (-np.inf, np.inf, 254.5 / 255)
    got = to_uint8(color)
    assert got.dtype == np.uint8 and got.shape == color.shape
    np.testing.assert_array_equal(got, one_piece(color))
    assert tuple(got[0, 0]) == (0, 255, 1) and tuple(got[-1, -1])[:2] == (0, 255)


def test_to_uint8_of_an_empty_frame():
    assert to_uint8(np.zeros((0, 4, 3), np.float32)).shape == (0, 4, 3)


@pytest.mark.parametrize("ext", [".png", ".bmp", ".tif", ".tiff", ".webp"])
def test_lossless_formats_hold_the_8_bit_colour(tmp_path, ext):
    rng = np.random.default_rng(3)
    color = rng.random((2 * _ROWS_AT_A_TIME + 5, 21, 3)).astype(np.float32)
    path = save_image(tmp_path / f"f{ext}", color)
    np.testing.assert_array_equal(iio.imread(path), one_piece(color))
    assert path.read_bytes() == encode_image(color, ext)
    assert [p.name for p in tmp_path.iterdir()] == [f"f{ext}"], "a temporary file was left"


@pytest.mark.parametrize("ext", sorted(set(IMAGE_FORMATS) - {".tif", ".tiff", ".png"}))
def test_8_bit_files_are_those_imageio_writes(ext):
    """The 8-bit formats but PNG are written by Pillow directly; imageio (through Pillow) gives
    the same file (WebP written lossless, as the other formats but JPEG are). (Its TIFF writer
    fails under numpy 2: TIFF is checked by reading it back. PNG is written here: see the
    tests below.)"""
    color = np.random.default_rng(4).random((70, 30, 3)).astype(np.float32)
    options = {"lossless": True} if ext == ".webp" else {}
    assert encode_image(color, ext) == iio.imwrite("<bytes>", one_piece(color), extension=ext,
                                                   **options)


def _png_parts(data: bytes) -> list:
    """(type, payload) of each chunk of a PNG file, every CRC checked."""
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    pos, parts = 8, []
    while pos < len(data):
        (size,) = struct.unpack(">I", data[pos:pos + 4])
        kind, payload = data[pos + 4:pos + 8], data[pos + 8:pos + 8 + size]
        (crc,) = struct.unpack(">I", data[pos + 8 + size:pos + 12 + size])
        assert crc == zlib.crc32(kind + payload), kind
        parts.append((kind, payload))
        pos += 12 + size
    return parts


@pytest.mark.parametrize("shape", [(1, 1), (7, 1), (1, 4000), (70, 30), (300, 211)])
@pytest.mark.parametrize("piece_bytes", [1 << 20, 1000, 1])
@pytest.mark.parametrize("channels", [3, 4, 1])
def test_png_files_hold_the_image(monkeypatch, shape, piece_bytes, channels):
    """PNG is written here: Pillow reads back every pixel, and the file is PNG as the
    standard has it (chunk CRCs, one zlib stream across the IDAT chunks whose checksum holds),
    in one piece or in pieces deflated apart (one row each at piece_bytes = 1); RGB, RGBA or
    grey."""
    monkeypatch.setattr(output, "PNG_PIECE_BYTES", piece_bytes)
    rng = np.random.default_rng(shape[0])
    image = rng.integers(0, 256, shape + ((channels,) if channels > 1 else ()), dtype=np.uint8)
    image[: shape[0] // 2] = 200                     # flat rows, as a background
    data = output.encode_png(image)
    with Image.open(io.BytesIO(data)) as im:
        assert im.mode == {3: "RGB", 4: "RGBA", 1: "L"}[channels]
        assert im.size == (shape[1], shape[0])
        np.testing.assert_array_equal(np.asarray(im), image)
    parts = _png_parts(data)
    kinds = [k for k, _ in parts]
    assert kinds[0] == b"IHDR" and kinds[-1] == b"IEND" and set(kinds[1:-1]) == {b"IDAT"}
    assert struct.unpack(">IIBBBBB", parts[0][1]) == (shape[1], shape[0], 8,
                                                      {3: 2, 4: 6, 1: 0}[channels], 0, 0, 0)
    stream = zlib.decompressobj()
    rows = stream.decompress(b"".join(d for k, d in parts if k == b"IDAT"))
    assert stream.eof and not stream.unused_data   # (the checksum checked, nothing after it)
    assert len(rows) == shape[0] * (1 + channels * shape[1])


def test_png_bytes_do_not_depend_on_the_threads(monkeypatch):
    """The pieces are cut by size: one thread or several write the same file."""
    monkeypatch.setattr(output, "PNG_PIECE_BYTES", 2000)
    rgb = np.random.default_rng(8).integers(0, 256, (120, 50, 3), dtype=np.uint8)
    files = set()
    for threads in (1, 2, 5):
        monkeypatch.setattr(output, "_encode_threads", lambda: threads)
        files.add(output.encode_png(rgb))
    assert len(files) == 1


def test_png_compresses_a_rendered_frame_as_well_as_pillow():
    """The rows' "Up" filter and zlib's default level: a rendered frame (smooth shading on a
    flat background) is no larger than Pillow's own PNG of it."""
    t = primitives.uv_sphere(24, 48)
    frame = rk.render(rk.Mesh(t.vertices, t.faces, normals=t.normals),
                      rk.Camera(eye=(0.0, 0.0, 3.0), width=320, height=240))
    rgb = to_uint8(frame.color)
    buf = io.BytesIO()
    Image.fromarray(rgb).save(buf, format="PNG")
    assert len(output.encode_png(rgb)) <= len(buf.getvalue())


@pytest.mark.parametrize("bad", [np.zeros((4, 4, 3), np.float32), np.zeros((4, 4, 2), np.uint8),
                                 np.zeros((4,), np.uint8), np.zeros((0, 4, 3), np.uint8)])
def test_png_refuses_what_is_not_8_bit_rgb_or_grey(bad):
    with pytest.raises(ValueError, match="PNG image needs"):
        output.encode_png(bad)


def test_every_image_format_is_written():
    assert set(_PILLOW_FORMATS) == set(IMAGE_FORMATS)


def test_float_formats_keep_float32(tmp_path):
    color = np.random.default_rng(5).random((9, 8, 3)) * 3 - 1
    path = save_image(tmp_path / "f.npy", color)
    back = np.load(path)
    assert back.dtype == np.float32
    np.testing.assert_array_equal(back, color.astype(np.float32))


@pytest.mark.parametrize("shape", [(9, 8), (1, 1), (3, 130)])
def test_exr_keeps_float32_bit_for_bit(tmp_path, shape):
    """The EXR file is written here without an EXR library; the OpenEXR project's own reader
    gets the same float32 values back, bit for bit (signed zeros, subnormals, inf too)."""
    import OpenEXR  # (the test extra has it)
    rng = np.random.default_rng(shape[1])
    color = (rng.standard_normal(shape + (3,)) * 2.0).astype(np.float32)
    color.flat[:3] = (-0.0, 1e-40, np.inf)
    path = save_image(tmp_path / "f.exr", color)
    with OpenEXR.File(str(path)) as f:
        assert f.header()["compression"] == OpenEXR.NO_COMPRESSION
        rgb = np.array(f.channels()["RGB"].pixels)
    assert rgb.dtype == np.float32 and rgb.shape == color.shape
    np.testing.assert_array_equal(rgb.view(np.uint32), color.view(np.uint32))


def test_our_exr_files_read_back_bit_for_bit_and_others_are_refused_by_name():
    from rasterkern.output import decode_exr, encode_exr
    rgb = np.random.default_rng(3).normal(size=(5, 7, 3)).astype(np.float32)
    data = encode_exr(rgb)
    np.testing.assert_array_equal(decode_exr(data), rgb)
    zip_compressed = data.replace(b"compression\0compression\0\x01\0\0\0\0",
                                  b"compression\0compression\0\x01\0\0\0\x03")
    assert zip_compressed != data
    with pytest.raises(ValueError, match="OpenEXR library"):
        decode_exr(zip_compressed)
    with pytest.raises(ValueError, match="truncated"):
        decode_exr(data[:-10])
    with pytest.raises(ValueError, match="not an OpenEXR file"):
        decode_exr(b"\x89PNG....")


def test_threads_saving_to_one_path_each_write_a_whole_file(tmp_path):
    """save_image renames a finished file into place: with threads saving to one path at once
    (they shared one temporary name), every save succeeds and a reader sees one whole frame or
    the other, never a mix or a torn file."""
    import threading
    from rasterkern.output import save_image
    path = tmp_path / "latest.npy"
    frames = [np.full((24, 32, 3), k / 3.0, np.float32) for k in (1, 2)]
    save_image(path, frames[0])
    failures, seen = [], {"whole": 0, "other": 0}
    stop = threading.Event()

    def save(k):
        for _ in range(300):
            try:
                save_image(path, frames[k])
            except Exception as exc:  # (collected: an exception in a thread fails nothing)
                failures.append(repr(exc))

    def read():
        while not stop.is_set():
            try:
                a = np.load(path)
                whole = a.shape == frames[0].shape and len(np.unique(a)) == 1
            except Exception:
                whole = False
            seen["whole" if whole else "other"] += 1

    savers = [threading.Thread(target=save, args=(k,)) for k in (0, 1)]
    reader = threading.Thread(target=read)
    reader.start()
    for t in savers:
        t.start()
    for t in savers:
        t.join()
    stop.set()
    reader.join()
    assert not failures, failures[:3]
    assert seen["other"] == 0 and seen["whole"] > 0, seen
    assert sorted(p.name for p in tmp_path.iterdir()) == ["latest.npy"]
