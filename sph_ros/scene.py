"""Scenes: YAML files in ``config/scenes`` turned into a typed, validated ``Scene``.

A scene file may ``extends:`` another (by name or relative path) and overrides
its keys; ``defaults.yaml`` holds model.md's table 5.1. Every key is checked:
an unknown or misspelt key, a wrong type or an out-of-range value is a
``SceneError`` that names the key and the file it came from.

Coordinates are in the tank frame (REP-103: metres, z up): the tank spans
[0, size] on each axis. 2D scenes live in the x–z plane (y = 0) and give
sizes and corners as [x, z].
"""
from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import yaml

from .solver import Solver
from .solver.parameters import FLUID_PARAMETERS, FluidParameters
from .solver.settings import (DENSITY_METHODS, KERNELS, PRESSURE_SOLVERS, SOLVERS_OF_KERNEL, WALLS,
                              DfsphSettings, FluidBlock, PcisphSettings, Scene, TimeStepSettings)

__all__ = ["SceneError", "Scene", "FluidBlock", "TimeStepSettings", "PcisphSettings", "DfsphSettings",
           "PRESSURE_SOLVERS", "DENSITY_METHODS", "KERNELS", "WALLS", "SOLVERS_OF_KERNEL", "load_scene", "load_solver",
           "available_scenes", "scene_directory"]


class SceneError(ValueError):
    """A scene file or override that cannot be used, with the key and file at fault."""


SCHEMA = {
    "extends": str,
    "description": str,
    "dim": int,
    "tank": {"size": list},
    "fluid_blocks": list,
    "fluid": {**{name: float for name in FLUID_PARAMETERS}, "gravity": list},
    "terms": {"viscosity": bool, "surface_tension": bool},
    "time_step": {"mode": str, "dt": float, "cfl_factor": float, "dt_min": float, "max_compression": float},
    "max_particles": int,
    "pressure_solver": str,
    "pcisph": {"density_error_target": float, "min_iterations": int, "max_iterations": int, "max_dt": float,
               "xsph": float},
    "density": str,
    "density_reinit_steps": int,
    "negative_pressure": bool,
    "kernel": str,
    "walls": str,
    "dfsph": {"density_error_target": float, "rest_density_error_target": float, "divergence_error_target": float,
              "max_density_error": float, "min_iterations": int,
              "divergence_min_iterations": int, "max_iterations": int, "relaxation": float, "xsph": float},
}
BLOCK_SCHEMA = {"min": list, "max": list}


# the tank's default: water (DFSPH, cubic spline, walls in the sums); the thesis model
# (model.md) is its twin ``dam_break_3d``
DEFAULT_SCENE = "dam_break_3d_water"


def scene_directory() -> Path:
    """``config/scenes`` of the installed package (ament index; or, in an unsourced shell,
    the share folder of the install prefix this module lies in), else of the source tree."""
    try:
        from ament_index_python.packages import get_package_share_directory
        installed = Path(get_package_share_directory("sph_ros")) / "config" / "scenes"
        if installed.is_dir():
            return installed
    except Exception:  # not installed through colcon, or no ament index (an unsourced shell)
        pass
    here = Path(__file__).resolve().parent
    if here.parent.name == "site-packages":  # installed: <prefix>/lib/pythonX.Y/site-packages/sph_ros
        beside = here.parents[3] / "share" / "sph_ros" / "config" / "scenes"
        if beside.is_dir():
            return beside
    return here.parent / "config" / "scenes"


def available_scenes():
    """Names of the runnable scenes shipped in ``config/scenes``."""
    return sorted(p.stem for p in scene_directory().glob("*.yaml") if not p.stem.startswith("defaults"))


def resolve_scene_path(name_or_path, relative_to=None) -> Path:
    """The YAML file of a scene name (in ``config/scenes``) or path."""
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml"):
        if not p.is_absolute() and relative_to is not None and (relative_to / p).exists():
            p = relative_to / p
        if not p.exists():
            raise SceneError(f"scene file {p} does not exist")
        return p.resolve()
    candidate = scene_directory() / f"{name_or_path}.yaml"
    if not candidate.exists():
        raise SceneError(f"unknown scene {name_or_path!r}; available: {', '.join(available_scenes())}")
    return candidate


def _check_keys(data, schema, where, source):
    if not isinstance(data, dict):
        raise SceneError(f"{source}: {where or 'the scene'} must be a mapping, got {type(data).__name__}")
    for key, value in data.items():
        path = f"{where}.{key}" if where else str(key)
        if key not in schema:
            raise SceneError(f"{source}: unknown key {path!r} (allowed here: {', '.join(schema)})")
        expected = schema[key]
        if isinstance(expected, dict):
            _check_keys(value, expected, path, source)
        elif expected is float:
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise SceneError(f"{source}: {path} must be a number, got {value!r}")
        elif expected is int:
            if isinstance(value, bool) or not isinstance(value, int):
                raise SceneError(f"{source}: {path} must be an integer, got {value!r}")
        elif not isinstance(value, expected):
            raise SceneError(f"{source}: {path} must be a {expected.__name__}, got {value!r}")


def _merge(base, over):
    out = dict(base)
    for key, value in over.items():
        out[key] = _merge(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out


def _read(path: Path, seen=()):
    """The file's mapping merged over what it extends; each key remembers its file."""
    if path in seen:
        raise SceneError(f"{path}: 'extends' forms a cycle through {', '.join(map(str, seen))}")
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as exc:
        raise SceneError(f"{path}: not valid YAML: {exc}") from None
    _check_keys(data, SCHEMA, "", path)
    if "extends" in data:
        base = _read(resolve_scene_path(data["extends"], path.parent), seen + (path,))
        data = _merge(base, {k: v for k, v in data.items() if k != "extends"})
    return data


def _vector(value, n, key, source):
    if not isinstance(value, list) or len(value) != n or not all(
            isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c) for c in value):
        raise SceneError(f"{source}: {key} must be a list of {n} finite numbers, got {value!r}")
    return tuple(float(c) for c in value)


def _to_3d(v, dim):
    return v if dim == 3 else (v[0], 0.0, v[1])


def load_scene(name_or_path=DEFAULT_SCENE, overrides=None) -> Scene:
    """Load a scene by name (``config/scenes/NAME.yaml``) or path, with optional
    ``overrides``: a nested mapping of the same keys as the file (e.g.
    ``{"fluid": {"viscosity": 0.5}}``), checked the same way."""
    path = resolve_scene_path(name_or_path)
    data = _read(path)
    source = str(path)
    if overrides:
        _check_keys(overrides, SCHEMA, "", "overrides")
        data = _merge(data, overrides)
        source = f"{path} (with overrides)"
    dim = data.get("dim", 3)
    if dim not in (2, 3):
        raise SceneError(f"{source}: dim must be 2 or 3, got {dim!r}")
    if "tank" not in data or "size" not in data["tank"]:
        raise SceneError(f"{source}: tank.size is required")
    tank = _to_3d(_vector(data["tank"]["size"], dim, "tank.size", source), dim)
    if any(tank[k] <= 0 for k in (0, 2)) or (dim == 3 and tank[1] <= 0):
        raise SceneError(f"{source}: tank.size must be positive, got {data['tank']['size']!r}")
    blocks = []
    for k, block in enumerate(data.get("fluid_blocks", [])):
        _check_keys(block, BLOCK_SCHEMA, f"fluid_blocks[{k}]", source)
        lo = _to_3d(_vector(block.get("min"), dim, f"fluid_blocks[{k}].min", source), dim)
        hi = _to_3d(_vector(block.get("max"), dim, f"fluid_blocks[{k}].max", source), dim)
        axes = (0, 1, 2) if dim == 3 else (0, 2)
        if not all(0.0 <= lo[a] < hi[a] <= tank[a] for a in axes):
            raise SceneError(f"{source}: fluid_blocks[{k}] must satisfy 0 ≤ min < max ≤ tank.size")
        blocks.append(FluidBlock(lo, hi))
    if not blocks:
        raise SceneError(f"{source}: a scene needs at least one entry in fluid_blocks")
    fluid_data = dict(data.get("fluid", {}))
    if "gravity" in fluid_data:
        fluid_data["gravity"] = _to_3d(_vector(fluid_data["gravity"], dim, "fluid.gravity", source), dim)
    try:
        fluid = FluidParameters(**fluid_data)
    except ValueError as exc:
        raise SceneError(f"{source}: fluid: {exc}") from None
    ts = TimeStepSettings(**data.get("time_step", {}))
    if ts.mode not in ("fixed", "adaptive"):
        raise SceneError(f"{source}: time_step.mode must be 'fixed' or 'adaptive', got {ts.mode!r}")
    if not (0.0 < ts.dt_min <= ts.dt <= 1.0) or not (0.0 < ts.cfl_factor <= 1.0):
        raise SceneError(f"{source}: time_step needs 0 < dt_min ≤ dt ≤ 1 s and 0 < cfl_factor ≤ 1")
    terms = data.get("terms", {})
    max_particles = data.get("max_particles", 200_000)
    if max_particles < 1:
        raise SceneError(f"{source}: max_particles must be positive, got {max_particles}")
    solver_name = data.get("pressure_solver", "wcsph")
    if solver_name not in PRESSURE_SOLVERS:
        raise SceneError(f"{source}: pressure_solver must be one of {PRESSURE_SOLVERS}, got {solver_name!r}")
    pc = PcisphSettings(**data.get("pcisph", {}))
    if not (0.0 < pc.density_error_target < 1.0 and 1 <= pc.min_iterations <= pc.max_iterations <= 1000
            and 0.0 <= pc.max_dt < 1.0 and 0.0 <= pc.xsph < 1.0):
        raise SceneError(f"{source}: pcisph needs 0 < density_error_target < 1, "
                         f"1 ≤ min_iterations ≤ max_iterations ≤ 1000, 0 ≤ max_dt < 1 s and 0 ≤ xsph < 1")
    density = data.get("density", "summation")
    if density not in DENSITY_METHODS:
        raise SceneError(f"{source}: density must be one of {DENSITY_METHODS}, got {density!r}")
    reinit = data.get("density_reinit_steps", Scene.density_reinit_steps)
    if isinstance(reinit, bool) or not isinstance(reinit, int) or not 0 <= reinit <= 100_000:
        raise SceneError(f"{source}: density_reinit_steps must be an integer in [0, 100000] (0 = never), "
                         f"got {reinit!r}")
    negative_pressure = data.get("negative_pressure", True)
    if density == "continuity" and negative_pressure:
        raise SceneError(f"{source}: density: continuity needs negative_pressure: false (under tension an "
                         f"evolved density has no lower bound and falls through zero in splashes)")
    kernel = data.get("kernel", "mueller2003")
    if kernel not in KERNELS:
        raise SceneError(f"{source}: kernel must be one of {KERNELS}, got {kernel!r}")
    if solver_name not in SOLVERS_OF_KERNEL[kernel]:
        raise SceneError(f"{source}: pressure_solver {solver_name!r} does not run on kernel {kernel!r} "
                         f"(it runs {', '.join(SOLVERS_OF_KERNEL[kernel])})")
    walls = data.get("walls", "clamp")
    if walls not in WALLS:
        raise SceneError(f"{source}: walls must be one of {WALLS}, got {walls!r}")
    if walls == "volume" and kernel != "cubic_spline":
        raise SceneError(f"{source}: walls: volume is tabulated for kernel: cubic_spline only")
    if pc.xsph and kernel != "cubic_spline":
        raise SceneError(f"{source}: pcisph.xsph smooths the cubic spline's PCISPH; kernel {kernel!r} has none")
    if density == "continuity" and kernel == "cubic_spline":
        raise SceneError(f"{source}: density: continuity is WCSPH's; the spline's solvers (DFSPH, PCISPH) sum "
                         f"density and solve for it")
    if not 0.0 <= ts.max_compression < 1.0:
        raise SceneError(f"{source}: time_step.max_compression must be in [0, 1) (0 = off), "
                         f"got {ts.max_compression!r}")
    if ts.max_compression and (solver_name == "wcsph" or ts.mode != "adaptive"):
        raise SceneError(f"{source}: time_step.max_compression needs pressure_solver: dfsph or pcisph and "
                         f"time_step.mode: adaptive (it shortens their adaptive steps)")
    df = DfsphSettings(**data.get("dfsph", {}))
    if not (0.0 < df.density_error_target < 0.1 and 0.0 < df.divergence_error_target < 0.1
            and 0.0 <= df.rest_density_error_target <= df.density_error_target
            and df.density_error_target <= df.max_density_error < 1.0
            and 1 <= df.min_iterations <= df.max_iterations <= 1000
            and 1 <= df.divergence_min_iterations <= df.max_iterations and 0.0 <= df.xsph < 1.0
            and 0.0 < df.relaxation < 2.0):
        raise SceneError(f"{source}: dfsph needs 0 < density_error_target, divergence_error_target < 0.1, "
                         f"0 ≤ rest_density_error_target ≤ density_error_target ≤ max_density_error < 1, "
                         f"1 ≤ min_iterations, divergence_min_iterations ≤ max_iterations ≤ 1000, 0 ≤ xsph < 1 "
                         f"and 0 < relaxation < 2")
    return Scene(name=path.stem, source=source, description=data.get("description", ""), dim=dim,
                 tank_size=tank, blocks=tuple(blocks), fluid=fluid,
                 viscosity_enabled=terms.get("viscosity", True),
                 surface_tension_enabled=terms.get("surface_tension", True),
                 time_step=replace(ts, dt=float(ts.dt), cfl_factor=float(ts.cfl_factor), dt_min=float(ts.dt_min),
                                   max_compression=float(ts.max_compression)),
                 max_particles=max_particles, pressure_solver=solver_name,
                 pcisph=replace(pc, density_error_target=float(pc.density_error_target)),
                 density=density, density_reinit_steps=reinit, negative_pressure=negative_pressure,
                 kernel=kernel, walls=walls,
                 dfsph=replace(df, density_error_target=float(df.density_error_target),
                               rest_density_error_target=float(df.rest_density_error_target),
                               max_density_error=float(df.max_density_error),
                               divergence_error_target=float(df.divergence_error_target), xsph=float(df.xsph),
                               relaxation=float(df.relaxation)))


def load_solver(name_or_path=DEFAULT_SCENE, overrides=None, **solver_options) -> Solver:
    """A ``Solver`` on the scene ``load_scene(name_or_path, overrides)`` gives."""
    return Solver(load_scene(name_or_path, overrides), **solver_options)
