"""The set around a fitted rig (ballplate_studies.around) and `tune --around`: the
plants drawn hold what the rig file says, as widely as its fit allows and no wider."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from ballplate_sim.plant import PlantParams
from ballplate_studies import around, identify, tune

NOMINAL = PlantParams()
ROOT = Path(__file__).resolve().parents[2]
SHIPPED = ROOT / "config" / "ballplate.yaml"


def estimate(value: float, half: float, name: str = "linkage_gain") -> identify.Estimate:
    return identify.Estimate(value, half, identify.poorly_determined(name, value, half))


def axis_fit(axis: int, **values: tuple[float, float]) -> identify.AxisFit:
    """An axis fit with every parameter well determined unless ``values`` says."""
    base = {"linkage_gain": (1.1, 0.01), "servo_bandwidth": (0.8, 0.02),
            "servo_speed": (0.7, 0.02), "level_error_rad": (0.02 * (1 - 2 * axis), 0.0005),
            "rolling_resistance": (0.002, 0.0002), "dead_time_samples": (1.0, 0.1)}
    base.update(values)
    est = {name: estimate(v, h, name) for name, (v, h) in base.items()}
    b = estimate(1.5 * base["linkage_gain"][0], 1.5 * base["linkage_gain"][1])
    return identify.AxisFit(axis, est, b, estimate(0.03, 0.002), 0.001, 10, 1000)


def rig_file(tmp_path: Path, x: dict | None = None, y: dict | None = None,
             name: str = "rig.yaml") -> Path:
    """The rig file `identify` writes for a fit with these axis values."""
    fit = identify.RigFit("hollow", (axis_fit(0, **(x or {})), axis_fit(1, **(y or {}))),
                          (0.001, 0.0012), (0.0005, 0.0004), 0.01)
    path = tmp_path / name
    path.write_text(identify.rig_file_text(fit, "a test", PlantParams(ball="hollow")))
    return path


def factors(plants, name: str) -> np.ndarray:
    """Each plant's value of a shared entry in the fit's units (factors on nominal)."""
    get = {"linkage_gain": lambda p: p.servo_arm_m / NOMINAL.servo_arm_m,
           "servo_bandwidth": lambda p: p.servo_bandwidth_rad_s / NOMINAL.servo_bandwidth_rad_s,
           "servo_speed": lambda p: NOMINAL.servo_speed_s_per_60deg / p.servo_speed_s_per_60deg}
    return np.array([get[name](v.plant) for v in plants])


def test_the_set_is_the_rig_files_rig_within_the_floors_when_the_fit_is_tight(tmp_path):
    model = around.read_rig_file(rig_file(tmp_path))
    assert model.plant.ball == "hollow" and model.b_hat == pytest.approx(1.5 * 1.1, rel=1e-4)
    assert model.dead_time_samples == 1 and model.dropout_rate == pytest.approx(0.01)
    plants = around.sample_around(model, seed=7, n=400)
    # Tight intervals (3 × 1 %): the floor, ± 5 % of the linkage and ± 20 % of the servo.
    link = factors(plants, "linkage_gain")
    assert link.min() >= 1.1 * 0.95 - 1e-9 and link.max() <= 1.1 * 1.05 + 1e-9
    assert link.min() < 1.1 * 0.96 and link.max() > 1.1 * 1.04  # and the whole of it
    speed = factors(plants, "servo_speed")
    assert speed.min() >= 0.7 * 0.8 - 1e-9 and speed.max() <= 0.7 * 1.2 + 1e-9
    assert speed.min() < 0.7 * 0.82 and speed.max() > 0.7 * 1.18
    assert {v.extra_delay_samples for v in plants} == {1}
    assert all(v.plant.ball == "hollow" and v.dropout_rate == pytest.approx(0.01)
               for v in plants)
    # The level error of each axis around its own fit, within the 0.2° floor.
    level = np.array([v.level_error_rad for v in plants])
    assert np.all(np.abs(level - [0.02, -0.02]) <= math.radians(0.2) + 1e-12)
    noise = np.array([v.screen.noise_std_m for v in plants]) / model.screen.noise_std_m
    assert noise.min() >= 0.8 - 1e-12 and noise.max() <= 1.2 + 1e-12
    assert noise.min() < 0.82 and noise.max() > 1.18
    # Near the centre, anywhere around it: the set is for the rig's tracking.
    start = np.array([v.initial_position_m for v in plants])
    bound = around.START_FRACTION * np.array(NOMINAL.plate_half_size_m)
    assert np.all(np.abs(start) <= bound)
    assert np.all(start.min(axis=0) < -0.9 * bound) and np.all(start.max(axis=0) > 0.9 * bound)
    assert abs(np.corrcoef(start[:, 0], start[:, 1])[0, 1]) < 0.2  # x and y drawn apart
    # Each plant its own noise streams, and a report line that says where it came from.
    seeds = [(v.screen_seed, v.dropout_seed) for v in plants]
    assert all(isinstance(a, int) and isinstance(b, int) for a, b in seeds)
    assert len(set(seeds)) == len(seeds)
    assert plants[0].describe().startswith("around rig.yaml, linkage ×")


def test_the_servo_bandwidth_is_drawn_log_uniformly_as_in_xi(tmp_path):
    """Its range spans a factor of several: drawn log-uniformly, half the plants lie
    below the range's geometric middle, as Ξ draws it."""
    model = around.read_rig_file(rig_file(tmp_path, x={"servo_bandwidth": (0.4, 0.01)},
                                          y={"servo_bandwidth": (1.2, 0.1)}))
    low, high = model.shared_range("servo_bandwidth", around.DEFAULT_MARGIN)
    bandwidth = factors(around.sample_around(model, 7, 800), "servo_bandwidth")
    assert np.median(bandwidth) == pytest.approx(math.sqrt(low * high), rel=0.08)


def test_the_margin_widens_the_fits_intervals(tmp_path):
    model = around.read_rig_file(rig_file(tmp_path, x={"linkage_gain": (1.1, 0.05)}))
    for margin, want in ((1.0, 0.055), (3.0, 0.15)):  # the floor, then 3 × the interval
        link = factors(around.sample_around(model, 7, 400, margin), "linkage_gain")
        assert link.max() - 1.1 == pytest.approx(want, abs=0.006)
        assert 1.1 - link.min() == pytest.approx(want, abs=0.006)
        assert link.max() <= 1.1 + want + 1e-9 and link.min() >= 1.1 - want - 1e-9


def test_axes_that_disagree_give_a_set_that_holds_both(tmp_path):
    """x's servo says 0.4, y's 1.2, each with a tight interval: the plant has one servo,
    so the set spans both, and the truth (whichever it is) is in it."""
    model = around.read_rig_file(rig_file(tmp_path, x={"servo_bandwidth": (0.4, 0.01)},
                                          y={"servo_bandwidth": (1.2, 0.1)}))
    bandwidth = factors(around.sample_around(model, 7, 400), "servo_bandwidth")
    assert bandwidth.min() < 0.45 and bandwidth.max() > 1.3
    # From the shared value (pooled: near x's, the tighter) less its 20 % floor, to y's
    # fit plus 3 × its interval.
    centre = model.centre("servo_bandwidth")
    assert 0.4 < centre < 0.42
    assert bandwidth.min() >= 0.8 * centre - 1e-9 and bandwidth.max() <= 1.5 + 1e-9


def test_a_poorly_determined_axis_is_left_out_and_two_give_xis_spread(tmp_path):
    model = around.read_rig_file(rig_file(tmp_path, x={"servo_speed": (3.0, 9.0)}))
    speed = factors(around.sample_around(model, 7, 400), "servo_speed")
    assert speed.max() <= 0.7 * 1.2 + 1e-9  # x's 3.0 ± 9 says nothing: y's range alone
    both = {"dead_time_samples": (0.1, 0.4)}
    model = around.read_rig_file(rig_file(tmp_path, x=both, y=both))
    assert {v.extra_delay_samples for v in around.sample_around(model, 7, 200)} == {0, 1, 2}


def test_plant_k_depends_on_the_seed_and_k_only(tmp_path):
    model = around.read_rig_file(rig_file(tmp_path))
    assert around.sample_around(model, 5, 3) == around.sample_around(model, 5, 8)[:3]
    assert around.sample_around(model, 5, 3) != around.sample_around(model, 6, 3)


@pytest.mark.parametrize("text, says", [
    ("", "not a ROS parameters file"),
    ("/**/plant:\n  ros__parameters: {ball: solid}\n", "no /**/identification section"),
    ("[unclosed", "cannot read it"),
])
def test_a_file_that_is_not_a_rig_file_is_refused_naming_it(tmp_path, text, says):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ValueError) as err:
        around.read_rig_file(path)
    assert says in str(err.value) and str(path) in str(err.value)


def test_a_rig_file_with_a_broken_entry_is_refused(tmp_path):
    path = rig_file(tmp_path)
    data = yaml.safe_load(path.read_text())
    data["/**/identification"]["ros__parameters"]["x.servo_speed"] = "fast"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ValueError, match=r"x,y\}\.servo_speed"):
        around.read_rig_file(path)
    data["/**/identification"]["ros__parameters"]["x.servo_speed"] = [0.7, 0.02]
    data["/**/identification"]["ros__parameters"]["dead_time_samples"] = 9
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ValueError, match="dead time 9 samples"):
        around.read_rig_file(path)


def test_the_shipped_set_is_read_back_into_the_tuners_space():
    values = tune.start_values("consecutive_rho4_integral", SHIPPED)
    shipped = yaml.safe_load(SHIPPED.read_text())["/**/controller"]["ros__parameters"]
    cs = tune.build("consecutive_rho4_integral", values, True)
    assert cs.params_x.sigma == shipped["consecutive.x.sigma"]
    assert cs.params_x.integral_rate == shipped["consecutive.x.integral_rate"]
    # To the 6 digits the file holds: its d was written from the factored form.
    assert np.allclose(cs.params_x.d, shipped["consecutive.x.d"], rtol=1e-5, atol=0)
    assert tune.start_values("pid", SHIPPED)["kd"] == shipped["pid.x.kd"]
    with pytest.raises(ValueError, match="ρ = 4, consecutive_rho3 is ρ = 3"):
        tune.start_values("consecutive_rho3", SHIPPED)


def test_tuning_around_a_rig_runs_every_candidate_with_its_b_hat_near_the_start(tmp_path):
    model = around.read_rig_file(rig_file(tmp_path))
    start = tune.start_values("consecutive_rho4_integral", SHIPPED)
    seen = []

    def evaluate(cs):
        seen.append((cs.params_x.b_hat, cs.params_x.sigma))
        return np.array([1.0 + abs(cs.params_x.sigma - 30.0)])

    for given in (start, None):
        seen.clear()
        result = tune.tune("consecutive_rho4_integral", 9, 1, [], start=given,
                           b_hat=model.b_hat, evaluate=evaluate)
        assert result.history[0][0] == (given or tune.default_values(
            "consecutive_rho4_integral"))
        assert {b for b, _ in seen} == {model.b_hat}
        # CMA-ES's first generation: a tenth of the box from a given set, a quarter else.
        box = tune._Box(tune.SPACES["consecutive_rho4_integral"])
        z0 = np.array(box.coordinates(result.history[0][0]))
        spread = max(np.abs(np.array(box.coordinates(c)) - z0).max()
                     for c, _ in result.history[1:])
        assert (spread < 0.35) if given else (spread > 0.35)
    assert "b_hat: " + tune._double(model.b_hat) in tune.to_yaml(result)


def test_the_tuners_samples_around_a_rig_are_drawn_around_it_with_their_seeds(tmp_path):
    model = around.read_rig_file(rig_file(tmp_path))
    train, test = tune.training_and_test_samples(101, 202, 3, 4, model, 2.0)
    assert train == around.sample_around(model, 101, 3, 2.0)
    assert test == around.sample_around(model, 202, 4, 2.0)


def test_tune_around_on_the_command_line(tmp_path, capsys):
    path = rig_file(tmp_path)
    out = tmp_path / "tuned"
    code = tune.main(["--controller", "consecutive_rho4_integral", "--budget", "2",
                      "--train-plants", "2", "--test-plants", "2", "--duration", "6",
                      "--around", str(path), "--start", str(SHIPPED), "--out", str(out)])
    assert code == 0
    text = (out / "consecutive_rho4_integral.yaml").read_text()
    b_hat = yaml.safe_load(path.read_text())["/**/controller"]["ros__parameters"]["b_hat"]
    params = yaml.safe_load(text)["/**/controller"]["ros__parameters"]
    assert params["b_hat"] == pytest.approx(b_hat)
    report = (out / "consecutive_rho4_integral.md").read_text()
    assert f"plants of the set around {path} (margin 3)" in report
    assert "default (evaluation 0, the start): sigma 24.51" in report
    for bad, says in (([str(tmp_path / "none.yaml")], "cannot read it"),
                      ([str(path), "--margin", "-1"], "the margin must be")):
        with pytest.raises(SystemExit) as stop:
            tune.main(["--controller", "consecutive", "--around", *bad])
        assert stop.value.code == 2
        assert says in capsys.readouterr().err



def test_tuning_around_a_rig_checks_jitter_on_the_fitted_rig_against_the_starts_own(tmp_path):
    path = rig_file(tmp_path)
    model = around.read_rig_file(path)
    rig = model.fitted_variant()
    assert (rig.plant, rig.screen, rig.level_error_rad, rig.rolling_resistance,
            rig.extra_delay_samples, rig.dropout_rate, rig.initial_position_m) == (
        model.plant, model.screen, model.level_error_rad, model.rolling_resistance,
        model.dead_time_samples, model.dropout_rate, (0.0, 0.0))
    law = "consecutive_rho4_integral"
    start = tune.start_values(law, SHIPPED)

    def objective(*extra: str) -> tune.Objective:
        args = tune.parser().parse_args(["--controller", law, "--duration", "6", *extra])
        chosen = None if args.around is None else model
        return tune._objective(args, chosen, start, tune.Shaping())

    first = tune.build(law, start, True, tune.Shaping(), model.b_hat)
    obj = objective("--around", str(path), "--jitter-not-above-start")
    assert obj.jitter_rig == rig
    assert obj.nominal_jitter_limit_mrad == tune.nominal_jitter_mrad(first, 6.0, rig)
    given = objective("--around", str(path), "--nominal-jitter-limit", "30")
    assert (given.jitter_rig, given.nominal_jitter_limit_mrad) == (rig, 30.0)
    plain = objective("--jitter-not-above-start")
    assert plain.jitter_rig is None and plain.nominal_jitter_limit_mrad == (
        tune.nominal_jitter_mrad(tune.build(law, start, True, tune.Shaping()), 6.0))
    assert objective().nominal_jitter_limit_mrad is None
