"""Figures of jilc.plots from synthetic histories arrays (no engine run)."""

import time

import matplotlib

matplotlib.use("Agg")  # before pyplot: the tests only look at pyplot's figure registry

import matplotlib.image as mpimg
import matplotlib.pyplot as plt
import numpy as np
import pytest

from jilc import plots

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
MIN_PIXELS = 100  # each side of a written figure
BIG_BATCH_SECONDS = 10.0


def synthetic_histories(B=6, K=5, N1=50, M=20, n=3, traj=True, seed=0):
    """A deterministic histories dict in the schema of jilc.results.histories.

    Runs are gain sets 1..B/2 x (bea, co); run b makes 3 + b % 3 trials (the rest is
    NaN / -1 padding); BEA trials 0 and 1 are cut (by joints 3 and 2), CO trial 0 by
    joint 1; the last run does not converge.
    """
    rng = np.random.default_rng(seed)
    T = 2.0 * np.pi
    t = np.linspace(0.0, T, N1)
    q_d = np.stack([np.sin(t + j) * (j + 1) for j in range(n)], axis=-1)
    algorithm = np.array(["bea", "co"] * (B // 2))
    gain_set = np.array([f"set{1 + b // 2}" for b in range(B)])
    trials = np.array([min(K, 3 + b % 3) for b in range(B)])
    stop_time = np.full((B, K), np.nan)
    cut = np.zeros((B, K), bool)
    stop_joint = np.full((B, K), -1)
    mae = np.full((B, K, n), np.nan)
    enm = np.full((B, K), np.nan)
    for b in range(B):
        for k in range(trials[b]):
            e = 0.4 * 0.3 ** k * (1.0 + 0.1 * rng.random(n))
            mae[b, k] = e
            enm[b, k] = np.linalg.norm(e) * 1.1
            stop_time[b, k] = T
        cuts = [(0, 2), (1, 1)] if algorithm[b] == "bea" else [(0, 0)]
        for k, j in cuts:
            if k < trials[b] - 1:
                cut[b, k], stop_joint[b, k] = True, j
                stop_time[b, k] = T * (0.3 + 0.2 * k)
    converged = np.ones(B, bool)
    converged[-1] = False
    q = q_d[None] + 0.01 * rng.standard_normal((B, N1, n))
    h = dict(
        algorithm=algorithm, gain_set=gain_set, iterations=trials - 1, trials=trials,
        converged=converged, diverged=np.zeros(B, bool), stop_time=stop_time, cut=cut,
        stop_joint=stop_joint, max_abs_error=mae, error_norm_max=enm,
        eps=np.full(B, 0.3), mu=np.full(B, 0.005), T=np.asarray(T), t=t, q_d=q_d, q=q,
        u=np.zeros((B, N1, n)),
    )
    if traj:
        traj_t = np.linspace(0.0, T, M)
        tr = np.full((B, K, M, n), np.nan)
        qd_m = np.stack([np.interp(traj_t, t, q_d[:, j]) for j in range(n)], axis=-1)
        for b in range(B):
            for k in range(trials[b]):
                tr[b, k] = qd_m + 0.5 * 0.5 ** k
        h["traj"], h["traj_t"] = tr, traj_t
    return h


def grid_histories(nx=4, ny=3, K=6, seed=1):
    """2 algorithms x (nx x ny) grid, log-spaced x, runs in shuffled order."""
    xs = np.geomspace(10.0, 1000.0, nx)
    ys = np.linspace(5.0, 50.0, ny)
    X, Y = np.meshgrid(xs, ys, indexing="xy")
    cells = np.stack([X.ravel(), Y.ravel()], axis=-1)
    algos = np.repeat(["bea", "co"], len(cells))
    gx, gy = np.tile(cells[:, 0], 2), np.tile(cells[:, 1], 2)
    B = len(algos)
    perm = np.random.default_rng(seed).permutation(B)
    h = synthetic_histories(B=B, K=K, traj=False)
    h["algorithm"], h["grid_x"], h["grid_y"] = algos[perm], gx[perm], gy[perm]
    h["gain_set"] = np.array([f"Kp={x:g},Lp={y:g}" for x, y in zip(h["grid_x"], h["grid_y"])])
    # iterations encode the cell, so that placement can be checked: k = 10*ix + iy (+100 for CO)
    ix = np.searchsorted(xs, h["grid_x"])
    iy = np.searchsorted(ys, h["grid_y"])
    h["iterations"] = 10 * ix + iy + 100 * (h["algorithm"] == "co")
    h["trials"] = np.minimum(h["iterations"] + 1, K)
    conv = np.ones(B, bool)
    conv[(ix == 0) & (iy == 0)] = False          # one non-converged cell per algorithm
    div = np.zeros(B, bool)
    div[(ix == nx - 1) & (iy == ny - 1) & (h["algorithm"] == "bea")] = True
    conv[div] = False
    h["converged"], h["diverged"] = conv, div
    h["grid_x_name"], h["grid_y_name"] = np.asarray("Kp"), np.asarray("Lp")
    return h


def assert_png(path):
    assert path.is_file(), path
    data = path.read_bytes()
    assert data[:8] == PNG_SIGNATURE, path
    img = mpimg.imread(path)
    assert img.ndim == 3 and img.shape[0] > MIN_PIXELS and img.shape[1] > MIN_PIXELS, (path, img.shape)
    # not a blank canvas: a figure has lines, text and background
    assert np.ptp(img[..., :3]) > 0.5, path


def names(paths):
    return sorted(p.name for p in paths)


SMALL_FILES = sorted(
    ["final_tracking.png", "error_norm.png", "iteration_duration.png", "stop_joints.png"]
    + [f"trajectories_{b}.png" for b in range(6)]
)


@pytest.mark.slow
def test_plot_all_small_batch(tmp_path):
    before = set(plt.get_fignums())
    paths = plots.plot_all(synthetic_histories(), tmp_path / "figs")
    assert names(paths) == SMALL_FILES
    assert sorted(p.name for p in (tmp_path / "figs").iterdir()) == SMALL_FILES
    for p in paths:
        assert_png(p)
    assert set(plt.get_fignums()) == before  # no figure left open


@pytest.mark.slow
def test_plot_all_from_npz_roundtrip(tmp_path):
    # what np.load gives: str arrays, 0-d arrays, through a compressed file
    np.savez_compressed(tmp_path / "histories.npz", **synthetic_histories(B=8))
    with np.load(tmp_path / "histories.npz", allow_pickle=False) as z:
        h = {k: z[k] for k in z.files}
    paths = plots.plot_all(h, tmp_path)
    # 6 < B <= 12: one trajectories figure, for run 0
    assert names(paths) == sorted(
        ["final_tracking.png", "error_norm.png", "trajectories.png", "iteration_duration.png",
         "stop_joints.png"])
    for p in paths:
        assert_png(p)


@pytest.mark.slow
def test_absent_optional_keys_are_skipped(tmp_path):
    h = synthetic_histories(traj=False)
    assert plots.plot_trajectories(h, tmp_path / "t.png") is None
    assert plots.plot_grid_heatmap(h, tmp_path / "g.png") is None
    assert not (tmp_path / "t.png").exists() and not (tmp_path / "g.png").exists()
    paths = plots.plot_all(h, tmp_path / "out")
    assert names(paths) == sorted(
        ["final_tracking.png", "error_norm.png", "iteration_duration.png", "stop_joints.png"])
    # without the per-iteration arrays only the tracking figure can be drawn
    lean = {k: h[k] for k in ("algorithm", "gain_set", "iterations", "t", "q_d", "q")}
    assert names(plots.plot_all(lean, tmp_path / "lean")) == ["final_tracking.png"]


@pytest.mark.slow
def test_single_figures_return_their_path(tmp_path):
    h = synthetic_histories()
    for fn in (plots.plot_final_tracking, plots.plot_error_norm, plots.plot_iteration_duration,
               plots.plot_stop_joints, plots.plot_trajectories):
        p = tmp_path / f"{fn.__name__}.png"
        assert fn(h, p) == p
        assert_png(p)
    p = plots.plot_final_tracking(h, tmp_path / "sub.png", runs=[0, 1])
    assert_png(p)
    with pytest.raises(IndexError):
        plots.plot_trajectories(h, tmp_path / "bad.png", run=6)


def test_run_labels_and_gain_sets():
    h = synthetic_histories()
    assert plots._run_labels(h) == ["BEA set1", "CO set1", "BEA set2", "CO set2", "BEA set3", "CO set3"]
    assert plots._gain_sets(h) == {"set1": [0, 1], "set2": [2, 3], "set3": [4, 5]}
    h["gain_set"] = np.array(["custom"] * 6)
    assert plots._run_labels(h)[:3] == ["BEA custom #0", "CO custom #1", "BEA custom #2"]


def test_grid_matrix_places_runs_on_their_cells():
    h = grid_histories(nx=4, ny=3)
    for algo, offset in (("bea", 0), ("co", 100)):
        xs, ys, k, state = plots.grid_matrix(h, algo)
        np.testing.assert_allclose(xs, np.geomspace(10.0, 1000.0, 4))
        np.testing.assert_allclose(ys, np.linspace(5.0, 50.0, 3))
        assert k.shape == state.shape == (3, 4)
        iy, ix = np.mgrid[0:3, 0:4]
        np.testing.assert_array_equal(k, 10 * ix + iy + offset)
        assert state[0, 0] == 2                      # not converged
        assert state[2, 3] == (3 if algo == "bea" else 1)  # diverged only for BEA
        assert (state == 1).sum() == (10 if algo == "bea" else 11)


@pytest.mark.slow
def test_plot_all_grid_batch(tmp_path):
    h = grid_histories(nx=4, ny=3)  # B = 24 > BIG_BATCH: aggregates only
    paths = plots.plot_all(h, tmp_path)
    assert names(paths) == ["grid_iterations.png", "iterations_summary.png"]
    for p in paths:
        assert_png(p)
    # a grid of a small batch gets the heat map besides the per-run figures
    small = grid_histories(nx=3, ny=2)
    assert "grid_iterations.png" in names(plots.plot_all(small, tmp_path / "small"))


def test_heatmap_shows_converged_and_masked_cells_differently(tmp_path):
    h = grid_histories(nx=4, ny=3)
    h["converged"][:] = False
    h["diverged"][:] = False
    all_masked = mpimg.imread(plots.plot_grid_heatmap(h, tmp_path / "masked.png"))[..., :3]
    h["converged"][:] = True
    all_conv = mpimg.imread(plots.plot_grid_heatmap(h, tmp_path / "conv.png"))[..., :3]
    # viridis cells are saturated colours; the masked cells are grey (R = G = B)
    def coloured(img):
        return (np.ptp(img, axis=-1) > 0.3).mean()
    assert coloured(all_conv) > coloured(all_masked) + 0.1


def test_big_grid_batch_is_fast(tmp_path):
    h = grid_histories(nx=32, ny=32, K=4)  # B = 2048
    assert len(h["algorithm"]) == 2048
    t0 = time.perf_counter()
    paths = plots.plot_all(h, tmp_path)
    elapsed = time.perf_counter() - t0
    assert names(paths) == ["grid_iterations.png", "iterations_summary.png"]
    for p in paths:
        assert_png(p)
    assert elapsed < BIG_BATCH_SECONDS, elapsed


@pytest.mark.slow
def test_ilc_diverged_and_single_run(tmp_path):
    h = synthetic_histories(B=6)
    h["algorithm"] = np.array(["bea", "co", "ilc", "bea", "co", "ilc"])
    h["diverged"][2], h["converged"][2] = True, False
    K = h["trials"][2]
    h["error_norm_max"][2, K - 1] = np.inf      # a diverged last trial
    h["max_abs_error"][2, K - 1] = np.nan
    h["traj"][2, K - 1] = np.nan
    paths = plots.plot_all(h, tmp_path / "mixed")
    assert names(paths) == SMALL_FILES
    for p in paths:
        assert_png(p)
    assert plots.ALGORITHM_COLORS["ilc"] not in (plots.ALGORITHM_COLORS["bea"], plots.ALGORITHM_COLORS["co"])
    one = {k: (v[:1] if isinstance(v, np.ndarray) and v.ndim and v.shape[0] == 6 else v)
           for k, v in synthetic_histories(B=6).items()}
    paths = plots.plot_all(one, tmp_path / "one")
    assert "trajectories_0.png" in names(paths) and len(paths) == 5
    for p in paths:
        assert_png(p)
