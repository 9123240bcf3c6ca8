"""Writing frames to files; the format follows the extension."""

from __future__ import annotations

import io
import itertools
import os
import struct
import sys
import zlib
from pathlib import Path

import numpy as np

# The 8-bit formats, each with Pillow's name for it (see encode_image)
_PILLOW_FORMATS = {".png": "PNG", ".jpg": "JPEG", ".jpeg": "JPEG", ".bmp": "BMP", ".tif": "TIFF",
                   ".tiff": "TIFF", ".gif": "GIF", ".webp": "WEBP"}
# (WebP lossless, as the other 8-bit formats but JPEG are; Pillow's default is lossy. A GIF
# holds 256 colours: Pillow picks them for the image, the nearest standing in for the rest.)
_PILLOW_OPTIONS = {".webp": {"lossless": True}}
IMAGE_FORMATS = tuple(_PILLOW_FORMATS)
FLOAT_FORMATS = (".npy", ".exr")
FORMATS = IMAGE_FORMATS + FLOAT_FORMATS


# to_uint8 converts this many rows at a time: a 1080p frame in one piece needed a 25 MB float32
# temporary (its first touch alone cost ~45 ms of a command-line render, bench/NOTES.md)
_ROWS_AT_A_TIME = 64


def to_uint8(color: np.ndarray) -> np.ndarray:
    """(H, W, 3) linear float colour to 8-bit, clamped to [0, 1] and rounded (no gamma):
    ``uint8(clip(c, 0, 1) * 255 + 0.5)`` in float32, worked out a few rows at a time. A uint8
    array is returned as it is (already 8-bit); other integer arrays are refused (TypeError:
    is 1 full intensity or 1/255?). NaN gives 0, as numpy casts it."""
    color = np.asarray(color)
    if color.dtype == np.uint8:
        return color
    if not (np.issubdtype(color.dtype, np.floating) or color.dtype == np.bool_):
        raise TypeError(f"to_uint8 takes linear float colour in [0, 1], got an array of dtype "
                        f"{color.dtype}")
    if color.ndim == 0 or color.shape[0] <= _ROWS_AT_A_TIME:
        return _scaled(np.array(color, dtype=np.float32)).astype(np.uint8)
    out = np.empty(color.shape, dtype=np.uint8)
    rows = _ROWS_AT_A_TIME
    work = np.empty((rows,) + color.shape[1:], dtype=np.float32)
    for r0 in range(0, color.shape[0], rows):
        r1 = min(r0 + rows, color.shape[0])
        part = work[:r1 - r0]
        part[...] = color[r0:r1]
        out[r0:r1] = _scaled(part)
    return out


def _scaled(part: np.ndarray) -> np.ndarray:
    """clip(part, 0, 1) * 255 + 0.5, in place (float32)."""
    np.clip(part, 0.0, 1.0, out=part)
    part *= np.float32(255.0)
    part += np.float32(0.5)
    return part


def encode_image(color: np.ndarray, ext: str) -> bytes:
    """The bytes of an image file of format ``ext`` (".png", ".npy", ...) holding the (H, W, 3)
    colour: 8-bit clamped (:func:`to_uint8`) for image formats, float32 for .npy and .exr.

    PNG is written here (:func:`encode_png`). The other 8-bit formats go straight to Pillow,
    which imageio would use for them (the same bytes), without imageio's plugin look-up, which
    imports every format Pillow has (~60 ms of a command-line render), and without its TIFF
    writer, which fails under numpy 2."""
    ext = ext.lower()
    if ext == ".npy":
        buf = io.BytesIO()
        np.save(buf, np.asarray(color, dtype=np.float32))
        return buf.getvalue()
    if ext == ".png":
        return encode_png(to_uint8(color))
    if ext in _PILLOW_FORMATS:
        from PIL import Image
        buf = io.BytesIO()
        Image.fromarray(to_uint8(color)).save(buf, format=_PILLOW_FORMATS[ext],
                                              **_PILLOW_OPTIONS.get(ext, {}))
        return buf.getvalue()
    if ext == ".exr":
        return encode_exr(color)
    raise ValueError(f"unknown image format {ext!r} (use one of {', '.join(FORMATS)})")


# encode_png deflates the filtered rows in pieces of about this many bytes, in parallel
PNG_PIECE_BYTES = 1 << 20
PNG_LEVEL = 6   # zlib's default, as Pillow's


def _png_chunk(kind: bytes, data: bytes) -> bytes:
    return (struct.pack(">I", len(data)) + kind + data
            + struct.pack(">I", zlib.crc32(data, zlib.crc32(kind))))


def _deflate_piece(piece: bytes, last: bool) -> bytes:
    """Raw deflate blocks of ``piece``: ended on a byte boundary by a sync flush, or, for the
    last piece, by the final block."""
    z = zlib.compressobj(PNG_LEVEL, zlib.DEFLATED, -15)
    return z.compress(piece) + z.flush(zlib.Z_FINISH if last else zlib.Z_SYNC_FLUSH)


def encode_png(image: np.ndarray) -> bytes:
    """The bytes of a PNG file holding an 8-bit image: (H, W, 3) uint8 RGB, or (H, W, 4) RGBA,
    or (H, W) grey; no interlace, every row "Up"-filtered (its difference from the row above,
    which compresses rendered images' smooth shading and flat backgrounds well).

    The filtered rows are deflated in pieces of about ``PNG_PIECE_BYTES``, several at a time
    (zlib lets go of Python's lock while it compresses; on as many threads as Numba is set to
    use, once it is loaded, else the CPUs this process may run on), and joined into the one
    zlib stream PNG holds, an IDAT chunk a piece: each piece ends on a byte boundary with a
    sync flush, the last with the final block, and the stream's checksum covers all of it.
    The pieces are cut by size, not by the number of threads, so the file's bytes are the same
    on any machine. A piece starts without the previous one's last 32 KiB to match against,
    which costs a 1080p frame well under 1 % of its size; compressing it is 2-3 times quicker
    than Pillow's writer, whose filter choice per row takes most of its time."""
    image = np.asarray(image)
    channels = image.shape[2] if image.ndim == 3 else 1
    if (image.dtype != np.uint8 or image.ndim not in (2, 3) or channels not in _PNG_COLOUR_TYPES
            or 0 in image.shape):
        raise ValueError(f"a PNG image needs (H, W, 3), (H, W, 4) or (H, W) uint8 values, got "
                         f"{image.dtype} of shape {image.shape}")
    height, width = image.shape[:2]
    rows = np.empty((height, 1 + channels * width), dtype=np.uint8)
    rows[:, 0] = 2                                    # filter type Up
    flat = image.reshape(height, channels * width)
    rows[0, 1:] = flat[0]                             # (the row above the first is all 0)
    np.subtract(flat[1:], flat[:-1], out=rows[1:, 1:])   # (modulo 256, as the filter is)
    step = max(1, PNG_PIECE_BYTES // rows.shape[1])
    pieces = [rows[r:r + step].tobytes() for r in range(0, height, step)]
    last = [False] * (len(pieces) - 1) + [True]
    workers = min(len(pieces), _encode_threads())
    if workers == 1:
        deflated = [_deflate_piece(piece, end) for piece, end in zip(pieces, last)]
    else:
        from concurrent.futures import ThreadPoolExecutor
        with ThreadPoolExecutor(max_workers=workers) as pool:
            deflated = list(pool.map(_deflate_piece, pieces, last))
    checksum = 1
    for piece in pieces:
        checksum = zlib.adler32(piece, checksum)
    deflated[0] = b"\x78\x9c" + deflated[0]          # (the zlib header: deflate, 32 KiB window)
    deflated[-1] += struct.pack(">I", checksum)
    header = struct.pack(">IIBBBBB", width, height, 8, _PNG_COLOUR_TYPES[channels], 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + _png_chunk(b"IHDR", header)
            + b"".join(_png_chunk(b"IDAT", d) for d in deflated) + _png_chunk(b"IEND", b""))


# PNG's colour type for each number of channels: grey, RGB, RGBA
_PNG_COLOUR_TYPES = {1: 0, 3: 2, 4: 6}


def _encode_threads() -> int:
    """Threads for encode_png: Numba's setting where it is loaded (a batch's worker is given its
    share of the cores there), else the CPUs this process may run on."""
    numba = sys.modules.get("numba")
    if numba is not None:
        try:
            return max(1, int(numba.get_num_threads()))
        except Exception:  # (its threading layer cannot start here: count the CPUs)
            pass
    if hasattr(os, "sched_getaffinity"):
        return max(1, len(os.sched_getaffinity(0)))
    return os.cpu_count() or 1


def _exr_attribute(name: str, kind: str, value: bytes) -> bytes:
    return (name.encode() + b"\0" + kind.encode() + b"\0"
            + struct.pack("<i", len(value)) + value)


_EXR_MAGIC = 20000630
# channels in the file's (alphabetical) order, each FLOAT (2), linear 0, sampling 1 x 1
_EXR_CHANNELS = b"".join(n + b"\0" + struct.pack("<iB3xii", 2, 0, 1, 1)
                         for n in (b"B", b"G", b"R")) + b"\0"


def encode_exr(color: np.ndarray) -> bytes:
    """The bytes of an OpenEXR file holding the (H, W, 3) colour as 32-bit float channels R, G,
    B: a single-part scanline image, uncompressed, one scanline per block, written here (no
    EXR library is needed; any OpenEXR reader opens it)."""
    rgb = np.asarray(color, dtype=np.float32)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.shape[0] == 0 or rgb.shape[1] == 0:
        raise ValueError(f"an EXR image needs (H, W, 3) colour, got shape {rgb.shape}")
    height, width = rgb.shape[:2]
    window = struct.pack("<iiii", 0, 0, width - 1, height - 1)
    header = (struct.pack("<ii", _EXR_MAGIC, 2)
              + _exr_attribute("channels", "chlist", _EXR_CHANNELS)
              + _exr_attribute("compression", "compression", b"\0")  # none
              + _exr_attribute("dataWindow", "box2i", window)
              + _exr_attribute("displayWindow", "box2i", window)
              + _exr_attribute("lineOrder", "lineOrder", b"\0")  # increasing y
              + _exr_attribute("pixelAspectRatio", "float", struct.pack("<f", 1.0))
              + _exr_attribute("screenWindowCenter", "v2f", struct.pack("<ff", 0.0, 0.0))
              + _exr_attribute("screenWindowWidth", "float", struct.pack("<f", 1.0))
              + b"\0")
    line_bytes = 3 * 4 * width
    block = 8 + line_bytes  # y, the data's size, then the line's B, G and R values
    first = len(header) + 8 * height
    offsets = first + block * np.arange(height, dtype="<u8")
    lines = np.empty((height, block), dtype=np.uint8)
    lines[:, 0:4] = np.arange(height, dtype="<i4").view(np.uint8).reshape(height, 4)
    lines[:, 4:8] = np.frombuffer(struct.pack("<i", line_bytes), np.uint8)
    planar = np.ascontiguousarray(rgb[:, :, ::-1].transpose(0, 2, 1), dtype="<f4")
    lines[:, 8:] = planar.reshape(height, 3 * width).view(np.uint8)
    return header + offsets.tobytes() + lines.tobytes()


def decode_exr(data: bytes) -> np.ndarray:
    """(H, W, 3) float32 colour of an EXR file as :func:`encode_exr` writes it: scanline,
    uncompressed, FLOAT channels R, G and B. Raises ValueError for any other EXR (read those
    with an OpenEXR library)."""
    if len(data) < 8 or struct.unpack_from("<i", data, 0)[0] != _EXR_MAGIC:
        raise ValueError("not an OpenEXR file")
    pos, attrs = 8, {}
    while data[pos:pos + 1] != b"\0":
        name_end = data.index(b"\0", pos)
        kind_end = data.index(b"\0", name_end + 1)
        size = struct.unpack_from("<i", data, kind_end + 1)[0]
        start = kind_end + 5
        attrs[data[pos:name_end].decode()] = data[start:start + size]
        pos = start + size
    pos += 1
    if attrs.get("compression") != b"\0" or attrs.get("channels") != _EXR_CHANNELS \
            or attrs.get("lineOrder") != b"\0" or "dataWindow" not in attrs:
        raise ValueError("an EXR file rasterkern did not write (compressed, or other channels "
                         "than float R, G, B): read it with an OpenEXR library")
    x0, y0, x1, y1 = struct.unpack("<iiii", attrs["dataWindow"])
    width, height = x1 - x0 + 1, y1 - y0 + 1
    block = 8 + 12 * width
    first = pos + 8 * height
    if width < 1 or height < 1 or len(data) < first + block * height:
        raise ValueError("a truncated EXR file")
    lines = np.frombuffer(data, np.uint8, count=block * height, offset=first).reshape(height, block)
    planar = lines[:, 8:].copy().view("<f4").reshape(height, 3, width)   # B, G, R per line
    return np.ascontiguousarray(planar[:, ::-1].transpose(0, 2, 1), dtype=np.float32)


def check_output_path(path) -> Path:
    p = Path(path)
    if p.is_dir():
        raise ValueError(f"output {str(p)!r} is a folder")
    if p.suffix.lower() not in FORMATS:
        raise ValueError(f"output {str(p)!r}: unknown format {p.suffix!r} (use one of {', '.join(FORMATS)})")
    if p.parent != Path("") and not p.parent.is_dir():
        raise ValueError(f"output {str(p)!r}: folder {str(p.parent)!r} does not exist")
    return p


_save_serial = itertools.count()  # (next() on it is atomic: one number per call, any thread)


def save_image(path, color: np.ndarray) -> Path:
    """Write (H, W, 3) float colour: 8-bit clamped for image formats, float32 for .npy and .exr.

    The file is written next to its destination and renamed into place, so a reader never sees
    a half-written image (under a name of its own per call: threads saving to one path at once
    each rename a whole file, the last one's stays).
    """
    p = check_output_path(path)
    ext = p.suffix.lower()
    tmp = p.with_name(f".{p.name}.{os.getpid()}.{next(_save_serial)}.tmp{ext}")
    try:
        data = encode_image(color, ext)
        try:
            with open(tmp, "wb") as fh:
                fh.write(data)
            os.replace(tmp, p)
        except OSError as exc:  # (named after the output, not the temporary file)
            raise OSError(f"output {str(p)!r} cannot be written: {exc.strerror or exc}") from None
    finally:
        if tmp.exists():
            tmp.unlink()
    return p
