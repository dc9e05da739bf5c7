"""jilc: JAX-accelerated batch experiments for constrained iterative learning control.

Importing jilc changes no global state: not ``XLA_FLAGS``, not the device count,
not ``jax_enable_x64``. The engine's entry points (:func:`run_ilc`,
:func:`contraction_factor`) run in float64 by switching JAX's 64-bit mode on for
their own duration; :func:`use_host_devices` splits the host CPU into devices when
called (the CLI and the bench call it).
"""

__version__ = "0.1.0"

# The public API: every name below is documented on the site's API page (docs/api.md).
__all__ = [
    # running ILC
    "run_ilc", "certify", "IlcResult", "Gains", "paper_gains", "stack_gains", "default_bounds", "use_host_devices",
    # the robot and its model
    "Robot", "paper_robot", "paper_estimate", "calibrated_model", "stack_robots", "with_link_errors",
    "validate_robot", "cylinder_inertia", "load_chain", "robot_from_urdf",
    # dynamics
    "mass_matrix", "bias_forces", "gravity_forces", "inverse_dynamics", "forward_dynamics",
    "christoffel_symbols", "coriolis_matrix", "contraction_factor",
    # the paper's signals, integration
    "desired", "disturbance", "rk4_step", "rk4_integrate",
    # results
    "RunData", "load", "load_sweep",
    # tuning, identification
    "tune_gains", "identify",
]

from .engine import Gains as Gains
from .engine import IlcResult as IlcResult
from .engine import default_bounds as default_bounds
from .engine import paper_gains as paper_gains
from .engine import rk4_integrate as rk4_integrate
from .engine import rk4_step as rk4_step
from .engine import run_ilc as run_ilc
from .engine import certify as certify
from .engine import stack_gains as stack_gains
from .engine import use_host_devices as use_host_devices
from . import identify as identify  # callable: jilc.identify(...) is jilc.identify.identify
from .model import Robot as Robot
from .model import bias_forces as bias_forces
from .model import calibrated_model as calibrated_model
from .model import stack_robots as stack_robots
from .model import with_link_errors as with_link_errors
from .model import christoffel_symbols as christoffel_symbols
from .model import contraction_factor as contraction_factor
from .model import coriolis_matrix as coriolis_matrix
from .model import cylinder_inertia as cylinder_inertia
from .model import desired as desired
from .model import disturbance as disturbance
from .model import forward_dynamics as forward_dynamics
from .model import gravity_forces as gravity_forces
from .model import inverse_dynamics as inverse_dynamics
from .model import mass_matrix as mass_matrix
from .model import paper_estimate as paper_estimate
from .model import paper_robot as paper_robot
from .model import validate_robot as validate_robot
from .model import load_chain as load_chain, robot_from_urdf as robot_from_urdf
from .results import RunData as RunData
from .results import load as load
from .results import load_sweep as load_sweep
from .tune import tune_gains as tune_gains
