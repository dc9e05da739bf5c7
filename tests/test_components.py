"""The trial's components: a stop rule written outside the package runs batched beside
BEA; the registry and the per-run selection by hand-checkable cases; the carry's field
table."""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np
import pytest

import jilc
from jilc.engine.carry import Packing
from jilc.engine.components import STOP_RULES, Registry, StopRule, register_stop_rule, select
from jilc.engine.components.stop_rules import argmax

RTOL = 1e-12  # a batch against its runs alone (as tests/test_ilc.py's BATCH_RTOL)
SHORT = dict(dt=2e-2, T=2.0, max_iterations=12, mu=0.02)


@dataclasses.dataclass(frozen=True)
class HalfRadius(StopRule):
    """A toy rule: BEA's hypercylinder at half the run's eps."""

    name: str = "half_radius"

    def check(self, p, obs):
        return obs.norm_e - 0.5 * p.eps >= 0.0, argmax([jnp.abs(e) for e in obs.e])[0]


def _runs(algorithm, eps):
    robot, estimate, kw = jilc.calibrated_model()
    gains = jilc.stack_gains([jilc.paper_gains("set1")] * len(algorithm))
    return jilc.run_ilc(robot, estimate, gains, algorithm, eps=eps, **{**kw, **SHORT})


def _same_run(a, i, b, j):
    """Run i of ``a`` is run j of ``b``: the same records over its own trials (a batch's
    histories are as long as its longest run's)."""
    assert a.iterations[i] == b.iterations[j] and a.converged[i] == b.converged[j]
    assert a.trials[i] == b.trials[j]
    k = int(a.trials[i])
    np.testing.assert_array_equal(a.cut[i][:k], b.cut[j][:k])
    np.testing.assert_array_equal(a.stop_joint[i][:k], b.stop_joint[j][:k])
    np.testing.assert_array_equal(a.stop_time[i][:k], b.stop_time[j][:k])
    np.testing.assert_allclose(a.max_abs_error[i][:k], b.max_abs_error[j][:k], rtol=RTOL)
    np.testing.assert_allclose(a.u[i], b.u[j], rtol=RTOL, atol=RTOL * np.abs(b.u[j]).max())


def test_a_stop_rule_from_outside_the_package_runs_batched_beside_bea():
    eps = 0.5
    batch = _runs(["bea", HalfRadius()], eps)
    assert batch.algorithm == ("bea", "half_radius")
    assert batch.cut[1].sum() > batch.cut[0].sum() > 0  # the toy rule cuts more: its radius is eps / 2
    _same_run(batch, 1, _runs("bea", eps / 2), 0)  # the toy run is a BEA run at eps / 2
    _same_run(batch, 0, _runs("bea", eps), 0)


def test_a_registered_stop_rule_is_named_like_the_built_in_ones():
    rule = register_stop_rule(HalfRadius(), replace=True)
    try:
        assert STOP_RULES.resolve("half_radius") is rule
        res = _runs(["half_radius", "co"], 0.06)
        assert res.algorithm == ("half_radius", "co")
    finally:
        STOP_RULES._kinds.pop("half_radius")
    with pytest.raises(ValueError, match=r"^algorithm: unknown name 'half_radius'; expected one of \['ilc', 'bea', 'co'\]$"):
        _runs(["half_radius"], 0.06)


def test_registry_errors_are_one_line_and_name_the_argument():
    reg = Registry("stop rule", "algorithm")
    reg.register(HalfRadius())
    with pytest.raises(ValueError, match=r"^algorithm: a stop rule named 'half_radius' is registered already$"):
        reg.register(_Other())
    with pytest.raises(ValueError, match=r"^algorithm: a stop rule needs a non-empty str name, got ''$"):
        reg.register(StopRule())
    with pytest.raises(ValueError, match=r"^algorithm: expected a stop rule name or object, got 3$"):
        reg.resolve(3)


@dataclasses.dataclass(frozen=True)
class _Other(StopRule):
    name: str = "half_radius"
    radius: float = 0.25


def test_select_takes_each_runs_kind_and_the_default_for_kinds_without_output():
    code = jnp.array([0, 1, 2, 1, 0])
    a, b, c = (jnp.full((5,), v) for v in (10.0, 20.0, 30.0))
    np.testing.assert_array_equal(select(code, [a, b, c]), [10, 20, 30, 20, 10])
    np.testing.assert_array_equal(select(code, [None, b, c], default=lambda: jnp.zeros(5)), [0, 20, 30, 20, 0])
    np.testing.assert_array_equal(select(code, [None, b, c]), [30, 20, 30, 20, 30])  # no default: the last kind's
    assert select(code, [None, None]) is None


class _Swapped(NamedTuple):
    n: jnp.ndarray
    x: tuple
    flag: jnp.ndarray


def test_the_field_table_packs_by_dtype_in_tree_order_and_round_trips():
    c = _Swapped(n=jnp.array([1, 2], jnp.int32), x=(jnp.array([0.5, 1.5]), jnp.array([2.5, 3.5])),
                 flag=jnp.array([7, 8], jnp.int32))
    table = Packing.of(c)
    assert table.rows == ((1, 0), (0, 0), (0, 1), (1, 1))
    floats, ints = table.pack(c)
    np.testing.assert_array_equal(floats, [[0.5, 1.5], [2.5, 3.5]])
    np.testing.assert_array_equal(ints, [[1, 2], [7, 8]])
    back = table.unpack((floats, ints))
    for got, want in zip(jnp.asarray(back.x), jnp.asarray(c.x)):
        np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(back.n, c.n)
    np.testing.assert_array_equal(back.flag, c.flag)


def test_the_how_to_of_docs_components_runs():
    """The stop-rule example of docs/components.md runs as written."""
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "docs" / "components.md").read_text()
    block = text.split("```python\n", 1)[1].split("```", 1)[0]
    scope: dict = {}
    try:
        exec(compile(block, "docs/components.md", "exec"), scope)
        res = scope["res"]
        assert res.algorithm == ("bea", "half_radius") and res.converged.all()
        assert STOP_RULES.resolve("half_radius") == scope["HalfRadius"]()
    finally:
        STOP_RULES._kinds.pop("half_radius", None)
