"""Config errors: :class:`ConfigError`, and the engine's argument names re-keyed to config keys.

The engine checks every value (:func:`jilc.engine.prepare`, :func:`jilc.run_ilc`,
:func:`jilc.validate_robot`) and names the argument in a one-line ValueError
(``eps: must be ...``). The app checks no range itself; it only says which config
key that argument came from (``ilc.eps: must be ...``).
"""

from __future__ import annotations

__all__ = ["ConfigError", "ARGUMENT_KEYS", "config_key", "argument_name", "config_error"]


class ConfigError(ValueError):
    """A bad config value; the one-line message starts with the key."""


# run_ilc argument (or a field of one) -> the config key it is read from.
ARGUMENT_KEYS = {
    "dt": "sim.dt", "substeps": "sim.substeps", "T": "sim.T", "dtype": "sim.dtype",
    "eps": "ilc.eps", "mu": "ilc.mu", "max_iterations": "ilc.max_iterations",
    "divergence_guard": "ilc.divergence_guard", "bounds": "ilc.bounds",
    "disturbance_scale": "disturbance.scale", "algorithm": "algorithms",
    "disturbance_placement": "disturbance.placement", "co_margin": "ilc.co_margin",
    "target_rho": "estimate.target_rho",
    "law": "law.kinds", "gamma_p": "law.gamma_p", "gamma_d": "law.gamma_d", "q_cutoff": "law.q_cutoff",
    "q_order": "law.q_order", "beta": "law.beta", "weight_q": "law.weight_q", "weight_r": "law.weight_r",
    "cg_tol": "law.cg_tol", "cg_maxiter": "law.cg_maxiter",
    "q_order": "law.q_order",
    **{k: f"arm.{k}" for k in ("torque_limit", "sensor", "sensor_sigma", "sensor_quantum", "derivative",
                               "savgol_window", "savgol_order", "derivative_cutoff", "seed", "eta_amplitude_sigma",
                               "noise_torque_sigma", "noise_torque_cutoff", "initial_error_sigma", "control_period",
                               "input_delay", "velocity_cutoff", "torque_rate_limit")},
    "save_trajectories": "output.trajectory_every",
    "estimate.masses": "estimate.mass_scale",  # the estimate's masses are the robot's x mass_scale
}


def config_key(name: str, gains: str | None = None) -> str:
    """The config key of an engine argument name such as ``bounds.q_min`` or ``robot.masses[0]``.

    ``gains`` is the key that the engine's ``gains.<field>`` stands for (e.g.
    ``gains.sets.set2.Kp``), when the caller can tell. Names the app does not read
    from one key stay as they are.
    """
    base, bracket, index = name.partition("[")
    if gains is not None and base.startswith("gains."):
        return gains + bracket + index
    for arg in sorted(ARGUMENT_KEYS, key=len, reverse=True):
        if base == arg or base.startswith(arg + "."):
            return ARGUMENT_KEYS[arg] + base[len(arg):] + bracket + index
    return name


def argument_name(err: Exception) -> str | None:
    """The argument an engine error names (``gains.Kp`` of ``"gains.Kp: ..."``), or None."""
    name, sep, _ = str(err).partition(": ")
    return name if sep and " " not in name else None


def config_error(err: Exception, gains: str | None = None) -> ConfigError:
    """The engine's one-line ``name: message`` error as a :class:`ConfigError` naming the key."""
    name = argument_name(err)
    if name is None:  # not "name: ..." (e.g. "batch sizes do not match: ...")
        return ConfigError(str(err))
    return ConfigError(f"{config_key(name, gains)}: {str(err)[len(name) + 2:]}")
