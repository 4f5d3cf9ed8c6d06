"""The quick report: runs end to end, exports the fronts, and stays within the stated errors.

Tolerances, from the quick run on this 2-core machine with margin (the report prints the
figures): hydrostatic mean profile error (WCSPH k = 200) 0.061 → < 0.10; dam-break front
RMS in Z = x/a against Martin & Moyce: 2D, k = 30, 0.38 → < 0.7 (model.md's density) and
0.10 → < 0.3 (continuity density); 3D, k = 30, 0.28 → < 0.6 and 0.17 → < 0.5; sloshing
period with the continuity density, k = 30, 3.1 % → < 8 % (model.md's form is not held to a
figure there: at k = 30 it boils, and its period moves with rounding, 3–15 %)."""
import json
import subprocess

import pytest

from rosgraph import executable

CONTINUITY = "WCSPH k=30 adaptive continuity ρ"
TOLERANCE = {("hydrostatic_3d", "WCSPH k=200 adaptive"): 0.10,
             ("dam_break_2d", "WCSPH k=30 adaptive"): 0.7,
             ("dam_break_2d", CONTINUITY): 0.3,
             ("dam_break_3d", "WCSPH k=30 adaptive"): 0.6,
             ("dam_break_3d", CONTINUITY): 0.5,
             ("sloshing_2d", CONTINUITY): 0.08}


@pytest.fixture(scope="module")
def quick_report(tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    done = subprocess.run([executable("report"), "--quick", "--out", str(out)], capture_output=True,
                          text=True, timeout=1200)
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
