"""Learning laws: u_{k+1} from trial k (docs/laws.md).

Every law updates the samples j < j* before the trial's stop and keeps
u_{k+1}(t_j) = u_k(t_j) from j* on (a cut trial learns only from [0, T_k]):

    u_{k+1}(t_j) = u_k(t_j) + step_j   (j < j*),

and reads the sample's closed-loop stage (no trajectory is stored). Kinds:

* ``model_based`` (:class:`ModelBasedLaw`), the paper's (3.2) with L = Ahat:
  step_j = Ahat(y_j) [q''_d - y''_j + Lv (q'_d - y'_j) + Lp (q_d - y_j)];
* ``pd`` (:class:`PDLaw`), Arimoto's PD-type law with constant gain matrices:
  step_j = Gamma_p e_j + Gamma_d e'_j, e = q_d - y, e' = q'_d - y' (P-type:
  Gamma_d = 0; D-type: Gamma_p = 0).

A batch may mix the kinds: the batch's static part holds the tuple of laws present,
each run an int32 code (:class:`LawParams`), and :func:`step` selects each run's
step by its code (:func:`jilc.engine.components.select`), so only the laws present
are traced and compiled. The Q filter on u_{k+1} (:mod:`.q_filter`) runs after the
trial.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp

from .feedback import gain_times
from .q_filter import QParams
from .registry import Registry, select

__all__ = ["ModelBasedParams", "PDParams", "LawParams", "LearningLaw", "ModelBasedLaw", "PDLaw", "LAWS",
           "needs_Ahat", "step", "update"]


class ModelBasedParams(NamedTuple):
    """Per-run gains of (3.2): n x n nested entries, each (B,)."""

    Lp: tuple
    Lv: tuple


class PDParams(NamedTuple):
    """Per-run gains of the PD-type law: n x n nested entries, each (B,)."""

    Gp: tuple  # Gamma_p, on e = q_d - y
    Gd: tuple  # Gamma_d, on e' = q'_d - y'


class LawParams(NamedTuple):
    """Per-run parameters of the learning laws (batch axis last)."""

    law: jax.Array  # (B,) int32: the index of the run's law in the batch's laws
    model_based: ModelBasedParams  # Lp, Lv of (3.2)
    pd: PDParams | None  # Gamma_p, Gamma_d (None when no run of the batch is PD)
    q: QParams | None = None  # the Q filter's per-run coefficients; None: no run of the batch filters


@dataclasses.dataclass(frozen=True)
class LearningLaw:
    """A learning law kind. Subclasses set ``name`` and implement :meth:`step`."""

    name: str = ""
    diagonal: bool = False  # every run's gain matrices are diagonal (the zeros fold)
    needs_Ahat: bool = False  # the stage keeps Ahat(y_j) for it

    def step(self, p: LawParams, x) -> list:
        """u_{k+1}(t_j) - u_k(t_j) from the closed loop's stage ``x`` at x_j, n (B,) entries."""
        raise NotImplementedError

    def update(self, p: LawParams, u_j, x, learns) -> tuple:
        """u_{k+1}(t_j) of this law alone: u_k(t_j) plus the step where ``learns`` (j < j*)."""
        return _masked(u_j, self.step(p, x), learns)


@dataclasses.dataclass(frozen=True)
class ModelBasedLaw(LearningLaw):
    """The paper's law (3.2) with L = Ahat."""

    name: str = "model_based"
    needs_Ahat: bool = True

    def step(self, p: LawParams, x) -> list:
        n, g = len(x.e), p.model_based
        Lv_ed = gain_times(g.Lv, x.ed, self.diagonal)
        Lp_e = gain_times(g.Lp, x.e, self.diagonal)
        return gain_times(x.Ahat, [x.qdd_d[i] - x.ydd[i] + Lv_ed[i] + Lp_e[i] for i in range(n)])


@dataclasses.dataclass(frozen=True)
class PDLaw(LearningLaw):
    """Arimoto's PD-type law: step_j = Gamma_p e_j + Gamma_d e'_j."""

    name: str = "pd"

    def step(self, p: LawParams, x) -> list:
        Gp_e = gain_times(p.pd.Gp, x.e, self.diagonal)
        Gd_ed = gain_times(p.pd.Gd, x.ed, self.diagonal)
        return [Gp_e[i] + Gd_ed[i] for i in range(len(x.e))]


LAWS = Registry("learning law", "law")
for _law in (ModelBasedLaw(), PDLaw()):
    LAWS.register(_law)


def needs_Ahat(laws: tuple) -> bool:
    """Whether some law of the batch reads Ahat(y_j) (the stage then keeps it)."""
    return any(law.needs_Ahat for law in laws)


def step(laws: tuple, p: LawParams, x) -> list:
    """Each run's step, by its law's code: n (B,) entries."""
    steps = [law.step(p, x) for law in laws]
    return [select(p.law, [s[i] for s in steps]) for i in range(len(x.e))]


def update(laws: tuple, p: LawParams, u_j, x, learns) -> tuple:
    """u_{k+1}(t_j) of every run: u_k(t_j) plus its law's step where ``learns`` (j < j*), else u_k(t_j)."""
    return _masked(u_j, step(laws, p, x), learns)


def _masked(u_j, step_j, learns) -> tuple:
    return tuple(jnp.where(learns, u_j[i] + step_j[i], u_j[i]) for i in range(len(u_j)))
