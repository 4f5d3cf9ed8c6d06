"""The quick report: runs end to end, exports the fronts, and stays within the stated errors.

Tolerances, from the quick run and the full run (docs/report/, 2026-12-13) on this 2-core
machine, with margin; figures as quick / full. Hydrostatic mean profile error, WCSPH
k = 200: 0.061 / 0.038 → < 0.10. Dam-break front RMS in Z = x/a against Martin & Moyce,
k = 30: 2D 0.38 / 0.50 → < 0.7 and 3D 0.28 / 0.31 → < 0.6 with model.md's density; 2D
0.10 / 0.12 → < 0.25 and 3D 0.17 / 0.17 → < 0.35 with the continuity density. Sloshing
period with the continuity density, k = 30: 3.0 % / 4.1 % → < 8 % (the fitted decaying swing,
2026-12-22; by mean crossings 3.1 % / 3.7 %); model.md's form is not held to a figure there:
at k = 30 it boils, and the fitted swing explains 63 % of its motion, too little for the
report to give it a period."""
import json
import subprocess

import pytest

from rosgraph import executable

CONTINUITY = "WCSPH k=30 adaptive continuity ρ"
WATER = "DFSPH water"
TOLERANCE = {("hydrostatic_3d", "WCSPH k=200 adaptive"): 0.10,
             ("dam_break_2d", "WCSPH k=30 adaptive"): 0.7,
             ("dam_break_2d", CONTINUITY): 0.25,
             ("dam_break_3d", "WCSPH k=30 adaptive"): 0.6,
             ("dam_break_3d", CONTINUITY): 0.35,
             ("sloshing_2d", CONTINUITY): 0.08,
             # the water model (DFSPH, cubic spline, walls in the sums), quick runs 2026-12-14:
             # profile 0.020 and 0.045 (after 1.5 s the layer still sways), fronts 0.16 (2D)
             # and 0.30 (3D), period 2.3 % (1.6 % by the fitted decaying swing, 2026-12-22)
             ("hydrostatic_3d", WATER): 0.08,
             ("dam_break_2d", WATER): 0.3,
             ("dam_break_3d", WATER): 0.5,
             ("sloshing_2d", WATER): 0.06}


@pytest.fixture(scope="module")
def quick_report(tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    # a budget of 90 s per run (the quick default is 40) so that a loaded machine (a CI run
    # beside other work took 4× as long) fails on accuracy, not on wall time
    done = subprocess.run([executable("report"), "--quick", "--budget", "90", "--out", str(out)],
                          capture_output=True, text=True, timeout=1800)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    return out, json.loads((out / "report.json").read_text())


def test_files_are_written(quick_report):
    out, report = quick_report
    assert (out / "report.md").read_text().startswith("# sph_ros accuracy")
    assert report["plots"] and all((out / p).is_file() for p in report["plots"])
    fronts = sorted(out.glob("*front*.json"))
    assert len(fronts) >= 4
    for f in fronts:
        data = json.loads(f.read_text())
        assert {"t", "front", "a", "H", "g"} <= set(data) and len(data["t"]) == len(data["front"]) > 5
        assert data["H"] == pytest.approx(2 * data["a"], rel=0.15)  # Martin & Moyce's n² = 2
    assert report["machine"]["threads"] >= 1 and report["machine"]["numba"]


@pytest.mark.parametrize("case, setting", sorted(TOLERANCE))
def test_errors_within_tolerance(quick_report, case, setting):
    _, report = quick_report
    row = next(r for r in report["accuracy"][case] if r["setting"] == setting)
    assert row["error"] < TOLERANCE[(case, setting)], row


def test_must_be_stable_rows_are_stable(quick_report):
    _, report = quick_report
    rows = report["stability"]
    assert any(not r["must_be_stable"] for r in rows)  # the matrix also probes beyond the promise
    for r in rows:
        if r["must_be_stable"]:
            assert r["stable"], r
        assert r["escaped"] == 0 and r["nan"] == 0, r  # never, in any row


def test_soak_mode_runs_the_water_row_alone_and_says_its_wall_time(tmp_path):
    """``report --soak S`` runs only the water dam break under alternating pushes for S
    simulated seconds and writes soak.json/soak.md (an hour: README)."""
    done = subprocess.run([executable("report"), "--soak", "4", "--out", str(tmp_path)],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    row = json.loads((tmp_path / "soak.json").read_text())
    assert row["stable"] and row["sim_s"] == pytest.approx(4.0) and row["wall_s"] > 0
    assert row["nan"] == 0 and row["escaped"] == 0 and row["max_density_ratio"] < 1.2
    assert "4 s in" in (tmp_path / "soak.md").read_text() and not (tmp_path / "report.md").exists()


@pytest.mark.parametrize("scene, spacing", [("hydrostatic_3d", 0.5), ("dam_break_mm_2d", 0.5),
                                            ("dam_break_mm_3d", 0.8)])
def test_the_water_model_at_a_finer_spacing_keeps_two_spacings_of_support(scene, spacing):
    """The full sweep's water rows at finer spacings (how the front converges): the particle
    mass scales with the spacing to the power of the dimension and the support stays two of
    the new rest spacings, so each particle keeps its neighbour count."""
    from sph_ros.report.cases import Setting, sweep, water_overrides
    from sph_ros.scene import load_scene
    assert f"DFSPH water spacing×{spacing:g}" in [s.label for s in sweep(False, water_spacings=(spacing,))]
    assert not any("spacing×" in s.label and "DFSPH" in s.label for s in sweep(True, water_spacings=(spacing,)))
    base = Setting(WATER, water_overrides(), water=True).scene(scene)
    finer = Setting(WATER, water_overrides(), spacing, water=True).scene(scene)
    assert base.kernel == finer.kernel == "cubic_spline" and finer.pressure_solver == "dfsph"
    assert finer.fluid.particle_mass == pytest.approx(base.fluid.particle_mass * spacing ** base.dim)
    assert finer.fluid.support_radius == pytest.approx(2.0 * finer.fluid.rest_spacing(finer.dim))
    assert finer.fluid.support_radius == pytest.approx(spacing * base.fluid.support_radius)
    assert load_scene(scene).kernel == "mueller2003"  # the thesis scene itself is left as it is
