"""The laws preset's record and table (docs/laws.md#the-comparison), from its summary.json.

``python -m jilc.results.laws SUMMARY OUT`` writes the record committed as
docs/results/laws.json: per run its gain set, law (the label after ``set/``, the
paper's ``model_based`` without one), the encoder's noise sigma, algorithm, outcome,
max_j ||e(t_j)||_2 per trial, the norm-optimal runs' largest CG relative residual,
and its certificate.
"""

from __future__ import annotations

import json
import sys

import numpy as np

from .atomic import atomic_write_text

__all__ = ["record", "runs", "table", "agreement", "main"]

GROWTH = 10.0  # "diverges": a run that diverged or whose error norm grew this much over trial 0's


def runs(summary: dict) -> list:
    """One dict per run of a laws job's summary (see the module doc)."""
    certs = summary.get("certificates") or [None] * len(summary["runs"])
    out = []
    for r, c in zip(summary["runs"], certs):
        head, *cond = r["gain_set"].split()
        gain_set, _, law = head.partition("/")
        sigma = dict(x.split("=", 1) for x in cond).get("sensor_sigma", "0.0")
        res = [x for x in r.get("cg_residual", []) if x is not None]
        out.append(dict(gain_set=gain_set, law=law or "model_based", sigma=float(sigma), algorithm=r["algorithm"],
                        converged=r["converged"], diverged=r["diverged"], iterations=r["iterations"],
                        cut_trials=r["cut_trials"], final_error=max(x for x in r["final_max_abs_error"]
                                                                  if x is not None) if not r["diverged"] else None,
                        error_norm=r["max_error_norm"], cylinder_excess=r["cylinder_excursion"]["excess"],
                        cg_residual=max(res) if res else None, certificate=c))
    return out


def record(summary: dict, command: str) -> dict:
    """The committed record: the command, the grid, the engine's wall time and :func:`runs`."""
    cfg = summary["config"]
    return dict(command=command, dt=summary.get("dt", cfg["sim"]["dt"]), max_iterations=cfg["ilc"]["max_iterations"],
                mu=cfg["ilc"]["mu"], wall_time_s=summary["wall_time_s"], law=cfg["law"], runs=runs(summary))


def _cell(r: dict) -> str:
    if r["diverged"]:
        return "diverged"
    head = f"**k = {r['iterations']}**" if r["converged"] else f"{r['final_error']:.2e}"
    return f"{head} ({r['cut_trials']} cut)"


def table(rec: dict) -> str:
    """Per law and gain set: each (noise, algorithm)'s outcome (the goal's trial in bold,
    else max_i |e_i| of the last trial [rad]; cut trials) and the certificate."""
    rows, cols = {}, []
    for r in rec["runs"]:
        rows.setdefault((r["law"], r["gain_set"]), {})[(r["sigma"], r["algorithm"])] = r
        if (r["sigma"], r["algorithm"]) not in cols:
            cols.append((r["sigma"], r["algorithm"]))
    label = {"bea": "BEA", "co": "CO", "ilc": "ilc"}
    head = ["law", "set"] + [f"{label[a]}, σ = {s:g}" for s, a in cols] + ["ρ", "σ_max"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for (law, gset), by in rows.items():
        c = next(iter(by.values()))["certificate"] or {}
        cert = [f"{c['rho']:.3g}" if c else "", f"{c['sigma']:.3g}" if c else ""]
        lines.append("| " + " | ".join([law, gset[-1]] + [_cell(by[k]) for k in cols] + cert) + " |")
    return "\n".join(lines)


def agreement(rec: dict) -> dict:
    """The certificates against the noise-free plain-ILC runs (the certificate ignores the
    stop rules and the noise): for the runs predicted divergent (rho > 1), whether each
    diverged or grew GROWTH x; for those predicted monotone (sigma < 1), whether each
    error norm is non-increasing; for those predicted convergent (rho < 1), whether each
    ends below trial 0's."""
    plain = [r for r in rec["runs"] if r["algorithm"] == "ilc" and r["sigma"] == 0 and r["certificate"]]

    def grew(r):
        e = np.asarray([np.nan if x is None else x for x in r["error_norm"]])
        return bool(r["diverged"] or np.nanmax(e) >= GROWTH * e[0])

    def monotone(r):
        e = np.asarray([x for x in r["error_norm"] if x is not None])
        return bool(not r["diverged"] and np.all(np.diff(e) <= 0))

    def below(r):
        e = [x for x in r["error_norm"] if x is not None]
        return bool(not r["diverged"] and e[-1] < e[0])

    div = [r for r in plain if r["certificate"]["rho"] > 1]
    mono = [r for r in plain if r["certificate"]["sigma"] < 1]
    conv = [r for r in plain if r["certificate"]["rho"] < 1]
    name = lambda r: f"{r['gain_set']}/{r['law']}"  # noqa: E731
    return dict(plain=len(plain), divergent=[name(r) for r in div], divergent_grew=[grew(r) for r in div],
                monotone=[name(r) for r in mono], monotone_held=[monotone(r) for r in mono],
                convergent=[name(r) for r in conv], convergent_below=[below(r) for r in conv],
                counts=dict(divergent=len(div), monotone=len(mono), convergent=len(conv),
                            divergent_grew=sum(grew(r) for r in div)),
                divergent_rho_excess=max((r["certificate"]["rho"] - 1 for r in div), default=0.0),
                divergent_cg_residual=min((r["cg_residual"] for r in div if r["cg_residual"] is not None),
                                          default=None))


def main(argv=None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    src, dst, command = argv[0], argv[1], " ".join(argv[2:]) or "python -m jilc +experiment=laws"
    with open(src) as f:
        summary = json.load(f)
    atomic_write_text(dst, json.dumps(record(summary, command), indent=1) + "\n")


if __name__ == "__main__":
    main()
