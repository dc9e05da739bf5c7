"""The robust preset's table (docs/robust.md): each run's error floor, the first trial
within 1.1x of it, cut trials, worst excursion and time saturated, from summary.json.

With noise or trial-varying disturbances the goal mu may be out of reach, so a run is
summarised by where its error settles: the floor is the median of max_j ||e(t_j)|| over
its last ``TAIL`` trials (its last trials, if fewer), and ``within`` the first trial
k whose max_j ||e(t_j)|| <= 1.1 x floor.
"""

from __future__ import annotations

import numpy as np

__all__ = ["TAIL", "FACTOR", "floor", "robust_rows", "condition", "tables", "claims"]

TAIL = 5  # trials whose median is the error floor
FACTOR = 1.1  # "within 1.1x of the floor"


def floor(errors) -> tuple:
    """(floor, first trial within FACTOR x floor) of a run's per-trial max ||e|| (None: NaN)."""
    e = np.asarray([np.nan if x is None else x for x in errors], dtype=np.float64)
    f = float(np.nanmedian(e[-TAIL:]))
    return f, int(np.argmax(e <= FACTOR * f))


def condition(label: str) -> dict:
    """The ``name=value`` parts of a run's label after its gain set (``arm.cross``)."""
    return dict(part.split("=", 1) for part in label.split()[1:])


def robust_rows(summary: dict) -> list:
    """One dict per run: gain set, algorithm, the conditions, converged, iterations, floor,
    within, cut trials, worst BEA-cylinder excursion [rad], time saturated (total [s])."""
    rows = []
    for r in summary["runs"]:
        f, within = floor(r["max_error_norm"])
        sat = [x for x in r.get("saturated_time", []) if x is not None]
        rows.append(dict(gain_set=r["gain_set"].split()[0], algorithm=r["algorithm"], **condition(r["gain_set"]),
                         converged=r["converged"], iterations=r["iterations"], floor=f, within=within,
                         cut_trials=r["cut_trials"], cylinder_excess=r["cylinder_excursion"]["excess"],
                         saturated=float(sum(sat)), saturated_first=float(sat[0]) if sat else 0.0,
                         first_cut=r["stop_joints"][0] is not None))
    return rows


def _cell(r: dict) -> str:
    """A run's outcome: the goal's trial, else its floor and the first trial within 1.1x of it."""
    head = f"k = {r['iterations']}" if r["converged"] else f"floor {r['floor']:.3g} from k = {r['within']}"
    return f"{head} ({r['cut_trials']} cut)"


def tables(rows: list) -> dict:
    """The page's markdown tables: outcome per condition and algorithm; excursion and saturation."""
    algos = list(dict.fromkeys(r["algorithm"] for r in rows))
    keys = [k for k in rows[0] if k not in ("gain_set", "algorithm", "converged", "iterations", "floor", "within",
                                            "cut_trials", "cylinder_excess", "saturated", "saturated_first",
                                            "first_cut")]
    groups: dict = {}
    for r in rows:
        groups.setdefault((r["gain_set"], *(r[k] for k in keys)), {})[r["algorithm"]] = r
    head = ["gain set", *keys, *(a.upper() for a in algos)]
    line = lambda cells: "| " + " | ".join(str(c) for c in cells) + " |"  # noqa: E731
    out = [line(head), line(["---"] * len(head))]
    for g, by in groups.items():
        out.append(line([*g, *(_cell(by[a]) for a in algos)]))
    outcome = "\n".join(out)
    out = [line(["algorithm", "worst excursion outside the ε-cylinder [rad]", "first trial saturated, most [s]",
                 "time saturated over the run, most [s]"]), line(["---"] * 4)]
    for a in algos:
        mine = [r for r in rows if r["algorithm"] == a]
        out.append(line([a.upper(), f"{max(r['cylinder_excess'] for r in mine):.3g}",
                         f"{max(r['saturated_first'] for r in mine):.3g}", f"{max(r['saturated'] for r in mine):.3g}"]))
    return dict(outcome=outcome, safety="\n".join(out))


def claims(rows: list) -> dict:
    """What docs/robust.md says of the preset's results, as values (tests/test_robust_doc.py)."""
    off = [r for r in rows if r.get("disturbance") == "off"]
    on = [r for r in rows if r.get("disturbance") == "on"]
    bea = [r for r in rows if r["algorithm"] == "bea"]
    others = [r for r in rows if r["algorithm"] != "bea"]
    binding = [r for r in rows if r.get("torque_limit") == "binding"]

    free = [r for r in off if r.get("torque_limit") != "binding"]
    limited = [r for r in off if r.get("torque_limit") == "binding"]

    def iters(sigma):  # the unlimited runs without the varying disturbance
        return {(r["gain_set"], r["algorithm"]): r["iterations"] for r in free if r["sensor_sigma"] == sigma}
    base, noisy = iters("0.0"), iters("0.001")
    return dict(
        off_free_all_converge=all(r["converged"] for r in free),
        off_limited_converge=sum(r["converged"] for r in limited), off_limited_runs=len(limited),
        floor_limited_min=min((r["floor"] for r in limited), default=float("nan")),
        floor_limited_max=max((r["floor"] for r in limited), default=float("nan")),
        on_none_converge=not any(r["converged"] for r in on),
        floor_on_min=min(r["floor"] for r in on), floor_on_max=max(r["floor"] for r in on),
        within_on_max=max(r["within"] for r in on),
        bea_excess_max=max(r["cylinder_excess"] for r in bea),
        others_excess_min=min(r["cylinder_excess"] for r in others),
        bea_inside=max(r["cylinder_excess"] for r in bea) < min(r["cylinder_excess"] for r in others),
        bea_first_unsaturated=all(r["saturated_first"] == 0.0 for r in binding if r["algorithm"] == "bea"),
        others_first_saturated=all(r["saturated_first"] > 0.0 for r in binding if r["algorithm"] != "bea"),
        bea_first_cut=all(r["first_cut"] for r in bea),
        bea_most_saturated=max(r["saturated"] for r in bea) > max(r["saturated"] for r in others),
        noise_extra_max=max(noisy[k] - base[k] for k in base),
        noise_extra_min=min(noisy[k] - base[k] for k in base),
        runs=len(rows),
    )
