"""ROS-free SPH solver (numpy + Numba). See ``Solver`` and ``sph_ros.scene.load_scene``."""
from .parameters import FLUID_PARAMETERS, FluidParameters, ParameterSpec
from .solver import Forcing, ParticleCapacityError, SimulationDiverged, Solver

__all__ = ["FLUID_PARAMETERS", "FluidParameters", "ParameterSpec", "Forcing",
           "ParticleCapacityError", "SimulationDiverged", "Solver"]
