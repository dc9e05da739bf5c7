"""The calibration: scores on hand-made cases, a variant's runs against single runs, the
two-stage search resuming, and ``python -m jilc.calibrate`` (files, bad input)."""

import json
import subprocess
import sys

import numpy as np
import pytest

import jilc
from jilc.calibrate.run import Settings, calibrate, evaluate
from jilc.calibrate.score import CLAIM_NAMES, PAPER_ITERATIONS, SCORED, disturbance_claim, score
from jilc.calibrate.space import Range, Space, discrete, draw, models, perturb
from jilc.engine.batch import PLACEMENTS

K = 4  # trials in the hand-made histories


def _hist(cuts_by_run):
    """(1, 6, K) cut and stop-joint histories from, per run, a list of stop joints (0-based)."""
    cut = np.zeros((1, 6, K), bool)
    joint = np.full((1, 6, K), -1)
    for r, joints in enumerate(cuts_by_run):
        cut[0, r, : len(joints)] = True
        joint[0, r, : len(joints)] = joints
    return cut, joint


def test_the_papers_own_numbers_score_zero_and_hold_every_claim():
    its = PAPER_ITERATIONS[None]
    # set 1 BEA: 3 cuts by joint 3; set 2 BEA: 2 by joint 3; set 3 BEA: 2 by joint 2
    cut, joint = _hist([[2, 2, 2], [1], [2, 2], [1], [1, 1], []])
    s = score(its, np.ones((1, 6), bool), cut, joint, max_iterations=100, iterations_off=its,
              converged_off=np.ones((1, 6), bool))
    assert s.distance.tolist() == [0] and s.claims.all() and s.score.tolist() == [0.0]
    assert s.claims.shape == (1, 7) == (1, len(CLAIM_NAMES))
    # without the runs with the disturbance off, claim 7 reads False and the score is unchanged
    s = score(its, np.ones((1, 6), bool), cut, joint, max_iterations=100)
    assert s.claims[0].tolist() == [True] * 6 + [False] and s.score.tolist() == [0.0]
    assert s.main_joint.tolist() == [[2, 2, 1]] and s.cut_trials.tolist() == [[3, 1, 2, 1, 2, 0]]


def test_each_claim_fails_on_its_own_counter_example():
    its = PAPER_ITERATIONS.copy()
    ok = np.ones((1, 6), bool)
    base = [[2, 2, 2], [1], [2, 2], [1], [1, 1], []]
    cases = {
        0: (its + np.array([0, 0, 0, 0, -4, 0]), ok, base),  # CO set 3 (9) not below BEA (9)
        1: (its, np.array([[True, True, False, True, True, True]]), base),  # BEA set 2 does not converge (charged 20)
        2: (its, ok, [[2, 2], [1], [2, 2], [1], [1, 1], []]),  # set 2 BEA cuts (2) not below set 1's (2)
        3: (its - np.array([0, 0, 1, 0, 0, 0]), ok, base),  # BEA set 2 (19) not above set 1 (19)
        4: (its, ok, [[2, 2, 0], [1], [2, 2], [1], [1, 2], []]),  # set 3: joints 2 and 3 tie
        5: (its + np.array([0, 0, 0, 0, 7, 0]), ok, base),  # BEA set 3 (20) not below set 1 (19)
    }
    for claim, (it, conv, cuts) in cases.items():
        s = score(it[None] if it.ndim == 1 else it, conv, *_hist(cuts), max_iterations=20, penalty=5.0)
        held = s.claims[0, :SCORED].tolist()
        assert held == [k != claim for k in range(SCORED)], (claim, held)
        assert s.score[0] == s.distance[0] + 5.0
    # claim 7 (held out): it never enters the score
    off = its + np.array([0, 0, 0, 0, 0, 3])  # CO set 3: 12 against 9, beyond max(2, 1.8)
    s = score(its[None], ok, *_hist(base), max_iterations=100, iterations_off=off[None], converged_off=ok)
    assert s.claims[0].tolist() == [True] * 6 + [False] and s.score[0] == 0.0
    # a run that does not converge is charged max_iterations
    s = score(its[None], np.array([[True] * 4 + [False, True]]), *_hist(base), max_iterations=50)
    assert s.distance[0] == 50 - 13


def test_claim_7_reads_each_count_within_max_2_or_20_percent():
    on = np.array([[19, 13, 20, 16, 13, 9]])
    assert disturbance_claim(on, on + np.array([2, -2, 4, 3, 2, -2])).tolist() == [True]  # 4 <= 0.2 x 20, 3 <= 3.2
    assert disturbance_claim(on, on + np.array([0, 0, 5, 0, 0, 0])).tolist() == [False]  # 5 > 4
    assert disturbance_claim(on, on + np.array([0, 0, 0, 0, 3, 0])).tolist() == [False]  # 3 > max(2, 2.6)
    assert disturbance_claim(on, on + np.array([0, 0, 0, 0, 0, 3])).tolist() == [False]  # 3 > max(2, 1.8)


def test_the_papers_givens_hold_in_every_family_but_the_relaxation():
    from jilc.calibrate.families import FAMILIES, RELAXATIONS

    for fam in FAMILIES:
        sp = fam.space
        sp.check()
        assert sp.target_rho == 0.9282 and not fam.relaxation, fam.name
        assert (sp.scale.low, sp.scale.high) == (1.0, 1.0) and (sp.output_scale.low, sp.output_scale.high) == (1.0, 1.0)
        assert set(sp.placements) == {"torque", "acceleration", "output"}
    (relaxed,) = RELAXATIONS
    assert relaxed.relaxation and not relaxed.space.scale.fixed and relaxed.free == FAMILIES[-1].free + 1


def _free(fam):
    sp = fam.space
    out = {k for k in ("radius", "com_error", "co_margin", "scale") if not getattr(sp, k).fixed}
    if not sp.inertia_with_mass:
        out.add("inertia_error")
    return out | {"mass_" + sp.errors}


def test_the_families_are_nested_with_more_free_unknowns_each():
    from jilc.calibrate.families import FAMILIES

    frees = [f.free for f in FAMILIES]
    assert frees == sorted(frees) and frees == [0, 0, 2, 8, 9, 10]
    for a, b in zip(FAMILIES[2:], FAMILIES[3:]):  # from the per-link family on, each frees a superset
        assert _free(a) < _free(b), (a.name, b.name)
    rng = np.random.default_rng(0)
    for fam in FAMILIES:
        sp = fam.space
        v = discrete(sp) if fam.discrete else draw(sp, 8, rng)
        if fam.discrete:
            assert len(v.radius) == {"uniform": 2, "one_link": 6}[sp.errors] * 3, fam.name
        if sp.inertia_with_mass:
            np.testing.assert_array_equal(v.inertia_error, v.mass_error)
        if sp.errors == "one_link":  # one link has errors, the other two are exact
            assert ((v.mass_error != 1.0).sum(axis=1) == 1).all()
        if sp.errors == "uniform":
            assert (v.mass_error == v.mass_error[:, :1]).all()
        for key in ("radius", "co_margin", "scale"):
            if getattr(sp, key).fixed:
                assert (getattr(v, key) == getattr(sp, key).low).all(), (fam.name, key)
        if not fam.discrete:  # the refining stage keeps the family's ties and givens
            p = perturb(sp, v, 2, 0.3, rng)
            if sp.inertia_with_mass:
                np.testing.assert_array_equal(p.inertia_error, p.mass_error)
            assert (p.scale == 1.0).all() and ((p.radius == 0.02).all() or not sp.radius.fixed)
    with pytest.raises(ValueError, match="calibration.space.radius: a discrete family needs it fixed"):
        discrete(Space())


def test_the_default_is_the_simplest_family_that_meets_the_goal():
    from jilc.calibrate.families import FAMILIES, RELAXATIONS
    from jilc.calibrate.ladder import Climb, choose_default
    from jilc.calibrate.score import Scores

    def climb(fam, its, claims):
        s = Scores(np.asarray([its]), np.ones((1, 6), bool), np.zeros((1, 6), int), np.zeros((1, 3), int),
                   np.asarray([claims]), np.asarray([np.abs(np.asarray(its) - PAPER_ITERATIONS).sum()]),
                   np.asarray([np.abs(np.asarray(its) - PAPER_ITERATIONS).sum() + 5.0 * (6 - sum(claims[:6]))]))
        return Climb(fam, None, None, None, s, s, s, None, {})

    paper, near = PAPER_ITERATIONS.tolist(), (PAPER_ITERATIONS + 2).tolist()
    far = (PAPER_ITERATIONS + 3).tolist()
    ok, no7 = [True] * 7, [True] * 6 + [False]
    climbs = [climb(FAMILIES[2], far, ok), climb(FAMILIES[3], near, ok), climb(FAMILIES[4], paper, ok),
              climb(RELAXATIONS[0], paper, ok)]
    assert choose_default(climbs)[0] == 1  # the fewest free unknowns among those within +-2 and 7 claims
    climbs[1] = climb(FAMILIES[3], near, no7)
    assert choose_default(climbs)[0] == 2
    # none meets the goal: the lowest score, never the relaxation
    climbs = [climb(FAMILIES[2], far, ok), climb(FAMILIES[3], near, no7), climb(RELAXATIONS[0], paper, ok)]
    k, reason = choose_default(climbs)
    assert k == 1 and reason.startswith("no family meets the goal")


def test_bad_ranges_are_named():
    with pytest.raises(ValueError, match=r"calibration.space.radius: the range \[0.05, 0.01\] is empty"):
        Space(radius=Range(0.05, 0.01)).check()
    with pytest.raises(ValueError, match="calibration.space.mass_error: a log range needs low > 0"):
        Space(mass_error=Range(0.0, 2.0, log=True)).check()
    with pytest.raises(ValueError, match="calibration.space.placements"):
        Space(placements=("sideways",)).check()
    with pytest.raises(ValueError, match="calibration.samples: must be an integer >= 1"):
        Settings(samples=0).check()


SMALL = dict(dt=0.05, max_iterations=4, fine_dt=0.0, batch_variants=2)


@pytest.mark.slow
def test_a_variants_six_runs_equal_the_same_runs_alone():
    space = Space(scale=Range(0.5, 1.5), output_scale=Range(0.005, 0.1, log=True))  # a free amplitude, a leaf per run
    v = draw(space, 2, np.random.default_rng(3))
    settings = Settings(samples=2, **SMALL)
    _, _, s, results, factors = evaluate(space, settings, v)
    m = models(space, v.take([1]))
    one = jilc.run_ilc(jilc.paper_robot(float(v.radius[1])), jilc.model.robot.take_robot(m.estimate, 0),
                       jilc.stack_gains([jilc.paper_gains(g) for g in ("set1", "set1", "set2", "set2", "set3", "set3")]),
                       ["bea", "co"] * 3, dt=0.05, max_iterations=4, bounds=(m.q_min[0], m.q_max[0]),
                       disturbance_scale=v.scale[1], disturbance_placement=PLACEMENTS[v.placement[1]])
    res = results[0]
    np.testing.assert_array_equal(res.iterations[6:], one.iterations)
    np.testing.assert_array_equal(res.cut[6:, : one.cut.shape[1]], one.cut)
    # the batch carries the variant's parameters as array leaves, the single run folds them
    # into the code: the same arithmetic up to the order of its roundings
    np.testing.assert_allclose(res.max_abs_error[6:, : one.cut.shape[1]], one.max_abs_error, rtol=1e-10)
    np.testing.assert_array_equal(s.cut_trials[1], one.cut_trials)
    # the final factors are those of the estimate that ran, relative to the robot
    est = jilc.model.robot.take_robot(m.estimate, 0)
    np.testing.assert_allclose(factors[1, 0], est.masses / jilc.paper_robot(float(v.radius[1])).masses, rtol=1e-12)


@pytest.mark.slow
def test_the_search_resumes_where_it_stopped():
    space, settings = Space(), Settings(samples=4, refine_best=1, refine_per=2, **SMALL)
    states = []
    full = calibrate(space, settings, on_batch=states.append)
    assert [len(e.rho) for e in states] == [2, 4, 6]
    resumed = calibrate(space, settings, done=states[0])
    for a, b in zip(full.scores, resumed.scores):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(full.variants.radius, resumed.variants.radius)


def _cli(args, cwd):
    return subprocess.run([sys.executable, "-m", "jilc.calibrate", *args], capture_output=True, text=True,
                          cwd=cwd, timeout=600)


@pytest.mark.slow
def test_cli_writes_the_calibration_files(tmp_path):
    out = tmp_path / "cal"
    proc = _cli(["calibration.samples=2", "calibration.refine_best=1", "calibration.refine_per=1",
                 "calibration.batch_variants=2", "calibration.dt=0.05", "calibration.max_iterations=3",
                 "calibration.fine_dt=0", "progress=false", f"hydra.run.dir={out}"], tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    for name in ("calibration.csv", "calibration.npz", "calibration.json", "score_distribution.png",
                 "sensitivity.png"):
        assert (out / name).is_file(), name
    assert not (out / "calibration_state.npz").exists()
    summary = json.loads((out / "calibration.json").read_text())
    assert summary["variants"] == 3 and summary["best_overrides"][0].startswith("robot.radius=")
    lines = (out / "calibration.csv").read_text().splitlines()
    assert len(lines) == 4 and "claim5_paper_stop_joints" in lines[0] and "claim6_set3_fewest_iterations" in lines[0]
    # the best variant's overrides compose and run as the main job
    run = subprocess.run([sys.executable, "-m", "jilc", *summary["best_overrides"], "sim.dt=0.05",
                          "ilc.max_iterations=2", "output.figures=false", "output.rho=false",
                          f"hydra.run.dir={tmp_path / 'main'}"], capture_output=True, text=True, cwd=tmp_path,
                         timeout=600)
    assert run.returncode == 0, run.stderr[-2000:]


@pytest.mark.slow
@pytest.mark.parametrize("override,key", [
    ("calibration.space.radius.low=0.5", "calibration.space.radius: the range [0.5, 0.06] is empty"),
    ("calibration.space.mass_error={low:1.0,high:1.0}", "calibration.space.target_rho: no variant"),
    ("calibration.batch_variants=100000000", "calibration.batch_variants: batch:"),
])
def test_cli_bad_input_is_one_line_before_any_run(override, key, tmp_path):
    args = [override, f"hydra.run.dir={tmp_path / 'x'}"]
    if "mass_error" in override:  # an exact estimate: rho = 0 whatever power its errors get
        args += ["calibration.space.inertia_error={low:1.0,high:1.0}", "calibration.space.com_error={low:1.0,high:1.0}"]
    proc = _cli(args, tmp_path)
    assert proc.returncode == 2, proc.stderr[-2000:]
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: " + key), lines
    assert not (tmp_path / "x" / "calibration.csv").exists()


@pytest.mark.slow
def test_the_calibration_preset_and_cfg_flags_compose(tmp_path):
    proc = _cli(["+sweeps=calibrate/placements", "--cfg", "hydra"], tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "calibration.space.placements: '[torque],[acceleration],[output]'" in proc.stdout
    main = subprocess.run([sys.executable, "-m", "jilc", "sim.dt=0.5", "--cfg", "job"], capture_output=True,
                          text=True, cwd=tmp_path, timeout=300)
    assert main.returncode == 0 and "dt: 0.5" in main.stdout, main.stderr[-2000:]


@pytest.mark.slow
def test_an_interrupted_calibration_resumes_from_its_state_file(tmp_path, monkeypatch):
    from omegaconf import OmegaConf

    from jilc.app.calibration import job
    from jilc.app.calibration.schema import CalibrationConfig
    from jilc.calibrate import run

    cfg = OmegaConf.to_container(OmegaConf.merge(OmegaConf.structured(CalibrationConfig), {
        "calibration": dict(samples=4, refine_best=1, refine_per=2, **SMALL), "progress": False,
        "figures": False}))
    space, settings = job.space_and_settings(cfg["calibration"])
    calls = []
    real = run.evaluate
    monkeypatch.setattr(run, "evaluate", lambda *a, **k: calls.append(1) or real(*a, **k))
    job.run_calibration(cfg, tmp_path / "fresh", "fp")
    fresh_calls = len(calls)
    # interrupted after its first engine call: the state file holds that batch
    states = []
    calibrate(space, settings, on_batch=states.append)
    (tmp_path / "resumed").mkdir()
    (tmp_path / "resumed" / job.STATE).write_bytes(job._state_bytes(states[0], "fp"))
    calls.clear()
    job.run_calibration({**cfg, "resume": True}, tmp_path / "resumed", "fp")
    assert len(calls) == fresh_calls - 1  # the first batch is not run again
    assert (tmp_path / "resumed" / "calibration.csv").read_text() == (tmp_path / "fresh" / "calibration.csv").read_text()
    assert not (tmp_path / "resumed" / job.STATE).exists()
    with pytest.raises(ValueError, match="written by a different calibration config"):
        (tmp_path / "other").mkdir()
        (tmp_path / "other" / job.STATE).write_bytes(job._state_bytes(states[0], "fp"))
        job.run_calibration({**cfg, "resume": True}, tmp_path / "other", "another")


@pytest.mark.slow
def test_the_unknowns_are_config_keys_with_effect():
    from jilc.app.experiment import build_experiment
    from jilc.app.schema import typed_config

    exp = build_experiment(typed_config({
        "robot": {"radius": [0.02, 0.03, 0.04]}, "ilc": {"co_margin": 0.25},
        "estimate": {"mass_scale": [1.0, 1.0, 0.6], "com_scale": 1.0, "inertia_scale": None, "target_rho": 0.9282},
        "disturbance": {"placement": "output", "scale": 0.01}}))
    assert abs(jilc.contraction_factor(exp.robot, exp.estimate) - 0.9282) < 2e-3
    np.testing.assert_allclose(exp.estimate.masses[:2], exp.robot.masses[:2])  # only link 3's error, scaled
    assert exp.estimate.masses[2] < exp.robot.masses[2]
    np.testing.assert_allclose(exp.robot.inertias[2], jilc.cylinder_inertia(0.35, (0, 0.35, 0), 0.04))
    assert exp.kwargs["co_margin"] == 0.25 and exp.kwargs["disturbance_placement"] == "output"
    with pytest.raises(ValueError, match="estimate.target_rho: these errors reach no rho"):
        build_experiment(typed_config({"estimate": {"mass_scale": 1.0, "com_scale": 1.0, "inertia_scale": None,
                                                    "target_rho": 0.5}}))


def _screen(V=40, seed=0):
    rng = np.random.default_rng(seed)
    its = np.clip(PAPER_ITERATIONS + rng.integers(-4, 5, (V, 6)), 1, None)
    return dict(radius=[0.02] * V, mass_1=np.exp(rng.normal(0, 0.3, V)).tolist(), mass_2=[1.0] * V,
                mass_3=[1.0] * V, com_1=[1.0] * V, com_2=[1.0] * V, com_3=[1.0] * V,
                inertia_1=[1.0] * V, inertia_2=[1.0] * V, inertia_3=[1.0] * V, co_margin=rng.uniform(0.1, 0.5, V).tolist(),
                scale=[1.0] * V, placement=["acceleration"] * V, reached=[True] * V, iterations=its.tolist(),
                claims=np.ones((V, SCORED), bool).tolist(), distance=np.abs(its - PAPER_ITERATIONS).sum(1).tolist())


def test_the_ladder_figures_show_the_free_unknowns_only(tmp_path):
    from jilc.plots.calibration import free_columns, plot_counts, plot_ladder, plot_pairs

    screens = {"fam": _screen()}
    assert free_columns(screens["fam"]) == ["mass_1", "co_margin"]  # fixed ones get no panel
    assert plot_counts(screens, tmp_path / "c.png", "fam").is_file()
    assert plot_pairs(screens, tmp_path / "p.png").is_file()
    fixed = dict(_screen(6), mass_1=[1.0] * 6, co_margin=[0.3] * 6)
    assert plot_counts({"d": fixed}, tmp_path / "d.png", "d").is_file()  # a discrete family: one panel
    best = dict(coarse=dict(distance=3), fine=dict(distance=4, claims={k: True for k in CLAIM_NAMES}))
    summary = dict(families=[dict(name="fam", free=2, best=best)])
    assert plot_ladder(summary, tmp_path / "l.png").is_file()


@pytest.mark.slow
def test_an_interrupted_ladder_rerank_resumes_from_its_partial_file(tmp_path, monkeypatch):
    """The re-rank at fine_dt stopped after its first engine call resumes from
    calibration_rerank_partial.npz: that call is not run again and the ladder's
    records equal an uninterrupted climb's."""
    from omegaconf import OmegaConf

    from jilc.app.calibration import ladder as app_ladder
    from jilc.app.calibration.schema import CalibrationConfig
    from jilc.calibrate import ladder

    cfg = OmegaConf.to_container(OmegaConf.merge(OmegaConf.structured(CalibrationConfig), {
        "calibration": dict(dt=0.05, fine_dt=0.025, max_iterations=4, fine_batch_variants=1),
        "ladder": dict(enabled=True, families=["one_link_mass"], rerank=1, rerank_discrete=2,
                       claim7_at_fine="all", screen="docs/results/calibration_screen.json",
                       screen_summary="docs/results/calibration.json"),
        "progress": False, "figures": False}))
    real, fine_calls = ladder.evaluate, []

    def counted(*a, stop_at=None, **k):
        if k.get("dt") == 0.025:
            fine_calls.append(1)
            if stop_at is not None and len(fine_calls) == stop_at:
                raise KeyboardInterrupt
        return real(*a, **k)

    monkeypatch.chdir(__import__("pathlib").Path(__file__).resolve().parents[1])
    monkeypatch.setattr(ladder, "evaluate", counted)
    fresh = app_ladder.run_ladder(cfg, tmp_path / "fresh")
    total = len(fine_calls)  # 2 re-rank calls, then the disturbance-off call
    assert total == 3 and fresh["resumed"] is None
    fine_calls.clear()
    monkeypatch.setattr(ladder, "evaluate", lambda *a, **k: counted(*a, stop_at=2, **k))
    with pytest.raises(KeyboardInterrupt):
        app_ladder.run_ladder(cfg, tmp_path / "cut")
    partial = np.load(tmp_path / "cut" / app_ladder.PARTIAL)
    assert int(partial["calls"]) == 1 and not (tmp_path / "cut" / "calibration_ladder.json").exists()
    fine_calls.clear()
    monkeypatch.setattr(ladder, "evaluate", counted)
    resumed = app_ladder.run_ladder({**cfg, "resume": True}, tmp_path / "cut")
    assert len(fine_calls) == total - 1  # the finished call is not run again
    assert resumed["resumed"]["fine_calls"] == 1
    for a, b in zip(fresh["families"], resumed["families"]):
        assert a["reranked"] == b["reranked"] and a["best"] == b["best"], a["name"]
