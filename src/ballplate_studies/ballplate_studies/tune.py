"""Tuner: one procedure for every controller, over a training sample of Ξ (pure, no ROS).

``python -m ballplate_studies.tune --controller consecutive --budget 40 --seed 1``

- **Search**: CMA-ES (the ``cma`` package) or seeded random search in a box per
  controller (``SPACES``); evaluation 0 is always the documented default set, so the
  result is never worse than it on the training sample. Each generation's candidates
  (random search: eight at a time) run as one batch (``run_sets``).
- **Objective**: CVaR_α (mean of the worst α share, default 20 %) over the training
  plants of a per-plant cost: circle RMS |e| after T (mm) + ``jitter_weight`` × command
  jitter (mrad) + ``saturation_weight`` × saturated share, and ``FALL_COST`` for a ball
  that left the plate. The ball starts anywhere on the plate (Ξ), so the first 5 s are
  the step part of the task; the cost is taken after them.
- **Budget**: exactly ``budget`` evaluations for every controller, each one run of the
  candidate on the whole training sample.
- **Validation**: the best candidate and the default are run on a test sample drawn
  with another seed; both are reported.
- **Output**: a ``ros2 param load``-able YAML (``/**/controller: ros__parameters``) and
  a markdown report.

Deterministic: the same arguments give the same candidates, costs and result.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ballplate_common.params import node_sections
from ballplate_control.baselines import LQRParams, PIDParams
from ballplate_control.compensator import default_params
from ballplate_control.trajectories import ReferenceConfig
from ballplate_sim.uncertainty import RigVariant, nominal_variant, sample_xi
from ballplate_studies.around import DEFAULT_MARGIN, RigModel, read_rig_file, sample_around
from ballplate_studies.distributed import run_sets_on
from ballplate_studies.robustness import (
    TRANSIENT_S,
    BatchResult,
    ControllerSet,
    run_sets,
)

FALL_COST = 1000.0

# (name, low, high, log scale) per free parameter.
Space = tuple[tuple[str, float, float, bool], ...]
_CONSECUTIVE: Space = (("sigma", 4.0, 45.0, True), ("kappa", 4.0, 40.0, True),
                       ("d1", 0.15, 0.8, False))
_INTEGRAL = (("integral_rate", 0.2, 2.5, False),)
# ρ = 3, 4: D(λ) = (1 + lead_s·λ)(1 + lag_s·λ)^(ρ−2), its zeros' time constants free
# (docs/tuning.md §6: the documented defaults have this shape).
_HIGHER: Space = (("sigma", 8.0, 60.0, True), ("kappa", 4.0, 40.0, True),
                  ("lead_s", 0.15, 0.8, False), ("lag_s", 0.002, 0.05, True))
# Remark 2's adaptation of κ (docs/tuning.md §16) on top of a ρ = 4 set: its speed, its
# dead zone and the top of κ̂'s range (κ̂ never falls below κ: it grows, then leaks).
_ADAPTIVE: Space = (("adapt_rate", 20.0, 2.0e4, True), ("adapt_dead_zone_m", 0.003, 0.06, True),
                    ("adapt_kappa_max", 1.05, 3.0, False))
#: The documented D factors (lead_s, lag_s) of default_params(3) and (4).
DEFAULT_FACTORS = {3: (0.4, 0.01), 4: (0.35, 0.02)}
SPACES: dict[str, Space] = {
    "consecutive": _CONSECUTIVE,
    "consecutive_integral": (*_CONSECUTIVE, *_INTEGRAL),
    "consecutive_rho3": _HIGHER,
    "consecutive_rho3_integral": (*_HIGHER, *_INTEGRAL),
    "consecutive_rho4": _HIGHER,
    "consecutive_rho4_integral": (*_HIGHER, *_INTEGRAL),
    "consecutive_rho4_integral_adaptive": (*_HIGHER, *_INTEGRAL, *_ADAPTIVE),
    # Each law's noise filter is free too: the PID's derivative filter, the Kalman
    # filter's assumed acceleration noise (a smaller one trusts the model more).
    "pid": (("kp", 4.0, 40.0, True), ("ki", 0.0, 10.0, False), ("kd", 1.0, 10.0, True),
            ("tf_s", 0.02, 0.3, True)),
    "lqr": (("q_pos", 50.0, 5000.0, True), ("q_vel", 1.0, 100.0, True),
            ("accel_noise", 0.02, 2.0, True)),
}


#: Each controller's salt in the search's seed. Fixed numbers, not positions in SPACES:
#: a controller added later takes the next one and leaves every other controller's
#: candidates (and the runs behind config/) as they were.
SEED_SALTS = {name: i for i, name in enumerate((
    "consecutive", "consecutive_integral", "consecutive_rho3", "consecutive_rho3_integral",
    "consecutive_rho4", "consecutive_rho4_integral", "lqr", "pid",
    "consecutive_rho4_integral_adaptive"))}
#: The salts' stride in a CMA-ES seed: the eight controllers there were first. A later
#: controller's seed s is then the number "consecutive" has at s + 1; the two searches
#: are of different spaces, so their candidates still differ.
_SALT_STRIDE = 8


@dataclass(frozen=True)
class Shaping:
    """The measurement options every controller gets alike (ballplate_control.shaping);
    the defaults are the shipped ones (config/ballplate.yaml)."""

    outlier_gate_m: float = 0.008
    approach_accel: float = 0.3


NO_SHAPING = Shaping(0.0, 0.0)


def build(controller: str, values: dict[str, float], feedforward: bool,
          shaping: Shaping = NO_SHAPING, b_hat: float | None = None) -> ControllerSet:
    """The gain set of ``controller`` with the free ``values`` (ValueError if invalid);
    ``b_hat`` the rig's b̂ (None: the nominal rig's, the laws' default)."""
    common = {"feedforward": feedforward, "outlier_gate_m": shaping.outlier_gate_m,
              "approach_accel": shaping.approach_accel}
    if b_hat is not None:
        common["b_hat"] = b_hat
    if controller in SPACES and controller.startswith("consecutive"):
        v = dict(values)
        rho = _rho(controller)
        d1 = v.pop("d1", None)
        lead, lag = v.pop("lead_s", None), v.pop("lag_s", None)
        if controller.endswith("_adaptive"):
            low, top = default_params(rho).adapt_kappa_range  # r_min is not searched
            v.update(adaptation="kappa",
                     adapt_kappa_range=(low, v.pop("adapt_kappa_max", top)))
        if d1 is not None:
            v["d"] = (1.0, d1)
        elif lead is not None:
            # (1 + aλ)(1 + bλ)^(ρ−2), ascending coefficients.
            coeffs = np.array([1.0, lead])
            for _ in range(rho - 2):
                coeffs = np.polynomial.polynomial.polymul(coeffs, [1.0, lag])
            v["d"] = tuple(float(c) for c in coeffs)
        p = default_params(rho, **common, **v)
        return ControllerSet(controller, "consecutive", p, p)
    if controller == "pid":
        p = PIDParams(**common, **values)
        return ControllerSet(controller, "pid", p, p)
    if controller == "lqr":
        p = LQRParams(**common, **values)
        return ControllerSet(controller, "lqr", p, p)
    raise ValueError(f"controller must be one of {sorted(SPACES)}, got {controller!r}")


def _rho(controller: str) -> int:
    return 3 if "rho3" in controller else 4 if "rho4" in controller else 2


def default_values(controller: str) -> dict[str, float]:
    """The documented defaults of the free parameters (evaluation 0)."""
    cs = build(controller, {}, False)
    out = {}
    for name, lo, hi, _ in SPACES[controller]:
        if name == "d1":
            out[name] = float(cs.params_x.d[1])
        elif name in ("lead_s", "lag_s"):
            out[name] = DEFAULT_FACTORS[_rho(controller)][name == "lag_s"]
        elif name == "integral_rate":
            out[name] = 1.0  # the documented recommendation (docs/tuning.md §11)
        elif name == "adapt_kappa_max":
            out[name] = float(cs.params_x.adapt_kappa_range[1])
        else:
            out[name] = float(getattr(cs.params_x, name))
        out[name] = min(max(out[name], lo), hi)
    return out


def start_values(controller: str, params_file: str | Path) -> dict[str, float]:
    """The free values of ``controller``'s space that a params file's controller section
    holds (e.g. config/ballplate.yaml's shipped set), for the search to start from;
    ValueError when the file has no such set. The x axis is read: the tuner's sets are
    the same on both axes. A consecutive law's d is factored back into the space's
    (1 + lead_s·λ)(1 + lag_s·λ)^(ρ−2)."""
    import yaml

    algo = "consecutive" if controller.startswith("consecutive") else controller
    try:
        sections = node_sections(yaml.safe_load(Path(params_file).read_text()), "controller")
    except (OSError, yaml.YAMLError) as exc:
        raise ValueError(f"{params_file}: no controller section to start from ({exc})") from None
    if not sections:
        raise ValueError(f"{params_file}: no controller section to start from")
    get = {name[len(algo) + 3:]: v for name, v in sections[0].items()
           if name.startswith(f"{algo}.x.")}
    if algo == "consecutive":
        get = _consecutive_values(controller, get, params_file)
    missing = [n for n, *_ in SPACES[controller] if n not in get]
    if missing:
        raise ValueError(f"{params_file}: the controller section has no {algo}.x."
                         f"{', '.join(missing)}")
    return {n: float(get[n]) for n, *_ in SPACES[controller]}


def _consecutive_values(controller: str, get: dict, source: str | Path) -> dict:
    rho = _rho(controller)
    if int(get.get("rho", rho)) != rho:
        raise ValueError(f"{source}: its consecutive law has ρ = {get['rho']}, "
                         f"{controller} is ρ = {rho}")
    out = {k: v for k, v in get.items() if k in ("sigma", "kappa", "integral_rate")}
    if controller.endswith("_adaptive"):
        # A set without the adaptation's fields starts it at the module's defaults.
        base = default_params(rho)
        out["adapt_rate"] = get.get("adapt_rate", base.adapt_rate)
        out["adapt_dead_zone_m"] = get.get("adapt_dead_zone_m", base.adapt_dead_zone_m)
        out["adapt_kappa_max"] = list(get.get("adapt_kappa_range",
                                              base.adapt_kappa_range))[1]
    d = np.asarray(get.get("d", ()), dtype=float)
    if d.size != rho or d[0] == 0:
        raise ValueError(f"{source}: consecutive.x.d must have ρ = {rho} coefficients")
    d = d / d[0]
    if rho == 2:
        return {**out, "d1": float(d[1])}
    roots = np.polynomial.polynomial.polyroots(d)
    if np.any(np.abs(roots.imag) > 1e-9 * np.abs(roots)) or np.any(roots.real >= 0):
        raise ValueError(f"{source}: consecutive.x.d has no real negative zeros: it is "
                         f"not of the form (1 + aλ)(1 + bλ)^{rho - 2}")
    tau = np.sort(-1.0 / roots.real)
    return {**out, "lead_s": float(tau[-1]), "lag_s": float(np.mean(tau[:-1]))}


@dataclass(frozen=True)
class Objective:
    duration_s: float = 20.0
    cvar_alpha: float = 0.2
    jitter_weight: float = 0.02      # mm of cost per mrad of jitter
    saturation_weight: float = 10.0  # mm of cost for always saturated
    #: A constraint, not a cost: a candidate commanding more jitter than this (mrad) on
    #: the nominal rig at 0.5 mm screen noise is rejected (cost inf); None = no limit.
    nominal_jitter_limit_mrad: float | None = None
    #: The rig that jitter limit is checked on, when it is not the nominal one: the
    #: fitted rig itself, for ``--around`` (a lab's rig is its nominal rig).
    jitter_rig: RigVariant | None = None
    #: Likewise: a candidate that does not bring the ball back within 1 mm of a
    #: setpoint within this long (s) on the nominal rig tilted 2° per axis is rejected.
    tilt_settle_limit_s: float | None = None


#: Length (s) of the tilt check's setpoint run: a set not settled by then counts inf.
TILT_RUN_S = 12.0


def tilt_settle_s(cset: ControllerSet) -> float:
    """Seconds until the ball stays within 1 mm of a setpoint on the nominal rig with
    the plate 2° off level on both axes (inf if not within 12 s)."""
    return tilt_settle_many([cset])[0]


def tilt_settle_many(csets: Sequence[ControllerSet]) -> list[float]:
    """``tilt_settle_s`` of each set, all in one batch (``run_sets``)."""
    tilt = math.radians(2.0)
    rig = replace(nominal_variant(seed=1, noise_std_m=0.0005), level_error_rad=(tilt, -tilt))
    results = run_sets(csets, [rig], TILT_RUN_S, reference=ReferenceConfig(trajectory="setpoint"),
                       trace=True)
    return [float(res.settled_after(0.001)[0]) for res in results]


def nominal_jitter_mrad(cset: ControllerSet, duration_s: float,
                       rig: RigVariant | None = None) -> float:
    """Command jitter (mrad) of ``cset`` on the nominal rig at 0.5 mm screen noise (or
    on ``rig``), paper circle, ball starting at the centre."""
    return nominal_jitter_many([cset], duration_s, rig)[0]


def nominal_jitter_many(csets: Sequence[ControllerSet], duration_s: float,
                        rig: RigVariant | None = None) -> list[float]:
    """``nominal_jitter_mrad`` of each set, all in one batch (``run_sets``)."""
    rig = nominal_variant(seed=1, noise_std_m=0.0005) if rig is None else rig
    results = run_sets(csets, [rig], duration_s)
    return [float(res.jitter_mrad[0]) for res in results]


def no_more_jitter_than(cset: ControllerSet, obj: Objective,
                        rig: RigVariant | None = None) -> Objective:
    """``obj`` with the jitter limit at ``cset``'s own jitter on ``rig`` (None: the
    nominal rig), checked there: a search started from ``cset`` keeps it feasible and
    picks nothing that commands more jitter on that rig."""
    return replace(obj, nominal_jitter_limit_mrad=nominal_jitter_mrad(cset, obj.duration_s, rig),
                   jitter_rig=rig)


def plant_costs(cset: ControllerSet, plants: Sequence[RigVariant], obj: Objective) -> np.ndarray:
    return plant_costs_many([cset], plants, obj)[0]


def plant_costs_many(csets: Sequence[ControllerSet], plants: Sequence[RigVariant],
                     obj: Objective) -> list[np.ndarray]:
    """Per-plant costs of each set on ``plants`` (all inf for a set that fails a
    constraint), every check and run one batch of all the sets that are left."""
    return [e.costs for e in evaluate_many(csets, plants, obj)]


@dataclass(frozen=True)
class Evaluation:
    """One candidate's per-plant costs (all inf when it fails a constraint) and by how
    much it fails them: the sum of each constraint's relative excess (0 if feasible)."""

    costs: np.ndarray
    violation: float


def evaluate_many(csets: Sequence[ControllerSet], plants: Sequence[RigVariant],
                  obj: Objective, scheduler: str | None = None) -> list[Evaluation]:
    """``Evaluation`` of each set: the constraint checks of every set in one batch each,
    then the training plants for the feasible sets, in one batch (here, or in chunks
    on the Dask cluster at ``scheduler``: ``distributed.run_sets_on``)."""
    violation = np.zeros(len(csets))
    if obj.nominal_jitter_limit_mrad is not None and csets:
        jitter = np.array(nominal_jitter_many(csets, obj.duration_s, obj.jitter_rig))
        violation += np.maximum(jitter / obj.nominal_jitter_limit_mrad - 1.0, 0.0)
    if obj.tilt_settle_limit_s is not None and csets:
        # A set that never settles counts as settling at the end of the run.
        settle = np.minimum(tilt_settle_many(csets), TILT_RUN_S)
        violation += np.maximum(settle / obj.tilt_settle_limit_s - 1.0, 0.0)
    feasible = [i for i in range(len(csets)) if not violation[i] > 0.0]
    out = [Evaluation(np.full(len(plants), math.inf), float(v)) for v in violation]
    if feasible:
        runs = run_sets_on([csets[i] for i in feasible], plants, obj.duration_s, scheduler)
        for i, res in zip(feasible, runs, strict=True):
            out[i] = Evaluation(costs_of(res, obj), 0.0)
    return out


def costs_of(res: BatchResult, obj: Objective) -> np.ndarray:
    """The per-plant cost of the objective: RMS error (mm) + weighted jitter and
    saturation, ``FALL_COST`` for a ball that left the plate."""
    cost = (res.rms_mm + obj.jitter_weight * res.jitter_mrad
            + obj.saturation_weight * res.saturation_share)
    return np.where(res.on_plate, cost, FALL_COST)


def cvar(costs: np.ndarray, alpha: float) -> float:
    """Mean of the worst ⌈α N⌉ costs."""
    k = max(1, math.ceil(alpha * costs.size))
    return float(np.sort(costs)[-k:].mean())


@dataclass
class TuneResult:
    controller: str
    feedforward: bool
    best: dict[str, float]
    best_cost: float
    default_cost: float
    history: list[tuple[dict[str, float], float]] = field(default_factory=list)
    test: dict[str, dict[str, float]] = field(default_factory=dict)
    shaping: Shaping = NO_SHAPING
    optimizer: str = "cmaes"
    #: The rig's b̂ every candidate ran with (``tune --around``); None: the nominal one.
    b_hat: float | None = None


#: The least CMA-ES is told for a candidate that fails a constraint: worse than any
#: finite CVaR (at most FALL_COST), so it ranks after every feasible one.
INFEASIBLE_COST = 10.0 * FALL_COST


class _Box:
    """The search box of a controller, mapped to [0, 1] per parameter (log-scaled
    where the space says so), the coordinates CMA-ES searches in."""

    def __init__(self, space: Space) -> None:
        self.space = space

    def values(self, z: Sequence[float]) -> dict[str, float]:
        out = {}
        for (name, lo, hi, log), u in zip(self.space, z, strict=True):
            u = min(max(float(u), 0.0), 1.0)
            out[name] = (math.exp(math.log(lo) + u * (math.log(hi) - math.log(lo)))
                         if log else lo + u * (hi - lo))
        return out

    def coordinates(self, values: dict[str, float]) -> list[float]:
        return [(math.log(values[name]) - math.log(lo)) / (math.log(hi) - math.log(lo))
                if log else (values[name] - lo) / (hi - lo)
                for name, lo, hi, log in self.space]


class _RandomSearch:
    """Seeded uniform draws in the box, a batch at a time (the same draws, in the
    same order, whatever the batch size)."""

    def __init__(self, controller: str, seed: int, start: dict[str, float],
                 step: float = 0.25) -> None:
        self.box = _Box(SPACES[controller])
        self.rng = np.random.default_rng([seed, SEED_SALTS[controller]])

    def ask(self, count: int) -> list[dict[str, float]]:
        return [self.box.values([self.rng.random() for _ in self.box.space])
                for _ in range(min(count, RANDOM_BATCH))]

    def tell(self, candidates: list[dict[str, float]], costs: list[float]) -> None:
        pass


#: CMA-ES's first step, in the box's [0, 1] coordinates: from the documented defaults,
#: a quarter of the box; from a given set (``--start``, a set already good, such as the
#: shipped one), a tenth: 40 evaluations at a quarter spend themselves far from it
#: (docs/identification.md, "Tuning for your rig").
STEP = 0.25
STEP_FROM_SET = 0.1
#: Random-search candidates evaluated together (one run_sets batch).
RANDOM_BATCH = 8


class _CMAES:
    """CMA-ES (the ``cma`` package) in the box's [0, 1] coordinates, from the start
    values with step ``step``, its default population; seeded."""

    def __init__(self, controller: str, seed: int, start: dict[str, float],
                 step: float = 0.25) -> None:
        import cma

        self.box = _Box(SPACES[controller])
        x0 = [min(max(u, 0.0), 1.0) for u in self.box.coordinates(start)]
        self.es = cma.CMAEvolutionStrategy(x0, step, {
            "bounds": [0.0, 1.0], "seed": seed * _SALT_STRIDE + SEED_SALTS[controller] + 1,
            "verbose": -9})

    def ask(self, count: int) -> list[dict[str, float]]:
        self._asked = self.es.ask()
        return [self.box.values(z) for z in self._asked[:count]]

    def tell(self, candidates: list[dict[str, float]], costs: list[float]) -> None:
        if len(candidates) < len(self._asked):
            return  # the budget ended inside a generation: nothing more to learn
        self.es.tell(self._asked, costs)


OPTIMIZERS = {"cmaes": _CMAES, "random": _RandomSearch}


def tune(controller: str, budget: int, seed: int, train: Sequence[RigVariant],
         feedforward: bool = True, objective: Objective | None = None,
         shaping: Shaping = NO_SHAPING,
         evaluate: Callable[[ControllerSet], np.ndarray] | None = None,
         progress: Callable[[int, float, float], None] | None = None,
         optimizer: str = "cmaes", scheduler: str | None = None,
         start: dict[str, float] | None = None, b_hat: float | None = None) -> TuneResult:
    """``optimizer`` ("cmaes" or "random") with exactly ``budget`` evaluations on
    ``train``, evaluation 0 ``start`` (default: the documented default values), which
    CMA-ES also starts from, with step ``STEP`` from the defaults and ``STEP_FROM_SET``
    from a given set; every candidate with ``b_hat`` (None: the nominal rig's).
    ``progress(evaluations done, its cost, best cost so far)`` after each. A
    generation's candidates run as one batch, here or on the Dask cluster at
    ``scheduler`` (the same costs, bit for bit)."""
    if budget < 1:
        raise ValueError(f"budget must be ≥ 1, got {budget}")
    if optimizer not in OPTIMIZERS:
        raise ValueError(f"optimizer must be one of {sorted(OPTIMIZERS)}, got {optimizer!r}")
    obj = objective or Objective()
    step = STEP if start is None else STEP_FROM_SET
    start = default_values(controller) if start is None else dict(start)
    search = OPTIMIZERS[optimizer](controller, seed, start, step)
    history: list[tuple[dict[str, float], float]] = []
    batch, asked = [start], False  # the start is not the search's
    while True:
        costs, told = _batch_costs(controller, batch, feedforward, shaping, train, obj,
                                   evaluate, scheduler, b_hat)
        if asked:
            search.tell(batch, told)
        for candidate, cost in zip(batch, costs, strict=True):
            history.append((candidate, cost))
            if progress is not None:
                progress(len(history), cost, min(c for _, c in history))
        if len(history) >= budget:
            break
        batch, asked = search.ask(budget - len(history)), True
    best, best_cost = min(history, key=lambda hc: hc[1])
    return TuneResult(controller, feedforward, best, best_cost, history[0][1], history,
                      shaping=shaping, optimizer=optimizer, b_hat=b_hat)


def _batch_costs(controller: str, batch: list[dict[str, float]], feedforward: bool,
                 shaping: Shaping, train: Sequence[RigVariant], obj: Objective,
                 evaluate: Callable[[ControllerSet], np.ndarray] | None,
                 scheduler: str | None = None,
                 b_hat: float | None = None) -> tuple[list[float], list[float]]:
    """(CVaR, what the search is told) of each candidate. The CVaR is inf for a set
    that is invalid (e.g. Euler unstable) or fails a constraint; the search is then
    told ``INFEASIBLE_COST`` × (1 + v / (1 + v)), v by how much it fails, so that it
    can move towards the feasible region, and an invalid set 3 × ``INFEASIBLE_COST``."""
    csets: dict[int, ControllerSet] = {}
    for i, values in enumerate(batch):
        try:
            csets[i] = build(controller, values, feedforward, shaping, b_hat)
        except ValueError:
            pass
    if evaluate is not None:
        evaluations = [Evaluation(evaluate(cs), 0.0) for cs in csets.values()]
    else:
        evaluations = evaluate_many(list(csets.values()), train, obj, scheduler)
    by_index = dict(zip(csets, evaluations, strict=True))
    cvars, told = [], []
    for i in range(len(batch)):
        e = by_index.get(i)
        cost = math.inf if e is None else cvar(e.costs, obj.cvar_alpha)
        cvars.append(cost)
        if math.isfinite(cost):
            told.append(cost)
        elif e is None:
            told.append(3.0 * INFEASIBLE_COST)
        else:  # 1 to 2 × INFEASIBLE_COST, growing with the violation
            told.append(INFEASIBLE_COST * (1.0 + e.violation / (1.0 + e.violation)))
    return cvars, told


def validate(result: TuneResult, test: Sequence[RigVariant], obj: Objective,
             scheduler: str | None = None) -> None:
    """Run the best set and evaluation 0 (``default``: the start) on the test sample
    (one batch, here or on the Dask cluster at ``scheduler``); figures into result.test."""
    labels = ("default", "tuned")
    csets = [build(result.controller, values, result.feedforward, result.shaping,
                   result.b_hat) for values in (result.history[0][0], result.best)]
    runs = run_sets_on(csets, test, obj.duration_s, scheduler)
    for label, res in zip(labels, runs, strict=True):
        result.test[label] = {
            "cvar": cvar(costs_of(res, obj), obj.cvar_alpha),
            "stable_share": float(res.stable.mean()),
            "rms_median_mm": float(np.median(res.rms_mm)),
            "rms_worst_mm": float(res.rms_mm.max()),
            "jitter_median_mrad": float(np.median(res.jitter_mrad)),
        }


def _double(value: float) -> str:
    """A YAML double that stays one: ROS refuses an integer for a double parameter."""
    text = f"{value:.6g}"
    if "e" in text and "." not in text.split("e")[0]:  # 1e-05: YAML 1.1 reads a string
        mantissa, exponent = text.split("e")
        return f"{mantissa}.0e{exponent}"
    return text if any(c in text for c in ".n") else text + ".0"


def to_yaml(result: TuneResult) -> str:
    """The tuned set as a `ros2 param load` / --params-file YAML for the controller."""
    cs = build(result.controller, result.best, result.feedforward, result.shaping,
               result.b_hat)
    algo = cs.algorithm
    lines = ["/**/controller:", "  ros__parameters:", f"    algorithm: {algo}",
             f"    feedforward: {str(result.feedforward).lower()}",
             f"    outlier_gate_m: {_double(result.shaping.outlier_gate_m)}",
             f"    approach_accel: {_double(result.shaping.approach_accel)}"]
    if result.b_hat is not None:  # the rig's: the set was tuned with it
        lines.append(f"    b_hat: {_double(result.b_hat)}")
    p = cs.params_x
    if algo == "consecutive":  # the whole law: ρ, c and d belong together
        names = ["rho", "sigma", "kappa", "c", "d", "integral_rate"]
        if p.adaptation != "none":
            names += ["adaptation", "adapt_rate", "adapt_leakage", "adapt_dead_zone_m",
                      "adapt_kappa_range"]
    else:
        names = [n for n, *_ in SPACES[result.controller]]
    for axis in ("x", "y"):
        for name in names:
            value = getattr(p, name)
            text = (f"[{', '.join(_double(v) for v in value)}]" if isinstance(value, tuple)
                    else str(value) if isinstance(value, (int, str)) else _double(value))
            lines.append(f"    {algo}.{axis}.{name}: {text}")
    return "\n".join(lines) + "\n"


def report(result: TuneResult, train_seed: int, test_seed: int, n_train: int,
           n_test: int, sample: str = "Ξ") -> str:
    def fmt(d: dict[str, Any]) -> str:
        return ", ".join(f"{k} {v:.4g}" for k, v in d.items())

    lines = [f"# Tuning report: {result.controller} (feed-forward "
             f"{'on' if result.feedforward else 'off'})", "",
             f"- training sample: {n_train} plants of {sample}, seed {train_seed}; test "
             f"sample: {n_test} plants, seed {test_seed}",
             f"- budget: {len(result.history)} evaluations, optimizer {result.optimizer}",
             f"- training CVaR: default {result.default_cost:.4g}, tuned "
             f"{result.best_cost:.4g}",
             f"- default (evaluation 0, the start): {fmt(result.history[0][0])}",
             f"- tuned values: {fmt(result.best)}",
             f"- every candidate: outlier gate {result.shaping.outlier_gate_m:g} m, approach "
             f"{result.shaping.approach_accel:g} m/s²"
             + ("" if result.b_hat is None else f", b̂ {result.b_hat:.5g} m/s² per rad"), ""]
    for label, figs in result.test.items():
        lines.append(f"- test, {label}: {fmt(figs)}")
    return "\n".join(lines) + "\n"


def training_and_test_samples(train_seed: int, test_seed: int, n_train: int, n_test: int,
                              around: RigModel | None = None, margin: float = DEFAULT_MARGIN,
                              ) -> tuple[list[RigVariant], list[RigVariant]]:
    """The training plants and the held-out test plants of Ξ, or of the set around a
    fitted rig (``around``, ``margin``: ballplate_studies.around). Different seeds give
    different plants, so the test figures say how a pick does on rigs it was not
    chosen on (a pick can over-fit its training plants: docs/tuning.md)."""
    if train_seed == test_seed:
        raise ValueError("the training and test samples need different seeds")
    if around is not None:
        return (sample_around(around, train_seed, n_train, margin),
                sample_around(around, test_seed, n_test, margin))
    return sample_xi(train_seed, n_train), sample_xi(test_seed, n_test)


def parser() -> argparse.ArgumentParser:
    """The command line of docs/tuning.md §12 (its usage line gives these defaults)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controller", choices=sorted(SPACES), required=True,
                    help="the law and search space to tune")
    ap.add_argument("--budget", type=int, default=40, help="evaluations of the search")
    ap.add_argument("--optimizer", choices=sorted(OPTIMIZERS), default="cmaes",
                    help="CMA-ES, or seeded random search in the box")
    ap.add_argument("--seed", type=int, default=1, help="search seed")
    ap.add_argument("--train-seed", type=int, default=101, help="seed of the training plants")
    ap.add_argument("--test-seed", type=int, default=202, help="seed of the test plants")
    ap.add_argument("--train-plants", type=int, default=24,
                    help="plants of Ξ each candidate runs on")
    ap.add_argument("--test-plants", type=int, default=100,
                    help="held-out plants of Ξ the default and the pick are validated on")
    ap.add_argument("--duration", type=float, default=20.0, help="seconds of each run")
    ap.add_argument("--no-feedforward", action="store_true",
                    help="tune the law without the reference's feed-forward")
    ap.add_argument("--outlier-gate-m", type=float, default=Shaping.outlier_gate_m,
                    help="outlier gate of every candidate (m); 0 = off")
    ap.add_argument("--approach-accel", type=float, default=Shaping.approach_accel,
                    help="approach path's peak acceleration of every candidate (m/s²); 0 = off")
    jitter = ap.add_mutually_exclusive_group()  # both would set the one limit
    jitter.add_argument("--nominal-jitter-limit", type=float, default=None, metavar="MRAD",
                        help="reject candidates commanding more jitter than this on the "
                             "nominal rig at 0.5 mm screen noise (with --around: on the "
                             "fitted rig)")
    jitter.add_argument("--jitter-not-above-start", action="store_true",
                        help="reject candidates commanding more jitter than the start set "
                             "does on the nominal rig (with --around: on the fitted rig)")
    ap.add_argument("--tilt-settle-limit", type=float, default=None, metavar="S",
                    help="reject candidates that take longer than this to hold the ball "
                         "within 1 mm of a setpoint on the nominal rig tilted 2°")
    ap.add_argument("--scheduler", default=None, metavar="ADDRESS",
                    help="run the evaluations on the Dask cluster at this scheduler "
                         "(tcp://host:port); without it they run here")
    ap.add_argument("--around", type=Path, default=None, metavar="RIG_FILE",
                    help="train and test on plants around the rig `identify` fitted "
                         "(config/rig.yaml), with its b_hat, instead of Ξ")
    ap.add_argument("--margin", type=float, default=DEFAULT_MARGIN,
                    help="with --around: the fit's 95 %% intervals are widened this many "
                         "times (docs/identification.md)")
    ap.add_argument("--start", type=Path, default=None, metavar="PARAMS_FILE",
                    help="start the search from this file's set (e.g. config/ballplate.yaml, "
                         "the shipped one) instead of the documented defaults")
    ap.add_argument("--out", type=Path, default=Path("tuned"),
                    help="folder for <controller>.yaml and <controller>.md")
    return ap


def check_sizes(args: argparse.Namespace) -> None:
    """ValueError naming the option when a count is not ≥ 1, or a run would end
    before the transient the figures skip."""
    for flag, value in (("--budget", args.budget), ("--train-plants", args.train_plants),
                        ("--test-plants", args.test_plants)):
        if value < 1:
            raise ValueError(f"{flag} must be ≥ 1, got {value}")
    if not args.duration > TRANSIENT_S:
        raise ValueError(f"--duration must exceed the {TRANSIENT_S:g} s transient the figures "
                         f"skip, got {args.duration:g}")


def _inputs(ap: argparse.ArgumentParser, args: argparse.Namespace):
    """(training plants, test plants, rig model or None, start values or None), or the
    parser's one-line error and exit 2 for a bad option or file."""
    try:
        check_sizes(args)
        model = None if args.around is None else read_rig_file(args.around)
        train, test = training_and_test_samples(args.train_seed, args.test_seed,
                                                args.train_plants, args.test_plants,
                                                model, args.margin)
        start = None if args.start is None else start_values(args.controller, args.start)
        build(args.controller, start or {}, True, Shaping(args.outlier_gate_m,
                                                          args.approach_accel))
    except ValueError as exc:
        ap.error(str(exc))
    return train, test, model, start


def main(argv: list[str] | None = None) -> int:
    ap = parser()
    args = ap.parse_args(argv)
    train, test, model, start = _inputs(ap, args)
    shaping = Shaping(args.outlier_gate_m, args.approach_accel)
    obj = _objective(args, model, start, shaping)

    def show(done: int, cost: float, best: float) -> None:
        print(f"tune {args.controller}: evaluation {done}/{args.budget}, CVaR {cost:.4g} "
              f"(best {best:.4g})", file=sys.stderr, flush=True)

    try:
        result = tune(args.controller, args.budget, args.seed, train,
                      feedforward=not args.no_feedforward, objective=obj, shaping=shaping,
                      progress=show, optimizer=args.optimizer, scheduler=args.scheduler,
                      start=start, b_hat=None if model is None else model.b_hat)
        print(f"tune {args.controller}: validating on {args.test_plants} test plants",
              file=sys.stderr, flush=True)
        validate(result, test, obj, args.scheduler)
    except OSError as exc:  # the cluster: no scheduler there, or it went away
        print(f"tune: the Dask scheduler {args.scheduler}: {exc}", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / f"{args.controller}.yaml").write_text(to_yaml(result))
    text = report(result, args.train_seed, args.test_seed, args.train_plants,
                  args.test_plants, sample_name(args))
    command = "python -m ballplate_studies.tune " + " ".join(argv if argv is not None
                                                             else sys.argv[1:])
    (args.out / f"{args.controller}.md").write_text(f"{text}\nCommand: `{command}`\n")
    print(text)
    return 0


def _objective(args: argparse.Namespace, model: RigModel | None,
               start: dict[str, float] | None, shaping: Shaping) -> Objective:
    """The constraints asked for; with ``--around`` the jitter is checked on the fitted
    rig, against the start set's own there with ``--jitter-not-above-start``."""
    rig = None if model is None else model.fitted_variant()
    obj = Objective(duration_s=args.duration, nominal_jitter_limit_mrad=args.nominal_jitter_limit,
                    jitter_rig=rig, tilt_settle_limit_s=args.tilt_settle_limit)
    if not args.jitter_not_above_start:
        return obj
    first = build(args.controller, start or default_values(args.controller),
                  not args.no_feedforward, shaping, None if model is None else model.b_hat)
    return no_more_jitter_than(first, obj, rig)


def sample_name(args: argparse.Namespace) -> str:
    """What the plants were drawn from, for the report."""
    if args.around is None:
        return "Ξ"
    return f"the set around {args.around} (margin {args.margin:g})"


if __name__ == "__main__":
    raise SystemExit(main())
