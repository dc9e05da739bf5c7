"""The batch on devices (engine/parallel.py): a device's share padded against 4K
aliasing (device_share; README, "Where the time goes"), the layout's zeros and
padding, which batches are sharded, and a sharded batch against one device."""

import math

import jax.numpy as jnp
import numpy as np
import pytest

import jilc
from jilc.engine.batch import prepare
from jilc.engine.iteration import batched_iteration as _iteration
from jilc.engine.parallel import DeviceLayout, device_share
from jilc.engine.thresholds import ALIAS_BYTES, ALIAS_MIN_RUNS, ALIAS_PAD_RUNS
from tests.test_ilc import BATCH_RTOL, DT, ESTIMATE, ROBOT


@pytest.mark.parametrize("batch,devices,itemsize,share", [
    (1024, 1, 8, 1032),  # 8 KiB rows: padded
    (2048, 2, 8, 1032), (4096, 2, 8, 2056),  # 1024 / 2048 runs a device
    (1000, 1, 8, 1000), (1016, 1, 8, 1016), (1032, 1, 8, 1032),  # 8,000 / 8,128 / 8,256 bytes
    (1024, 2, 8, 512), (512, 1, 8, 512),  # 4 KiB rows, but fewer than ALIAS_MIN_RUNS runs
    (1024, 1, 4, 1032), (2048, 1, 4, 2056), (1536, 1, 4, 1536),  # float32: 4 / 8 / 6 KiB
    (3072, 1, 8, 3080),
    (5, 2, 8, 3), (1, 1, 8, 1), (7, 3, 4, 3),  # small batches: the even split only
    (1024, 1, None, 1024),  # None: no padding
])
def test_device_share_by_hand(batch, devices, itemsize, share):
    assert ALIAS_MIN_RUNS == 1024 and ALIAS_PAD_RUNS == 8 and ALIAS_BYTES == 4096  # as the README states
    assert device_share(batch, devices, itemsize) == share
    if itemsize is not None:  # the rule: padded exactly where a large share's rows are 4 KiB multiples
        even = math.ceil(batch / devices)
        assert (share != even) == (even >= ALIAS_MIN_RUNS and even * itemsize % ALIAS_BYTES == 0)
        assert share - even in (0, ALIAS_PAD_RUNS)


def test_placement_pads_each_share_and_take_drops_the_padding():
    place = DeviceLayout(1024, 1)
    assert place.padded == 1032
    x = np.arange(1024.0)
    on_device = place.put(x)
    assert on_device.shape == (1032,)
    np.testing.assert_array_equal(np.asarray(on_device)[1024:], 1023.0)  # copies of the last run
    np.testing.assert_array_equal(place.take(on_device), x)
    assert DeviceLayout(1024, 1, itemsize=None).padded == 1024
    assert DeviceLayout(1024, 1, itemsize=4).padded == 1032 and DeviceLayout(1024, 2).padded == 1024


@pytest.mark.slow
def test_a_padded_batch_equals_a_loop_of_single_runs():
    """1024 runs on one device (a float64 row of 8 KiB: padded to 1032): runs taken from
    the start, the middle and the end of the batch equal the same runs alone."""
    B = 1024
    assert DeviceLayout(B, 1).padded == 1032
    sets = [jilc.paper_gains(s) for s in ("set1", "set2", "set3")]
    gains = jilc.stack_gains([sets[b % 3] for b in range(B)])
    algos = ["bea" if b % 2 else "co" for b in range(B)]
    eps = np.linspace(0.25, 0.35, B)
    kw = dict(dt=DT, max_iterations=3)
    batch = jilc.run_ilc(jilc.paper_robot(), jilc.paper_estimate(), gains, algos, eps=eps, devices=1, **kw)
    assert batch.u.shape[0] == B and batch.iterations.shape == (B,)
    for b in (0, 511, 1022, 1023):
        g = jilc.Gains(*[x[b] for x in gains])
        one = jilc.run_ilc(jilc.paper_robot(), jilc.paper_estimate(), g, algos[b], eps=eps[b], **kw)
        assert batch.iterations[b] == one.iterations[0]
        K = one.trials[0]
        np.testing.assert_array_equal(batch.cut[b, :K], one.cut[0, :K])
        np.testing.assert_allclose(batch.max_abs_error[b, :K], one.max_abs_error[0, :K], rtol=1e-12)
        np.testing.assert_allclose(batch.u[b], one.u[0], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(batch.q[b], one.q[0], rtol=1e-12, atol=1e-12)


def test_batches_that_are_not_pipelined_are_sharded_by_default():
    """README, Devices: batches of 5 runs or more are sharded, smaller ones (pipelined,
    engine/planner.py) stay on one device."""
    import jax

    from jilc.engine import planner
    from jilc.engine.thresholds import SHARD_BATCH

    machine = planner.Machine.current()
    assert SHARD_BATCH == 5
    assert [planner.shards(B, None, machine) for B in (1, 4, 5, 6, 16, 1024)] == [1, 1] + [len(jax.devices())] * 4
    assert planner.shards(6, 1, machine) == 1


@pytest.mark.slow
def test_sharded_batch_equals_unsharded():
    """The batch axis sharded over 2 host devices (padded from 5 to 6 runs) gives the
    same results as one device. `import jilc` splits the host into one device per core."""
    import jax

    assert len(jax.devices()) >= 2, "conftest should have split the host CPU into devices"
    sets = [jilc.paper_gains(s) for s in ("set1", "set2", "set3")]
    gains = jilc.stack_gains([sets[0], sets[1], sets[2], sets[0], sets[1]])
    algos = ["bea", "co", "bea", "ilc", "co"]
    kw = dict(dt=DT, max_iterations=5, save_trajectories=100)
    one = jilc.run_ilc(ROBOT, ESTIMATE, gains, algos, devices=1, **kw)
    two = jilc.run_ilc(ROBOT, ESTIMATE, gains, algos, devices=2, **kw)
    np.testing.assert_array_equal(two.iterations, one.iterations)
    np.testing.assert_array_equal(two.cut, one.cut)
    np.testing.assert_array_equal(two.stop_joint, one.stop_joint)
    for field in ("stop_time", "max_abs_error", "error_norm_max", "u", "q", "traj"):
        np.testing.assert_allclose(getattr(two, field), getattr(one, field), rtol=BATCH_RTOL,
                                   atol=1e-12, err_msg=field)
    with pytest.raises(ValueError, match="devices"):
        jilc.run_ilc(ROBOT, ESTIMATE, gains, algos, devices=99, **kw)


def test_a_sharded_iteration_traces_its_trial_once(monkeypatch):
    """Compiling the iteration of a sharded batch traces one sample's code once (its
    outputs' shapes come without a second trace; README, "Devices")."""
    import jax

    from jilc.engine import trial
    from jilc.engine.parallel import DeviceLayout

    calls = []
    sample = trial.sample
    monkeypatch.setattr(trial, "sample", lambda *a, **k: calls.append(1) or sample(*a, **k))
    gains = jilc.stack_gains([jilc.paper_gains(s) for s in ("set1", "set2", "set3") for _ in range(2)])
    batch = prepare(ROBOT, ESTIMATE, gains, ["bea", "co"] * 3, dt=0.0113)
    place = DeviceLayout(6, 2)
    u = tuple(place.zeros((batch.st.samples, 6), "float64") for _ in range(3))
    active = place.put(np.ones((6,), bool), fill=False)
    _iteration.lower(batch.st, place.put_tree(batch.p), u, active, False, mesh=place.mesh)
    assert len(calls) == 1
    jax.clear_caches()


def test_placement_zeros_are_padded_and_sharded_in_place():
    import jax
    from jilc.engine.parallel import DeviceLayout

    devices = len(jax.devices())
    place = DeviceLayout(5, devices)
    z = place.zeros((7, 5), jnp.float32)
    assert z.shape == (7, place.padded) and z.dtype == jnp.float32 and place.padded % devices == 0
    assert not np.asarray(z).any()
    ref = place.put(jnp.zeros((7, 5), jnp.float32), fill=0.0)
    assert z.sharding.is_equivalent_to(ref.sharding, 2)
