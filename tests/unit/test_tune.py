"""The tuner: deterministic for a seed, the same budget for every controller, a
loadable YAML."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from ballplate_control.algorithms import NAMES
from ballplate_control.compensator import default_params
from ballplate_sim.uncertainty import sample_xi
from ballplate_studies.tune import (
    OPTIMIZERS,
    SPACES,
    Objective,
    build,
    cvar,
    default_values,
    plant_costs,
    plant_costs_many,
    to_yaml,
    training_and_test_samples,
    tune,
)


def _fake_costs(calls):
    """A cheap stand-in for the plant runs: a deterministic function of the gains."""
    def evaluate(cs):
        calls.append(cs)
        p = cs.params_x
        key = sum(float(v) for v in (getattr(p, n, 0.0) for n in ("sigma", "kappa", "kp", "kd",
                                                                   "q_pos", "q_vel")))
        return np.array([abs(key - 30.0), abs(key - 35.0)])
    return evaluate


@pytest.mark.parametrize("optimizer", sorted(OPTIMIZERS))
@pytest.mark.parametrize("controller", sorted(SPACES))
def test_every_controller_gets_exactly_the_budget(controller, optimizer):
    # 23: the last CMA-ES generation (7 or 8 candidates) is cut short by the budget.
    calls = []
    result = tune(controller, 23, seed=3, train=[], evaluate=_fake_costs(calls),
                  optimizer=optimizer)
    assert len(result.history) == 23
    invalid = sum(1 for _, cost in result.history if cost == np.inf)
    assert len(calls) == 23 - invalid
    assert result.history[0][0] == default_values(controller)  # evaluation 0: the default
    assert result.best_cost == min(c for _, c in result.history) <= result.default_cost
    for values, _ in result.history:  # every candidate inside its box
        for name, lo, hi, _ in SPACES[controller]:
            assert lo <= values[name] <= hi


@pytest.mark.parametrize("optimizer", sorted(OPTIMIZERS))
def test_the_search_is_deterministic_for_a_seed_and_differs_across_seeds(optimizer):
    runs = [tune("pid", 12, seed=s, train=[], evaluate=_fake_costs([]), optimizer=optimizer)
            for s in (4, 4, 5)]
    assert runs[0].history == runs[1].history
    assert runs[0].history[1:] != runs[2].history[1:]


def test_cma_es_finds_a_bowls_bottom_that_random_search_at_the_same_budget_misses():
    # A bowl in the box's own coordinates, its bottom far from the defaults: CMA-ES
    # learns from each generation, random search does not.
    from ballplate_studies.tune import _Box

    box = _Box(SPACES["pid"])
    bottom = np.array([0.9, 0.15, 0.8, 0.2])

    def bowl(cs):
        p = cs.params_x
        z = np.array(box.coordinates({"kp": p.kp, "ki": p.ki, "kd": p.kd, "tf_s": p.tf_s}))
        return np.full(3, float(np.sum((z - bottom) ** 2)))

    best = {opt: tune("pid", 80, seed=2, train=[], evaluate=bowl, optimizer=opt).best_cost
            for opt in OPTIMIZERS}
    assert best["cmaes"] < 0.01 and best["cmaes"] < best["random"] / 5, best


def test_a_generation_in_one_batch_costs_what_each_set_costs_alone():
    train = sample_xi(101, 3)
    obj = Objective(duration_s=6.0, nominal_jitter_limit_mrad=60.0)
    sets = [build("pid", {"kp": kp, "ki": 1.0, "kd": 3.0, "tf_s": 0.1}, True)
            for kp in (4.0, 9.0, 40.0)]
    together = plant_costs_many(sets, train, obj)
    for cs, costs in zip(sets, together, strict=True):
        assert costs.tobytes() == plant_costs(cs, train, obj).tobytes()
    assert np.isinf(together[2]).all() and np.isfinite(together[0]).all()  # kp 40: jitter


def test_a_real_tuning_run_repeats_bit_for_bit():
    train = sample_xi(101, 2)
    obj = Objective(duration_s=6.0)
    a = tune("consecutive_integral", 3, seed=1, train=train, objective=obj)
    b = tune("consecutive_integral", 3, seed=1, train=train, objective=obj)
    assert a.history == b.history and a.best == b.best
    assert all(np.isfinite(c) for _, c in a.history)


@pytest.mark.parametrize("controller", sorted(SPACES))
def test_the_yaml_sets_real_controller_parameters(controller):
    result = tune(controller, 2, seed=1, train=[], evaluate=_fake_costs([]))
    doc = yaml.safe_load(to_yaml(result))
    params = doc["/**/controller"]["ros__parameters"]
    assert set(params) <= set(NAMES)
    floats = {k: v for k, v in params.items() if k.rsplit(".", 1)[-1] not in ("rho", "algorithm")
              and not isinstance(v, (bool, str))}
    for k, v in floats.items():  # a double parameter must not be written as an integer
        assert all(isinstance(x, float) for x in (v if isinstance(v, list) else [v])), (k, v)
    cs = build(controller, result.best, True)
    assert params["algorithm"] == cs.algorithm
    for name in (n for n, *_ in SPACES[controller] if hasattr(cs.params_x, n)):
        assert params[f"{cs.algorithm}.x.{name}"] == pytest.approx(result.best[name], rel=1e-5)
    if cs.algorithm == "consecutive":  # the whole law, ρ with its c and d
        assert params["consecutive.x.rho"] == cs.params_x.rho
        assert params["consecutive.y.d"] == pytest.approx(list(cs.params_x.d), rel=1e-5)


def test_the_adaptive_law_is_tuned_with_its_range_and_starts_from_a_set_without_it():
    """consecutive_rho4_integral_adaptive: the shipped ρ = 4 set's space plus the
    adaptation's rate, dead zone and the top of κ̂'s range (docs/tuning.md §16)."""
    from pathlib import Path

    from ballplate_studies.tune import start_values

    controller = "consecutive_rho4_integral_adaptive"
    values = {**default_values(controller), "adapt_kappa_max": 2.2, "adapt_rate": 300.0}
    cs = build(controller, values, True)
    assert cs.params_x.adaptation == "kappa"
    assert cs.params_x.adapt_kappa_range == (0.5, 2.2) and cs.params_x.adapt_rate == 300.0
    doc = yaml.safe_load(to_yaml(tune(controller, 1, seed=1, train=[],
                                      evaluate=_fake_costs([]))))["/**/controller"]
    assert doc["ros__parameters"]["consecutive.y.adaptation"] == "kappa"
    shipped = Path(__file__).resolve().parents[2] / "config" / "ballplate.yaml"
    start = start_values(controller, shipped)  # the shipped set has no adaptation fields
    base = default_params(4)
    assert start["adapt_rate"] == base.adapt_rate
    assert start["adapt_kappa_max"] == base.adapt_kappa_range[1]
    assert start["kappa"] == start_values("consecutive_rho4_integral", shipped)["kappa"]


@pytest.mark.parametrize("rho", [3, 4])
def test_the_higher_relative_degrees_start_from_their_documented_defaults(rho):
    cs = build(f"consecutive_rho{rho}", default_values(f"consecutive_rho{rho}"), False)
    assert cs.params_x.rho == rho
    assert cs.params_x.d == pytest.approx(default_params(rho).d)


def test_progress_is_reported_after_every_evaluation_with_the_best_so_far():
    seen = []
    result = tune("pid", 5, seed=2, train=[], evaluate=_fake_costs([]),
                  progress=lambda done, cost, best: seen.append((done, cost, best)))
    costs = [c for _, c in result.history]
    assert seen == [(i + 1, costs[i], min(costs[:i + 1])) for i in range(5)]


def test_a_candidate_that_fails_a_constraint_costs_infinity():
    plants = sample_xi(101, 1)
    loose = Objective(duration_s=6.0)
    tilt = Objective(duration_s=6.0, tilt_settle_limit_s=5.0)
    jitter = Objective(duration_s=6.0, nominal_jitter_limit_mrad=30.0)
    paper = build("consecutive", {}, True)  # no integral: a 2° tilt stays as an error
    soft = build("consecutive_integral", {"sigma": 7.0, "kappa": 8.0, "d1": 0.5,
                                          "integral_rate": 1.0}, True)
    assert np.isfinite(plant_costs(paper, plants, loose)).all()
    assert np.isinf(plant_costs(paper, plants, tilt)).all()
    assert np.isfinite(plant_costs(soft, plants, tilt)).all()
    assert np.isinf(plant_costs(paper, plants, jitter)).all()  # σκd_1 = 105 rad/m
    assert np.isfinite(plant_costs(soft, plants, jitter)).all()  # 28 rad/m


def test_cvar_is_the_mean_of_the_worst_tail_of_the_costs():
    costs = np.array([7.0, 1.0, 10.0, 3.0, 9.0, 2.0, 8.0, 4.0, 6.0, 5.0])
    assert cvar(costs, 0.2) == pytest.approx(9.5)     # the worst 2 of 10: 9 and 10
    assert cvar(costs, 0.25) == pytest.approx(9.0)    # ⌈2.5⌉ = 3: 8, 9, 10
    assert cvar(costs, 1.0) == pytest.approx(5.5)     # the whole sample: the mean
    assert cvar(costs, 0.01) == 10.0                  # at least one: the worst
    assert cvar(np.append(costs, np.inf), 0.1) == np.inf  # a lost ball dominates


def test_the_test_plants_are_not_the_training_plants():
    train, test = training_and_test_samples(101, 202, 24, 30)
    assert (len(train), len(test)) == (24, 30)

    def drawn(v):
        return (v.plant, v.level_error_rad, v.initial_position_m, v.screen_seed)

    assert not {drawn(v) for v in train} & {drawn(v) for v in test}
    with pytest.raises(ValueError, match="different seeds"):
        training_and_test_samples(7, 7, 4, 4)


def test_the_command_line_tunes_validates_on_held_out_plants_and_writes_both_files(
        tmp_path, capsys):
    from ballplate_studies.robustness import run_batch
    from ballplate_studies.tune import Shaping, costs_of, cvar, main

    out = tmp_path / "tuned"
    # Not the defaults: each option must reach the search, the files and the report.
    argv = ["--controller", "pid", "--budget", "2", "--train-plants", "1", "--test-plants", "2",
            "--duration", "6", "--no-feedforward", "--outlier-gate-m", "0.01",
            "--approach-accel", "0.2", "--train-seed", "11", "--test-seed", "12",
            "--out", str(out)]
    assert main(argv) == 0
    report = (out / "pid.md").read_text()
    assert report.startswith("# Tuning report: pid (feed-forward off)")
    assert "training sample: 1 plants of Ξ, seed 11; test sample: 2 plants, seed 12" \
        in report and "budget: 2 evaluations" in report
    assert "every candidate: outlier gate 0.01 m, approach 0.2 m/s²" in report
    assert f"Command: `python -m ballplate_studies.tune {' '.join(argv)}`" in report
    params = yaml.safe_load((out / "pid.yaml").read_text())["/**/controller"]["ros__parameters"]
    assert params["algorithm"] == "pid" and params["feedforward"] is False
    assert (params["outlier_gate_m"], params["approach_accel"]) == (0.01, 0.2)
    # The default's test figures are its run, with the command line's shaping and no
    # feed-forward, on the two held-out plants and nothing else.
    test = sample_xi(12, 2)
    res = run_batch(build("pid", default_values("pid"), False, Shaping(0.01, 0.2)), test, 6.0)
    line = next(x for x in report.splitlines() if x.startswith("- test, default:"))
    assert f"cvar {cvar(costs_of(res, Objective(duration_s=6.0)), 0.2):.4g}," in line
    assert f"stable_share {res.stable.mean():.4g}," in line
    assert f"rms_worst_mm {res.rms_mm.max():.4g}," in line
    assert any(x.startswith("- test, tuned:") for x in report.splitlines())
    err = capsys.readouterr().err
    assert "tune pid: evaluation 2/2" in err and "validating on 2 test plants" in err


def test_the_command_line_refuses_one_seed_for_both_samples(capsys):
    from ballplate_studies.tune import main

    with pytest.raises(SystemExit) as stop:
        main(["--controller", "pid", "--train-seed", "5", "--test-seed", "5"])
    assert stop.value.code == 2
    assert "the training and test samples need different seeds" in capsys.readouterr().err


def test_a_fallen_ball_costs_the_fall_cost_and_the_rest_weigh_jitter_and_saturation():
    from ballplate_studies.robustness import BatchResult
    from ballplate_studies.tune import FALL_COST, costs_of

    res = BatchResult(name="x", variants=[], stable=np.array([True, False]),
                      rms_mm=np.array([2.0, np.inf]), max_mm=np.array([3.0, np.inf]),
                      jitter_mrad=np.array([5.0, 1.0]), saturation_share=np.array([0.5, 0.0]),
                      on_plate=np.array([True, False]), plant_seconds=1.0, wall_s=1.0)
    obj = Objective(jitter_weight=0.1, saturation_weight=4.0)
    np.testing.assert_array_equal(costs_of(res, obj), [2.0 + 0.5 + 2.0, FALL_COST])


# ---------------------------------------------------------------- the command line

def _usage_in_docs() -> str:
    from pathlib import Path

    text = (Path(__file__).resolve().parents[2] / "docs" / "tuning.md").read_text()
    section = text[text.index("## 12. The tuner"):]
    return section[section.index("`python -m ballplate_studies.tune"):section.index("` runs")]


def test_the_defaults_are_those_of_the_usage_line_in_docs_tuning():
    import re
    from pathlib import Path

    from ballplate_studies.tune import SPACES, parser

    usage = _usage_in_docs()
    documented = dict(re.findall(r"(--[a-z-]+) ([0-9.]+|tuned/)", usage))
    assert len(documented) == 11, documented  # --margin 3 among them
    args = parser().parse_args(["--controller", "pid"])
    for flag, text in documented.items():
        value = getattr(args, flag[2:].replace("-", "_"))
        if isinstance(value, Path):
            assert f"{value}/" == text, flag
        else:
            assert value == float(text) and type(value) is (float if "." in text or flag in {
                "--duration", "--outlier-gate-m", "--approach-accel"} else int), flag
    assert (args.no_feedforward, args.nominal_jitter_limit, args.tilt_settle_limit) == (
        False, None, None)
    choices = re.search(r"--controller \{([^}]*)\}", usage)[1]
    assert sorted(c.strip() for c in choices.split(",")) == sorted(SPACES)
    for shown in ("[--nominal-jitter-limit MRAD | --jitter-not-above-start]",
                  "[--tilt-settle-limit S]"):
        assert shown in usage and shown in parser().format_usage()


def test_every_option_is_read_as_its_type_and_says_what_it_does():
    from pathlib import Path

    from ballplate_studies import tune

    args = tune.parser().parse_args([
        "--controller", "lqr", "--budget", "3", "--optimizer", "random", "--seed", "4",
        "--train-seed", "5",
        "--test-seed", "6", "--train-plants", "7", "--test-plants", "8", "--duration", "9.5",
        "--no-feedforward", "--outlier-gate-m", "0.01", "--approach-accel", "0.2",
        "--nominal-jitter-limit", "30", "--tilt-settle-limit", "4",
        "--scheduler", "tcp://127.0.0.1:1", "--around", "r.yaml", "--margin", "2.5",
        "--start", "s.yaml", "--out", "x/y"])
    want = {"controller": "lqr", "budget": 3, "optimizer": "random", "seed": 4,
            "train_seed": 5, "test_seed": 6,
            "train_plants": 7, "test_plants": 8, "duration": 9.5, "no_feedforward": True,
            "outlier_gate_m": 0.01, "approach_accel": 0.2, "nominal_jitter_limit": 30.0,
            "jitter_not_above_start": False,
            "tilt_settle_limit": 4.0, "scheduler": "tcp://127.0.0.1:1",
            "around": Path("r.yaml"), "margin": 2.5, "start": Path("s.yaml"), "out": Path("x/y")}
    assert vars(args) == want
    assert all(type(getattr(args, k)) is type(v) for k, v in want.items())
    helpless = [a.option_strings for a in tune.parser()._actions if not a.help]
    assert helpless == []
    assert tune.parser().description == tune.__doc__.splitlines()[0]
    with pytest.raises(SystemExit) as stop:
        tune.parser().parse_args([])  # --controller is required
    assert stop.value.code == 2


@pytest.mark.parametrize("extra, reason", [
    (["--budget", "0"], "--budget must be ≥ 1, got 0"),
    (["--train-plants", "0"], "--train-plants must be ≥ 1, got 0"),
    (["--test-plants", "-2"], "--test-plants must be ≥ 1, got -2"),
    (["--duration", "5"], "--duration must exceed the 5 s transient the figures skip, got 5"),
    (["--duration", "nan"], "--duration must exceed the 5 s transient the figures skip, got nan"),
    (["--outlier-gate-m", "-1"], "outlier_gate_m must be ≥ 0, got -1.0"),
    (["--approach-accel", "-1"], "approach_accel must be ≥ 0, got -1.0"),
    (["--controller", "bogus"], "invalid choice: 'bogus'"),
    (["--nominal-jitter-limit", "30", "--jitter-not-above-start"], "not allowed with"),
])
def test_a_bad_value_exits_2_naming_it_before_any_run(extra, reason, capsys):
    from ballplate_studies.tune import main

    with pytest.raises(SystemExit) as stop:
        main(["--controller", "pid", *extra])
    assert stop.value.code == 2
    assert reason in capsys.readouterr().err


@pytest.mark.parametrize("limit", ["--nominal-jitter-limit", "--tilt-settle-limit"])
def test_a_limit_no_candidate_meets_makes_every_cost_infinite(limit, tmp_path, capsys):
    """Each limit reaches the search on its own; the files go into a nested folder,
    made on the first run and written again on the second."""
    from ballplate_studies.tune import main

    out = tmp_path / "a" / "b"
    for _ in range(2):
        assert main(["--controller", "pid", "--budget", "1", "--train-plants", "1",
                     "--test-plants", "1", "--duration", "5.5", limit, "1e-9",
                     "--out", str(out)]) == 0
    report = (out / "pid.md").read_text()
    assert "training CVaR: default inf, tuned inf" in report, report


def test_a_set_that_fails_a_constraint_by_more_is_told_a_worse_cost():
    # CMA-ES needs a slope outside the feasible region: the violation grows with the
    # excess over the limit, and is 0 for a feasible set.
    from ballplate_studies.tune import INFEASIBLE_COST, NO_SHAPING, _batch_costs, evaluate_many

    train = sample_xi(101, 2)
    sets = [build("pid", {"kp": kp, "ki": 1.0, "kd": 3.0, "tf_s": 0.1}, True)
            for kp in (4.0, 40.0)]
    tight = evaluate_many(sets, train, Objective(duration_s=6.0, nominal_jitter_limit_mrad=1.0))
    assert 0.0 < tight[0].violation < tight[1].violation
    assert all(np.isinf(e.costs).all() for e in tight)
    loose = evaluate_many(sets, train, Objective(duration_s=6.0,
                                                 nominal_jitter_limit_mrad=1e6))
    assert [e.violation for e in loose] == [0.0, 0.0]
    values = [{"kp": kp, "ki": 1.0, "kd": 3.0, "tf_s": 0.1} for kp in (4.0, 40.0)]
    cvars, told = _batch_costs("pid", values, True, NO_SHAPING, train,
                               Objective(duration_s=6.0, nominal_jitter_limit_mrad=1.0), None)
    assert cvars == [np.inf, np.inf]
    assert INFEASIBLE_COST < told[0] < told[1]


def test_every_controller_has_a_fixed_seed_salt_of_its_own():
    """The salts are the positions the first eight controllers had in sorted(SPACES),
    so adding a controller changes no other controller's candidates."""
    from ballplate_studies.tune import SEED_SALTS

    assert set(SEED_SALTS) == set(SPACES)
    assert len(set(SEED_SALTS.values())) == len(SEED_SALTS)
    first = sorted(n for n in SPACES if not n.endswith("_adaptive"))
    assert [SEED_SALTS[n] for n in first] == list(range(8))


def test_a_jitter_limit_is_checked_on_its_rig_and_a_sets_own_keeps_it_feasible():
    from ballplate_sim.uncertainty import nominal_variant
    from ballplate_studies.tune import evaluate_many, no_more_jitter_than, nominal_jitter_mrad

    plants = sample_xi(101, 1)
    calm = build("consecutive_integral", {"sigma": 7.0, "kappa": 8.0, "d1": 0.5,
                                          "integral_rate": 1.0}, True)
    paper = build("consecutive", {}, True)  # σκd_1 = 105 rad/m against 28: more jitter
    noisy = nominal_variant(seed=3, noise_std_m=0.002)
    on_noisy = nominal_jitter_mrad(calm, 6.0, noisy)
    assert on_noisy > 1.5 * nominal_jitter_mrad(calm, 6.0)  # the rig matters
    obj = no_more_jitter_than(calm, Objective(duration_s=6.0), noisy)
    assert (obj.jitter_rig, obj.nominal_jitter_limit_mrad) == (noisy, on_noisy)
    assert np.isfinite(plant_costs(calm, plants, obj)).all()  # its own limit, exactly
    assert np.isinf(plant_costs(paper, plants, obj)).all()
    # Just under the set's jitter on the noisy rig: rejected there, not on the nominal.
    under = Objective(duration_s=6.0, nominal_jitter_limit_mrad=on_noisy * (1 - 1e-9),
                      jitter_rig=noisy)
    assert evaluate_many([calm], plants, under)[0].violation > 0
