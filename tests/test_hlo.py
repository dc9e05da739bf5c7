"""The compiled iteration's shape: kernels per sample in the optimized HLO (README,
"Where the time goes"). A change that adds a kernel to the hot loop fails here."""

import re

import jax.numpy as jnp
import numpy as np
import pytest

import jilc
from jilc.engine.batch import prepare
from jilc.engine import planner
from jilc.engine.iteration import batched_iteration
from jilc.engine.parallel import DeviceLayout, device_share
from jilc.engine.pipeline import pipelined_iterations

pytestmark = pytest.mark.perf

# Ops of an HLO computation that are not kernels (no work of their own at run time).
NOT_KERNELS = {"parameter", "get-tuple-element", "tuple", "constant", "bitcast"}


def _computations(text: str) -> dict:
    out, name = {}, None
    for line in text.splitlines():
        m = re.match(r"^(?:ENTRY )?%?([\w.\-]+) .*\{$", line)
        if m:
            name = m.group(1)
            out[name] = []
        elif line.startswith("}"):
            name = None
        elif name:
            out[name].append(line)
    return out


def _reaches_while(comps: dict, name: str, seen=None) -> bool:
    """The computation runs a loop, itself or through the computations it calls (a loop
    that XLA compiles into one kernel is a call of a computation holding the loop)."""
    seen = set() if seen is None else seen
    seen.add(name)
    for line in comps[name]:
        if " while(" in line:
            return True
        for callee in re.findall(r"(?:to_apply|calls)=%([\w.\-]+)", line):
            if callee not in seen and callee in comps and _reaches_while(comps, callee, seen):
                return True
    return False


def _inner_body(text: str) -> tuple:
    """(computations, name of the innermost loop body: one sample) of a compiled program."""
    comps = _computations(text)
    bodies = re.findall(r"while\(.*?body=%([\w.\-]+)", text)
    # a loop of no loop run inside another: the scan over a chunk's samples (the trial's
    # loop over the chunks not run, when recording, is no one's inner loop)
    inner = [b for b in bodies if not _reaches_while(comps, b)
             and any(_runs_body(comps, outer, b) for outer in bodies if outer != b)]
    assert len(inner) == 1, inner
    return comps, inner[0]


def _runs_body(comps: dict, name: str, body: str, seen=None) -> bool:
    """The computation runs the loop of ``body``, itself or through the computations it calls."""
    seen = set() if seen is None else seen
    seen.add(name)
    for line in comps[name]:
        if f"body=%{body}," in line or line.rstrip().endswith(f"body=%{body}"):
            return True
        for callee in re.findall(r"(?:to_apply|calls|body|condition)=%([\w.\-]+)", line):
            if callee not in seen and callee in comps and _runs_body(comps, callee, body, seen):
                return True
    return False


def _inner_kernels(text: str) -> int:
    """Kernels of the innermost loop body (one sample) of a compiled program."""
    comps, inner = _inner_body(text)
    ops = [re.match(r"\s*(?:ROOT )?%[\w.\-]+ = \S.*? ([\w\-]+)\(", line) for line in comps[inner]]
    return sum(1 for m in ops if m and m.group(1) not in NOT_KERNELS)


def _paper_batch(B: int):
    names = ("set1", "set2", "set3")
    gains = jilc.stack_gains([jilc.paper_gains(names[b % 3]) for b in range(B)])
    algos = ["bea" if b % 2 == 0 else "co" for b in range(B)]
    return prepare(jilc.paper_robot(), jilc.paper_estimate(), gains, algos, dt=1e-2, eps=1e3)


def pipelined_program_text(B: int, P: int) -> str:
    """The optimized HLO of the pipelined call (P trials of B runs, engine/pipeline.py)."""
    batch = _paper_batch(B)
    u = tuple(jnp.zeros((batch.st.samples, B)) for _ in range(3))
    return pipelined_iterations.lower(batch.st, P, batch.p, u, jnp.ones((B,), bool), 10).compile().as_text()


def pipelined_kernels_per_sample(B: int, P: int) -> int:
    """Kernels of one step of the pipelined call."""
    return _inner_kernels(pipelined_program_text(B, P))


def _iteration_text(B: int, devices=None, record: bool = False) -> str:
    """The optimized HLO of the batched iteration of B paper-arm runs (``record``: the
    trial records its positions)."""
    batch = _paper_batch(B)
    place = DeviceLayout(B, planner.shards(B, devices, planner.Machine.current()))
    u = tuple(place.zeros((batch.st.samples, B), "float64") for _ in range(3))
    active = place.put(np.ones((B,), bool), fill=False)
    return batched_iteration.lower(batch.st, place.put_tree(batch.p), u, active, False, record=record,
                                   mesh=place.mesh).compile().as_text()


def kernels_per_sample(B: int) -> int:
    """Kernels of the innermost loop body (one sample) of the compiled batched iteration."""
    return _inner_kernels(_iteration_text(B))


@pytest.mark.parametrize("B,expected", [(1, 18), (64, 17)])
def test_kernels_per_sample_as_the_readme_states(B, expected):
    assert kernels_per_sample(B) == expected


def test_a_recording_trial_costs_the_kernels_of_one_that_does_not_record():
    """README, "Memory": the positions leave each sample in the row of u_{k+1}."""
    assert _inner_kernels(_iteration_text(64, record=True)) == 17


def test_pipelined_step_costs_the_kernels_of_one_sample_plus_its_u_handoff():
    """8 and 32 trials of one run per call: one step is one sample of 8 (32) runs, with 19 kernels
    (the single trial's 18, less its slice of the sample index, plus the concatenate
    that hands trial p - 1's u over to trial p and the (2n, P B) row of u and positions it carries)."""
    assert pipelined_kernels_per_sample(1, 8) == 19
    assert pipelined_kernels_per_sample(1, 32) == 19


def inner_op_counts(B: int) -> dict:
    """Per-run float64 ops of one sample: every (B,)-shaped op in the fusions the
    innermost loop body calls (README, "Where the time goes")."""
    comps, inner = _inner_body(_iteration_text(B, devices=1))
    B = device_share(B, 1)  # the compiled shapes hold the padded batch (engine/parallel.py)
    todo, seen = [inner], []
    while todo:
        name = todo.pop()
        if name not in seen:
            seen.append(name)
            todo += [c for line in comps[name] for c in re.findall(r"calls=%([\w.\-]+)", line)]
    counts = {}
    for name in seen:
        for line in comps[name]:
            m = re.match(rf"\s*(?:ROOT )?%[\w.\-]+ = f64\[{B}\]\S* ([\w\-]+)\(", line)
            if m:
                counts[m.group(1)] = counts.get(m.group(1), 0) + 1
    return counts


def test_divisions_per_sample_as_the_readme_states():
    """One division per joint and stage (Cramer's rule divided per entry inside each
    stage's fusion), 3 more in the first stage for q' + h/2 q'', and one square root."""
    counts = inner_op_counts(1024)
    assert counts.get("divide") == 15
    assert counts.get("sqrt") == 1


def test_flops_per_sample_as_the_readme_states():
    """About 1,070 flops per run and sample for the paper arm, whose A, Ahat and bias
    forces take the closed form (model/closed_form.py); the generic chain took about
    1,500 (README, "Where the time goes")."""
    counts = inner_op_counts(1024)
    flops = sum(counts.get(k, 0) for k in ("multiply", "add", "subtract", "negate", "divide"))
    assert 1000 <= flops <= 1150, counts


COLLECTIVES = ("all-reduce", "all-gather", "all-to-all", "collective-permute", "reduce-scatter")


@pytest.mark.parametrize("B", [6, 1024])
def test_a_sharded_iteration_needs_no_communication(B):
    """Sharded over 2 devices, each device runs the trial loop of its own runs (README,
    "Devices"): the compiled iteration has no collective, so no device waits for the
    other at a chunk boundary. One device's compiled program, the other's is the same."""
    text = _iteration_text(B, devices=2)
    ops = [op for op in COLLECTIVES if re.search(rf"\s{op}(-start)?\(", text)]
    assert ops == [], ops
    comps, inner = _inner_body(text)  # the per-device sample: B / 2 runs (padded: device_share)
    share = device_share(B, 2)
    assert any(f"f64[{share}]" in line for line in comps[inner] + [l for c in comps.values() for l in c])
    assert not any(f"f64[{2 * share}]" in line for c in comps.values() for line in c)


@pytest.mark.parametrize("B", [1, 6, 1024])
def test_the_compiled_iteration_calls_no_sine_or_cosine(B):
    """sin and cos of the joint angles and of time (reference and disturbance) are
    inline polynomials (model/_linalg.py: sincos, sincos_of_time), not calls of libm
    (README, "Where the time goes"); the disturbance's exp remain: 2 per stage time."""
    text = _iteration_text(B)
    ops = re.findall(r"= \S+ (sine|cosine|tan|exponential)\(", text)
    assert "sine" not in ops and "cosine" not in ops and "tan" not in ops
    assert 0 < ops.count("exponential")


def test_the_encoders_draws_call_no_sine_cosine_or_log():
    """The Box-Muller pair's cosine and sine are _linalg.sincos's polynomials from one
    range reduction and its logarithm _linalg.log's (components/randomness.py;
    docs/robust.md#throughput), not XLA's: the program's only square root is r's."""
    import jax

    from jilc.engine.components import randomness

    with jax.enable_x64(True):
        keys = jnp.zeros((4, 2), jnp.uint32)
        text = jax.jit(randomness.sample_normals, static_argnums=(1, 2, 3)).lower(
            keys, 16, 3, jnp.float64).compile().as_text()
    ops = re.findall(r"= \S+ (sine|cosine|log|sqrt)\(", text)
    assert "sine" not in ops and "cosine" not in ops and "log" not in ops and "sqrt" in ops
