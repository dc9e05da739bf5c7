"""The trial's structure (jilc.engine.trial): chunked early termination and the
multi-output fusion tie change how the trial runs, not what it computes."""

import numpy as np
import pytest

from jilc.engine.batch import pad_samples
from jilc.engine.iteration import batched_iteration as _iteration
from tests.test_ilc import N, _params_and_static


def _iteration_outputs(st, p, u):
    import jax.numpy as jnp

    u_t = pad_samples(st, [np.repeat(u[:, i:i + 1], len(p.mu), axis=1) for i in range(3)])
    u_next, stats, goal, q = _iteration(st, p, u_t, jnp.ones(p.mu.shape, bool), False, record=True)
    cut = st.N + 1
    return dict(u_next=np.stack([np.asarray(x)[:cut] for x in u_next]),
                q=np.stack([np.asarray(x)[:cut] for x in q]),
                **{f: np.asarray(getattr(stats, f)) for f in stats._fields
                   if getattr(stats, f) is not None})  # cg_residual: None without a trial-level law


@pytest.mark.slow
def test_early_termination_by_chunks_equals_the_full_scan():
    """A batch whose every trial is cut early stops at the first chunk with no run
    alive; u_{k+1}, the recorded positions and the statistics equal a one-chunk scan
    of all N + 1 samples."""
    import dataclasses

    p, st = _params_and_static(["bea", "co", "bea"], eps=0.05)
    u = np.zeros((N + 1, 3))
    u[200, 2] = 1e3  # the CO run is pushed out of its box at sample 201
    full = _iteration_outputs(dataclasses.replace(st, chunk=N + 1), p, u)
    assert np.all(full["j_star"] <= 201), full["j_star"]  # every run stops early
    for chunk in (16, 37, st.chunk):
        short = _iteration_outputs(dataclasses.replace(st, chunk=chunk), p, u)
        for key in full:
            np.testing.assert_array_equal(short[key], full[key], err_msg=f"chunk={chunk}: {key}")


@pytest.mark.slow
def test_multi_output_fusion_tie_is_an_identity():
    """The variadic-reduce tie changes how XLA fuses the trial, not what it computes."""
    import dataclasses

    p, st = _params_and_static(["bea", "co", "ilc"])
    u = np.random.default_rng(3).normal(size=(N + 1, 3))
    tied = _iteration_outputs(st, p, u)
    plain = _iteration_outputs(dataclasses.replace(st, tie=False), p, u)
    for key in tied:
        np.testing.assert_allclose(tied[key], plain[key], rtol=1e-12, atol=1e-12 * np.abs(plain[key]).max(),
                                   err_msg=key)
    assert st.tie
