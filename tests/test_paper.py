"""The paper's experiment: 3 gain sets x BEA, CO, disturbance on, dt = 1e-3, one batch.

Two models: the first guess (``jilc.paper_robot()`` / ``paper_estimate()``, the
README's "first guess" column of "Reproducing the paper") and the default model
(``jilc.calibrated_model()``), whose counts, claims and provenance are recorded in
docs/results/calibration.json by the parsimony ladder (docs/calibration.md). The
engine is deterministic on a given machine, so counts are asserted exactly. The
claims are those of jilc.calibrate.score.CLAIM_NAMES (docs/model.md section 8).
"""

import json
from pathlib import Path


import numpy as np
import pytest

import jilc
from jilc.calibrate.score import CLAIM_NAMES, PAPER_ITERATIONS, PAPER_SET1_FINAL, score

SETS = ("set1", "set2", "set3")
DT = 1e-3
EPS = 0.3  # the paper's BEA radius (the default)
MU = 0.005  # the paper's accuracy goal (3.6) (the default)

# README, "Reproducing the paper", the first guess at dt = 1e-3: (BEA, CO) per gain set.
README_ITERATIONS = {"set1": (18, 12), "set2": (24, 20), "set3": (26, 24)}
README_CUT_TRIALS = {"set1": (10, 2), "set2": (8, 2), "set3": (11, 4)}
RESULT = Path(__file__).resolve().parent.parent / "docs" / "results" / "calibration.json"
SUMMARIES = RESULT.parent / "paper"  # the main jobs' summary.json that docs/paper.md renders
PRINTED = "{:.2e}"  # the console's format: three significant figures


@pytest.fixture(scope="module")
def paper():
    gains = jilc.stack_gains([jilc.paper_gains(s) for s in SETS for _ in range(2)])
    algos = ["bea", "co"] * 3
    return jilc.run_ilc(jilc.paper_robot(), jilc.paper_estimate(), gains, algos, dt=DT)


def _by_set(values):
    """(6,) in batch order -> {set: (BEA, CO)} as Python ints."""
    values = np.asarray(values).reshape(3, 2)
    return {s: tuple(int(v) for v in values[i]) for i, s in enumerate(SETS)}


def test_all_six_runs_converge_within_100_iterations(paper):
    assert paper.converged.all() and not paper.diverged.any()
    assert (paper.iterations < 100).all()
    # the goal trial ran to T and is below mu on every joint (the disturbance is on)
    final = paper.final_max_abs_error
    assert (final < 0.005).all()
    last = paper.iterations
    assert not paper.cut[np.arange(6), last].any()
    print("\niterations", paper.iterations.tolist(), "cut trials", paper.cut_trials.tolist())


def test_the_run_is_the_papers_setting(paper):
    """What the counts below are measured under: disturbance (3.7) on, eps, mu, dt."""
    np.testing.assert_array_equal(paper.disturbance_scale, 1.0)
    np.testing.assert_array_equal(paper.eps, EPS)
    np.testing.assert_array_equal(paper.mu, MU)
    assert paper.algorithm == ("bea", "co") * 3
    assert paper.substeps == 1 and paper.t.size == 6283 + 1  # N = round(2 pi / 1e-3)
    assert paper.dt == pytest.approx(2 * np.pi / 6283, rel=1e-15)


def test_iteration_counts_are_the_readmes(paper):
    assert _by_set(paper.iterations) == README_ITERATIONS


def test_cut_trial_counts_are_the_readmes(paper):
    assert _by_set(paper.cut_trials) == README_CUT_TRIALS


def test_co_needs_fewer_iterations_than_bea_for_every_set(paper):
    """Paper claim 1."""
    it = paper.iterations.reshape(3, 2)
    assert (it[:, 1] < it[:, 0]).all(), it


def test_both_algorithms_reject_the_disturbance_for_every_set(paper):
    """Paper claim 2: every run reaches mu with the disturbance on, and its goal trial
    is the first that meets the goal: every earlier trial was cut or missed mu."""
    assert paper.converged.all() and (paper.disturbance_scale == 1.0).all()
    assert (paper.final_max_abs_error < MU).all()
    for b in range(6):
        k = paper.iterations[b]
        missed = paper.cut[b, :k] | (paper.max_abs_error[b, :k].max(axis=1) >= MU)
        assert missed.all(), (b, k, missed)


def test_set2_gives_fewer_bea_cut_trials_than_set1(paper):
    """Paper claim 3: higher feedback gains (set 2) interrupt fewer BEA trials."""
    g1, g2 = jilc.paper_gains("set1"), jilc.paper_gains("set2")
    assert (np.diag(g2.Kp) > np.diag(g1.Kp)).all() and (np.diag(g2.Kv) > np.diag(g1.Kv)).all()
    cuts = paper.cut_trials.reshape(3, 2)
    assert cuts[1, 0] < cuts[0, 0], cuts


def test_set2_needs_more_iterations_than_set1_for_both_algorithms(paper):
    """Paper claim 4: lower learning gains (set 2) raise the iteration counts."""
    g1, g2 = jilc.paper_gains("set1"), jilc.paper_gains("set2")
    assert (np.diag(g2.Lp) < np.diag(g1.Lp)).all() and (np.diag(g2.Lv) < np.diag(g1.Lv)).all()
    it = paper.iterations.reshape(3, 2)
    assert (it[1] > it[0]).all(), it


def test_bea_error_norm_is_capped_at_eps(paper):
    """Fig. 3: cut BEA trials stop on the hypercylinder, ||e|| within one step of eps."""
    bea = paper.error_norm_max[0::2]
    cut = paper.cut[0::2]
    assert (bea[cut] >= 0.3).all() and (bea[cut] < 0.31).all()
    co_cut = paper.cut[1::2]
    assert (paper.error_norm_max[1::2][co_cut] > 0.3).any()  # CO allows larger deviations


# --- the default model (jilc.model.calibrated), recorded by the ladder ---------------------


@pytest.fixture(scope="module")
def record():
    summary = json.loads(RESULT.read_text())
    by_name = {f["name"]: f for f in summary["families"]}
    return summary, by_name[summary["default"]["family"]]


@pytest.fixture(scope="module")
def calibrated():
    """The default's six runs at dt = 1e-3 with the disturbance, and without it."""
    robot, estimate, kw = jilc.calibrated_model()
    gains = jilc.stack_gains([jilc.paper_gains(s) for s in SETS for _ in range(2)] * 2)
    scale = np.repeat([kw["disturbance_scale"], 0.0], 6)
    res = jilc.run_ilc(robot, estimate, gains, ["bea", "co"] * 6, dt=1e-3, max_iterations=30,
                       **dict(kw, disturbance_scale=scale))
    on, off = slice(0, 6), slice(6, 12)
    s = score(res.iterations[None, on], res.converged[None, on], res.cut[None, on], res.stop_joint[None, on],
              max_iterations=30, iterations_off=res.iterations[None, off], converged_off=res.converged[None, off])
    return res, s, robot, estimate


def test_the_result_file_records_its_provenance(record):
    summary, default = record
    prov = summary["provenance"]
    assert len(prov["commit"]) == 40 and int(prov["commit"], 16) >= 0
    assert prov["seed"] == summary["settings"]["seed"] and prov["command"].startswith("python -m jilc.calibrate")
    assert summary["paper"]["iterations"] == PAPER_ITERATIONS.tolist()
    assert summary["paper"]["claims"] == list(CLAIM_NAMES)
    names = [f["name"] for f in summary["families"]]
    frees = [f["free"] for f in summary["families"] if not f["relaxation"]]
    assert frees == sorted(frees) and len(names) == len(set(names))
    for f in summary["families"]:
        assert f["screened"] >= 1 and len(f["reranked"]) >= 1, f["name"]
        for r in f["reranked"]:  # the re-ranked variants: counts at both steps
            assert len(r["coarse"]["iterations"]) == 6 and len(r["fine"]["iterations"]) == 6
        assert f["best"]["fine"]["iterations"] == f["reranked"][0]["fine"]["iterations"]
    assert summary["settings"]["dt"] == 1e-3 and summary["settings"]["fine_dt"] == 1e-5
    assert not default["relaxation"]
    screen = prov["screen"]  # the screen was recorded by an earlier run: its own provenance
    assert len(screen["commit"]) == 40 and screen["seed"] == prov["seed"] and screen["settings"]["dt"] == 1e-3
    lad = summary["ladder"]
    for f in summary["families"]:  # each family's best of the screen re-ranked, as many as the settings say
        want = min(lad["rerank_discrete"], f["screened"]) if f["name"] in ("uniform_mass", "one_link_mass") \
            else lad["rerank"]
        assert len(f["reranked"]) == want, f["name"]
        assert sorted(r["screen_rank"] for r in f["reranked"]) == list(range(want)), f["name"]
    assert summary["reranked"] == sum(len(f["reranked"]) for f in summary["families"])
    assert summary["fine_variants_per_s"] == pytest.approx(summary["reranked"] / summary["rerank_seconds"])


def test_calibrated_py_is_the_result_files_default(record):
    best = record[1]["best"]
    c = jilc.model.calibrated.CALIBRATED
    assert c["radius"] == pytest.approx(best["radius"], rel=1e-5)
    for name, key in (("mass_scale", "mass"), ("com_scale", "com"), ("inertia_scale", "inertia")):
        np.testing.assert_allclose(c[name], [best[f"{key}_{j}"] for j in (1, 2, 3)], rtol=1e-5)
    assert c["co_margin"] == pytest.approx(best["co_margin"], rel=1e-5)
    assert c["disturbance_placement"] == best["placement"] and c["disturbance_scale"] == best["scale"] == 1.0


def test_the_defaults_six_runs_at_1e3_are_the_recorded_counts(calibrated, record):
    res, s, robot, estimate = calibrated
    coarse = record[1]["best"]["coarse"]
    assert s.iterations[0].tolist() == coarse["iterations"]
    assert s.cut_trials[0].tolist() == coarse["cut_trials"]
    assert (s.main_joint[0] + 1).tolist() == coarse["bea_main_joint"]
    assert res.iterations[6:].tolist() == coarse["iterations_disturbance_off"]
    assert abs(jilc.contraction_factor(robot, estimate) - 0.9282) < 5e-4  # the paper's rho


@pytest.mark.parametrize("k,name", list(enumerate(CLAIM_NAMES)))
def test_each_claim_of_the_default_at_1e3_is_as_recorded(calibrated, record, k, name):
    """The seven claims (jilc.calibrate.score), re-measured at dt = 1e-3 against the record."""
    assert bool(calibrated[1].claims[0, k]) == record[1]["best"]["coarse"]["claims"][name]


def test_the_defaults_claims_at_1e5_are_recorded_for_all_seven(record):
    fine = record[1]["best"]["fine"]
    assert list(fine["claims"]) == list(CLAIM_NAMES)
    assert all(isinstance(v, bool) for v in fine["claims"].values())  # claim 7 evaluated at 1e-5 too
    assert fine["distance"] == int(np.abs(np.asarray(fine["iterations"]) - PAPER_ITERATIONS).sum())


def test_the_held_out_final_errors_are_the_log_ratio_of_the_recorded_errors(record):
    best = record[1]["best"]
    ratio = np.log10(np.asarray(best["set1_final_error"]) / PAPER_SET1_FINAL)
    np.testing.assert_allclose(best["set1_final_log10_ratio"], ratio, atol=1e-3)
    assert (np.asarray(best["set1_final_error"]) < MU).all()  # the goal trial is below mu


def test_the_defaults_final_errors_at_1e3_are_below_mu_and_near_the_papers(calibrated):
    """Set 1's final max |e_i| at dt = 1e-3 within a factor of 10 of the paper's (held out)."""
    res = calibrated[0]
    final = res.final_max_abs_error[:2]
    assert (final < MU).all()
    assert (np.abs(np.log10(final / PAPER_SET1_FINAL)) < 1.0).all(), final.tolist()


def test_docs_calibration_renders_the_result_files_tables(record):
    """docs/calibration.md renders each table of the result file (docs/hooks.py:
    markdown_tables of calibration.json, ranges_table of calibration_screen.json)."""
    from jilc.app.calibration.ladder import markdown_tables

    doc = (RESULT.parent.parent / "calibration.md").read_text()
    for name in [*markdown_tables(record[0]), "ranges"]:
        assert "{{ calibration.tables.%s }}" % name in doc, name
    screens = json.loads((RESULT.parent / "calibration_screen.json").read_text())
    assert [f["name"] for f in record[0]["families"]] == list(screens)
    for f in record[0]["families"]:  # the screen file holds every screened variant
        assert len(screens[f["name"]]["distance"]) == f["screened"]


def test_no_screened_variant_holds_claim_5_within_two(record):
    """docs/calibration.md: 30 screened variants hold claim 5, none with its counts within
    +-2; the closest is at distance 14, in the family radius."""
    screens = json.loads((RESULT.parent / "calibration_screen.json").read_text())
    held, closest = 0, {}
    for name, s in screens.items():
        claim5 = np.asarray(s["claims"], bool)[:, 4]
        within = np.abs(np.asarray(s["iterations"]) - PAPER_ITERATIONS).max(axis=1) <= 2
        assert not (claim5 & within).any(), name
        held += int(claim5.sum())
        if claim5.any():
            closest[name] = int(np.asarray(s["distance"])[claim5].min())
    assert held == 30 and min(closest.values()) == 14 and closest["radius"] == 14
    import sys

    sys.path.insert(0, str(RESULT.parents[1]))  # docs/hooks.py renders these numbers
    from hooks import claim5_stats

    assert claim5_stats(screens) == dict(screened=920, held=30, within=0, closest=14, closest_family="radius")


def test_the_recorded_settings_are_those_docs_calibration_states(record):
    summary = record[0]
    s, lad = summary["provenance"]["screen"]["settings"], summary["ladder"]  # the screen's settings
    assert (s["samples"], s["refine_best"], s["refine_per"], s["max_iterations"]) == (128, 4, 16, 30)
    assert summary["settings"]["max_iterations"] == 30 and lad["samples_per_free"] == 32
    screened = {f["name"]: f["screened"] for f in summary["families"]}
    for f in summary["families"]:  # min(128, 32 x free) drawn, then 4 x 16 around the best
        expect = {"uniform_mass": 6, "one_link_mass": 18}.get(f["name"], min(128, 32 * max(f["free"], 1)) + 64)
        assert screened[f["name"]] == expect, f["name"]


# --- the committed summaries that docs/paper.md renders --------------------------------


def _summary(name: str) -> dict:
    """(gain set, algorithm) -> the run's record in the committed summary.json ``name``."""
    runs = json.loads((SUMMARIES / name).read_text())["runs"]
    return {(r["gain_set"], r["algorithm"]): r for r in runs}


def _agrees_with(result, runs: dict):
    for b, (s, a) in enumerate((s, a) for s in SETS for a in ("bea", "co")):
        r = runs[(s, a)]
        assert (r["iterations"], r["cut_trials"], r["converged"]) == (
            int(result.iterations[b]), int(result.cut_trials[b]), bool(result.converged[b])), (s, a)
        assert [PRINTED.format(x) for x in r["final_max_abs_error"]] == \
            [PRINTED.format(x) for x in result.final_max_abs_error[b]], (s, a)


def test_the_committed_first_guess_summary_is_this_run(paper):
    _agrees_with(paper, _summary("first_guess_dt1e-3.json"))


def test_the_committed_main_job_summary_is_the_defaults_runs(calibrated):
    _agrees_with(calibrated[0], _summary("calibrated_dt1e-3.json"))


def test_the_committed_all_algorithms_summary_has_the_main_jobs_bea_and_co(calibrated):
    runs = _summary("algorithm_all_dt1e-3.json")
    _agrees_with(calibrated[0], {k: v for k, v in runs.items() if k[1] != "ilc"})
    assert {a for _, a in runs} == {"bea", "co", "ilc"}


def test_the_pages_reading_of_the_ladder(record):
    """docs/calibration.md, "Results": what each family's best at 1e-5 holds and fails."""
    summary, default = record
    fams = {f["name"]: f for f in summary["families"]}
    failed = {n: {k + 1 for k, v in enumerate(f["best"]["fine"]["claims"].values()) if v is False}
              for n, f in fams.items()}
    fine = {n: f["best"]["fine"] for n, f in fams.items()}
    assert not any(f["best"]["meets_goal_fine"] or f["best"]["meets_goal_coarse"] for f in fams.values())
    for f in fams.values():  # none of the re-ranked meets the goal at 1e-5 (counts within 2, claims 1-6)
        for r in f["reranked"]:
            near = np.abs(np.asarray(r["fine"]["iterations"]) - PAPER_ITERATIONS).max() <= 2
            assert not (near and all(list(r["fine"]["claims"].values())[:6])), f["name"]
    assert default["name"] == "per_link_inertial" and failed["per_link_inertial"] == {5}
    assert fine["per_link_inertial"]["score"] == 14 and default["free"] == 8
    assert np.abs(np.asarray(fine["per_link_inertial"]["iterations"]) - PAPER_ITERATIONS).max() <= 2
    # radius: the same score, distance and claims, BEA set 3 at 18 against 13; one more free unknown
    assert failed["radius"] == {5} and (fine["radius"]["score"], fine["radius"]["distance"]) == (14, 9) == (
        fine["per_link_inertial"]["score"], fine["per_link_inertial"]["distance"])
    off = np.asarray(fine["radius"]["iterations"]) - PAPER_ITERATIONS
    assert np.flatnonzero(np.abs(off) > 2).tolist() == [4] and fine["radius"]["iterations"][4] == 18
    assert fams["radius"]["free"] == default["free"] + 1
    assert failed["per_link_mass"] == {5} and (fine["per_link_mass"]["distance"], fine["per_link_mass"]["score"]) == (11, 16)
    assert fine["co_margin"]["distance"] == 7 == min(f["distance"] for f in fine.values())
    for n in ("one_link_mass", "co_margin"):  # claim 4: BEA set 2 not above set 1
        assert failed[n] == {4, 5} and fine[n]["iterations"][2] <= fine[n]["iterations"][0], n
    relaxed = fams["co_margin+amplitude"]
    assert relaxed["relaxation"] and failed[relaxed["name"]] == {5, 7}
    assert (fine[relaxed["name"]]["distance"], fine[relaxed["name"]]["score"]) == (8, 13)
    assert failed["uniform_mass"] == {5, 6, 7}
    assert all(isinstance(v, bool) for f in fine.values() for v in f["claims"].values())  # claim 7 run for all
    plain = [f for f in fams.values() if not f["relaxation"]]  # the default: the lowest score at 1e-5
    assert min(plain, key=lambda f: (f["best"]["fine"]["score"], f["best"]["fine"]["distance"], f["free"]))["name"] \
        == "per_link_inertial"
    best = default["best"]  # "Claim 7 holds at both steps: ... the same as with it"
    for step in ("coarse", "fine"):
        assert best[step]["iterations_disturbance_off"] == best[step]["iterations"], step
        assert best[step]["claims"]["disturbance_little_effect"] is True, step
