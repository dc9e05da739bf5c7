"""The plant as an MJX model: q'' of (2.1) from MuJoCo's forward dynamics in JAX.

:class:`MjxPlant` is a plant kind (:mod:`.plant`) whose ``accelerations`` are
``mujoco.mjx.forward`` of (q, q', tau), vmapped over the batch: the closed loop
(``engine/closed_loop.py``) evaluates it at every RK4 stage in place of solving
A(q) q'' = tau - c(q, q') - g(q) - friction, inside the same trial, scan and RK4, so
a batch of runs learns on the MJX model in one call. What the model adds to the
rigid-body dynamics enters with it: joint damping, armature, and the constraint
forces MJX's solver computes (joint limits, contacts) where the model has them.
The controller's side is jilc's: the feedback (3.1) and the law (3.2) use the
estimate's Ahat.

    from jilc.stepwise.mujoco import model_of_robot
    plant = MjxPlant.of(model_of_robot(robot))
    jilc.run_ilc(robot, estimate, gains, "bea", plant=plant)

The torque disturbance is added to tau, the acceleration one to q'' (as for the
rigid-body plant); jilc's friction model is not applied (the MuJoCo model's own
damping and friction loss are its friction). The model's joints are the robot's:
nv = n, qpos = q (hinge joints). Needs the optional extra ``.[mujoco]``.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from .plant import Plant

__all__ = ["MjxPlant", "MjModelKey"]


class MjModelKey:
    """A ``mujoco.MjModel`` as a compile-time constant: hashed and compared by identity
    (one compiled program per model object; its MJX copy is made when traced)."""

    def __init__(self, model):
        self.model = model

    def __hash__(self):
        return id(self.model)

    def __eq__(self, other):
        return isinstance(other, MjModelKey) and other.model is self.model

    def __repr__(self):
        return f"MjModelKey(nv={self.model.nv})"


@dataclasses.dataclass(frozen=True)
class MjxPlant(Plant):
    """The plant kind of an MJX model (module doc); :meth:`of` builds it from a ``mujoco.MjModel``."""

    robot: object = None  # bound by run_ilc: the batch's robot (only its n and placements are used)
    model: MjModelKey | None = None
    name: str = "mjx"

    direct = True

    @classmethod
    def of(cls, model, name: str = "mjx") -> "MjxPlant":
        """The kind for ``model`` (a ``mujoco.MjModel`` of the true robot, nv joints)."""
        if not hasattr(model, "nv") or not hasattr(model, "opt"):
            raise ValueError(f"plant: MjxPlant.of expects a mujoco.MjModel, got {type(model).__name__}")
        return cls(model=MjModelKey(model), name=name)

    def bind(self, base: Plant, estimate_closed_form: bool, n: int) -> "MjxPlant":
        nv = self.model.model.nv
        if nv != n or self.model.model.nq != n:
            raise ValueError(f"plant: the MJX model has nq={self.model.model.nq}, nv={nv}; the robot has n={n} "
                             f"joints (one hinge joint each)")
        return dataclasses.replace(self, robot=base.robot, placements=base.placements,
                                   closed_form=estimate_closed_form)

    def accelerations(self, q, qd, tau) -> list:
        from mujoco import mjx

        mx = mjx.put_model(self.model.model)
        Q, QD, TAU = (jnp.stack(jnp.broadcast_arrays(*x), axis=-1) for x in (q, qd, tau))  # (B, n)

        def one(qi, qdi, taui):  # (2.1) by MuJoCo: qacc of qfrc_applied = tau
            d = mjx.make_data(mx).replace(qpos=qi, qvel=qdi, qfrc_applied=taui)
            return mjx.forward(mx, d).qacc

        qdd = jax.vmap(one)(Q, QD, TAU)
        return [qdd[:, i] for i in range(qdd.shape[1])]
