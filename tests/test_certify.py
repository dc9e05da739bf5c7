"""Convergence certificates (engine/certify.py, docs/laws.md#certificates): on a short
grid (T = 0.3 s, N = 10) the iteration map M = Q(I - L G) of each law is formed
explicitly from central finite differences of the NumPy reference's trial
(jilc/bench/numpy_ref.py: positions, velocities and the (3.2) update, no JAX) at the
certificate's u*, and its singular values and eigenvalues (NumPy, SciPy's filtfilt
for Q) are the certificates; (2.4) along q_d is jilc.contraction_norm's; runs agree
with the prediction."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal as ss

import jilc
from jilc.bench import numpy_ref as nr
from jilc.engine.certify import certify
from jilc.model.contraction import contraction_norm

I3 = np.eye(3)
GAINS = jilc.Gains(Kp=40 * I3, Kv=20 * I3, Lp=100 * I3, Lv=20 * I3)  # soft feedback: RK4 stable at dt = 0.03 with Ahat = 2.5 A
ROBOT = jilc.paper_robot()
GOOD = jilc.paper_robot(masses=(0.12, 0.4, 0.28))  # Ahat = 0.8 A: (2.4) gives 0.2
BAD = jilc.paper_robot(masses=(0.375, 1.25, 0.875))  # Ahat = 2.5 A: (2.4) gives 1.5
N, DT_EFF = 10, 0.03
SHORT = dict(T=0.3, dt=0.03)
GP, GD = np.diag([40.0, 30.0, 20.0]), np.diag([4.0, 3.0, 2.0])
BETA, W_Q, W_R, CUTOFF = 50.0, 1.0, 1e-3, 5.0
LAWS = ["model_based", "pd", "gradient", "norm_optimal", "model_based", "model_based"]
ESTIMATES = [GOOD, GOOD, GOOD, GOOD, GOOD, BAD]
CUTOFFS = [None, None, None, None, CUTOFF, None]


@pytest.fixture(scope="module")
def cert():
    return certify(ROBOT, jilc.stack_robots(ESTIMATES), GAINS, law=LAWS, gamma_p=GP, gamma_d=GD, beta=BETA,
                   weight_q=W_Q, weight_r=W_R, q_cutoff=CUTOFFS, disturbance_scale=0.0, iterations=40, **SHORT)


def _fd(fun, u, h=1e-4):
    """d fun / d u (rows and columns over (sample, joint)) by central differences."""
    cols = []
    for k in range(u.size):
        du = np.zeros(u.size)
        du[k] = h
        cols.append((fun(u + du.reshape(u.shape)) - fun(u - du.reshape(u.shape))).ravel() / (2 * h))
    return np.stack(cols, axis=1)


def _trial(estimate, u):
    return nr.trial(ROBOT, estimate, *GAINS, u, dt_eff=DT_EFF, N=N, algorithm="ilc", disturbance_scale=0.0)


def _explicit_M(run, u_star):
    """M of run ``run`` from finite differences of the NumPy reference, on u_0..u_{N-1}."""
    est = ESTIMATES[run]
    law = LAWS[run]
    if law == "model_based":
        M = _fd(lambda u: _trial(est, u).u_next, u_star)
    else:
        Gq = _fd(lambda u: _trial(est, u).q, u_star)
        if law == "pd":
            Gqd = _fd(lambda u: _trial(est, u).qd, u_star)
            M = np.eye(Gq.shape[0]) - np.kron(np.eye(N + 1), GP) @ Gq - np.kron(np.eye(N + 1), GD) @ Gqd
        elif law == "gradient":
            M = np.eye(Gq.shape[0]) - BETA * Gq.T @ Gq
        else:
            S = W_Q * Gq.T @ Gq
            M = np.eye(Gq.shape[0]) - np.linalg.solve(S + W_R * np.eye(len(S)), S)
    if CUTOFFS[run] is not None:  # Q: scipy's filtfilt of each column, per joint along the samples
        b, a = ss.butter(2, CUTOFFS[run], fs=1.0 / DT_EFF)
        cols = M.reshape(N + 1, 3, -1)
        M = ss.filtfilt(b, a, cols, axis=0).reshape(M.shape)
    return M[:-3, :-3]  # u_N acts on no measured sample


@pytest.mark.parametrize("run", range(len(LAWS)))
def test_sigma_is_the_largest_singular_value_of_the_explicit_M(cert, run):
    M = _explicit_M(run, cert.u_star[run])
    assert cert.sigma[run] == pytest.approx(np.linalg.svd(M, compute_uv=False)[0], rel=1e-6)


@pytest.mark.parametrize("run", range(len(LAWS)))
def test_rho_is_the_spectral_radius_of_the_explicit_M(cert, run):
    """Causal laws: M is block lower triangular, rho the largest eigenvalue of its
    diagonal blocks; symmetric M (gradient, norm-optimal): NumPy's eigenvalues; with
    a Q filter, the power iteration's estimate within 2 % of NumPy's eigenvalues."""
    M = _explicit_M(run, cert.u_star[run])
    eig = np.abs(np.linalg.eigvals(M)).max()
    method = cert.rho_method[run]
    if method == "blocks":
        blocks = M.reshape(N, 3, N, 3)
        assert max(np.abs(blocks[j, :, j + 1:]).max() for j in range(N - 1)) < 1e-8  # block lower triangular
        diag = max(np.abs(np.linalg.eigvals(blocks[j, :, j])).max() for j in range(N))
        assert cert.rho[run] == pytest.approx(diag, rel=1e-6)
    elif method == "symmetric":
        np.testing.assert_allclose(M, M.T, atol=1e-6 * np.abs(M).max())
        assert cert.rho[run] == pytest.approx(eig, rel=1e-6)
    else:
        assert method == "power" and cert.rho[run] == pytest.approx(eig, rel=2e-2)


def test_rho_24_is_the_contraction_norm_along_q_d(cert):
    q_d = np.asarray(jilc.desired(np.arange(N + 1) * DT_EFF)[0])
    for run, est in enumerate(ESTIMATES):
        expected = float(np.max(np.asarray(contraction_norm(ROBOT, est, q_d))))
        assert cert.rho_24[run] == pytest.approx(expected, rel=1e-9)
    assert cert.rho_24[0] == pytest.approx(0.2, rel=1e-9) and cert.rho_24[-1] == pytest.approx(1.5, rel=1e-9)


def test_runs_agree_with_the_prediction(cert):
    """Predicted monotone (sigma < 1): ||u_{k+1} - u_k||_2 never grows (the error norm falls
    a hundredfold); predicted divergent (rho > 1): it diverges or its error norm grows tenfold."""
    runs = [0, 5]
    assert cert.sigma[0] < 1 and cert.rho[5] > 1
    states = []
    res = jilc.run_ilc(ROBOT, jilc.stack_robots([ESTIMATES[r] for r in runs]), GAINS, "ilc", max_iterations=10,
                       disturbance_scale=0.0, mu=1e-12, checkpoint=lambda s: states.append(np.array(s["u"])),
                       **SHORT)
    steps = np.array([[np.linalg.norm(b[:N, i] - a[:N, i]) for i in range(2)]
                      for a, b in zip(states[:-1], states[1:])])
    assert np.all(np.diff(steps[:, 0]) <= 1e-12 * steps[0, 0])
    err = res.error_norm_max
    assert err[0, -1] < 1e-2 * err[0, 0]
    finite = err[1][np.isfinite(err[1])]
    assert res.diverged[1] or finite[-1] > 10 * finite[0]


def test_the_transient_growth_table_is_the_committed_measurement():
    """docs/laws.md's transient-growth table is docs/results/transient.json's; plain ILC grew
    >= 10x before it converged, BEA and CO stayed under a fifth of its growth, and the certificate said
    rho < 1 < sigma."""
    import json
    import pathlib

    root = pathlib.Path(__file__).resolve().parents[1]
    record = json.loads((root / "docs" / "results" / "transient.json").read_text())
    text = (root / "docs" / "laws.md").read_text()
    assert record["command"] in text and record["dt"] == pytest.approx(2 * np.pi / 628)
    by = {r["algorithm"]: r for r in record["runs"]}
    for name, label in (("bea", "BEA"), ("co", "CO"), ("ilc", "ilc")):
        r, c = by[name], by[name]["certificate"]
        assert r["growth"] == pytest.approx(max(r["max_error_norm"]) / r["max_error_norm"][0])
        row = (f"| {label} | {r['iterations']} | {r['cut_trials']} | {r['growth']:.2f} | {c['rho']:.3f} | "
               f"{c['sigma']:.2f} | {c['rho_24']:.3f} |")
        assert row in text, row
        assert r["converged"] and not r["diverged"] and c["rho"] < 1 < c["sigma"]
    assert by["ilc"]["growth"] >= 10
    assert by["bea"]["growth"] < by["ilc"]["growth"] / 5 and by["co"]["growth"] < by["ilc"]["growth"] / 5
    assert (root / "docs" / "figures" / "transient_growth.png").is_file()


def test_the_committed_comparisons_certificates_agree_with_its_runs():
    """docs/results/laws.json (docs/laws.md#certificates-against-the-runs), its 30 noise-free
    plain-ILC runs: those predicted monotone (sigma < 1) have a non-increasing error norm; those
    predicted convergent (rho < 1) end below trial 0's; those with rho > 1 are the norm-optimal
    runs of a truncated CG, rho within 1e-3 of 1, and none grew tenfold."""
    import json
    import pathlib

    from jilc.results.laws import agreement

    root = pathlib.Path(__file__).resolve().parents[1]
    rec = json.loads((root / "docs" / "results" / "laws.json").read_text())
    a = agreement(rec)
    assert a["plain"] == 30
    assert a["monotone"] == ["set1/gradient", "set2/gradient", "set3/gradient"] and all(a["monotone_held"])
    assert a["counts"]["convergent"] == 18 and all(a["convergent_below"])
    assert a["divergent"] == ["set1/norm_optimal", "set2/norm_optimal", "set3/norm_optimal"]
    assert 0 < a["divergent_rho_excess"] < 1e-3 and a["divergent_cg_residual"] > 0.1
    assert not any(a["divergent_grew"])
