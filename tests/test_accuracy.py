"""Regression locks on the measured accuracy of the shading algorithms (rasterkern.accuracy).

Every image is compared with the analytic ray-cast surface (rasterkern.analytic), the float64
numpy reference rasterizer or a brute-force computation; no test compares against output saved
from an earlier run. The PSNR floors below were measured with the study's fixed setup
(rasterkern.accuracy: two lights, ka/kd/ks = 0.1/0.6/0.3) and are locked 1 dB under the
measured value. Nothing here asserts a time.
"""

from __future__ import annotations

import csv
import itertools
import math
import random

import pytest

from rasterkern import accuracy as acc
from rasterkern.cli import main as cli_main

SIZE = 128                       # study images for the monotonicity locks
SURFACES = ("sphere", "torus", "ellipsoid")
ALGORITHMS = ("flat", "gouraud", "phong")

# Measured on icosphere levels 3 and 6 at 512x512, n = 32 (Phong 55.8 / 89.1 dB, Gouraud
# 39.9 / 75.1 dB); OpenGL (llvmpipe) on a comparable setup gives 54 / 87 and 39 / 73 dB.
PSNR_FLOOR = {("phong", 5): 88.0, ("gouraud", 5): 74.1, ("phong", 2): 54.7, ("gouraud", 2): 38.9}

CACHE = acc.AnalyticCache()      # analytic images shared by every test of this module


@pytest.fixture(scope="module")
def study():
    """Every algorithm on every level of the three surfaces at every shininess, 128x128,
    untimed (accuracy only)."""
    return acc.run_study(SURFACES, algorithms=ALGORITHMS, shininess=acc.SHININESS, sizes=[SIZE],
                         repeats=0, cache=CACHE)


def curve(points, surface, algorithm, shininess):
    pts = [p for p in points
           if p.surface == surface and p.algorithm == algorithm and p.shininess == shininess]
    return sorted(pts, key=lambda p: p.triangles)


# ------------------------------------------------------------------ tessellation locks

@pytest.mark.parametrize("surface", SURFACES)
@pytest.mark.parametrize("algorithm", ALGORITHMS)
@pytest.mark.parametrize("shininess", acc.SHININESS)
def test_error_decreases_with_tessellation(study, surface, algorithm, shininess):
    pts = curve(study, surface, algorithm, shininess)
    assert len(pts) == len(acc.SURFACES[surface].levels)
    rmse = [p.rmse for p in pts]
    assert all(b < a for a, b in zip(rmse, rmse[1:])), (
        f"{algorithm} RMSE not decreasing over {[p.tessellation for p in pts]}: {rmse}")


@pytest.mark.parametrize("surface", SURFACES)
@pytest.mark.parametrize("shininess", [32.0, 128.0, 1024.0])
def test_phong_highlight_peak_error_at_most_gouraud(study, surface, shininess):
    phong = curve(study, surface, "phong", shininess)
    gouraud = curve(study, surface, "gouraud", shininess)
    for p, g in zip(phong, gouraud):
        assert p.tessellation == g.tessellation
        assert p.highlight_peak_error <= g.highlight_peak_error, (
            f"{surface} {p.tessellation} n={shininess:g}: phong peak error "
            f"{p.highlight_peak_error:.3g} > gouraud {g.highlight_peak_error:.3g}")


@pytest.mark.parametrize("surface", ["sphere", "ellipsoid"])
@pytest.mark.parametrize("shininess", [32.0, 128.0, 1024.0])
def test_phong_highlight_position_error_at_most_gouraud(study, surface, shininess):
    # (On the torus two highlight lobes compete for the brightest 10 %, so the centroid
    # position is not a stable measure there; the peak error above covers it.)
    for p, g in zip(curve(study, surface, "phong", shininess), curve(study, surface, "gouraud", shininess)):
        assert p.highlight_pos_error <= g.highlight_pos_error + 0.01, (
            f"{surface} {p.tessellation} n={shininess:g}: phong {p.highlight_pos_error:.3g} px, "
            f"gouraud {g.highlight_pos_error:.3g} px")


@pytest.mark.parametrize("surface", SURFACES)
def test_coverage_iou_rises_with_tessellation(study, surface):
    pts = curve(study, surface, "phong", 32.0)
    iou = [p.iou for p in pts]
    assert iou[0] < 0.95                      # the coarsest mesh visibly misses the silhouette
    for a, b in zip(iou, iou[1:]):
        assert b > a or a == b == 1.0, f"IoU not rising: {iou}"
    assert iou[-1] > 0.9999
    # coverage depends on the mesh only, not on the shading algorithm
    for alg in ("flat", "gouraud"):
        assert [p.iou for p in curve(study, surface, alg, 32.0)] == iou


def test_phong_beats_gouraud_beats_flat_from_level_two(study):
    # At every shininess and surface, from the second level on (the coarsest level of a
    # low-shininess surface can go either way between flat and Gouraud).
    for surface, n in itertools.product(SURFACES, acc.SHININESS):
        f, g, p = (curve(study, surface, a, n) for a in ALGORITHMS)
        for fl, go, ph in list(zip(f, g, p))[1:]:
            assert ph.psnr > go.psnr, (surface, n, ph.tessellation)
            assert go.psnr > fl.psnr or n == 1024.0, (surface, n, go.tessellation)


@pytest.mark.parametrize("algorithm,level", sorted(PSNR_FLOOR))
def test_sphere_psnr_floor_512(algorithm, level):
    import rasterkern as rk
    case = acc.SURFACES["sphere"]
    renderer = rk.Renderer(512, 512)
    p = acc.measure_point(case, level, algorithm, 32.0, renderer, acc._mesh(case, level),
                          cache=CACHE, repeats=0)
    assert p.tessellation == f"ico{level + 1}"
    assert p.psnr >= PSNR_FLOOR[algorithm, level], f"{algorithm} {p.tessellation}: {p.psnr:.2f} dB"
    assert p.iou > 0.99


# --------------------------------------------------------------- float32, interpolation

def test_precision_study_leaves_out_what_has_no_float64_reference():
    """The float64 reference has flat, Gouraud and Phong: auto is left out of the precision
    study (chart --algorithms auto,... failed with "unknown shading mode 'auto'")."""
    rows = acc.precision_study("sphere", levels=1, algorithms=["auto", "phong"], size=48,
                               cache=CACHE)
    assert [r.algorithm for r in rows] == ["phong"]
    # a shader of another model than the reference's: its difference is one of model (a toon
    # shader came out at 20 dB "float32 against float64"); the built-in phong shader is the model
    toon = acc.Algorithm("toon-study", "phong", shader="toon", shader_params=(4.0,))
    same = acc.Algorithm("phong-shader-study", "phong", shader="phong")
    rows = acc.precision_study("sphere", levels=1, algorithms=[toon, same], size=48, cache=CACHE)
    assert [r.algorithm for r in rows] == ["phong-shader-study"]
    assert rows[0].f32_max_abs < 1e-4


@pytest.mark.parametrize("surface", ["sphere", "torus"])
def test_float32_error_far_below_tessellation_error(surface):
    rows = acc.precision_study(surface, levels=3, algorithms=ALGORITHMS, shininess=32.0, size=96,
                               cache=CACHE)
    assert len(rows) == 9
    for r in rows:
        # float32 against the float64 reference on the same mesh: a few float32 ulps
        assert r.f32_rmse < 2e-6, r
        assert r.f32_max_abs < 1e-4, r
        # ... at least 100x (40 dB) below the error of the tessellation itself
        assert r.f32_rmse * 100.0 < r.tess_rmse, r
        assert r.margin_db > 40.0, r
        # the float64 rasterizer makes the same tessellation error
        assert r.ref64_psnr == pytest.approx(r.tess_psnr, abs=0.1), r
        assert r.coverage_iou > 0.999, r


def test_affine_error_below_tessellation_error_and_shrinks():
    rows = acc.interpolation_study("sphere", levels=4, shininess=32.0, size=SIZE, cache=CACHE)
    for shading in ("gouraud", "phong"):
        rs = [r for r in rows if r.shading == shading]
        assert len(rs) == 4
        for r in rs:
            # affine interpolation changes the image, by less than the tessellation error
            assert math.isfinite(r.difference_psnr) and r.difference_psnr < 120.0, r
            assert r.difference_psnr > r.perspective_psnr + 10.0, r
        # and the change shrinks as the triangles get smaller (~12 dB a level here)
        diff = [r.difference_psnr for r in rs]
        assert all(b > a + 6.0 for a, b in zip(diff, diff[1:])), diff


# ------------------------------------------------------------------ analysis functions

class P:
    """A stand-in point for the analysis functions."""

    def __init__(self, time_ms, psnr, algorithm="a", triangles=1):
        self.time_ms, self.psnr, self.algorithm, self.triangles = time_ms, psnr, algorithm, triangles


def test_pareto_front_matches_brute_force():
    rng = random.Random(4)
    for trial in range(200):
        pts = [P(rng.choice([1, 2, 3, 5, 8]) * rng.random() + 0.1, rng.randint(0, 12) * 1.0)
               for _ in range(rng.randint(1, 25))]
        front = acc.pareto_front(pts)

        def dominated(p):
            return any(q.time_ms <= p.time_ms and q.psnr >= p.psnr
                       and (q.time_ms < p.time_ms or q.psnr > p.psnr) for q in pts)
        expected = {id(p) for p in pts if not dominated(p)}
        got = {id(p) for p in front}
        # exact duplicates: one of them is kept
        assert got <= expected
        assert {(p.time_ms, p.psnr) for p in front} == {(p.time_ms, p.psnr) for p in pts if id(p) in expected}
        assert [p.time_ms for p in front] == sorted(p.time_ms for p in front)
        assert all(b.psnr > a.psnr for a, b in zip(front, front[1:]))


def test_interleaved_timing_treats_identical_calls_alike(monkeypatch):
    """Two identical calls are timed alike whatever their place in the list, on a clock where
    the first call made is slow (a new Renderer's first frame) and a call right after another
    one's is slower than one after itself (its data out of the cache)."""
    now = [0.0]
    monkeypatch.setattr(acc, "_wall_clock", lambda: now[0])
    monkeypatch.setattr(acc, "_cpu_clock", lambda: now[0])
    runs = {}
    last = [None]

    def call(name, cost):
        def render():
            first = not runs
            runs[name] = runs.get(name, 0) + 1
            now[0] += cost + (0.1 if first else 0.0) + (cost * 0.2 if last[0] != name else 0.0)
            last[0] = name
        return render

    for cost in (0.0005, 0.004, 0.02):
        runs.clear()
        a, b, c = acc.time_interleaved([call("a", cost), call("b", cost), call("c", 2 * cost)],
                                       rounds=3, min_time=0.01)
        assert len(a.wall) == len(b.wall) >= 3
        assert a.summary_ms()["time_ms"] == pytest.approx(b.summary_ms()["time_ms"])
        assert c.summary_ms()["time_ms"] > a.summary_ms()["time_ms"]


def test_cheapest_and_triangles_to_match():
    # Gouraud: 10 dB per 4x triangles; Phong: the same slope, 10 dB higher, i.e. Gouraud
    # needs exactly 4x the triangles to match.
    gouraud = [P(k, 20.0 + 10.0 * k, "gouraud", 20 * 4 ** k) for k in range(1, 7)]
    phong = [P(2 * k, 30.0 + 10.0 * k, "phong", 20 * 4 ** k) for k in range(1, 7)]
    out = acc.triangles_to_match(gouraud + phong, "gouraud", "phong")
    assert [p.triangles for p, _, _ in out] == [p.triangles for p in phong]
    for p, need, ratio in out[:-1]:
        assert ratio == pytest.approx(4.0) and need == pytest.approx(4 * p.triangles)
    assert out[-1][1] is None                      # beyond the measured Gouraud levels
    # cheapest: 50 dB -> gouraud level 3 (time 3) vs phong level 2 (time 4)
    assert acc.cheapest(gouraud + phong, 50.0) is gouraud[2]
    assert acc.cheapest(gouraud + phong, 85.0) is phong[5]
    assert acc.cheapest(gouraud + phong, 91.0) is None


def test_algorithm_registry_accepts_new_entries():
    class Doubled(acc.Algorithm):
        def render(self, renderer, scene, threads=None):
            frame = super().render(renderer, scene, threads).copy()
            frame.color *= 2.0
            return frame

    acc.register_algorithm(Doubled("phong-doubled", "phong"))
    try:
        pts = acc.run_study(["sphere"], algorithms=["phong", "phong-doubled"], shininess=[8.0],
                            sizes=[64], levels=[3], repeats=0, cache=CACHE)
        base, doubled = sorted(pts, key=lambda p: p.algorithm)
        assert doubled.algorithm == "phong-doubled"
        assert doubled.psnr < base.psnr - 6.0     # doubling the intensities is far off
    finally:
        del acc.ALGORITHMS["phong-doubled"]


def test_shader_entry_measures_like_the_builtin_model():
    # The built-in "phong" shader is the reflection model itself: as an algorithm entry it
    # must land on the same errors as the built-in Phong mode.
    acc.register_algorithm(acc.Algorithm("phong-via-shader", "phong", shader="phong"))
    try:
        pts = acc.run_study(["torus"], algorithms=["phong", "phong-via-shader"], shininess=[32.0],
                            sizes=[64], levels=[1, 2], repeats=0, cache=CACHE)
    finally:
        del acc.ALGORITHMS["phong-via-shader"]
    by = {(p.algorithm, p.level): p for p in pts}
    for level in (1, 2):
        a, b = by["phong", level], by["phong-via-shader", level]
        assert b.iou == a.iou
        assert b.rmse == pytest.approx(a.rmse, rel=1e-3)


def test_auto_entry_stays_within_tau_of_phong():
    # shading "auto" promises every pixel within tau (half an 8-bit level) of Phong's; against
    # the true surface it is therefore as accurate as Phong to within that.
    import rasterkern as rk
    from rasterkern.auto import DEFAULT_TAU
    pts = acc.run_study(["sphere"], algorithms=["phong", "auto"], shininess=[32.0], sizes=[96],
                        levels=[1, 3], repeats=0, cache=CACHE)
    by = {(p.algorithm, p.level): p for p in pts}
    case = acc.SURFACES["sphere"]
    renderer = rk.Renderer(96, 96)
    for level in (1, 3):
        mesh = acc._mesh(case, level)
        frames = {}
        for name in ("phong", "auto"):
            alg = acc.ALGORITHMS[name]
            scene = alg.scene(mesh, acc.material(32.0), case.camera(96, 96), acc.lights(), acc.AMBIENT)
            frames[name] = alg.render(renderer, scene).copy()
        assert (frames["auto"].mask == frames["phong"].mask).all()
        diff = abs(frames["auto"].color.astype(float) - frames["phong"].color)[frames["phong"].mask]
        assert diff.max() <= DEFAULT_TAU * 1.01
        assert by["auto", level].rmse <= by["phong", level].rmse + DEFAULT_TAU


# -------------------------------------------------------------------------- the CLI

def test_chart_quick_writes_every_output(tmp_path, capsys):
    out = tmp_path / "chart"
    code = cli_main(["chart", "--quick", "--surfaces", "sphere", "--levels", "3", "--shininess", "8,32",
                     "--precision-levels", "1", "--out", str(out)])
    assert code == 0
    text = capsys.readouterr().out
    assert "Pareto front: sphere, n = 32, 128x128" in text
    assert "cheapest to 40 dB" in text
    for name in ("pareto.png", "pareto_n8.png", "pareto_n32.png", "points.csv", "fronts.txt",
                 "precision.csv", "interpolation.csv", "summary.txt"):
        assert (out / name).stat().st_size > 0, name
    with open(out / "points.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 3 * 3 * 2                 # levels x algorithms x shininess, one size
    assert {r["algorithm"] for r in rows} == set(ALGORITHMS)
    for r in rows:
        assert float(r["time_ms"]) > 0 and int(r["repeats"]) >= 3
        assert float(r["time_ms_min"]) <= float(r["time_ms"]) <= float(r["time_ms_max"])
    # the on_front flags are the Pareto front of each shininess group
    for n in ("8", "32"):
        group = [r for r in rows if float(r["shininess"]) == float(n)]
        pts = [P(float(r["time_ms"]), float(r["psnr"])) for r in group]
        front = {(p.time_ms, p.psnr) for p in acc.pareto_front(pts)}
        assert {(float(r["time_ms"]), float(r["psnr"])) for r in group if r["on_front"] == "True"} == front


    # the CSV reads back into the same points, and --from-csv redraws without measuring
    points = acc.read_points(out / "points.csv")
    assert [(p.algorithm, p.tessellation, p.shininess, p.psnr) for p in points] == [
        (r["algorithm"], r["tessellation"], float(r["shininess"]), float(r["psnr"])) for r in rows]
    again = tmp_path / "again"
    assert cli_main(["chart", "--from-csv", str(out / "points.csv"), "--out", str(again)]) == 0
    text2 = capsys.readouterr().out
    assert text2.split("Pareto front:", 1)[1].split("\n\n")[0] == text.split("Pareto front:", 1)[1].split("\n\n")[0]
    assert (again / "pareto.png").stat().st_size > 0 and not (again / "precision.csv").exists()


def test_chart_lists_are_taken_once_and_narrow_every_study(tmp_path, capsys, monkeypatch):
    """Repeated surfaces, sizes and exponents are measured once; of two sizes of equal area the
    summary and pareto.png both take the first; --levels narrows the float32 study too; and
    no Gouraud line is printed where Gouraud was not measured."""
    out = tmp_path / "chart"
    charted = []
    plot = acc.plot_pareto

    def plot_and_note(points, path, **kw):
        charted.append(kw.get("size") or acc.largest_size(p.size for p in points))
        return plot(points, path, **kw)
    monkeypatch.setattr(acc, "plot_pareto", plot_and_note)
    code = cli_main(["chart", "--surfaces", "sphere,sphere", "--sizes", "24x48,48x24,24x48",
                     "--shininess", "8,8", "--algorithms", "flat,phong", "--levels", "1",
                     "--repeats", "1", "--no-interpolation-study", "--out", str(out)])
    assert code == 0
    text = capsys.readouterr().out
    with open(out / "points.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert sorted((r["algorithm"], r["width"], r["height"]) for r in rows) == sorted(
        (a, w, h) for a in ("flat", "phong") for w, h in (("24", "48"), ("48", "24")))
    assert "sphere, n = 8, 24x48:" in text and "48x24:" not in text.split("Pareto front")[-1]
    assert "gouraud" not in text
    assert charted == [(24, 48)]
    with open(out / "precision.csv", newline="") as fh:
        assert {r["level"] for r in csv.DictReader(fh)} == {"0"}


def test_points_not_timed_are_on_no_front_and_never_the_cheapest():
    timed = [P(1.0, 30.0), P(2.0, 40.0)]
    untimed = [P(math.nan, 50.0), P(math.nan, 20.0)]
    assert acc.pareto_front(untimed + timed) == timed
    assert acc.cheapest(untimed + timed, 35.0) is timed[1]
    assert acc.cheapest(untimed + timed, 45.0) is None
    assert acc.largest_size([(24, 48), (48, 24), 32]) == (24, 48)


def test_points_csv_reads_back_the_floats_written(tmp_path):
    # a time of 1.1549996 ms printed to two places is 1.15; rounded to six digits on the way
    # through the CSV it would be 1.155 and print as 1.16 in a redrawn chart
    from dataclasses import fields
    values = {"int": 3, "float": 1.1549996183218, "str": "ico3", "bool": True}
    p = acc.StudyPoint(**{f.name: values[f.type] for f in fields(acc.StudyPoint)})
    p.psnr, p.highlight_pos_error = math.inf, math.nan
    acc.write_csv(tmp_path / "points.csv", [p])
    (q,) = acc.read_points(tmp_path / "points.csv")
    assert q.time_ms == p.time_ms and f"{q.time_ms:.2f}" == "1.15"
    assert q.psnr == math.inf and math.isnan(q.highlight_pos_error)
    assert q == acc.StudyPoint(**{**p.__dict__, "highlight_pos_error": q.highlight_pos_error})


@pytest.mark.parametrize("argv,needle", [
    (["--surfaces", "cube"], "unknown surface 'cube'"),
    (["--algorithms", "raytrace"], "unknown algorithm 'raytrace'"),
    # refused before anything is measured, naming the option
    (["--threads", "9999"], "--threads must be at most"),
    (["--from-csv", "no-such.csv"], "--from-csv 'no-such.csv': no such file"),
    (["--out", "a-file/x"], "--out"),
])
def test_chart_rejects_unknown_names(tmp_path, capsys, argv, needle):
    (tmp_path / "a-file").write_text("")
    argv = [str(tmp_path / a) if a.startswith("a-file") else a for a in argv]
    code = cli_main(["chart", "--quick", "--out", str(tmp_path / "x"), *argv])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("rasterkern: error:") and needle in err[0]


@pytest.mark.parametrize("lo, hi", [(0.6, 1.9), (0.9, 1.3), (1.05, 1.2), (3.0, 900.0), (0.011, 0.019)])
def test_a_time_axis_has_at_least_three_labels(lo, hi):
    """Ticks at 1, 2 and 5 times the powers of ten left a panel of 0.6-1.9 ms labelled "1"
    alone; finer multiples are taken where the times span too little for three."""
    subs = acc._log_ticks(lo, hi)
    ticks = [k * 10.0 ** d for d in range(-4, 5) for k in subs]
    assert 3 <= sum(lo <= t <= hi for t in ticks) <= 12
    if hi / lo > 100:
        assert subs == (1.0, 2.0, 5.0)


def test_a_panel_of_one_point_has_a_few_time_labels():
    """The ticks follow the axis as drawn (a decade about one point), not the points' times
    (one time gave 204 labels)."""
    from dataclasses import fields

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    vals = {f.name: 1.0 for f in fields(acc.StudyPoint)}
    vals.update(surface="sphere", level=0, tessellation="ico3", triangles=1280, rasterized=600,
                algorithm="phong", width=64, height=64, repeats=5, threads=1, n_common=100,
                time_ms=3.3, psnr=45.0)
    fig, ax = plt.subplots()
    acc._plot_group(ax, [acc.StudyPoint(**vals)])
    fig.canvas.draw()
    lo, hi = ax.get_xlim()
    shown = [t for t in ax.get_xticks() if lo <= t <= hi]
    plt.close(fig)
    assert 3 <= len(shown) <= 12, shown


def test_chart_rejects_bad_sizes(capsys):
    with pytest.raises(SystemExit) as exc:
        cli_main(["chart", "--sizes", "12q"])
    assert exc.value.code == 2
    assert "sizes look like" in capsys.readouterr().err
