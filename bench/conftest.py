"""pytest-benchmark suites for rasterkern: ``pytest bench/ --benchmark-only``.

These files are not part of the test run (``python -m pytest`` collects ``tests/`` only, through
``testpaths`` in pyproject.toml); they are collected only when ``bench/`` (or a file in it) is
named on the command line, so ``pytest .`` does not start hour-long benchmarks either.

By default the quick subset runs: the ~1k-triangle mesh and the bunny at 256², 1024² and
1920×1080. The cases marked ``large`` — the 1.3M-triangle icosphere and 3840×2160 — run with
``--bench-large``. Each benchmark runs for about ``--benchmark-max-time`` seconds (pytest-benchmark's
default 1.0); ``--benchmark-max-time=0.2`` makes the whole subset a few minutes.

Benchmarks measure; none of them passes or fails on time.
"""

from __future__ import annotations

from pathlib import Path

import pytest

BENCH_DIR = Path(__file__).resolve().parent


def pytest_addoption(parser):
    parser.addoption("--bench-large", action="store_true", default=False,
                     help="rasterkern bench/: also run the large cases (1.3M triangles, 3840x2160)")


def pytest_configure(config):
    config.addinivalue_line("markers", "large: a large benchmark case (needs --bench-large)")


def _named_on_command_line(config) -> bool:
    for arg in config.args:
        path = Path(str(arg).split("::", 1)[0]).resolve()
        if path == BENCH_DIR or BENCH_DIR in path.parents:
            return True
    return False


def pytest_ignore_collect(collection_path, config):
    if collection_path.suffix == ".py" and collection_path.name != "conftest.py" \
            and not _named_on_command_line(config):
        return True
    return None


def pytest_collection_modifyitems(config, items):
    try:
        import pytest_benchmark  # noqa: F401
        missing = None
    except ImportError:
        missing = pytest.mark.skip(reason="pytest-benchmark is not installed: pip install '.[bench]'")
    large = None if config.getoption("--bench-large") else pytest.mark.skip(
        reason="large case: run with --bench-large")
    for item in items:
        if BENCH_DIR not in Path(str(item.fspath)).resolve().parents:
            continue
        if missing is not None:
            item.add_marker(missing)
        elif large is not None and "large" in item.keywords:
            item.add_marker(large)


_MESHES: dict = {}


@pytest.fixture(scope="session")
def bench_mesh():
    """``bench_mesh(name)``: a :class:`rasterkern.benchmark.BenchMesh`, built once per session."""
    from rasterkern.benchmark import build_mesh

    def get(name):
        if name not in _MESHES:
            _MESHES[name] = build_mesh(name)
        return _MESHES[name]

    return get


_RENDERERS: dict = {}


@pytest.fixture(scope="session")
def renderer_for():
    """``renderer_for(w, h)``: a reused :class:`rasterkern.Renderer` (only the latest size is kept,
    so 4K buffers do not pile up)."""
    import rasterkern as rk

    def get(w, h):
        if (w, h) not in _RENDERERS:
            _RENDERERS.clear()
            _RENDERERS[(w, h)] = rk.Renderer(w, h)
        return _RENDERERS[(w, h)]

    return get
