"""Config -> :class:`Experiment`: the runs of one job as plain arrays, checked by the engine.

:func:`build_experiment` takes a plain dict (from Hydra or a notebook). Types and
list lengths are config parsing and are checked here (and by the schema); every
range is the engine's to check: the batch goes through :func:`jilc.engine.prepare`,
the one validation of run_ilc's arguments, and its errors are re-keyed to config
keys (:mod:`jilc.app.errors`).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import jax
import numpy as np

from ..engine.batch import check_positive_int, prepare
from ..engine.gains import GAIN_FIELDS, Gains, stack_gains
from ..engine.memory import check_memory
from ..model.paper_signals import desired, disturbance
from ..model.references import load_waypoints_csv, sines, waypoints
from ..model.robot import PAPER_AXES, PAPER_MASSES, Robot, paper_estimate, paper_robot
from ..model.variants import with_link_errors
from .errors import ConfigError, argument_name, config_error
from .schema import typed_config

__all__ = ["Experiment", "build_experiment"]


@dataclass(frozen=True)
class Experiment:
    """Everything one job runs, as plain arrays (the numerics never see the config)."""

    robot: Robot
    estimate: Robot
    gains: Gains  # (B, n, n) each
    algorithms: tuple  # (B,) str
    gain_sets: tuple  # (B,) label of each run's gains
    kwargs: dict  # the other run_ilc keyword arguments (dt, ..., reference, disturbance)
    grid: dict | None  # (B,) grid axes when the job is an in-process grid

    @property
    def batch(self) -> int:
        return len(self.algorithms)


def _array(key: str, value, shapes=None) -> np.ndarray:
    """``value`` as float64 of one of ``shapes`` (None: any), else a ConfigError naming ``key``."""
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        a = None
    if a is None and shapes is None:
        raise ConfigError(f"{key}: expected numbers, got {value!r}")
    if shapes is not None and (a is None or a.shape not in shapes):
        want = " or ".join("a number" if s == () else f"a list of {s[0]}" if len(s) == 1 else
                           f"a {s[0]}x{s[1]} list" for s in shapes)
        raise ConfigError(f"{key}: expected {want}, got {value!r}")
    return a


def _models(cfg: dict) -> tuple:
    """The true robot and the estimate (paper_robot / paper_estimate check the values)."""
    if cfg["robot"]["kind"] != "paper":
        return _urdf_models(cfg)
    r, e = cfg["robot"], cfg["estimate"]
    n = len(PAPER_AXES)  # the paper chain's joints; everything after this uses robot.n
    masses = _array("robot.masses", r["masses"], [(n,)])
    friction = {f: _array(f"robot.{f}", r[f], [(), (n,)]) for f in ("viscous", "coulomb")}
    scale = _array("estimate.mass_scale", e["mass_scale"], [(), (n,)])
    errors = dict(com_scale=_array("estimate.com_scale", e["com_scale"], [(), (n,)]),
                  inertia_scale=None if e["inertia_scale"] is None else
                  _array("estimate.inertia_scale", e["inertia_scale"], [(), (n,)]))
    radii = {k: _array(f"{k}.radius", cfg[k]["radius"], [(), (n,)]) for k in ("robot", "estimate")}
    try:
        robot = paper_robot(radii["robot"], masses=masses, gravity=r["gravity"], **friction)
        # The estimate's masses are the robot's x mass_scale (paper_estimate scales PAPER_MASSES).
        estimate = paper_estimate(radii["estimate"], mass_scale=scale * masses / np.asarray(PAPER_MASSES),
                                  gravity=robot.gravity, viscous=robot.viscous, coulomb=robot.coulomb, **errors)
        if e["masses"] is not None:  # explicit parameters (e.g. an identified estimate)
            estimate = _explicit(estimate, e, n)
        if e["target_rho"] is not None:  # the same errors, raised to the power that gives target_rho
            estimate = _to_rho(robot, estimate, e["target_rho"])
    except ConfigError:  # already named by its key (explicit parameters)
        raise
    except ValueError as err:
        raise config_error(err) from None
    return robot, estimate


ROBOT_KINDS = ("paper", "urdf")
REFERENCE_KINDS = ("paper", "sines", "waypoints")
DISTURBANCE_KINDS = ("paper", "sines")
CO_BOXES = ("limits", "reference")


def _choice(key: str, value, options) -> str:
    if value not in options:
        raise ConfigError(f"{key}: unknown option {value!r}; expected one of {list(options)}")
    return value


def _urdf_chain(cfg: dict):
    """robot=urdf: the chain of robot.path (or of example-robot-data's robot.name) from
    robot.base to robot.tip (:func:`jilc.model.urdf.load_chain`), gravity robot.gravity."""
    from pathlib import Path

    from ..model import urdf

    r = cfg["robot"]
    _choice("robot.kind", r["kind"], ROBOT_KINDS)
    gravity = _array("robot.gravity", r["gravity"], [(3,)])
    if r["path"] is not None:
        key, path = "robot.path", Path(r["path"])
        if not path.is_file():
            raise ConfigError(f"robot.path: no such file {r['path']!r}")
    elif r["name"] is not None:
        key = "robot.name"
        try:
            path = urdf.example_robot_urdf(r["name"])
        except (ValueError, LookupError, ImportError, OSError) as err:
            raise ConfigError(f"robot.name: {err}") from None
    else:
        raise ConfigError("robot.path: robot=urdf needs robot.path (a URDF file) or robot.name (e.g. ur5)")
    try:
        return _load_chain(str(path), path.stat().st_mtime_ns, r["base"], r["tip"], tuple(gravity.tolist()))
    except (ValueError, KeyError, OSError) as err:
        message = str(err).strip("'\"")
        key = next((f"robot.{k}" for k in ("tip", "base") if f"{k} link" in message or f"{k}=" in message), key)
        raise ConfigError(f"{key}: {message}") from None


@functools.lru_cache(maxsize=8)
def _load_chain(path: str, mtime_ns: int, base, tip, gravity: tuple):
    """One parse per URDF file version and chain in a process (build_experiment asks twice)."""
    from ..model.urdf import load_chain

    return load_chain(path, base=base, tip=tip, gravity=gravity)


def _urdf_models(cfg: dict) -> tuple:
    """robot=urdf: the chain's robot (friction robot.viscous, robot.coulomb), and the estimate:
    the same chain with link i's mass, COM and inertia x estimate.{mass,com,inertia}_scale[i]
    (inertia_scale null: with the mass) (:func:`jilc.with_link_errors`)."""
    from ..model.robot import validate_robot

    chain = _urdf_chain(cfg)
    r, e = cfg["robot"], cfg["estimate"]
    n = chain.robot.n
    # robot.viscous and robot.coulomb add to the URDF's <dynamics> damping and friction.
    friction = {f: getattr(chain.robot, f) + _array(f"robot.{f}", r[f], [(), (n,)]) for f in ("viscous", "coulomb")}
    scales = {k: _array(f"estimate.{k}", e[k], [(), (n,)]) for k in ("mass_scale", "com_scale")}
    scales["inertia_scale"] = (scales["mass_scale"] if e["inertia_scale"] is None else
                               _array("estimate.inertia_scale", e["inertia_scale"], [(), (n,)]))
    try:
        robot = chain.robot._replace(**friction)
        validate_robot(robot, "robot")
        estimate = with_link_errors(robot, **scales)
        validate_robot(estimate, "estimate")
        if e["target_rho"] is not None:
            if n > 4:  # scale_to_rho bisects rho on a grid of 12^n angles
                raise ConfigError(f"estimate.target_rho: a search over 12^{n} angles per step; give the "
                                  "errors themselves for n > 4")
            estimate = _to_rho(robot, estimate, e["target_rho"], scales)
    except ValueError as err:
        if isinstance(err, ConfigError):
            raise
        name = argument_name(err) or ""
        raise (ConfigError(f"estimate.{err}") if name.split(".")[0] in scales else config_error(err)) from None
    return robot, estimate


def _joint_limits(cfg: dict) -> tuple | None:
    """(lower, upper) (n,) of the URDF's joint limits; None for the paper's arm or a chain
    with a joint without them (:class:`jilc.model.urdf.UrdfChain`)."""
    if cfg["robot"]["kind"] != "urdf":
        return None
    chain = _urdf_chain(cfg)
    return None if chain.lower is None or chain.upper is None else (chain.lower, chain.upper)


def _signals(cfg: dict, n: int) -> tuple:
    """(reference, disturbance) of the config: hashable callables of t (see jilc.model.references)."""
    ref, dist = cfg["reference"], cfg["disturbance"]
    kind = _choice("reference.kind", ref["kind"], REFERENCE_KINDS)
    try:
        if kind == "paper":
            reference = desired
            if n != 3:
                raise ValueError(f"reference.kind: the paper's q_d (3.3) has 3 joints, the robot {n}; "
                                 "use reference=sines or reference=waypoints")
        elif kind == "sines":
            reference = sines(ref["amplitudes"], ref["frequencies"], ref["phases"], ref["offsets"],
                              n=n, prefix="reference.")
        else:
            times, positions = ((ref["times"], ref["positions"]) if ref["csv"] is None else
                                load_waypoints_csv(ref["csv"], n, prefix="reference."))
            reference = waypoints(times, positions, n=n, prefix="reference.")
            if reference.times[-1] > cfg["sim"]["T"]:
                raise ValueError(f"reference.times: the last waypoint, at {reference.times[-1]:g}, is past "
                                 f"the trial's end sim.T = {cfg['sim']['T']:g}; set sim.T")
        if _choice("disturbance.kind", dist["kind"], DISTURBANCE_KINDS) == "paper":
            eta = disturbance
            if n != 3 and dist["scale"] == 0.0:  # disturbance=off: no eta, on any robot
                eta = sines(0.0, 0.0, n=n, disturbance=True)
            elif n != 3:
                raise ValueError(f"disturbance.kind: the paper's eta (3.7) has 3 joints, the robot {n}; "
                                 "use disturbance=sines or disturbance.scale=0")
        else:
            eta = sines(dist["amplitudes"], dist["frequencies"], dist["phases"], dist["offsets"],
                        n=n, prefix="disturbance.", disturbance=True)
    except (ValueError, TypeError) as err:
        raise ConfigError(str(err)) from None
    return reference, eta


def _check_inside_limits(reference, limits, T: float) -> None:
    """The reference stays strictly inside the robot's joint limits over [0, T]."""
    if limits is None:
        return
    t = np.linspace(0.0, T, 20_001)
    q = np.asarray(reference(t)[0], dtype=np.float64)
    for i, (lo, hi) in enumerate(zip(*limits)):
        below, above = q[:, i].min() <= lo, q[:, i].max() >= hi
        if below or above:
            j = int(np.argmin(q[:, i]) if below else np.argmax(q[:, i]))
            raise ConfigError(f"reference: q_d of joint {i + 1} reaches {q[j, i]:.6g} at t = {t[j]:.4g}, outside "
                              f"its URDF limits [{lo:.6g}, {hi:.6g}]")


def _explicit(estimate, e: dict, n: int):
    """``estimate``'s kinematics with estimate.masses, .coms and .inertias (all three given)."""
    from ..model.robot import validate_robot

    shapes = dict(masses=(n,), coms=(n, 3), inertias=(n, 3, 3))
    for k in shapes:
        if e[k] is None:
            raise ConfigError(f"estimate.{k}: must be given with estimate.masses (explicit parameters), got null")
    explicit = estimate._replace(**{k: _array(f"estimate.{k}", e[k], [s]) for k, s in shapes.items()})
    try:
        validate_robot(explicit, "estimate")
    except ValueError as err:  # named as given (not via estimate.mass_scale)
        raise ConfigError(str(err)) from None
    return explicit


def _to_rho(robot, estimate, target, factors=None):
    """``estimate`` with its per-link errors relative to ``robot`` (``factors``, or read off
    the two) scaled to rho = ``target``."""
    from ..model.robot import take_robot
    from ..model.variants import scale_to_rho

    factors = factors or dict(mass_scale=estimate.masses / robot.masses,
                   com_scale=np.linalg.norm(estimate.coms, axis=-1) / np.linalg.norm(robot.coms, axis=-1),
                   inertia_scale=np.trace(estimate.inertias, axis1=-2, axis2=-1)
                   / np.trace(robot.inertias, axis1=-2, axis2=-1))
    scaled, rho, reached = scale_to_rho(robot, float(target), **factors)
    if not reached[0]:
        raise ValueError(f"estimate.target_rho: these errors reach no rho = {target} "
                         f"(at most {rho[0]:.4g}); make them larger")
    return take_robot(scaled, 0)


def _gain_set(spec: dict, key: str, n: int) -> Gains:
    """One gain set of the config as (n, n) matrices (a list of n is a diagonal)."""
    mats = {}
    for f in GAIN_FIELDS:
        a = _array(f"{key}.{f}", spec[f], [(n,), (n, n)])
        mats[f] = np.diag(a) if a.ndim == 1 else a
    return Gains(**mats)


def _named_sets(cfg: dict, n: int) -> dict:
    """label -> (config key, unscaled Gains) for every name of ``gain_sets``."""
    sets, custom = cfg["gains"]["sets"], cfg["gains"]["custom"]
    names = list(cfg["gain_sets"])
    if any(v is not None for v in custom.values()) and "custom" not in names:
        names.append("custom")
    if not names:
        raise ConfigError("gain_sets: must name at least one gain set")
    out = {}
    for name in names:
        if name == "custom":
            base = sets.get("set1", {f: None for f in GAIN_FIELDS})
            spec = {f: base[f] if custom[f] is None else custom[f] for f in GAIN_FIELDS}
            out[name] = ("gains.custom.{field}", _gain_set(spec, "gains.custom", n))
        elif name in sets:
            out[name] = (f"gains.sets.{name}.{{field}}", _gain_set(sets[name], f"gains.sets.{name}", n))
        else:
            raise ConfigError(f"gain_sets: unknown gain set {name!r}; expected one of {sorted(sets) + ['custom']}")
    return out


def _scaled(g: Gains, fb: float, lr: float) -> Gains:
    """(Kp, Kv) x feedback_scale, (Lp, Lv) x learning_scale."""
    return Gains(Kp=g.Kp * fb, Kv=g.Kv * fb, Lp=g.Lp * lr, Lv=g.Lv * lr)


def _scale_sources(fb: float, lr: float, n: int) -> list:
    eye = np.eye(n)
    return [("gains.feedback_scale", _scaled(Gains(eye, eye, eye, eye), fb, 1.0)),
            ("gains.learning_scale", _scaled(Gains(eye, eye, eye, eye), 1.0, lr))]


def _bounds(value) -> tuple | None:
    """ilc.bounds as (Q_min, Q_max) arrays (their shapes and values are the engine's to check)."""
    if value is None:
        return None
    if not isinstance(value, dict) or set(value) != {"q_min", "q_max"}:
        raise ConfigError(f"ilc.bounds: expected null or {{q_min: [...], q_max: [...]}}, got {value!r}")
    return tuple(_array(f"ilc.bounds.{k}", value[k]) for k in ("q_min", "q_max"))


def _run_kwargs(cfg: dict, n: int = 3, limits=None) -> dict:
    """run_ilc's keyword arguments from sim, ilc, reference and disturbance (values unchecked).

    The CO box: ilc.bounds when given; else, with ilc.co_box=limits, the robot's URDF joint
    limits (``limits``) when present; else max_t |q_d,i| + ilc.co_margin (the engine's default).
    """
    sim, ilc = cfg["sim"], cfg["ilc"]
    reference, eta = _signals(cfg, n)
    bounds, co_box = _bounds(ilc["bounds"]), _choice("ilc.co_box", ilc["co_box"], CO_BOXES)
    if limits is not None:
        _check_inside_limits(reference, limits, sim["T"])
        if bounds is None and co_box == "limits":
            bounds = limits
    return dict(dt=sim["dt"], substeps=sim["substeps"], max_iterations=ilc["max_iterations"],
                eps=ilc["eps"], mu=ilc["mu"], bounds=bounds,
                disturbance_scale=cfg["disturbance"]["scale"], T=sim["T"],
                disturbance_placement=cfg["disturbance"]["placement"],
                co_margin=None if bounds is not None else ilc["co_margin"],  # a given box wins
                divergence_guard=ilc["divergence_guard"], dtype=sim["dtype"],
                reference=reference, disturbance=eta, **_law_kwargs(cfg["law"], n), **_arm_kwargs(cfg))


def _law_kwargs(law: dict, n: int, where: str = "law") -> dict:
    """run_ilc's law options from ``law`` (but the kinds, which the runs' list sets)."""
    def gamma(key):
        value = law[key]
        if value is None:
            return None
        a = _array(f"{where}.{key}", value)
        return a * np.eye(n) if a.ndim == 0 else np.diag(a) if a.ndim == 1 else a
    return dict(gamma_p=gamma("gamma_p"), gamma_d=gamma("gamma_d"), q_cutoff=law["q_cutoff"], q_order=law["q_order"],
                **{key: law[key] for key in ("beta", "weight_q", "weight_r", "cg_tol", "cg_maxiter")})


ARM_KEYS = ("torque_limit", "sensor", "sensor_sigma", "sensor_quantum", "derivative", "savgol_window",
            "savgol_order", "derivative_cutoff", "seed", "eta_amplitude_sigma", "noise_torque_sigma",
            "noise_torque_cutoff", "initial_error_sigma", "control_period", "input_delay", "velocity_cutoff",
            "torque_rate_limit")


def _torque_limit(value, cfg: dict):
    """arm.torque_limit: `urdf` is the chain's effort limits (robot=urdf)."""
    if value != "urdf":
        return value
    effort = _urdf_chain(cfg).effort if cfg["robot"]["kind"] == "urdf" else None
    if effort is None:
        raise ConfigError("arm.torque_limit: `urdf` needs robot=urdf with a positive <limit effort> on every joint")
    return effort


def _arm_kwargs(cfg: dict) -> dict:
    """run_ilc's real-arm options from ``arm`` (values unchecked; the cross is applied later)."""
    arm = cfg["arm"]
    out = {k: arm[k] for k in ARM_KEYS}
    out["torque_limit"] = _torque_limit(arm["torque_limit"], cfg)
    return out


def _conditions(cfg: dict) -> list:
    """arm.cross as a list of (label, {run_ilc option: value}) conditions (one without a cross)."""
    import itertools

    cross = cfg["arm"]["cross"] or {}
    axes = []
    for name, values in cross.items():
        if not isinstance(values, list) or not values:
            raise ConfigError(f"arm.cross.{name}: expected a non-empty list of values, got {values!r}")
        entries = []
        for i, v in enumerate(values):
            if isinstance(v, dict):
                v = dict(v)
                label = str(v.pop("label", i))
                bad = [k for k in v if k not in ARM_KEYS]
                if bad:
                    raise ConfigError(f"arm.cross.{name}[{i}].{bad[0]}: unknown key; expected one of {list(ARM_KEYS)}")
                entries.append((f"{name}={label}", {k: _torque_limit(x, cfg) if k == "torque_limit" else x
                                                    for k, x in v.items()}))
            elif name in ARM_KEYS:
                entries.append((f"{name}={v}", {name: _torque_limit(v, cfg) if name == "torque_limit" else v}))
            else:
                raise ConfigError(f"arm.cross.{name}[{i}]: a value of an axis not named after an arm key "
                                  f"must be a dict of arm keys, got {v!r}")
        axes.append(entries)
    out = []
    for combo in itertools.product(*axes):
        label = " ".join(lab for lab, _ in combo)
        opts = {}
        for _, o in combo:
            opts.update(o)
        out.append((label, opts))
    return out or [("", {})]


def _per_run_arm(kwargs: dict, conditions: list, per_condition: int, n: int) -> None:
    """The crossed options as per-run arrays in ``kwargs`` (runs condition-major)."""
    keys = {k for _, o in conditions for k in o}
    for k in keys:
        if k in ("sensor", "derivative", "savgol_window", "savgol_order", "control_period"):
            values = {str(o.get(k, kwargs[k])) for _, o in conditions}
            if len(values) > 1:
                raise ConfigError(f"arm.cross: {k} fixes the compiled program and must be one value, got {sorted(values)}")
            kwargs[k] = next(o[k] for _, o in conditions if k in o)
            continue
        vals = [o.get(k, kwargs[k]) for _, o in conditions]
        if k in ("torque_limit", "torque_rate_limit"):
            vals = [np.full(n, np.inf) if v is None else np.broadcast_to(np.asarray(v, np.float64), (n,)) for v in vals]
        elif k in ("sensor_sigma", "sensor_quantum", "noise_torque_sigma", "initial_error_sigma"):
            vals = [np.broadcast_to(np.asarray(v, np.float64), (n,)) for v in vals]
        kwargs[k] = np.repeat(np.asarray(vals), per_condition, axis=0)
        if k in ("derivative_cutoff", "noise_torque_cutoff", "velocity_cutoff") and any(v is None for v in vals):
            if all(v is None for v in vals):
                kwargs[k] = None
            else:  # a cutoff for the runs without that part is never used
                given = next(v for v in vals if v is not None)
                kwargs[k] = np.repeat(np.asarray([given if v is None else v for v in vals], np.float64), per_condition)


LAW_ENTRY_KEYS = ("kind", "label", "gamma_p", "gamma_d", "q_cutoff", "beta", "weight_q", "weight_r")


def _laws(cfg: dict) -> list:
    """law.kinds, at least one: each a law's name, or a dict ``{kind, label, ...}`` whose
    other keys (LAW_ENTRY_KEYS) replace the law.* keys for its runs (docs/laws.md#the-comparison)."""
    kinds = list(cfg["law"]["kinds"])
    if not kinds:
        raise ConfigError("law.kinds: must name at least one learning law")
    return kinds


def _law_name(entry) -> str:
    return entry["kind"] if isinstance(entry, dict) else entry


def _law_label(entry) -> str:
    return str(entry.get("label", entry["kind"])) if isinstance(entry, dict) else entry


def _check_entries(laws: list) -> None:
    labels = [_law_label(e) for e in laws]
    for i, e in enumerate(laws):
        if isinstance(e, dict):
            bad = [k for k in e if k not in LAW_ENTRY_KEYS]
            if bad or "kind" not in e:
                raise ConfigError(f"law.kinds[{i}].{bad[0] if bad else 'kind'}: "
                                  f"{'unknown key' if bad else 'missing'}; expected keys {list(LAW_ENTRY_KEYS)}")
        if labels[i] in labels[:i]:
            raise ConfigError(f"law.kinds[{i}]: the label {labels[i]!r} is used twice; give each entry its own label")


def _per_run_laws(kwargs: dict, cfg: dict, entries: list, n: int) -> None:
    """The law options of dict entries of law.kinds as per-run values in ``kwargs`` (one
    entry per run: its law.kinds entry)."""
    if not any(isinstance(e, dict) for e in entries):
        return
    opts = [_law_kwargs({**cfg["law"], **{k: v for k, v in e.items() if k not in ("kind", "label")}}, n,
                        f"law.kinds[{cfg['law']['kinds'].index(e)}]") if isinstance(e, dict)
            else _law_kwargs(cfg["law"], n) for e in entries]
    for e, o in zip(entries, opts):
        for key in ("gamma_p", "gamma_d"):
            if isinstance(e, dict) and key in e and o[key] is not None and not (np.isfinite(o[key]).all()
                                                                               and (o[key] >= 0).all()):
                raise ConfigError(f"law.kinds[{cfg['law']['kinds'].index(e)}].{key}: entries must be finite "
                                  f"and >= 0, got {e[key]!r}")
    for key in ("gamma_p", "gamma_d"):
        if any(o[key] is not None for o in opts):
            kwargs[key] = np.stack([np.zeros((n, n)) if o[key] is None else o[key] for o in opts])
    cuts = [o["q_cutoff"] for o in opts]
    kwargs["q_cutoff"] = None if all(c is None for c in cuts) else cuts
    for key in ("beta", "weight_q", "weight_r"):
        kwargs[key] = np.asarray([o[key] for o in opts], np.float64)


def _engine_check(robot, estimate, gains, algorithms, kwargs, sources=()) -> None:
    """The engine's checks of the batch; an error names the config key.

    ``sources`` are (config key, Gains) pairs the batch's gains came from (the key
    may hold ``{field}``): a bad ``gains.<field>`` is blamed on the first source
    whose gains alone the engine refuses.
    """
    args = {k: v for k, v in kwargs.items() if k != "max_iterations"}
    try:
        check_positive_int(kwargs["max_iterations"], "max_iterations")
        with jax.enable_x64(True):
            prepare(robot, estimate, gains, list(algorithms), **args)
    except ValueError as err:
        name = argument_name(err) or ""
        key = _blame(robot, estimate, name, sources) if name.startswith("gains.") else None
        raise config_error(err, key) from None


def _blame(robot, estimate, name: str, sources) -> str | None:
    field = name.split(".")[1]
    for key, g in sources:
        try:
            with jax.enable_x64(True):
                prepare(robot, estimate, g, "ilc")  # engine defaults for all but the gains
        except ValueError as err:
            if argument_name(err) == name:
                return key.replace("{field}", field)
    return None


def build_experiment(cfg: dict) -> Experiment:
    """Turn a config (plain dict; missing keys take the schema's defaults) into an
    :class:`Experiment`; raises :class:`ConfigError` naming the key of a bad value."""
    cfg = typed_config(cfg)
    robot, estimate = _models(cfg)
    n = robot.n
    algorithms = list(cfg["algorithms"])
    kwargs = _run_kwargs(cfg, n, _joint_limits(cfg))
    fb, lr = cfg["gains"]["feedback_scale"], cfg["gains"]["learning_scale"]
    if cfg["grid"]["enabled"]:
        return _grid_experiment(cfg, robot, estimate, algorithms, kwargs, fb, lr)
    named = _named_sets(cfg, n)
    sources = _scale_sources(fb, lr, n) + list(named.values())
    laws = _laws(cfg)  # law x gain set x algorithm; a run of another law than (3.2) is labelled "set/law"
    _check_entries(laws)
    conditions = _conditions(cfg)  # arm.cross (docs/robust.md), outermost
    runs = [(law, name) for law in laws for name in named for _ in algorithms]
    labels = [name if law == "model_based" else f"{name}/{_law_label(law)}" for law, name in runs]
    if len(conditions) > 1:
        _per_run_arm(kwargs, conditions, len(runs), n)
        labels = [f"{lab} {cond}" for cond, _ in conditions for lab in labels]
        runs = runs * len(conditions)
    _per_run_laws(kwargs, cfg, [law for law, _ in runs], n)
    kwargs["law"] = _law_name(laws[0]) if len(laws) == 1 else [_law_name(law) for law, _ in runs]
    scaled = {name: _scaled(g, fb, lr) for name, (_, g) in named.items()}
    # With no algorithm there is nothing to stack: one set goes to the check, which names them.
    gains = stack_gains([scaled[name] for _, name in runs], n) if runs else next(iter(scaled.values()))
    algos = tuple(algorithms) * (len(named) * len(laws) * len(conditions))
    _engine_check(robot, estimate, gains, algos, kwargs, sources)
    return Experiment(robot, estimate, gains, algos, tuple(labels), kwargs, None)


def _grid_experiment(cfg, robot, estimate, algorithms, kwargs, fb, lr) -> Experiment:
    """The in-process grid: the base set with two gains replaced by value x I over a grid."""
    grid, n = cfg["grid"], robot.n
    laws = _laws(cfg)
    if len(laws) > 1:
        raise ConfigError(f"law.kinds: a grid runs one learning law, got {laws}")
    if isinstance(laws[0], dict):
        raise ConfigError("law.kinds: a grid runs one learning law by its name, got a dict entry")
    kwargs["law"] = laws[0]
    base_name = grid["base"]
    if base_name not in cfg["gains"]["sets"]:
        raise ConfigError(f"grid.base: unknown gain set {base_name!r}; expected one of {sorted(cfg['gains']['sets'])}")
    base = _gain_set(cfg["gains"]["sets"][base_name], f"gains.sets.{base_name}", n)
    sources = _scale_sources(fb, lr, n) + [(f"gains.sets.{base_name}.{{field}}", base)]
    _engine_check(robot, estimate, _scaled(base, fb, lr), algorithms, kwargs, sources)  # before N is used
    axes = {}
    for axis in ("x", "y"):
        spec = grid[axis] or {}
        if spec.get("name") not in GAIN_FIELDS:
            raise ConfigError(f"grid.{axis}.name: expected one of {list(GAIN_FIELDS)}, got {spec.get('name')!r}")
        num = _positive_int(spec["num"], f"grid.{axis}.num")
        axes[axis] = (spec["name"], np.linspace(spec["start"], spec["stop"], num))
    (xn, xs), (yn, ys) = axes["x"], axes["y"]
    if xn == yn:
        raise ConfigError(f"grid.y.name: must differ from grid.x.name, both are {xn!r}")
    B = len(algorithms) * len(xs) * len(ys)
    try:  # before any per-run array is built
        check_memory(B, int(round(kwargs["T"] / kwargs["dt"])), n, kwargs["max_iterations"])
    except ValueError as err:
        raise ConfigError(f"grid: {err}") from None
    X, Y = (a.ravel() for a in np.meshgrid(xs, ys, indexing="ij"))
    eye = np.eye(n)
    one = _scaled(base, fb, lr)
    runs = one._replace(**{xn: X[:, None, None] * eye, yn: Y[:, None, None] * eye})
    gains = Gains(*[np.tile(np.broadcast_to(m, (len(X), n, n)), (len(algorithms), 1, 1)) for m in runs])
    algos = tuple(a for a in algorithms for _ in X)
    sources += [(f"grid.{axis}", base._replace(**{name: values[:, None, None] * eye}))
                for axis, (name, values) in axes.items()]
    _engine_check(robot, estimate, gains, algos, kwargs, sources)
    labels = tuple(f"{xn}={x:g},{yn}={y:g}" for _ in algorithms for x, y in zip(X, Y))
    info = dict(grid_x=np.tile(X, len(algorithms)), grid_y=np.tile(Y, len(algorithms)),
                grid_x_name=np.asarray(xn), grid_y_name=np.asarray(yn))
    return Experiment(robot, estimate, gains, algos, labels, kwargs, info)


def _positive_int(value, key: str) -> int:
    """The engine's integer check (>= 1) of an app-only key, as a ConfigError."""
    try:
        return check_positive_int(value, key)
    except ValueError as err:
        raise ConfigError(str(err)) from None
