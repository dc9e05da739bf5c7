"""The model: the robot, its dynamics, the reference and disturbance signals, and rho."""

from .contraction import contraction_factor as contraction_factor
from .contraction import contraction_norm as contraction_norm
from .dynamics import bias_forces as bias_forces
from .dynamics import christoffel_symbols as christoffel_symbols
from .dynamics import coriolis_matrix as coriolis_matrix
from .dynamics import forward_dynamics as forward_dynamics
from .dynamics import gravity_forces as gravity_forces
from .dynamics import inverse_dynamics as inverse_dynamics
from .dynamics import mass_matrix as mass_matrix
from .reference import desired as desired
from .reference import disturbance as disturbance
from .robot import Robot as Robot
from .robot import cylinder_inertia as cylinder_inertia
from .robot import paper_estimate as paper_estimate
from .robot import paper_robot as paper_robot
from .robot import validate_robot as validate_robot
from .calibrated import CALIBRATED as CALIBRATED
from .calibrated import FIRST_GUESS as FIRST_GUESS
from .calibrated import calibrated_model as calibrated_model
from .robot import stack_robots as stack_robots
from .robot import take_robot as take_robot
from .variants import rho_on_grid as rho_on_grid
from .variants import scale_to_rho as scale_to_rho
from .variants import with_link_errors as with_link_errors
