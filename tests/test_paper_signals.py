"""The paper's reference (3.3) and disturbance (3.7) as jilc computes them
(jilc.model.paper_signals), against NumPy's sin and cos."""

import jax
import numpy as np


def test_the_papers_signals_match_numpys_sin_and_cos():
    from jilc.model.paper_signals import desired, disturbance

    t = np.linspace(0.0, 2.0 * np.pi, 100_001)
    q, qd, qdd = (np.asarray(x) for x in jax.jit(desired)(t))
    np.testing.assert_allclose(q, np.stack([4 * np.sin(t), 2 * np.cos(t), 0.8 * np.cos(2 * t)], -1), rtol=0, atol=2e-15)
    np.testing.assert_allclose(qd, np.stack([4 * np.cos(t), -2 * np.sin(t), -1.6 * np.sin(2 * t)], -1), rtol=0, atol=2e-15)
    np.testing.assert_allclose(qdd, np.stack([-4 * np.sin(t), -2 * np.cos(t), -3.2 * np.cos(2 * t)], -1), rtol=0,
                               atol=2e-15)
    eta = np.asarray(jax.jit(disturbance)(t))
    np.testing.assert_allclose(eta[:, 2], 0.5 * (1 - np.cos(2 * t)), rtol=0, atol=4.5e-16)
