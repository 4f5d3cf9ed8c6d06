"""Scene files: every shipped scene loads; bad keys and values are errors naming key and file."""
import os
import subprocess
import sys

import numpy as np
import pytest

from sph_ros.scene import SceneError, available_scenes, load_scene
from sph_ros.solver import FluidParameters

from rosgraph import ROOT, executable


def test_shipped_scenes_load():
    names = available_scenes()
    for required in ("dam_break_3d", "dam_break_2d", "hydrostatic_3d", "drop_3d"):
        assert required in names
    for name in names:
        scene = load_scene(name)
        assert scene.blocks and scene.dim in (2, 3)


def test_every_thesis_scene_has_a_water_twin():
    """model.md's model (Müller's kernels) and the water model (DFSPH, cubic spline, walls in
    the sums, h = 2 rest spacings) are one scene apart: each thesis scene X has a twin
    X_water of the same case, with tank and blocks within one rest spacing (each fills
    its own lattice) and the same particle mass."""
    names = available_scenes()
    thesis = [name for name in names if load_scene(name).kernel == "mueller2003"]
    assert len(thesis) >= 7
    for name in thesis:
        assert f"{name}_water" in names, f"{name} has no water twin"
        a, b = load_scene(name), load_scene(f"{name}_water")
        spacing = b.fluid.rest_spacing(b.dim)
        assert (b.kernel, b.pressure_solver, b.walls) == ("cubic_spline", "dfsph", "volume"), name
        assert b.dim == a.dim and b.fluid.particle_mass == a.fluid.particle_mass, name
        assert b.fluid.support_radius == pytest.approx(2.0 * spacing, rel=1e-3), name
        np.testing.assert_allclose(b.tank_size, a.tank_size, atol=spacing, err_msg=name)
        assert len(b.blocks) == len(a.blocks), name
        for block_a, block_b in zip(a.blocks, b.blocks):
            np.testing.assert_allclose(block_b.min + block_b.max, block_a.min + block_a.max, atol=spacing,
                                       err_msg=name)


def test_defaults_are_model_table():
    fluid = load_scene("dam_break_3d").fluid
    assert fluid == FluidParameters()  # model.md table 5.1
    assert fluid.viscosity == 3.5 and fluid.stiffness == 3.0 and fluid.support_radius == 0.0457


def write(tmp_path, text):
    p = tmp_path / "s.yaml"
    p.write_text("extends: dam_break_3d\n" + text)
    return p


@pytest.mark.parametrize("text, words", [
    ("fluid:\n  viscosty: 1.0\n", ["fluid.viscosty", "s.yaml"]),
    ("tank_size: [1, 1, 1]\n", ["tank_size", "s.yaml"]),
    ("time_step:\n  mode: sometimes\n", ["time_step.mode", "sometimes"]),
    ("fluid:\n  viscosity: -1.0\n", ["viscosity", "outside"]),
    ("fluid:\n  stiffness: .nan\n", ["stiffness", "finite"]),
    ("fluid:\n  viscosity: fast\n", ["fluid.viscosity", "number"]),
    ("fluid_blocks:\n  - {min: [0, 0, 0], max: [9, 0.1, 0.1]}\n", ["fluid_blocks[0]"]),
    ("fluid_blocks:\n  - {min: [0, 0, 0], maks: [0.1, 0.1, 0.1]}\n", ["fluid_blocks[0].maks"]),
    ("terms:\n  surface_tension: 1\n", ["terms.surface_tension", "bool"]),
    ("density: guessed\n", ["density", "guessed", "continuity"]),
    ("negative_pressure: no_thanks\n", ["negative_pressure", "bool"]),
    ("density: continuity\n", ["continuity", "negative_pressure: false"]),
    ("density_reinit_steps: -1\n", ["density_reinit_steps", "0 = never", "s.yaml"]),
    ("density_reinit_steps: 2.5\n", ["density_reinit_steps"]),
])
def test_bad_scene_is_named(tmp_path, text, words):
    with pytest.raises(SceneError) as err:
        load_scene(str(write(tmp_path, text)))
    for w in words:
        assert w in str(err.value)


def test_unknown_scene_lists_available():
    with pytest.raises(SceneError, match="dam_break_3d"):
        load_scene("no_such_scene")


def test_extends_cycle(tmp_path):
    (tmp_path / "a.yaml").write_text("extends: b.yaml\n")
    (tmp_path / "b.yaml").write_text("extends: a.yaml\n")
    with pytest.raises(SceneError, match="cycle"):
        load_scene(str(tmp_path / "a.yaml"))


def test_overrides_are_checked_and_applied():
    assert load_scene("dam_break_3d", {"fluid": {"viscosity": 0.5}}).fluid.viscosity == 0.5
    with pytest.raises(SceneError, match="overrides"):
        load_scene("dam_break_3d", {"fluid": {"viscosityy": 0.5}})


def test_two_dimensional_scene_lives_in_xz_plane():
    scene = load_scene("dam_break_2d")
    assert scene.tank_size[1] == 0.0 and scene.blocks[0].max[1] == 0.0


def test_the_installed_executables_run_from_an_unsourced_shell(tmp_path):
    """As the acceptance probes start them: no install/setup.bash sourced, so no ament index
    and no PYTHONPATH. The venv finds the installed package (``make build``'s .pth), and the
    package finds its scenes in the install's share folder, not the source tree's."""
    env = {k: v for k, v in os.environ.items()
           if k != "PYTHONPATH" and not k.startswith(("AMENT", "COLCON"))}
    done = subprocess.run([executable("simulate"), "--seconds", "0.001", "--report-every", "0.001"],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    assert "scene dam_break_3d_water" in done.stdout
    where = subprocess.run([sys.executable, "-c", "import sph_ros.scene as s; print(s.scene_directory())"],
                           cwd=tmp_path, env=env, capture_output=True, text=True, timeout=60)
    assert where.stdout.strip() == str(ROOT / "install" / "sph_ros" / "share" / "sph_ros" / "config" / "scenes")
