"""The sample's named steps reach the compiled program: every kernel of the batched
iteration's sample is attributed to one of jilc.engine.trial.SAMPLE_STEPS by its
op_name metadata (what python -m jilc.bench.kernel_profile reports per step)."""

import collections

import jax
import jax.numpy as jnp

import jilc
from jilc.bench.kernel_profile import hlo_steps, step_times
from jilc.engine.batch import prepare
from jilc.engine.iteration import batched_iteration
from jilc.engine.trial import SAMPLE_STEPS


def test_hlo_steps_reads_the_named_scope_of_each_instruction():
    text = "\n".join([
        '  %fusion.3 = f64[8]{0} fusion(%p), kind=kLoop, calls=%f3, metadata={op_name="jit(_iteration)/while/body/closed_loop/mul"}',
        '  ROOT %x.1 = f64[8]{0} add(%a, %b), metadata={op_name="jit(f)/while/body/stop_rule/ge" source_file="t.py"}',
        '  %y = f64[8]{0} add(%a, %b), metadata={op_name="jit(f)/transpose"}',
    ])
    assert hlo_steps(text, SAMPLE_STEPS) == {"fusion.3": "closed_loop", "x.1": "stop_rule", "y": "other"}
    rows = [dict(step="closed_loop", us_per_step=1.5), dict(step="closed_loop", us_per_step=0.5),
            dict(us_per_step=2.0)]
    assert step_times(rows) == {"closed_loop": 2.0, "other": 2.0}


def test_every_named_step_of_the_sample_is_in_the_compiled_iteration():
    with jax.enable_x64(True):
        b = prepare(jilc.paper_robot(), jilc.paper_estimate(), jilc.stack_gains([jilc.paper_gains("set1")] * 8),
                    ["bea", "co"] * 4, dt=1e-2)
        u = tuple(jnp.zeros((b.st.samples, 8)) for _ in range(3))
        text = batched_iteration.lower(b.st, b.p, u, jnp.ones((8,), bool), False).compile().as_text()
    found = collections.Counter(hlo_steps(text, SAMPLE_STEPS).values())
    assert set(SAMPLE_STEPS) <= set(found), found
