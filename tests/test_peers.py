"""The bench's peers (jilc.bench.peers) against the per-run NumPy reference (jilc.bench.numpy_ref).

Both peers write the paper arm's dynamics in closed form and loop over time their own
way; numpy_ref builds A(q) from the link Jacobians and n(q, q') by Newton-Euler, one
run at a time. Two ILC iterations from u_0 = 0 on a short horizon must give the same
u_2, j*, stop joints and error maxima.
"""

import subprocess
import sys

import numpy as np
import pytest

import jilc
from jilc.bench import numpy_ref as nr
from jilc.bench.peers import arm_constants, numba_loop, numpy_batch, problem

pytestmark = pytest.mark.perf  # the bench's peers

# Relative tolerance on u_{k+1} (to its largest entry) and on the error maxima. The
# peers and numpy_ref differ only in rounding: closed form against Jacobians and
# Newton-Euler, 2 (v2 + v3) against 2 v2 + 2 v3, and the Numba peer's fast-math
# reassociation and contraction (no NaN/inf assumptions), each ~1e-16 per operation;
# measured ~1e-14 after two iterations of 50 samples. 1e-10 leaves room for that and
# for nothing else: a wrong term of the dynamics moves u by far more.
TOL = 1e-10
T, DT = 0.5, 0.01  # 50 samples
ITERATIONS = 2

PEERS = {
    "numpy_batch": numpy_batch.iteration,
    "numba": pytest.param(numba_loop.iteration,
                          marks=pytest.mark.skipif(not numba_loop.AVAILABLE, reason="numba is not installed")),
}


def paper_case():
    """BEA and CO of the three gain sets, plain ILC, a BEA run cut by a tight eps and a
    CO run cut by a tight box; the first-guess model, the disturbance on the torque."""
    names = ["set1", "set2", "set3"] * 2 + ["set1", "set2", "set3"]
    algos = ["bea"] * 3 + ["co"] * 3 + ["bea", "co", "ilc"]
    eps = np.full(len(algos), 0.3)
    eps[6] = 2e-4  # cut at sample 1
    q_max = np.tile(np.array([4.0, 2.0, 0.8]) + 0.3, (len(algos), 1))
    q_max[7, 0] = 0.5  # q_1 = 4 sin t leaves the box near t = 0.125
    gains = jilc.stack_gains([jilc.paper_gains(n) for n in names])
    return dict(robot=jilc.paper_robot(), estimate=jilc.paper_estimate(), gains=gains, algorithms=algos,
                eps=eps, bounds=(-q_max, q_max), disturbance_scale=1.0, placement="torque")


def calibrated_case():
    """The calibrated model (per-link estimate errors of mass, COM and inertia; the
    disturbance as an acceleration) with one full, non-diagonal gain set."""
    robot, estimate, kw = jilc.calibrated_model()
    full = jilc.paper_gains("set3")
    off = np.array([[0.0, 5.0, -3.0], [2.0, 0.0, 4.0], [-1.0, 6.0, 0.0]])
    full = jilc.Gains(*(np.asarray(g) + s * off for g, s in zip(full, (1.0, 0.5, 0.8, 0.2))))
    gains = jilc.stack_gains([full, full, jilc.paper_gains("set1"), jilc.paper_gains("set2")])
    q_max = np.array([4.0, 2.0, 0.8]) + kw["co_margin"]
    return dict(robot=robot, estimate=estimate, gains=gains, algorithms=["bea", "co", "co", "bea"],
                eps=np.array([0.3, 0.3, 0.3, 0.05]), bounds=(-q_max, q_max),
                disturbance_scale=kw["disturbance_scale"], placement=kw["disturbance_placement"])


def reference_iterations(case, pr):
    """numpy_ref.trial run by run, u_{k+1} fed back: the last trial of each run."""
    g = case["gains"]
    last = []
    for b, algo in enumerate(case["algorithms"]):
        u = np.zeros((pr.N + 1, 3))
        for _ in range(ITERATIONS):
            res = nr.trial(case["robot"], case["estimate"], g.Kp[b], g.Kv[b], g.Lp[b], g.Lv[b], u,
                           dt_eff=pr.dt_eff, N=pr.N, substeps=pr.substeps, algorithm=algo, eps=pr.eps[b],
                           q_max=pr.q_max[b], q_min=pr.q_min[b], disturbance_scale=case["disturbance_scale"],
                           divergence_guard=1e4, placement=case["placement"])
            u = res.u_next
        last.append(res)
    return last


@pytest.mark.parametrize("peer", PEERS.values(), ids=PEERS.keys())
@pytest.mark.parametrize("make_case, substeps", [(paper_case, 1), (paper_case, 2), (calibrated_case, 1)],
                         ids=["paper", "paper-substeps2", "calibrated-fullgains"])
def test_peer_matches_numpy_ref(peer, make_case, substeps):
    case = make_case()
    pr = problem(case["robot"], case["estimate"], case["gains"], case["algorithms"], dt=DT, T=T,
                 substeps=substeps, eps=case["eps"], bounds=case["bounds"],
                 disturbance_scale=case["disturbance_scale"], placement=case["placement"])
    u = np.zeros((pr.B, pr.N + 1, 3))
    for _ in range(ITERATIONS):
        out = peer(pr, u)
        u = out.u_next
    refs = reference_iterations(case, pr)
    j_ref = np.array([r.j_star for r in refs])
    if make_case is paper_case:  # the case exercises both cuts and full trials
        assert j_ref[6] == 1 and 1 < j_ref[7] < pr.N + 1 and np.all(j_ref[:6] == pr.N + 1)
    np.testing.assert_array_equal(out.j_star, j_ref)
    np.testing.assert_array_equal(out.stop_joint, [r.stop_joint for r in refs])
    assert not out.diverged.any() and not any(r.diverged for r in refs)
    for b, r in enumerate(refs):
        scale = np.abs(r.u_next).max()
        assert np.abs(out.u_next[b] - r.u_next).max() <= TOL * scale, b
        np.testing.assert_allclose(out.max_abs_error[b], r.max_abs_error, rtol=TOL, atol=0)
        np.testing.assert_allclose(out.error_norm_max[b], r.error_norm_max, rtol=TOL, atol=0)


def test_peers_refuse_another_structure():
    robot = jilc.paper_robot()
    with pytest.raises(ValueError, match=r"^robot\.axes: the closed form needs the paper arm's axes"):
        arm_constants(robot._replace(axes=np.array([[0.0, 0, 1], [0, 1, 0], [0, 1, 0]])))
    coms = np.array(robot.coms)
    coms[2, 0] = 0.01
    with pytest.raises(ValueError, match=r"^estimate\.coms\[1:3, 0\]: .* got \[0\.0, 0\.01\]"):
        arm_constants(robot._replace(coms=coms), "estimate")
    with pytest.raises(ValueError, match=r"^robot\.masses: the peers take one 3-joint robot"):
        arm_constants(jilc.stack_robots([robot, robot]))
    with pytest.raises(ValueError, match=r"^disturbance_placement: .* got 'output'"):
        problem(robot, robot, jilc.paper_gains("set1"), ["bea"], placement="output")


@pytest.mark.slow
def test_without_numba():
    """Without numba, jilc.bench.peers imports, the Numba peer says how to install it, and
    the bench reports it unavailable."""
    code = (
        "import sys; sys.modules['numba'] = None\n"
        "import numpy as np\n"
        "from jilc.bench import throughput as bench\n"
        "from jilc.bench.peers import numba_loop, numpy_batch, problem\n"
        "import jilc\n"
        "assert not numba_loop.AVAILABLE and numba_loop.threads() == 0\n"
        "pr = problem(jilc.paper_robot(), jilc.paper_estimate(), jilc.paper_gains('set1'), ['ilc'], dt=0.01, T=0.03)\n"
        "assert numpy_batch.iteration(pr, np.zeros((1, 4, 3))).j_star[0] == 4\n"
        "try:\n"
        "    numba_loop.iteration(pr, np.zeros((1, 4, 3)))\n"
        "except ImportError as e:\n"
        "    print(e)\n"
        "print(bench.peer_settings()['numba'])\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.splitlines() == ["the Numba peer needs numba: pip install -e '.[bench]'",
                                        "{'available': False, 'install': \"pip install -e '.[bench]'\"}"]
