"""The calibrated model: the default model of the main job, chosen by the parsimony ladder.

``python -m jilc.calibrate ladder.enabled=true`` (docs/calibration.md) calibrated
nested model families, each keeping the paper's rho = 0.9282 and the disturbance
(3.7) at its own amplitude, re-ranked each family's best at the paper's step 1e-5,
and chose this variant: the best at 1e-5 of the family ``per_link_inertial`` (per-link
mass, COM and inertia factors free; the link radius and the CO margin at the first
guess's). Its record
(seed, search space, code commit, counts at both steps) is
``docs/results/calibration.json``; ``tests/test_paper.py`` checks these values
against it. :data:`FIRST_GUESS` (uniform cylinders of radius 0.02, every estimate
mass x 1.9282, a joint-torque disturbance) is the model before calibration, the
preset ``+experiment=first_guess`` and the default of the Python functions
:func:`paper_robot` / :func:`paper_estimate` / :func:`run_ilc`.
"""

from __future__ import annotations

from .robot import Robot, paper_estimate, paper_robot

__all__ = ["CALIBRATED", "FIRST_GUESS", "calibrated_model"]

CALIBRATED = dict(
    radius=0.02,  # [m] link radius of the true arm (and of the estimate's geometry): the first guess's, not free in this family
    mass_scale=(1.58683, 0.466801, 0.920391),  # the estimate's link masses x these
    com_scale=(1.23728, 0.805823, 0.784553),  # the estimate's centres of mass x these
    inertia_scale=(1.00024, 1.2726, 0.769987),  # the estimate's inertias x these
    co_margin=0.3,  # [rad] CO box Q_max = max_t |q_d| + margin (the first guess's eps: not free in this family)
    disturbance_placement="acceleration",  # eta of (3.7) as a joint acceleration (torque A(q) eta)
    disturbance_scale=1.0,  # (3.7)'s own amplitude
)
FIRST_GUESS = dict(radius=0.02, mass_scale=(1.9282,) * 3, com_scale=1.0, inertia_scale=None, co_margin=None,
                   disturbance_placement="torque", disturbance_scale=1.0)


def calibrated_model(**robot_kwargs) -> tuple:
    """The calibrated model (the main job's default; docs/model.md#2-assumptions-where-the-paper-is-silent).

    Args:
      **robot_kwargs: more arguments of :func:`paper_robot` for the true robot
        (``gravity``, ``viscous``, ``coulomb``, ``masses``).

    Returns:
      (robot, estimate, run_kwargs): the true robot, the estimate, and the
      :func:`jilc.run_ilc` arguments of its disturbance and CO box
      (``co_margin``, ``disturbance_placement``, ``disturbance_scale``).
    """
    c = CALIBRATED
    robot: Robot = paper_robot(c["radius"], **robot_kwargs)
    estimate = paper_estimate(c["radius"], mass_scale=c["mass_scale"], com_scale=c["com_scale"],
                              inertia_scale=c["inertia_scale"])
    return robot, estimate, dict(co_margin=c["co_margin"], disturbance_placement=c["disturbance_placement"],
                                 disturbance_scale=c["disturbance_scale"])
