"""Closed-loop simulation: true plant, camera sensor, RK4 integrators, results on disk.

Example::

    from visadapt.sim import simulate, SensorModel
    result = simulate(robot, camera, controller, trajectory, q0, duration=30.0)
    result.summary()["final_error_px"]
    result.save("out/run1")          # result.npz + summary.json; visadapt.sim.load(...)

Many starts of one scenario family at once, each with its single run's numbers::

    from visadapt.sim import BatchStart, simulate_batch
    results = simulate_batch([BatchStart(robot, camera, make_controller(), trajectory, q0)
                              for q0 in starts])
"""

from ..runtime.result import ERROR_TIMES_S, EXTRA_SUMMARY_KEYS, SUMMARY_KEYS, SimulationResult, load
from .batch import BatchStart, simulate_batch
from .integrators import rk4_held_torque, rk4_step
from .plant import (
    Plant,
    SimulatedPlant,
    TorquePlant,
    VelocityPlant,
    default_torque_limits,
    make_plant,
)
from .sensors import CameraSensor, SensorModel
from .simulate import Bounds, check_timing, simulate

__all__ = [
    "simulate",
    "simulate_batch",
    "BatchStart",
    "check_timing",
    "Bounds",
    "SimulationResult",
    "load",
    "SUMMARY_KEYS",
    "EXTRA_SUMMARY_KEYS",
    "ERROR_TIMES_S",
    "SensorModel",
    "CameraSensor",
    "Plant",
    "SimulatedPlant",
    "TorquePlant",
    "VelocityPlant",
    "default_torque_limits",
    "make_plant",
    "rk4_step",
    "rk4_held_torque",
]
