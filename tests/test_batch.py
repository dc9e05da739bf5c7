"""The batch's setup (jilc.engine.batch): bad arguments of run_ilc get one-line errors
naming them, and the default CO box of docs/model.md section 2 comes from the paper's
reference or from the reference a run tracks, evaluated as one compiled program."""

import jax.numpy as jnp
import numpy as np
import pytest

import jilc
from jilc.engine.batch import prepare
from tests.test_ilc import SET1, _single


@pytest.mark.parametrize("kwargs,key", [
    (dict(eps=0.0), "eps"), (dict(mu=-1.0), "mu"), (dict(eps=np.nan), "eps"),
    (dict(gains=jilc.Gains(-SET1.Kp, *SET1[1:])), "gains.Kp"),
    (dict(gains=jilc.Gains(*SET1[:3], np.full((3, 3), np.inf))), "gains.Lv"),
    (dict(bounds=(np.ones(3), np.zeros(3))), "bounds"), (dict(dt=-1e-3), "dt"),
    (dict(bounds=(-np.ones(3), np.ones(3)), algorithm="co"), r"bounds: q_d\(0\)"),
    (dict(substeps=0), "substeps"), (dict(max_iterations=0), "max_iterations"),
    (dict(disturbance_scale=np.inf), "disturbance_scale"),
])
def test_bad_arguments_raise_one_line_errors_naming_the_argument(kwargs, key):
    kwargs = dict(kwargs)
    gains = kwargs.pop("gains", SET1)
    algorithm = kwargs.pop("algorithm", "bea")
    with pytest.raises(ValueError, match=key) as info:
        _single(algorithm, gains=gains, **kwargs)
    assert "\n" not in str(info.value)


def test_default_bounds_match_spec():
    q_min, q_max = jilc.default_bounds(0.3)
    np.testing.assert_allclose(q_max, [4.3, 2.3, 1.1], atol=1e-9)
    np.testing.assert_allclose(q_min, -q_max)
    # per run (B,) eps -> (B, n) boxes, the same as one call per run
    eps = np.array([0.3, 0.1, 1.0])
    q_min_b, q_max_b = jilc.default_bounds(eps)
    assert q_max_b.shape == (3, 3)
    for b, e in enumerate(eps):
        np.testing.assert_array_equal(q_max_b[b], jilc.default_bounds(e)[1])


def test_default_box_follows_the_runs_reference():
    """docs/model.md section 2: Q_max = max_t |q_d(t)| + eps of the reference the run tracks."""
    def slow(t):
        t = jnp.asarray(t)[..., None]
        amp = jnp.array([1.0, 0.5, 0.25])
        return amp * jnp.sin(t), amp * jnp.cos(t), -amp * jnp.sin(t)

    batch = prepare(jilc.paper_robot(), jilc.paper_estimate(), SET1, ["co", "co"], dt=0.01,
                        eps=np.array([0.3, 0.2]), reference=slow)
    np.testing.assert_allclose(batch.q_max, [[1.3, 0.8, 0.55], [1.2, 0.7, 0.45]], atol=1e-9)
    np.testing.assert_allclose(batch.q_min, -batch.q_max)


def test_the_default_box_evaluates_the_reference_as_one_program(caplog):
    """prepare's default CO box evaluates q_d on 100,001 points in one compiled program,
    not one per jnp call of the reference (that took 0.9 s of every run)."""
    import logging

    import jax

    from jilc.engine.batch import default_bounds

    reference = lambda t: jilc.model.paper_signals.desired(t)  # noqa: E731 (a function no test has compiled)
    with caplog.at_level(logging.DEBUG, logger="jax"), jax.log_compiles(True):
        q_min, q_max = default_bounds(0.3, reference=reference)
    compiles = [r for r in caplog.records if "Finished XLA compilation" in r.getMessage()]
    assert len(compiles) == 1, [r.getMessage() for r in compiles]
    np.testing.assert_allclose(q_max, np.array([4.0, 2.0, 0.8]) + 0.3, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(q_min, -q_max)
