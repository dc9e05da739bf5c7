"""Learning laws: u_{k+1} from trial k (docs/laws.md).

Every law updates the samples j < j* before the trial's stop and keeps
u_{k+1}(t_j) = u_k(t_j) from j* on (a cut trial learns only from [0, T_k]):

    u_{k+1}(t_j) = u_k(t_j) + step_j   (j < j*),

and reads the sample's closed-loop stage (no trajectory is stored). Kinds:

* ``model_based`` (:class:`ModelBasedLaw`), the paper's (3.2) with L = Ahat:
  step_j = Ahat(y_j) [q''_d - y''_j + Lv (q'_d - y'_j) + Lp (q_d - y_j)];
* ``pd`` (:class:`PDLaw`), Arimoto's PD-type law with constant gain matrices:
  step_j = Gamma_p e_j + Gamma_d e'_j, e = q_d - y, e' = q'_d - y' (P-type:
  Gamma_d = 0; D-type: Gamma_p = 0);
* ``gradient`` (:class:`GradientLaw`): u_{k+1} = u_k + beta J^T e, J the trial's
  input-to-output map linearised along trial k (applied by ``jax.vjp``);
* ``norm_optimal`` (:class:`NormOptimalLaw`): u_{k+1} = u_k + du, du minimising
  w_q ||e - J du||^2 + w_r ||du||^2, solved by conjugate gradients with J v and
  J^T w products (:mod:`.conjugate_gradient`).

The last two are trial-level laws (``trial_level``): their step needs the whole
trial, so the trial keeps u_k for them and :func:`trial_update` adds their step
after it, from the trial linearised along it (:class:`Linearised`, built by
:mod:`jilc.engine.linearised`). A law defined outside jilc is registered with
:func:`register_law`; its per-run parameters come from ``run_ilc(law_params=...)``
through its :meth:`LearningLaw.params` (``LawParams.custom``).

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

from typing import Callable

import numpy as np

from . import conjugate_gradient as cg
from .feedback import gain_times
from .q_filter import QParams
from .registry import Registry, select

__all__ = ["ModelBasedParams", "PDParams", "GradientParams", "NormOptimalParams", "LawParams", "Linearised",
           "LearningLaw", "ModelBasedLaw", "PDLaw", "GradientLaw", "NormOptimalLaw", "LAWS", "register_law",
           "needs_Ahat", "trial_level", "reports_residual", "step", "update", "trial_update"]


class ModelBasedParams(NamedTuple):
    """Per-run gains of (3.2): n x n nested entries, each (B,)."""

    Lp: tuple
    Lv: tuple


class PDParams(NamedTuple):
    """Per-run gains of the PD-type law: n x n nested entries, each (B,)."""

    Gp: tuple  # Gamma_p, on e = q_d - y
    Gd: tuple  # Gamma_d, on e' = q'_d - y'


class GradientParams(NamedTuple):
    """Per-run step size of the gradient law, (B,)."""

    beta: jax.Array


class NormOptimalParams(NamedTuple):
    """Per-run weights of the norm-optimal law's cost w_q ||e_{k+1}||^2 + w_r ||du||^2, (B,) each."""

    weight_q: jax.Array
    weight_r: jax.Array


class LawParams(NamedTuple):
    """Per-run parameters of the learning laws (batch axis last)."""

    law: jax.Array  # (B,) int32: the index of the run's law in the batch's laws
    model_based: ModelBasedParams  # Lp, Lv of (3.2)
    pd: PDParams | None  # Gamma_p, Gamma_d (None when no run of the batch is PD)
    q: QParams | None = None  # the Q filter's per-run coefficients; None: no run of the batch filters
    gradient: GradientParams | None = None  # beta (None when no run of the batch is gradient)
    norm_optimal: NormOptimalParams | None = None  # w_q, w_r (None when no run is norm-optimal)
    custom: dict | None = None  # registered laws' own parameters by law name (LearningLaw.params)


class Linearised(NamedTuple):
    """Trial k linearised along itself, for the trial-level laws (n arrays (N + 1, B) each).

    ``e`` is q_d - y on the samples j < j* and 0 from j* on (a cut trial learns only
    from [0, T_k]); ``mask`` (N + 1, B) marks j < j*; ``jvp(v)`` is J v and ``vjp(w)``
    J^T w, J = dy/du the trial's lifted input-to-output map (matrix-free).
    """

    e: tuple
    mask: jax.Array
    jvp: Callable
    vjp: Callable


@dataclasses.dataclass(frozen=True)
class LearningLaw:
    """A learning law kind. Subclasses set ``name`` and implement :meth:`step`."""

    name: str = ""
    diagonal: bool = False  # every run's gain matrices are diagonal (the zeros fold)
    needs_Ahat: bool = False  # the stage keeps Ahat(y_j) for it
    trial_level: bool = False  # the step needs the whole trial (trial_step), not one sample

    def step(self, p: LawParams, x) -> list:
        """u_{k+1}(t_j) - u_k(t_j) from the closed loop's stage ``x`` at x_j, n (B,) entries
        (a trial-level law's is 0: its step is :meth:`trial_step`)."""
        raise NotImplementedError

    def trial_step(self, p: LawParams, lin: Linearised) -> tuple:
        """A trial-level law's u_{k+1} - u_k, n arrays (N + 1, B), 0 from j* on."""
        raise NotImplementedError

    def trial_step_info(self, p: LawParams, lin: Linearised) -> tuple:
        """(:meth:`trial_step`, what the step reached: (B,) or None). The norm-optimal
        law's is its conjugate gradients' relative residual."""
        return self.trial_step(p, lin), None

    def params(self, value, B: int, n: int, dtype: str):
        """This law's per-run parameters (``LawParams.custom[name]``) from
        ``run_ilc(law_params={name: value})``: by default a dict of names to numbers
        or (B,) arrays, each finite, as (B,) arrays; None: no parameters."""
        if value is None:
            return None
        if not isinstance(value, dict):
            raise ValueError(f"law_params.{self.name}: expected a dict of names to numbers, got {value!r}")
        out = {}
        for key, v in value.items():
            a = np.asarray(v, dtype=np.float64)
            if a.shape not in ((), (B,)) or not np.all(np.isfinite(a)):
                raise ValueError(f"law_params.{self.name}.{key}: expected a finite number or {B} of them, got {v!r}")
            out[key] = jnp.asarray(np.broadcast_to(a, (B,)), dtype)
        return out

    def own(self, p: LawParams):
        """This law's entry of ``p.custom`` (what :meth:`params` built)."""
        return (p.custom or {}).get(self.name)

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


def _zeros(x) -> list:
    return [jnp.zeros_like(e) for e in x.e]


@dataclasses.dataclass(frozen=True)
class GradientLaw(LearningLaw):
    """Gradient ILC: u_{k+1} = u_k + beta J^T e on the samples j < j*."""

    name: str = "gradient"
    trial_level: bool = True

    def step(self, p: LawParams, x) -> list:
        return _zeros(x)

    def trial_step(self, p: LawParams, lin: Linearised) -> tuple:
        g = lin.vjp(lin.e)  # J^T e
        return tuple(jnp.where(lin.mask, p.gradient.beta * gi, 0.0) for gi in g)


@dataclasses.dataclass(frozen=True)
class NormOptimalLaw(LearningLaw):
    """Norm-optimal ILC on the linearised trial: du = argmin w_q ||e - J du||^2 + w_r ||du||^2
    over the samples j < j*, i.e. (w_q J^T J + w_r I) du = w_q J^T e, by conjugate
    gradients to a relative residual ``cg_tol`` (at most ``cg_maxiter`` steps)."""

    name: str = "norm_optimal"
    trial_level: bool = True
    cg_tol: float = 1e-10
    cg_maxiter: int = 200

    def step(self, p: LawParams, x) -> list:
        return _zeros(x)

    def trial_step(self, p: LawParams, lin: Linearised) -> tuple:
        return self.trial_step_info(p, lin)[0]

    def trial_step_info(self, p: LawParams, lin: Linearised) -> tuple:
        w_q, w_r = p.norm_optimal.weight_q, p.norm_optimal.weight_r
        masked = lambda v: tuple(jnp.where(lin.mask, vi, 0.0) for vi in v)  # noqa: E731

        def normal(v):  # P (w_q J^T P J + w_r) P v: the normal equations on j < j*
            v = masked(v)
            Jv = masked(lin.jvp(v))
            return masked(tuple(w_q * a + w_r * b for a, b in zip(lin.vjp(Jv), v)))

        rhs = masked(tuple(w_q * g for g in lin.vjp(lin.e)))
        du, residual = cg.solve_info(normal, rhs, self.cg_tol, self.cg_maxiter)
        return masked(du), residual


LAWS = Registry("learning law", "law")
for _law in (ModelBasedLaw(), PDLaw(), GradientLaw(), NormOptimalLaw()):
    LAWS.register(_law)


def register_law(law: LearningLaw, *, replace: bool = False) -> LearningLaw:
    """Make ``law`` usable by name in ``run_ilc(law=...)`` and configs (``law.kinds``).

    Args:
      law: a frozen-dataclass :class:`LearningLaw` with a ``name``; its per-run
        parameters come from ``run_ilc(law_params={name: ...})`` through its
        :meth:`LearningLaw.params`.
      replace: allow replacing a law registered under the same name.

    Returns:
      ``law``.
    """
    return LAWS.register(law, replace=replace)


def trial_level(laws: tuple) -> bool:
    """Whether some law of the batch is trial-level (the iteration then linearises the trial)."""
    return any(law.trial_level for law in laws)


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


def trial_update(laws: tuple, p: LawParams, u_next, lin: Linearised, info: bool = False):
    """u_{k+1} of every run: the trial's, plus each trial-level law's step on its runs
    (samples 0..N; the trial kept u_k there for them). With ``info``: (u_{k+1}, (B,)
    what each run's step reached, :meth:`LearningLaw.trial_step_info`; NaN for the
    runs of a law that reports nothing)."""
    both = [law.trial_step_info(p, lin) if law.trial_level else (None, None) for law in laws]
    steps = [s for s, _ in both]
    N1 = lin.mask.shape[0]
    out = []
    for i, ui in enumerate(u_next):
        du = select(p.law, [None if s is None else s[i] for s in steps], default=lambda: jnp.zeros_like(lin.e[i]))
        out.append(jax.lax.dynamic_update_slice_in_dim(ui, ui[:N1] + du, 0, 0))
    if not info:
        return tuple(out)
    nan = lambda: jnp.full(p.law.shape, jnp.nan, lin.e[0].dtype)  # noqa: E731
    return tuple(out), select(p.law, [r for _, r in both], default=nan)


def reports_residual(laws: tuple) -> bool:
    """Whether some law of the batch reports what its step reached (the norm-optimal CG residual)."""
    return any(isinstance(law, NormOptimalLaw) for law in laws)
