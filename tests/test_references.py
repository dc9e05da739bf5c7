"""References and disturbances from config (jilc.model.references): the sines and the
minimum-jerk spline against closed forms, SciPy's quintic interpolating spline and
forward-mode derivatives; a CSV of waypoints; the config keys and their one-line errors;
the engine on these signals against the NumPy reference, from q(0) = q_d(0), q'(0) = q_d'(0)."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jilc
from jilc.bench import numpy_ref as nr
from jilc.app import ConfigError, build_experiment
from jilc.engine.iteration import compile_count
from jilc.model.paper_signals import desired
from jilc.model.references import (PAPER_ETA3_SINES, PAPER_SINES, PAPER_WAYPOINTS, Sines, SinesDisturbance,
                                   Waypoints, load_waypoints_csv, sines, waypoints)

from .test_app import _compose

EXACT = 1e-12  # a closed form evaluated two ways (rounding only)
DERIV = 1e-9  # forward mode vs the analytic derivative (relative to the signal's scale)
SPLINE = 1e-9  # two spline constructions (relative to the waypoints' scale)
REF_RTOL = 1e-9  # the JAX engine vs the NumPy reference (as tests/test_ilc.py)

T_GRID = np.linspace(0.0, 2.0 * math.pi, 401)
SPLINE_CASE = dict(times=(0.0, 0.7, 1.5, 2.0, 3.2), positions=((0.0, 1.0), (0.5, -0.3), (-0.2, 0.4),
                                                               (1.1, 0.0), (0.3, 0.9)))


def _jnp(f, t):
    with jax.enable_x64(True):
        return [np.asarray(x) for x in jax.jit(f)(jnp.asarray(t))]


def _jet(f, t):
    """(f, f', f'') of the first output of ``f`` by forward mode, at each time of ``t``."""
    with jax.enable_x64(True):
        g = lambda s: f(s)[0]
        jet = jax.jit(lambda s: (jax.vmap(jax.jacfwd(g))(s), jax.vmap(jax.jacfwd(jax.jacfwd(g)))(s)))
        return tuple(np.asarray(x) for x in jet(jnp.asarray(t)))


# --- sines -----------------------------------------------------------------------------------


def test_paper_sines_are_the_papers_reference_on_numpy_and_jax():
    ref = sines(**PAPER_SINES)
    for got in (ref(T_GRID), _jnp(ref, T_GRID)):
        for a, b in zip(got, desired(T_GRID)):
            np.testing.assert_allclose(a, np.asarray(b), rtol=0, atol=EXACT * 4)
    assert ref == sines(**PAPER_SINES) and hash(ref) == hash(sines(**PAPER_SINES))  # a static of the engine
    assert ref != sines(**{**PAPER_SINES, "offsets": 0.1})


def test_sines_derivatives_are_forward_mode():
    ref = sines([[0.5, 0.2], [0.3, 0.1]], [[1.0, 3.0], [2.0, 5.0]], [[0.1, 0.2], [0.3, -0.4]], [0.2, -1.0])
    d1, d2 = _jet(ref, T_GRID)
    _, qd, qdd = ref(T_GRID)
    np.testing.assert_allclose(qd, d1, rtol=0, atol=DERIV * 10)
    np.testing.assert_allclose(qdd, d2, rtol=0, atol=DERIV * 100)


def test_sines_disturbance_is_eta3_of_the_paper_on_every_joint():
    eta = sines(**PAPER_ETA3_SINES, n=4, disturbance=True)
    assert isinstance(eta, SinesDisturbance) and eta.n == 4
    value = eta(T_GRID)
    assert value.shape == (T_GRID.size, 4)
    paper_eta3 = np.asarray(jilc.disturbance(T_GRID))[:, 2]
    for i in range(4):
        np.testing.assert_allclose(value[:, i], paper_eta3, rtol=0, atol=EXACT)
    # its derivatives (an output disturbance needs them) against the NumPy reference's by hand
    _, d1, d2 = eta.derivatives(T_GRID)
    _, r1, r2 = nr.disturbance_derivatives(T_GRID)
    np.testing.assert_allclose(d1[:, 0], r1[:, 2], rtol=0, atol=EXACT)
    np.testing.assert_allclose(d2[:, 0], r2[:, 2], rtol=0, atol=EXACT)


@pytest.mark.parametrize("kwargs,message", [
    (dict(amplitudes=[1.0, 2.0], frequencies=1.0, n=3), "amplitudes: expected a number, a list of 3"),
    (dict(amplitudes=[[1.0, 2.0]] * 3, frequencies=[1.0, 2.0, 3.0]), "frequencies: expected a number or"),
    (dict(amplitudes=[1.0] * 3, frequencies=1.0, offsets=[0.0, 1.0]), "offsets: expected a number or a list of 3"),
    (dict(amplitudes=[1.0, math.nan], frequencies=1.0), "amplitudes: must be finite"),
])
def test_sines_refuse_bad_shapes(kwargs, message):
    with pytest.raises(ValueError, match=message):
        sines(**kwargs)


# --- the minimum-jerk spline -------------------------------------------------------------------


def test_one_segment_is_the_minimum_jerk_profile():
    """Two waypoints: q0 + (q1 - q0)(10 s^3 - 15 s^4 + 6 s^5), s = t / T (Flash and Hogan)."""
    T, q0, q1 = 2.0, np.array([0.2, -1.0]), np.array([1.2, 0.5])
    ref = waypoints([0.0, T], [q0, q1])
    t = np.linspace(0.0, T, 101)
    s = (t / T)[:, None]
    q = q0 + (q1 - q0) * (10 * s**3 - 15 * s**4 + 6 * s**5)
    qd = (q1 - q0) * (30 * s**2 - 60 * s**3 + 30 * s**4) / T
    qdd = (q1 - q0) * (60 * s - 180 * s**2 + 120 * s**3) / T**2
    for a, b in zip(ref(t), (q, qd, qdd)):
        np.testing.assert_allclose(a, b, rtol=0, atol=EXACT * 10)


def test_spline_is_scipys_quintic_interpolant_at_rest_at_both_ends():
    """The C4 quintic through the waypoints with q' = q'' = 0 at both ends is unique;
    SciPy builds it as a B-spline (knots at the waypoints)."""
    from scipy.interpolate import make_interp_spline

    t_k, y = np.asarray(SPLINE_CASE["times"]), np.asarray(SPLINE_CASE["positions"])
    rest = [(1, np.zeros(2)), (2, np.zeros(2))]
    spl = make_interp_spline(t_k, y, k=5, bc_type=(rest, rest))
    ref = waypoints(**SPLINE_CASE)
    t = np.linspace(0.0, t_k[-1], 777)
    for order, got in enumerate(ref(t)):
        np.testing.assert_allclose(got, spl(t, order), rtol=0, atol=SPLINE * 10**order)
    np.testing.assert_allclose(ref(t_k)[0], y, rtol=0, atol=EXACT)  # through every waypoint


def test_spline_is_c4_and_holds_after_its_last_waypoint():
    ref = waypoints(**SPLINE_CASE)
    C = np.asarray(ref.coefficients)  # (k-1, 6, n)
    h = np.diff(ref.times)
    for s in range(len(h)):  # derivative r at the segment's end == at the next one's start
        for r in range(5):
            end = sum(math.perm(p, r) * C[s, p] * h[s] ** (p - r) for p in range(r, 6))
            if s + 1 < len(h):
                np.testing.assert_allclose(end, math.factorial(r) * C[s + 1, r], rtol=0, atol=SPLINE * 10**r)
    q, qd, qdd = ref(np.array([0.0, 3.2, 4.0, 10.0]))
    np.testing.assert_array_equal(q[2], q[3])  # held after t = 3.2
    np.testing.assert_allclose(q[1], SPLINE_CASE["positions"][-1], rtol=0, atol=EXACT)
    np.testing.assert_allclose(qd, 0.0, rtol=0, atol=EXACT * 100)  # at rest at both ends and after
    np.testing.assert_allclose(qdd, 0.0, rtol=0, atol=EXACT * 100)


def test_spline_derivatives_are_forward_mode_and_jax_matches_numpy():
    ref = waypoints(**PAPER_WAYPOINTS)
    t = np.linspace(0.01, 6.27, 211)
    d1, d2 = _jet(ref, t)
    q, qd, qdd = ref(t)
    np.testing.assert_allclose(qd, d1, rtol=0, atol=DERIV * 10)
    np.testing.assert_allclose(qdd, d2, rtol=0, atol=DERIV * 100)
    for a, b in zip(_jnp(ref, t), (q, qd, qdd)):
        np.testing.assert_allclose(a, b, rtol=0, atol=EXACT * 100)
    # the default waypoints are q_d of (3.3) at their times
    np.testing.assert_allclose(PAPER_WAYPOINTS["positions"], np.asarray(desired(np.asarray(PAPER_WAYPOINTS["times"]))[0]),
                               rtol=0, atol=EXACT)


@pytest.mark.parametrize("times,positions,message", [
    ([0.0, 1.0, 1.0], [[0.0]] * 3, "times: must increase strictly, got 1.0 then 1.0"),
    ([0.5, 1.0], [[0.0], [1.0]], "times: must start at 0"),
    ([0.0], [[0.0]], "times: expected a list of k >= 2"),
    ([0.0, 1.0], [[0.0, 1.0]], "positions: expected 2 rows"),
])
def test_waypoints_refuse_bad_times(times, positions, message):
    with pytest.raises(ValueError, match=message):
        waypoints(times, positions)


def test_csv_of_waypoints_with_a_header(tmp_path):
    path = tmp_path / "wp.csv"
    rows = np.column_stack([SPLINE_CASE["times"], SPLINE_CASE["positions"]])
    path.write_text("t,q1,q2\n" + "\n".join(",".join(repr(float(x)) for x in r) for r in rows) + "\n")
    times, positions = load_waypoints_csv(path, n=2)
    np.testing.assert_array_equal(times, SPLINE_CASE["times"])
    np.testing.assert_array_equal(positions, SPLINE_CASE["positions"])
    assert waypoints(times, positions) == waypoints(**SPLINE_CASE)


# --- the config: groups, keys and one-line errors ---------------------------------------------


def test_reference_and_disturbance_groups_build_their_signals(tmp_path):
    paper = build_experiment(_compose())
    assert paper.kwargs["reference"] is desired and paper.kwargs["disturbance"] is jilc.disturbance
    exp = build_experiment(_compose(["reference=sines", "disturbance=sines"]))
    assert exp.kwargs["reference"] == sines(**PAPER_SINES)
    assert exp.kwargs["disturbance"] == sines(**PAPER_ETA3_SINES, n=3, disturbance=True)
    assert build_experiment(_compose(["reference=waypoints"])).kwargs["reference"] == waypoints(**PAPER_WAYPOINTS)
    path = tmp_path / "wp.csv"
    path.write_text("0,0,0,0\n1,0.5,0.2,-0.1\n2,0,0,0\n")
    exp = build_experiment(_compose(["reference=waypoints", f"reference.csv={path}", "sim.T=3.0"]))
    assert exp.kwargs["reference"] == waypoints([0, 1, 2], [[0, 0, 0], [0.5, 0.2, -0.1], [0, 0, 0]])
    assert exp.kwargs["T"] == 3.0
    # the default CO box follows the reference: max_t |q_d,i| + co_margin
    exp = build_experiment(_compose(["reference=sines", "reference.amplitudes=[0.5,0.4,0.3]",
                                     "reference.frequencies=1.0", "reference.phases=0.0", "ilc.co_margin=0.1"]))
    lo, hi = jilc.default_bounds(0.1, reference=exp.kwargs["reference"])
    np.testing.assert_allclose(hi, [0.6, 0.5, 0.4], rtol=0, atol=1e-8)


@pytest.mark.parametrize("overrides,message", [
    (["reference=sines", "reference.amplitudes=[[1,2],[3,4]]"],
     "reference.amplitudes: expected a number, a list of 3 or 3 lists of m"),
    (["reference=sines", "reference.phases=[0,1]"], "reference.phases: expected a number or the shape of amplitudes"),
    (["reference=waypoints", "reference.times=[0,2,1,3,4]"], "reference.times: must increase strictly, got 2.0 then 1.0"),
    (["reference=waypoints", "reference.csv=no/such.csv"], "reference.csv: no such file 'no/such.csv'"),
    (["reference=waypoints", "reference.times=[0,1,2,3,9]"], "reference.times: the last waypoint, at 9, is past"),
    (["reference.kind=spline"], "reference.kind: unknown option 'spline'"),
    (["disturbance=sines", "disturbance.offsets=[1,2]"], "disturbance.offsets: expected a number or a list of 3"),
    (["ilc.co_box=urdf"], "ilc.co_box: unknown option 'urdf'"),
])
def test_bad_reference_values_are_one_line_errors_naming_the_key(overrides, message):
    with pytest.raises(ConfigError, match="^" + message.replace("[", r"\[").replace("(", r"\(")):
        build_experiment(_compose(overrides))


def test_csv_with_the_wrong_column_count_names_the_key(tmp_path):
    path = tmp_path / "wp.csv"
    path.write_text("t,q1,q2\n0,0,0\n1,1,1\n")
    with pytest.raises(ConfigError, match=r"^reference.csv: expected 4 columns \(t, q1..q3\), got 3 in row 1"):
        build_experiment(_compose(["reference=waypoints", f"reference.csv={path}"]))


# --- the engine on these signals -----------------------------------------------------------------

ROBOT, ESTIMATE = jilc.paper_robot(), jilc.paper_estimate()
SET1 = jilc.paper_gains("set1")
DT = 2e-2


@pytest.mark.slow
def test_waypoints_and_sines_disturbance_match_the_numpy_reference_from_the_reset_state():
    """The engine on the paper arm with the spline and a sines torque disturbance: trials
    start at q_d(0), q_d'(0) and match the NumPy reference's trials on the same signals;
    equal signals built again compile nothing."""
    times, positions = [0.0, 1.0, 2.5, 3.0], [[0.3, 1.0, -0.5], [1.0, 0.5, 0.0], [-0.5, 1.5, 0.4], [0.3, 1.0, -0.5]]
    ref = waypoints(times, positions)
    eta = sines([[0.5, 0.2], [1.0, 0.0], [0.3, 0.1]], [[2.0, 5.0], [1.0, 1.0], [3.0, 7.0]], 0.2, [0.1, 0.0, -0.2],
                disturbance=True)
    peak = np.abs(ref(np.linspace(0.0, 3.0, 3001))[0]).max(axis=0)
    box = (-peak - 0.01, peak + 0.01)
    kw = dict(dt=DT, T=3.0, max_iterations=3, mu=1e-12, eps=0.02)
    res = jilc.run_ilc(ROBOT, ESTIMATE, SET1, ["bea", "co", "ilc"], reference=ref, disturbance=eta, bounds=box,
                       save_trajectories=1, **kw)
    count = compile_count()
    again = jilc.run_ilc(ROBOT, ESTIMATE, SET1, ["bea", "co", "ilc"], reference=waypoints(times, positions),
                       disturbance=sines(eta.amplitudes, eta.frequencies, eta.phases, eta.offsets,
                                                        disturbance=True), bounds=box, save_trajectories=1, **kw)
    assert compile_count() == count
    np.testing.assert_allclose(again.max_abs_error, res.max_abs_error, rtol=1e-12)
    q0, qd0, _ = ref(np.float64(0.0))
    np.testing.assert_allclose(res.traj[:, :, 0], np.broadcast_to(q0, res.traj[:, :, 0].shape), rtol=0, atol=EXACT)
    assert np.all(qd0 == 0.0)
    for b, algorithm in enumerate(["bea", "co", "ilc"]):
        out = nr.run(ROBOT, ESTIMATE, *SET1, algorithm=algorithm, reference=ref, disturbance=eta,
                     q_min=box[0], q_max=box[1], divergence_guard=1e4, **kw)
        np.testing.assert_array_equal(res.cut[b], out["cut"])
        np.testing.assert_allclose(res.max_abs_error[b], out["max_abs_error"], rtol=REF_RTOL)
    assert res.cut[0].any() and res.cut[1].any() and not res.cut[2].any()  # the comparison sees the cuts


def test_numpy_reference_needs_a_box_with_a_reference_of_its_own():
    with pytest.raises(ValueError, match="q_max, q_min"):
        nr.run(ROBOT, ESTIMATE, *SET1, algorithm="co", reference=waypoints(**PAPER_WAYPOINTS))
    assert isinstance(waypoints(**PAPER_WAYPOINTS), Waypoints) and isinstance(sines(**PAPER_SINES), Sines)
