"""Where the compiled kernels are cached, for installs that cannot write where Numba looks
first: rasterkern._cache against the folders Numba's own locators choose (faked here, as the
tests run as a user who can write anywhere)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from rasterkern import _cache, shader_kernels


@pytest.fixture
def folders(tmp_path, monkeypatch):
    """A package folder whose __pycache__ Numba cannot use, and the user-wide folder it then
    chooses (not made yet, as on a first run)."""
    package = tmp_path / "package"
    (package / "__pycache__").mkdir(parents=True)
    user_wide = tmp_path / "home" / ".cache" / "numba" / "rasterkern_1234"
    chosen = {"dir": user_wide}

    def chosen_dir(source_dir):      # Numba's locator makes the folder it picks
        if chosen["dir"] is not None:
            chosen["dir"].mkdir(parents=True, exist_ok=True)
        return chosen["dir"]

    monkeypatch.setattr(_cache, "_source_dirs", lambda: [package])
    monkeypatch.setattr(_cache, "_chosen_dir", chosen_dir)
    monkeypatch.setattr(_cache, "_cache_dirs", lambda: [package / "__pycache__", user_wide])
    monkeypatch.delenv("RASTERKERN_KEEP_CACHE", raising=False)
    return package, user_wide, chosen


def _run_again(monkeypatch):
    monkeypatch.setattr(_cache, "_done", False)
    _cache.invalidate_stale()


def test_kernels_compiled_into_a_new_folder_are_kept_by_the_next_process(folders, monkeypatch):
    """The first process stamps the folder Numba will cache in before it compiles into it;
    unstamped, the next process took what it found there for stale and deleted it (and
    compiled everything again)."""
    _, user_wide, _ = folders
    _run_again(monkeypatch)
    assert (user_wide / _cache.STAMP_NAME).read_text().strip() == _cache.source_hash()
    (user_wide / "raster.fill-130.py311.nbi").write_bytes(b"index")   # what it compiled
    _run_again(monkeypatch)
    assert (user_wide / "raster.fill-130.py311.nbi").exists()
    (user_wide / _cache.STAMP_NAME).write_text("other sources\n")    # an older install's
    _run_again(monkeypatch)
    assert not (user_wide / "raster.fill-130.py311.nbi").exists()


def test_a_warmed_cache_that_cannot_be_written_is_copied_where_numba_now_caches(folders, monkeypatch):
    """`rasterkern warmup` as the installing user fills the package's __pycache__; a user
    who cannot write there gets another folder, which Numba would fill by compiling again:
    the warmed kernels are copied there."""
    package, user_wide, _ = folders
    warmed = package / "__pycache__"
    (warmed / _cache.STAMP_NAME).write_text(_cache.source_hash() + "\n")
    (warmed / "raster.fill-130.py311.nbi").write_bytes(b"index")
    (warmed / "raster.fill-130.py311.1.nbc").write_bytes(b"code")
    real_access = os.access
    monkeypatch.setattr(os, "access", lambda path, mode: False if Path(path) == warmed
                        else real_access(path, mode))
    _run_again(monkeypatch)
    assert (user_wide / "raster.fill-130.py311.nbi").read_bytes() == b"index"
    assert (user_wide / "raster.fill-130.py311.1.nbc").read_bytes() == b"code"
    assert not list(user_wide.glob(".*.part"))           # (copied under other names, then renamed)
    # a writable package folder Numba passed over (NUMBA_CACHE_DIR given): nothing is copied
    monkeypatch.setattr(os, "access", real_access)
    for f in user_wide.iterdir():
        f.unlink()
    _run_again(monkeypatch)
    assert sorted(f.name for f in user_wide.iterdir()) == [_cache.STAMP_NAME]


def test_with_no_writable_cache_folder_the_kernels_are_cached_in_a_temporary_one(folders, monkeypatch,
                                                                               tmp_path):
    """A read-only install and no writable home: Numba has nowhere to cache and refused to
    define the kernels (`import rasterkern` failed with its traceback)."""
    from numba.core import config
    _, _, chosen = folders
    chosen["dir"] = None
    monkeypatch.setattr(config, "CACHE_DIR", "")
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.setenv("TMPDIR", str(tmp_path / "tmp"))
    (tmp_path / "tmp").mkdir()
    import tempfile
    monkeypatch.setattr(tempfile, "tempdir", None)
    _run_again(monkeypatch)
    expected = tmp_path / "tmp" / f"rasterkern-numba-cache-{os.getuid()}"
    assert config.CACHE_DIR == str(expected) and expected.is_dir()
    assert os.environ["NUMBA_CACHE_DIR"] == str(expected)    # (for the processes it starts)
    assert expected.stat().st_mode & 0o777 == 0o700


def test_shader_kernels_fall_back_to_a_temporary_folder_without_a_writable_home(tmp_path, monkeypatch):
    monkeypatch.delenv("RASTERKERN_CACHE_DIR", raising=False)
    (tmp_path / "home").write_text("a file, not a folder")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "home"))
    monkeypatch.setenv("TMPDIR", str(tmp_path / "tmp"))
    (tmp_path / "tmp").mkdir()
    import tempfile
    monkeypatch.setattr(tempfile, "tempdir", None)
    folder = shader_kernels._writable_cache_dir()
    assert folder == tmp_path / "tmp" / f"rasterkern-cache-{os.getuid()}" / "shaders"
    assert folder.is_dir()
    monkeypatch.setenv("RASTERKERN_CACHE_DIR", str(tmp_path / "home"))   # given, and unusable
    with pytest.raises(ValueError, match=r"RASTERKERN_CACHE_DIR: shader kernels cannot be kept in "
                                         r".*home/shaders.* set it to a folder you can write"):
        shader_kernels._writable_cache_dir()
