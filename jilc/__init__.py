"""jilc: JAX-accelerated batch experiments for constrained iterative learning control."""

import os as _os

# Split the host CPU into one XLA device per core, so that large batches can be
# sharded over all cores (jilc.parallel). Only takes effect if JAX has not started
# its CPU backend yet; JILC_HOST_DEVICES=N picks N, XLA_FLAGS naming it wins.
if "xla_force_host_platform_device_count" not in _os.environ.get("XLA_FLAGS", ""):
    _n = _os.environ.get("JILC_HOST_DEVICES") or str(len(_os.sched_getaffinity(0)) if hasattr(_os, "sched_getaffinity") else (_os.cpu_count() or 1))
    _os.environ["XLA_FLAGS"] = (_os.environ.get("XLA_FLAGS", "") + f" --xla_force_host_platform_device_count={_n}").strip()

import jax as _jax

# The numerics are float64 throughout (ILC accumulates corrections over many trials).
_jax.config.update("jax_enable_x64", True)

from .robot import Robot as Robot
from .robot import paper_robot as paper_robot
from .robot import paper_estimate as paper_estimate
from .robot import cylinder_inertia as cylinder_inertia
from .robot import validate_robot as validate_robot
from .dynamics import mass_matrix as mass_matrix
from .dynamics import bias_forces as bias_forces
from .dynamics import gravity_forces as gravity_forces
from .dynamics import inverse_dynamics as inverse_dynamics
from .dynamics import forward_dynamics as forward_dynamics
from .dynamics import christoffel_symbols as christoffel_symbols
from .dynamics import coriolis_matrix as coriolis_matrix

__version__ = "0.1.0"
from .integrate import rk4_step as rk4_step
from .integrate import rk4_integrate as rk4_integrate
from .reference import desired as desired
from .reference import disturbance as disturbance
from .contraction import contraction_factor as contraction_factor
from .ilc import Gains as Gains
from .ilc import IlcResult as IlcResult
from .ilc import paper_gains as paper_gains
from .ilc import stack_gains as stack_gains
from .ilc import default_bounds as default_bounds
from .ilc import run_ilc as run_ilc
from .results import load as load
from .results import load_sweep as load_sweep
from .results import RunData as RunData
