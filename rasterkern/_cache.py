"""Keep Numba's on-disk kernel cache consistent with the package's source.

Numba keys a cached kernel on the modification time of the file that defines it, but not on the
files of the functions it calls: after an edit to ``reflection.py`` alone, the cached raster
kernels (defined in ``raster.py``) would still hold the old reflection model. So the package
hashes the source of every module that defines kernels and, when the hash differs from the one
recorded beside the cache, removes rasterkern's cached kernels so they are compiled afresh.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent
STAMP_NAME = "rasterkern-kernels.sha1"
_done = False


def kernel_sources() -> list:
    """The package's modules that define Numba functions (kernels and the helpers they call)."""
    out = []
    for path in sorted(PACKAGE_DIR.rglob("*.py")):
        if "__pycache__" in path.parts:
            continue
        text = path.read_bytes()
        if b"@njit" in text or b"@numba.njit" in text:
            out.append((path, text))
    return out


def source_hash() -> str:
    """SHA-1 of every module that defines Numba functions."""
    h = hashlib.sha1()
    for path, text in kernel_sources():
        h.update(str(path.relative_to(PACKAGE_DIR)).encode())
        h.update(text)
    return h.hexdigest()


def _cache_dirs() -> list:
    """Every directory where Numba may keep rasterkern's cached kernels."""
    from numba.core import caching, config

    def probe():  # any function: the locators only read its first line number
        pass

    # (Numba 0.59 names them with a leading underscore, later versions without)
    user_wide = getattr(caching, "UserWideCacheLocator", None) or caching._UserWideCacheLocator
    user_provided = (getattr(caching, "UserProvidedCacheLocator", None)
                     or caching._UserProvidedCacheLocator)
    dirs = []
    for source_dir in {p.parent for p in PACKAGE_DIR.rglob("*.py") if "__pycache__" not in p.parts}:
        dirs.append(source_dir / "__pycache__")
        py_file = str(source_dir / "__init__.py")
        for locator in (user_wide, user_provided):
            if locator is user_provided and not config.CACHE_DIR:
                continue
            try:
                dirs.append(Path(locator(probe, py_file).get_cache_path()))
            except Exception:  # a locator that cannot work here has no cache to clear
                pass
    return dirs


def invalidate_stale() -> None:
    """Drop cached kernels compiled from other sources than the ones installed (once per process)."""
    global _done
    if _done or os.environ.get("RASTERKERN_KEEP_CACHE"):
        return
    _done = True
    digest = source_hash()
    from numba.core import config
    chosen = Path(config.CACHE_DIR) if config.CACHE_DIR else None
    for d in _cache_dirs():
        if not d.is_dir():
            if chosen is None or chosen not in d.parents:
                continue
            # NUMBA_CACHE_DIR's folder for us does not exist yet: create it with the stamp, so
            # the kernels this process compiles into it count as current next time
            try:
                d.mkdir(parents=True, exist_ok=True)
            except OSError:
                continue
        stamp = d / STAMP_NAME
        try:
            if stamp.read_text().strip() == digest:
                continue
        except OSError:
            pass
        try:
            for f in d.iterdir():
                if f.suffix in (".nbi", ".nbc"):
                    f.unlink(missing_ok=True)
            stamp.write_text(digest + "\n")
        except OSError:
            pass  # a read-only cache directory: Numba will not write there either
