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


def _probe():  # any function: Numba's cache locators only read its first line number
    pass


def _locators():
    """Numba's cache locator classes: those it tries in turn, and the user-wide and
    user-provided ones. (Numba 0.59 names them with a leading underscore, later versions
    without.)"""
    from numba.core import caching
    impl = getattr(caching, "CacheImpl", None) or caching._CacheImpl
    user_wide = getattr(caching, "UserWideCacheLocator", None) or caching._UserWideCacheLocator
    user_provided = (getattr(caching, "UserProvidedCacheLocator", None)
                     or caching._UserProvidedCacheLocator)
    return impl._locator_classes, user_wide, user_provided


def _source_dirs() -> list:
    return sorted({p.parent for p in PACKAGE_DIR.rglob("*.py") if "__pycache__" not in p.parts})


def _chosen_dir(source_dir: Path):
    """The folder Numba will cache the kernels of ``source_dir``'s modules in (made now, as
    Numba makes it when it first caches one), or None if no folder it tries can be written."""
    py_file = str(source_dir / "__init__.py")
    for locator in _locators()[0]:
        try:
            found = locator.from_function(_probe, py_file)
        except Exception:
            continue
        if found is not None:
            return Path(found.get_cache_path())
    return None


def _cache_dirs() -> list:
    """Every directory where Numba may keep rasterkern's cached kernels."""
    from numba.core import config
    _, user_wide, user_provided = _locators()
    dirs = []
    for source_dir in _source_dirs():
        dirs.append(source_dir / "__pycache__")
        py_file = str(source_dir / "__init__.py")
        for locator in (user_wide, user_provided):
            if locator is user_provided and not config.CACHE_DIR:
                continue
            try:
                dirs.append(Path(locator(_probe, py_file).get_cache_path()))
            except Exception:  # a locator that cannot work here has no cache to clear
                pass
    return dirs


def user_temp_dir(name: str) -> Path:
    """A folder of this user's alone under the temporary directory, ``rasterkern-NAME-UID``
    (made): the caches' last resort where the user's cache folder cannot be written."""
    import tempfile
    uid = os.getuid() if hasattr(os, "getuid") else "user"
    folder = Path(tempfile.gettempdir()) / f"rasterkern-{name}-{uid}"
    folder.mkdir(mode=0o700, exist_ok=True)
    return folder


def _use_a_temporary_cache() -> bool:
    """Where neither the package's folder nor the user's cache folder can be written (a
    read-only install run with no writable home), Numba has nowhere to cache a kernel and
    refuses to define one: cache in a folder of this user's under the temporary directory
    instead (NUMBA_CACHE_DIR, which the processes this one starts inherit). Returns whether
    it did."""
    from numba.core import config
    if config.CACHE_DIR:
        return False
    try:
        folder = user_temp_dir("numba-cache")
    except OSError:
        return False  # (nowhere at all: Numba's own error says so)
    config.CACHE_DIR = str(folder)
    os.environ["NUMBA_CACHE_DIR"] = str(folder)
    return True


def _stamp_is(folder: Path, digest: str) -> bool:
    try:
        return (folder / STAMP_NAME).read_text().strip() == digest
    except OSError:
        return False


def _copy_warmed(source: Path, target: Path, digest: str) -> None:
    """Copy the kernels ``rasterkern warmup`` cached in the package's folder, when that can
    no longer be written (a read-only install, a user other than the one who installed it),
    into the folder Numba now uses, which it would otherwise fill by compiling them again:
    Numba only reads a cache where it could write one."""
    if source == target or os.access(source, os.W_OK) or not _stamp_is(source, digest):
        return  # (a writable one Numba passed over for NUMBA_CACHE_DIR: the user's choice)
    import shutil
    try:
        present = {f.name for f in target.iterdir()}
        for f in source.iterdir():
            if f.suffix in (".nbi", ".nbc") and f.name not in present:
                # (whole or not at all: another process may be loading from ``target``)
                part = target / f".{f.name}.{os.getpid()}.part"
                shutil.copy2(f, part)
                os.replace(part, target / f.name)
    except OSError:
        pass


def invalidate_stale() -> None:
    """Drop cached kernels compiled from other sources than the ones installed (once per
    process), and stamp the folder Numba will cache them in as current: a folder it has not
    made yet is made now, so that what this process compiles into it counts as current in the
    next (unstamped, it was taken for stale and emptied)."""
    global _done
    if _done or os.environ.get("RASTERKERN_KEEP_CACHE"):
        return
    _done = True
    digest = source_hash()
    chosen = {source_dir: _chosen_dir(source_dir) for source_dir in _source_dirs()}
    if None in chosen.values() and _use_a_temporary_cache():
        chosen = {source_dir: _chosen_dir(source_dir) for source_dir in chosen}
    for d in dict.fromkeys(_cache_dirs() + [c for c in chosen.values() if c is not None]):
        if not d.is_dir() or _stamp_is(d, digest):
            continue
        try:
            for f in d.iterdir():
                if f.suffix in (".nbi", ".nbc"):
                    f.unlink(missing_ok=True)
            (d / STAMP_NAME).write_text(digest + "\n")
        except OSError:
            pass  # a read-only cache directory: Numba will not write there either
    for source_dir, target in chosen.items():
        if target is not None and _stamp_is(target, digest):
            _copy_warmed(source_dir / "__pycache__", target, digest)
