"""The `rasterkern bench` machinery: it runs on a tiny configuration and writes a JSON report
and a PNG chart with the expected structure. No timing is asserted anywhere; what is checked
against independent facts is the work the benchmark compares (the peers' images agree with
rasterkern's), the cost-model fit (exact recovery of a known linear law) and the scenes."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from rasterkern import benchmark as bm
from rasterkern import cli

MESH_DIR = Path(__file__).resolve().parents[2] / "shared" / "meshes"

try:
    import matplotlib  # noqa: F401
    HAVE_MPL = True
except ImportError:  # pragma: no cover - depends on the environment
    HAVE_MPL = False


def _strict_json(path):
    def no_constants(name):
        raise ValueError(f"non-standard JSON constant {name}")
    return json.loads(Path(path).read_text(encoding="utf-8"), parse_constant=no_constants)


def _finite_positive(x):
    return isinstance(x, (int, float)) and math.isfinite(x) and x > 0


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench")
    argv = ["bench", "--quick", "--no-jit", "--meshes", "ico1,ico2", "--sizes", "40x32,64x48",
            "--repeats", "1", "--warmup", "0", "--out", str(out)]
    if not HAVE_MPL:
        argv.append("--no-chart")
    status = cli.main(argv)
    return status, out


def test_quick_bench_measures_the_memory_floor_and_a_full_screen_quad(quick_run):
    status, out = quick_run
    assert status == 0
    floor = _strict_json(out / "bench.json")["floor"]
    w, h = floor["size"]
    assert (w, h) == bm.FLOOR_SIZE
    assert _finite_positive(floor["floor_ms"])
    assert floor["floor_bytes"] == w * h * 16  # float32 RGB and depth
    assert [r["mode"] for r in floor["modes"]] == list(bm.FLOOR_MODES)
    for r in floor["modes"]:
        assert r["covered_px"] == w * h, "the quad covers every pixel"
        assert _finite_positive(r["median_ms"])
        assert abs(r["over_floor"] - r["median_ms"] / floor["floor_ms"]) < 1e-9
    assert "Memory floor" in (out / "bench.md").read_text(encoding="utf-8")


def test_quick_bench_writes_json_with_the_expected_structure(quick_run):
    status, out = quick_run
    assert status == 0
    data = _strict_json(out / "bench.json")
    assert data["schema"] == bm.SCHEMA
    machine = data["machine"]
    for key in ("cpu_model", "logical_cpus", "usable_cpus", "python", "numba", "numpy",
                "llvmlite", "numba_threads", "gl_renderer", "loadavg_start", "loadavg_end",
                "cpu_steal_pct"):
        assert key in machine, key
    assert machine["numba_threads"] >= 1 and machine["cpu_model"]

    cases = data["cases"]
    assert len(cases) == 2 * 2 * len(bm.MODES)
    assert {(c["mesh"], tuple(c["size"]), c["mode"]) for c in cases} == {
        (m, s, mode) for m in ("ico1", "ico2") for s in ((40, 32), (64, 48)) for mode in bm.MODES}
    for c in cases:
        assert c["faces"] == {"ico1": 80, "ico2": 320}[c["mesh"]]
        assert c["covered_px"] > 0
        for key in ("median_ms", "q1_ms", "q3_ms", "min_ms", "max_ms", "ns_per_covered_px"):
            assert _finite_positive(c[key]), (key, c[key])
        assert c["min_ms"] <= c["median_ms"] <= c["max_ms"]
        assert {"clear", "vertex", "setup", "binning", "raster", "other"} <= set(c["stages_ms"])
    # Same geometry and camera: every filled mode covers the same pixels.
    for mesh in ("ico1", "ico2"):
        for size in ([40, 32], [64, 48]):
            px = {c["mode"]: c["covered_px"] for c in cases if c["mesh"] == mesh and c["size"] == size}
            assert px["flat"] == px["gouraud"] == px["phong"] == px["mixed"]

    ratios = data["phong_over_gouraud"]
    assert ratios["lecture_claim"] == 3.0
    assert len(ratios["cases"]) == 4
    assert all(_finite_positive(r["per_frame"]) for r in ratios["cases"])
    assert data["headline"] == {"mesh": "ico2", "size": [64, 48]}

    assert set(data["cost_model"]) == set(bm.MODES)
    for fit in data["cost_model"].values():
        assert fit["fitted"] and fit["n_cases"] == 4
        for key in ("a_ns_per_triangle", "b_ns_per_pixel", "c_ms", "r2"):
            assert isinstance(fit[key], float)

    threads = data["threads"]
    if "skipped" not in threads:
        assert [r["mode"] for r in threads["rasterkern"]] == list(bm.MODES)
        assert all(_finite_positive(r["t1_ms"]) and _finite_positive(r["t2_ms"])
                   for r in threads["rasterkern"])
    assert "skipped" in data["jit"]
    e2e = data["end_to_end"]
    assert e2e["command"] == "rasterkern render -o out.png" and _finite_positive(e2e["median_ms"])
    assert isinstance(e2e["bytecode_cached"], bool) and isinstance(e2e["scipy_installed"], bool)
    # (the modules the command imports: not the bench's, the batch runner's or the peers')
    assert e2e["modules_imported"] >= 10


def test_bytecode_cached_needs_every_module_compiled_since_its_last_edit(tmp_path):
    import os
    import py_compile
    stamped = py_compile.PycInvalidationMode.TIMESTAMP   # (not hashed, as SOURCE_DATE_EPOCH asks)
    (tmp_path / "sub").mkdir()
    sources = [tmp_path / "a.py", tmp_path / "sub" / "b.py"]
    for src in sources:
        src.write_text("X = 1\n")
        os.utime(src, (1_000_000, 1_000_000))
    assert not bm.bytecode_cached(sources)
    py_compile.compile(str(sources[0]), invalidation_mode=stamped)
    assert bm.bytecode_cached(sources[:1])
    assert not bm.bytecode_cached(sources), "one module still has none"
    py_compile.compile(str(sources[1]), invalidation_mode=stamped)
    assert bm.bytecode_cached(sources)
    os.utime(sources[1], (2_000_000, 2_000_000))     # edited since
    assert not bm.bytecode_cached(sources)
    py_compile.compile(str(sources[1]), invalidation_mode=stamped)
    sources[1].write_text("X = 22\n")                # the same time, another size
    os.utime(sources[1], (2_000_000, 2_000_000))
    assert not bm.bytecode_cached(sources)
    hashed = py_compile.PycInvalidationMode.CHECKED_HASH
    py_compile.compile(str(sources[1]), invalidation_mode=hashed)
    assert bm.bytecode_cached(sources)
    sources[1].write_text("X = 23\n")                # hashed: the text is what counts
    assert not bm.bytecode_cached(sources)


def test_quick_bench_writes_markdown_tables(quick_run):
    _, out = quick_run
    md = (out / "bench.md").read_text(encoding="utf-8")
    assert md.startswith("Machine: ")
    assert "| mode | ms/frame |" in md and "| mode | a (ns/triangle) |" in md
    for mode in bm.MODES:
        assert f"| {mode} |" in md


def test_quick_bench_peers_did_the_same_work(quick_run):
    _, out = quick_run
    data = _strict_json(out / "bench.json")
    npy = data["peers"]["numpy"]
    assert npy["available"] and [c["mode"] for c in npy["cases"]] == list(bm.NUMPY_MODES)
    for c in npy["cases"]:
        # float32 kernels against the float64 reference: agreement to ~1e-5 is > 90 dB
        assert c["numpy"]["psnr_db"] is None or c["numpy"]["psnr_db"] > 90.0
        assert c["numpy"]["coverage_mismatch_px"] == 0
        assert _finite_positive(c["ratio_rk_over_peer"])
    gl = data["peers"]["llvmpipe"]
    with_gl = [c for c in data["cases"] if "llvmpipe" in c]
    if not gl["available"]:
        assert gl["note"] and not with_gl
        return
    assert "llvmpipe" in gl["renderer"].lower()
    assert {c["mode"] for c in with_gl} == set(bm.PEER_MODES) and len(with_gl) == 16
    for c in with_gl:
        g = c["llvmpipe"]
        assert g["psnr_db"] is None or g["psnr_db"] > 40.0, c
        if c["mode"] == "wireframe":
            # one-pixel lines by two line rules: a pixel apart here and there, no further
            assert g["lines_within_1px"] > 0.99 and g["coverage_mismatch_frac"] < 0.15, c
        else:
            assert g["coverage_mismatch_frac"] < 0.02
        assert _finite_positive(c["ratio_rk_over_llvmpipe"])


@pytest.mark.skipif(not HAVE_MPL, reason="matplotlib not installed (the bench extra)")
def test_quick_bench_writes_a_png_chart(quick_run):
    import imageio.v3 as iio
    _, out = quick_run
    img = iio.imread(out / "bench.png")
    assert img.ndim == 3 and img.shape[0] >= 400 and img.shape[1] >= 600
    assert img[..., :3].std() > 0  # not a blank canvas


def test_cost_model_recovers_a_known_linear_law():
    rng = np.random.default_rng(3)
    tri = rng.integers(1_000, 2_000_000, 9).astype(float)
    px = rng.integers(10_000, 8_000_000, 9).astype(float)
    a, b, c = 120e-9, 3.5e-9, 2.5e-3
    fit = bm.fit_cost_model(tri, px, a * tri + b * px + c)
    assert fit["fitted"]
    assert fit["a_ns_per_triangle"] == pytest.approx(120.0, rel=1e-6)
    assert fit["b_ns_per_pixel"] == pytest.approx(3.5, rel=1e-6)
    assert fit["c_ms"] == pytest.approx(2.5, rel=1e-6)
    assert fit["r2"] == pytest.approx(1.0)
    assert not bm.fit_cost_model([1, 2], [3, 4], [1.0, 2.0])["fitted"]
    # pixels proportional to triangles: a and b cannot be told apart
    assert not bm.fit_cost_model([1, 2, 3, 4], [10, 20, 30, 40], [1.0, 2.0, 3.0, 4.5])["fitted"]


def test_summary_statistics():
    s = bm.summarize([0.004, 0.001, 0.003, 0.002, 0.010])
    assert s["median_ms"] == pytest.approx(3.0)
    assert s["min_ms"] == pytest.approx(1.0) and s["max_ms"] == pytest.approx(10.0)
    assert s["q1_ms"] == pytest.approx(2.0) and s["q3_ms"] == pytest.approx(4.0)
    assert s["n"] == 5


def test_sizes_and_errors():
    assert bm.parse_sizes("256,1920x1080,4k,1080p") == ((256, 256), (1920, 1080), (3840, 2160))
    for bad in ("12y", "0x10", ""):
        with pytest.raises(ValueError):
            bm.parse_sizes(bad)
    with pytest.raises(ValueError, match="unknown mode"):
        bm.parse_modes("flat,toon")
    with pytest.raises(ValueError, match="unknown mesh"):
        bm.parse_meshes("teapot")


@pytest.mark.parametrize("option,value", [("--sizes", "big"), ("--modes", "toon"),
                                          ("--meshes", "nowhere.obj")])
def test_cli_user_errors_are_one_line(option, value, tmp_path, capsys):
    assert cli.main(["bench", option, value, "--out", str(tmp_path), "--no-chart"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("rasterkern: error: ")


@pytest.mark.parametrize("option", ["--sizes", "--modes", "--meshes"])
def test_an_empty_list_is_refused_not_taken_for_the_default(option, tmp_path, capsys):
    assert cli.main(["bench", option, "", "--out", str(tmp_path), "--no-chart"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"{option}: give a comma-separated list" in err[0]


@pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="needs /proc")
def test_an_out_folder_that_cannot_be_written_is_refused_before_measuring(capsys):
    # (/proc/self exists and is a folder, and no one, root included, may create a file in it)
    assert cli.main(["bench", "--out", "/proc/self", "--no-chart"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--out: cannot write in '/proc/self'" in err[0]


def _tiny_run(**over):
    kw = dict(modes=("flat",), sizes=((24, 16),), meshes=("ico1",), repeats=1, warmup=0,
              peers=False, jit=False, e2e=False, scaling=False, floor=False)
    kw.update(over)
    return bm.run_benchmark(bm.full_config(**kw))


def test_the_bunny_given_as_a_file_is_the_headline(tmp_path):
    from rasterkern.primitives import icosphere
    t = icosphere(2)
    path = tmp_path / bm.BUNNY_FILE
    path.write_text("".join(f"v {x} {y} {z}\n" for x, y, z in t.vertices)
                    + "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in t.faces))
    results = _tiny_run(meshes=("ico1", str(path), "ico3"))
    assert results["headline"]["mesh"] == str(path)
    assert "Stage split, bunny 24x16" in bm.format_report(results)


def test_the_llvmpipe_agreement_says_what_was_compared():
    fmt = bm._fmt_agreement
    assert fmt({"psnr_db": 61.25}) == "61.2 dB" and fmt({"psnr_db": 61.25}, text=True) == "PSNR 61.2 dB"
    assert fmt({"psnr_db": None, "psnr_identical": True}) == "identical"
    assert fmt({"psnr_db": None, "psnr_identical": False}) == "no common px"
    assert fmt({"psnr_db": 99.0, "lines_within_1px": 0.995}) == "99.5% <=1px"
    assert fmt({"psnr_db": None, "lines_within_1px": None}) == "no lines"


def _gl_or_skip():
    ok, why = bm._gl_available()
    if not ok:
        pytest.skip(f"llvmpipe peer unavailable: {why}")


def test_a_size_llvmpipe_cannot_draw_skips_the_peer_there_only():
    _gl_or_skip()
    results = _tiny_run(sizes=((24, 16), (20000, 2)), peers=True)
    by_size = {tuple(c["size"]): c for c in results["cases"]}
    assert "llvmpipe" in by_size[(24, 16)] and "llvmpipe" not in by_size[(20000, 2)]
    assert any("llvmpipe peer skipped at 20000x2" in n and "largest framebuffer side" in n
               for n in results["notes"])


def test_wireframe_lines_drawn_by_one_renderer_only_are_no_agreement():
    _gl_or_skip()
    # ico0 in a 1x1 image: rasterkern draws its lines through the one pixel, llvmpipe none
    results = _tiny_run(sizes=((1, 1),), meshes=("ico0",), modes=("wireframe",), peers=True)
    (case,) = results["cases"]
    g = case["llvmpipe"]
    drawn = (case["covered_px"], g["covered_px"])
    if 0 not in drawn or drawn == (0, 0):
        pytest.skip(f"both or neither drew here ({drawn})")
    assert g["lines_within_1px"] == 0.0


def test_bunny_falls_back_to_an_icosphere_with_a_note(tmp_path):
    m = bm.build_mesh("bunny", mesh_dir=tmp_path)
    assert m.faces == 20 * 4 ** bm.BUNNY_FALLBACK_LEVEL
    assert m.note and bm.BUNNY_FILE in m.note


@pytest.mark.parametrize("name,data,words", [
    ("garbage.obj", bytes(range(256)) * 16, ["garbage.obj", "cannot load it"]),
    ("zero.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n", ["zero.obj", "index 0"]),
    ("empty.ply", b"", ["empty.ply"]),
])
def test_a_mesh_file_the_bench_cannot_use_is_named(tmp_path, name, data, words):
    path = tmp_path / name
    path.write_bytes(data)
    with pytest.raises(ValueError) as info:
        bm.build_mesh(str(path))
    for word in words:
        assert word in str(info.value)


def test_bunny_from_the_shared_meshes():
    if not (MESH_DIR / bm.BUNNY_FILE).is_file():
        pytest.skip(f"{bm.BUNNY_FILE} not found in {MESH_DIR}")
    m = bm.build_mesh("bunny", mesh_dir=MESH_DIR)
    assert (m.faces, m.vertices) == (69_451, 34_834) and m.note is None


def test_mixed_scene_is_the_mesh_in_two_halves():
    import rasterkern as rk
    mesh = bm.build_mesh("ico2")
    left, right = mesh.halves()
    assert len(left.faces) + len(right.faces) == mesh.faces
    assert abs(len(left.faces) - len(right.faces)) <= mesh.faces // 10
    scene = bm.build_scene(mesh, "mixed", 64, 48)
    assert [o.shading for o in scene.objects] == ["gouraud", "phong"]
    mixed = rk.render(scene)
    whole = rk.render(bm.build_scene(mesh, "phong", 64, 48))
    assert np.array_equal(mixed.mask, whole.mask) and mixed.mask.sum() > 100
    # the two halves both Phong or both Gouraud (each half shades relative to its own origin,
    # the point of its bounds nearest the eye, as in the mixed scene)
    from dataclasses import replace
    phong, gouraud = (rk.render(replace(scene, objects=[replace(o, shading=s) for o in scene.objects]))
                      for s in ("phong", "gouraud"))
    np.testing.assert_allclose(phong.color, whole.color, atol=1e-6)
    # a pixel shows the Gouraud colour where a left-half face is seen, Phong's elsewhere
    seen_left = mixed.mask & (mixed.face_id < len(left.faces))
    assert seen_left.any() and (mixed.mask & ~seen_left).any()
    np.testing.assert_array_equal(mixed.color[seen_left], gouraud.color[seen_left])
    np.testing.assert_array_equal(mixed.color[mixed.mask & ~seen_left],
                                  phong.color[mixed.mask & ~seen_left])
