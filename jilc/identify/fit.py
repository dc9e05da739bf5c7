"""Least-squares identification of the inertial parameters from samples (q, q', q'', tau)
(docs/model.md#11-identification-of-the-learning-operator).

tau = Y(q, q', q'') pi is linear in pi (:mod:`jilc.model.regressor`), so pi is a least-squares
solution of the stacked rows of Y. Some combinations of pi never enter the torques of a
chain (e.g. the mass of link 1 of a chain whose first joint is vertical): the regressor
has a structural rank r below 10 n, whatever the motion. The fit determines pi on the
identifiable r-dimensional subspace (the truncated-SVD solution) and keeps the prior's
values on the rest (the minimum change of the prior): every identifiable combination,
and so every torque and A(q), comes from the data, and the unidentifiable ones stay
physical. A window whose regressor has a rank below r cannot determine the identifiable
combinations either: :func:`identify` refuses it with a one-line error.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..model.regressor import (PARAMETERS_PER_LINK, friction_parameters, inertial_parameters, regressor,
                               robot_with_parameters)
from ..model.robot import Robot, validate_robot

__all__ = ["Identification", "identify", "structural_rank", "RANK_RTOL"]

# A singular value of the whitened regressor (:func:`_metric`) below RANK_RTOL x the
# largest counts as zero: rounding leaves the structural null directions near 1e-16
# relative, and a window is refused when it excites an identifiable one less than this.
RANK_RTOL = 1e-9
_RICH_STATES = 64  # random states that give the structural rank (a rich excitation)
# A fit is physical when every link's pseudo-inertia, whitened by the prior's
# (L^-1 J L^-T, J_0 = L L^T), has eigenvalues above PHYSICAL_MARGIN (the prior's are 1);
# else it is replaced by the physical one closest to it (:func:`_physical_fit`), whose
# change of the prior's bodies is weighed by PHYSICAL_REG against the data misfit.
PHYSICAL_MARGIN = 1e-3
PHYSICAL_REG = 1e-6
PHYSICAL_ITERATIONS = 500  # L-BFGS iterations of each search
NULL_REG = 1e-8  # the pull of the unidentifiable combinations to the prior's, in that search


class Identification(NamedTuple):
    """The result of :func:`identify` (n links, S samples)."""

    estimate: Robot  # the identified robot: the prior's kinematics with the fitted parameters
    parameters: np.ndarray  # (n, 10) fitted inertial parameters
    friction: np.ndarray  # (2n,) viscous..., coulomb... (the prior's unless fitted)
    rank: int  # numerical rank of the window's regressor
    structural_rank: int  # the rank a rich excitation gives (the identifiable combinations)
    samples: int  # S
    residual_rms: float  # [N m] rms of tau - Y pi over the window
    projected: bool  # the least-squares fit was not physical; the closest physical one replaced it


def _columns(robot: Robot, q, qd, qdd, friction: bool) -> np.ndarray:
    """The stacked regressor rows (S n, P) of the samples, in float64."""
    with jax.enable_x64(True):
        Y = regressor(robot, jnp.asarray(q), jnp.asarray(qd), jnp.asarray(qdd), friction=friction)
        return np.asarray(Y).reshape(-1, Y.shape[-1])


def _rich_states(n: int, seed: int = 0) -> tuple:
    """Random states (q, q', q'') whose regressor has the structural rank (a rich excitation)."""
    rng = np.random.default_rng(seed)
    shape = (_RICH_STATES, n)
    return rng.uniform(-np.pi, np.pi, shape), rng.normal(0, 2, shape), rng.normal(0, 5, shape)


def _rich_regressor(robot: Robot, friction: bool) -> np.ndarray:
    return _columns(robot, *_rich_states(robot.n), friction)


def _rank(Y: np.ndarray, T: np.ndarray) -> tuple:
    """(rank, U, s, Vt) of Y T by SVD with the relative cut RANK_RTOL."""
    U, s, Vt = np.linalg.svd(Y @ T, full_matrices=False)
    r = int(np.sum(s > RANK_RTOL * s[0])) if s.size and s[0] > 0 else 0
    return r, U, s, Vt


def pseudo_inertia(pi) -> np.ndarray:
    """The 4 x 4 pseudo-inertia [[tr(I)/2 1 - I, m c], [m c^T, m]] of (..., 10) parameters
    (linear in them; positive definite iff the parameters are those of a physical body)."""
    pi = np.asarray(pi, np.float64)
    I = np.zeros(pi.shape[:-1] + (3, 3))
    for k, (a, b) in enumerate(((0, 0), (0, 1), (1, 1), (0, 2), (1, 2), (2, 2))):
        I[..., a, b] = I[..., b, a] = pi[..., 4 + k]
    J = np.zeros(pi.shape[:-1] + (4, 4))
    J[..., :3, :3] = 0.5 * np.trace(I, axis1=-2, axis2=-1)[..., None, None] * np.eye(3) - I
    J[..., :3, 3] = J[..., 3, :3] = pi[..., 1:4]
    J[..., 3, 3] = pi[..., 0]
    return J


def _metric(prior: Robot, rich: np.ndarray, friction: bool) -> np.ndarray:
    """Columns T with pi = pi_0 + T x and |x| the change of the prior's bodies: per link the
    Frobenius norm of L^-1 (J(pi) - J(pi_0)) L^-T (J(pi_0) = L L^T its pseudo-inertia);
    friction columns by their norm over the rich states."""
    n, P = prior.n, PARAMETERS_PER_LINK
    blocks = []
    for J0 in pseudo_inertia(inertial_parameters(prior)):
        Linv = np.linalg.inv(np.linalg.cholesky(J0))
        M = np.stack([(Linv @ pseudo_inertia(e) @ Linv.T).ravel() for e in np.eye(P)], axis=1)  # (16, 10)
        w, V = np.linalg.eigh(M.T @ M)
        blocks.append((V / np.sqrt(w)) @ V.T)  # (M^T M)^-1/2
    size = P * n + (2 * n if friction else 0)
    T = np.zeros((size, size))
    for i, block in enumerate(blocks):
        T[P * i:P * (i + 1), P * i:P * (i + 1)] = block
    if friction:
        norms = np.linalg.norm(rich[:, P * n:], axis=0)
        T[P * n:, P * n:] = np.diag(np.where(norms > 0, 1.0 / np.where(norms > 0, norms, 1.0), 1.0))
    return T


def structural_rank(robot: Robot, friction: bool = False) -> int:
    """How many combinations of the inertial parameters (+ friction) any motion can determine."""
    rich = _rich_regressor(robot, friction)
    return _rank(rich, _metric(robot, rich, friction))[0]


def _samples(q, qd, qdd, tau, n: int) -> tuple:
    arrays = []
    for name, x in (("q", q), ("qd", qd), ("qdd", qdd), ("tau", tau)):
        a = np.asarray(x, dtype=np.float64)
        if a.ndim != 2 or a.shape[1] != n:
            raise ValueError(f"samples.{name}: expected shape (S, {n}), got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"samples.{name}: non-finite value at sample {int(np.argwhere(~np.isfinite(a))[0, 0])}")
        arrays.append(a)
    S = {a.shape[0] for a in arrays}
    if len(S) > 1:
        raise ValueError(f"samples: q, qd, qdd, tau have different sample counts {sorted(S)}")
    return tuple(arrays)


def _from_pseudo_inertia(J):
    """The (..., 10) parameters of pseudo-inertias (..., 4, 4) (inverse of :func:`pseudo_inertia`)."""
    Sigma = J[..., :3, :3]
    I = jnp.trace(Sigma, axis1=-2, axis2=-1)[..., None, None] * jnp.eye(3) - Sigma
    return jnp.concatenate([J[..., 3, 3:4], J[..., :3, 3]] + [I[..., a, b][..., None] for a, b in
                                                             ((0, 0), (0, 1), (1, 1), (0, 2), (1, 2), (2, 2))], -1)


def _whitening(prior: Robot) -> np.ndarray:
    """(n, 4, 4) L^-1 of each link's prior pseudo-inertia J_0 = L L^T."""
    J0 = pseudo_inertia(inertial_parameters(prior))
    try:
        return np.linalg.inv(np.linalg.cholesky(J0))
    except np.linalg.LinAlgError:
        raise ValueError("prior: its links are not physical bodies (a pseudo-inertia is not positive "
                         "definite); give a physical prior") from None


def _physical(parameters: np.ndarray, Linv: np.ndarray) -> bool:
    J = Linv @ pseudo_inertia(parameters) @ np.swapaxes(Linv, -1, -2)
    return bool(np.all(np.linalg.eigvalsh(J) > PHYSICAL_MARGIN))


def _whitened_eigenvalues(x, Linv, pi0, T, P):
    """Eigenvalues (n, 4) of the whitened pseudo-inertias at pi = pi0 + T x (jnp)."""
    n = Linv.shape[0]
    pi = (pi0 + T @ x)[:P].reshape(n, -1)
    idx = ((0, 0), (0, 1), (1, 1), (0, 2), (1, 2), (2, 2))
    inertia = jnp.zeros((n, 3, 3))
    for k, (a, b) in enumerate(idx):
        inertia = inertia.at[:, a, b].set(pi[:, 4 + k]).at[:, b, a].set(pi[:, 4 + k])
    J = jnp.zeros((n, 4, 4))
    J = J.at[:, :3, :3].set(0.5 * jnp.trace(inertia, axis1=-2, axis2=-1)[:, None, None] * jnp.eye(3) - inertia)
    J = J.at[:, :3, 3].set(pi[:, 1:4]).at[:, 3, :3].set(pi[:, 1:4]).at[:, 3, 3].set(pi[:, 0])
    return jnp.linalg.eigvalsh(Linv @ J @ jnp.swapaxes(Linv, -1, -2))


def _null_search(x: np.ndarray, N: np.ndarray, Linv, pi0, T, P) -> np.ndarray:
    """A step N z in the unidentifiable directions (the torques do not change) that makes
    every body physical if one exists: min over z of the squared shortfall of the whitened
    pseudo-inertias' eigenvalues below 2 PHYSICAL_MARGIN, + NULL_REG |z|^2 (L-BFGS)."""
    from scipy.optimize import minimize

    if N.shape[1] == 0:
        return np.zeros_like(x)

    def loss(z):
        lam = _whitened_eigenvalues(x + N @ z, Linv, pi0, T, P)
        return jnp.sum(jnp.maximum(2.0 * PHYSICAL_MARGIN - lam, 0.0) ** 2) + NULL_REG * z @ z

    with jax.enable_x64(True):
        f = jax.jit(jax.value_and_grad(loss))
        out = minimize(lambda z: tuple(np.asarray(v, np.float64) for v in f(jnp.asarray(z))), np.zeros(N.shape[1]),
                       jac=True, method="L-BFGS-B", options=dict(maxiter=PHYSICAL_ITERATIONS, gtol=1e-14))
    return N @ out.x


def _physical_fit(x_ls: np.ndarray, G: np.ndarray, Linv: np.ndarray, pi0: np.ndarray, T: np.ndarray) -> np.ndarray:
    """The physical parameters closest to the fit: min over (n, 10) pi with every whitened
    pseudo-inertia L^-1 J(pi_i) L^-T = C_i C_i^T + PHYSICAL_MARGIN 1 of
        (x - x_ls)^T G (x - x_ls) + PHYSICAL_REG |x|^2,   pi = pi_0 + T x,
    (G the normalised Gram matrix of the whitened regressor), by L-BFGS over the C_i."""
    from scipy.optimize import minimize

    n = Linv.shape[0]
    L = np.linalg.inv(Linv)
    Tinv = np.linalg.inv(T)
    tril = np.tril_indices(4)

    def params(c):
        C = jnp.zeros((n, 4, 4)).at[:, tril[0], tril[1]].set(c.reshape(n, -1))
        Jw = C @ jnp.swapaxes(C, -1, -2) + PHYSICAL_MARGIN * jnp.eye(4)
        return _from_pseudo_inertia(L @ Jw @ jnp.swapaxes(L, -1, -2)).ravel()

    def loss(c):
        x = Tinv @ (params(c) - pi0)
        d = x - x_ls
        return d @ G @ d + PHYSICAL_REG * x @ x

    with jax.enable_x64(True):
        f = jax.jit(jax.value_and_grad(loss))
        # start: the fit's whitened bodies, eigenvalues clipped
        Jw = Linv @ pseudo_inertia((pi0 + T @ x_ls).reshape(n, -1)) @ np.swapaxes(Linv, -1, -2)
        w, V = np.linalg.eigh(Jw)
        C0 = np.linalg.cholesky((V * np.maximum(w - PHYSICAL_MARGIN, PHYSICAL_MARGIN)[..., None, :]) @ np.swapaxes(V, -1, -2))
        out = minimize(lambda c: tuple(np.asarray(v, np.float64) for v in f(jnp.asarray(c))),
                       C0[:, tril[0], tril[1]].ravel(), jac=True, method="L-BFGS-B",
                       options=dict(maxiter=PHYSICAL_ITERATIONS, gtol=1e-12, ftol=1e-15))
        return np.asarray(params(jnp.asarray(out.x)))


def _within_groups(Y: np.ndarray, rhs: np.ndarray, groups, n: int) -> tuple:
    """Rows (S n, P) and right-hand side minus their mean over the samples of each group
    (per joint): an unknown torque common to a group drops out; groups of one sample drop."""
    g = np.asarray(groups)
    if g.shape != (Y.shape[0] // n,):
        raise ValueError(f"groups: expected one label per sample ({Y.shape[0] // n},), got shape {g.shape}")
    _, label, count = np.unique(g, return_inverse=True, return_counts=True)
    rows = np.repeat(label, n) * n + np.tile(np.arange(n), len(g))  # (group, joint) of each row
    size = np.bincount(rows, minlength=len(count) * n)

    def centred(a):
        total = np.zeros((len(count) * n,) + a.shape[1:])
        np.add.at(total, rows, a)
        return a - (total / size.reshape((-1,) + (1,) * (a.ndim - 1)))[rows]

    keep = size[rows] > 1
    return centred(Y)[keep], centred(rhs)[keep]


def check_noise(noise, acceleration_noise) -> None:
    """One-line errors for bad noise levels (also before a run that would feed them)."""
    for name, v in (("noise", noise), ("acceleration_noise", acceleration_noise)):
        if not (isinstance(v, (int, float, np.floating, np.integer)) and np.isfinite(v) and v >= 0):
            raise ValueError(f"{name}: must be finite and >= 0, got {v!r}")


def identify(prior: Robot, q, qd, qdd, tau, *, groups=None, friction: bool = False, noise: float = 0.0,
             acceleration_noise: float = 0.0, seed: int = 0) -> Identification:
    """Fit the inertial parameters (and optionally friction) of ``prior``'s chain to samples.

    Args:
      prior: the chain's kinematics, gravity and, unless ``friction``, friction; its own
        inertial parameters fill the combinations the samples cannot determine.
      q, qd, qdd: (S, n) joint positions, velocities and accelerations.
      tau: (S, n) the joint torques that produced them.
      groups: optional (S,) labels; the samples of one label share an unknown torque (the
        repetitive disturbance of ILC at one sample time t_j: label = j), which the fit
        eliminates (each row minus its label's mean; labels of one sample drop out).
      friction: also fit the 2n friction coefficients (columns q'_i, sign(q'_i)).
      noise, acceleration_noise: standard deviations of Gaussian noise added to ``tau``
        [N m] and ``qdd`` [rad/s^2] before the fit (a measurement model).
      seed: the seed of that noise.

    Returns:
      :class:`Identification`.

    Raises:
      ValueError: one line naming ``samples`` when the samples' regressor has a lower rank
        than a rich excitation gives (too few or too alike samples), or a bad argument.
    """
    validate_robot(prior, "prior")
    n = prior.n
    q, qd, qdd, tau = _samples(q, qd, qdd, tau, n)
    check_noise(noise, acceleration_noise)
    rng = np.random.default_rng(seed)
    tau = tau + noise * rng.standard_normal(tau.shape)
    qdd = qdd + acceleration_noise * rng.standard_normal(qdd.shape)

    # the rich states' rows and the samples' in one call (one compilation)
    rich_states = _rich_states(n)
    both = _columns(prior, *(np.concatenate([a, b]) for a, b in zip(rich_states, (q, qd, qdd))), friction)
    rich, Y = both[: _RICH_STATES * n], both[_RICH_STATES * n:]
    T = _metric(prior, rich, friction)
    r_struct = _rank(rich, T)[0]
    pi0 = inertial_parameters(prior).ravel()
    if friction:
        pi0 = np.concatenate([pi0, friction_parameters(prior)])
    known = 0.0 if friction else _columns_friction(prior, qd)
    rhs = tau.ravel() - known - Y @ pi0
    if groups is not None:
        Y, rhs = _within_groups(Y, rhs, groups, n)
    r, U, s, Vt = _rank(Y, T) if Y.size else (0, None, None, None)
    if r < r_struct:
        raise ValueError(f"samples: the regressor of {q.shape[0]} samples has rank {r}, below the {r_struct} "
                         f"identifiable parameter combinations; give more samples (more trials or longer ones)")
    frictionless = prior._replace(viscous=np.zeros(n), coulomb=np.zeros(n))
    # The least change of the prior's bodies that fits (:func:`_metric`): truncated SVD.
    x = Vt[:r].T @ ((U[:, :r].T @ rhs) / s[:r])
    pi = pi0 + T @ x
    P = PARAMETERS_PER_LINK * n
    parameters = pi[:P].reshape(n, PARAMETERS_PER_LINK)
    Linv = _whitening(prior)
    projected = False
    if not _physical(parameters, Linv):  # other values of the unidentifiable combinations
        x = x + _null_search(x, Vt[r:].T, Linv, pi0, T, P)
        pi = pi0 + T @ x
        parameters = pi[:P].reshape(n, PARAMETERS_PER_LINK)
    if not _physical(parameters, Linv):  # the data's bodies are unphysical: the closest physical ones
        YT = (Y @ T)[:, :P]
        G = YT.T @ YT / s[0] ** 2
        parameters = _physical_fit(x[:P], G, Linv, pi0[:P], T[:P, :P]).reshape(n, PARAMETERS_PER_LINK)
        pi = np.concatenate([parameters.ravel(), pi[P:]])
        projected = True
    residual = rhs - Y @ (pi - pi0)
    fric = pi[P:] if friction else friction_parameters(prior)
    fitted = robot_with_parameters(frictionless, parameters)._replace(viscous=np.maximum(fric[:n], 0.0),
                                                                       coulomb=np.maximum(fric[n:], 0.0))
    return Identification(estimate=fitted, parameters=parameters, friction=fric, rank=r, structural_rank=r_struct,
                          samples=int(q.shape[0]), residual_rms=float(np.sqrt(np.mean(residual**2))),
                          projected=projected)


def _columns_friction(robot: Robot, qd: np.ndarray) -> np.ndarray:
    """The known friction torques of the samples, stacked like the rows of Y."""
    return (np.asarray(robot.viscous) * qd + np.asarray(robot.coulomb) * np.sign(qd)).ravel()
