"""`inspect` on bags written here: the facts, a recorded run's metrics and plot, and a
clear exit 2 for what it cannot read."""

from __future__ import annotations

import json
import math

import pytest

from ballplate_bag import bag_inspect, bag_io, bag_schema
from ballplate_common import cdr

H_NS = 20_000_000
STEPS = 400  # 8 s
TYPES = {"/ball/position": "geometry_msgs/msg/PointStamped",
         "/reference": "geometry_msgs/msg/PointStamped",
         "/servo/command": "sensor_msgs/msg/JointState",
         "/ball/true_position": "geometry_msgs/msg/PointStamped"}


def _reference(k: int) -> tuple[float, float]:
    t = k * H_NS * 1e-9
    return 0.06 * math.sin(t), 0.06 * math.cos(t)


def _run_bag(path, *, error_m=0.002, true_error_m=0.001, topics=tuple(TYPES),
             custom=None, corrupt_at=None, first_step=None, offset_ns=0):
    """A recorded run: the ball ``error_m`` off the reference in x (the true ball
    ``true_error_m``), commands of ±0.1 rad, one message per topic per step; a topic
    is recorded from its ``first_step`` on (0), every stamp ``offset_ns`` later."""
    first_step = first_step or {}
    custom = {"ballplate.h": "0.02", "ballplate.u_limit_rad": "0.35",
              "ballplate.duration_s": str(STEPS * H_NS * 1e-9),
              "ballplate.title": "a known run"} if custom is None else custom
    w = bag_io.BagWriter(path, custom_data=custom)
    index = {name: w.add_topic(bag_io.TopicInfo(
        name, TYPES[name], [bag_schema.Qos()], "RIHS01_x",
        bag_schema.message_definition(TYPES[name]))) for name in topics}
    for k in range(STEPS + 1):
        t_ns = k * H_NS + offset_ns
        rx, ry = _reference(k)
        data = {"/ball/position": cdr.stamped3(t_ns, "plate", rx + error_m, ry),
                "/reference": cdr.stamped3(t_ns, "plate", rx, ry),
                "/servo/command": cdr.joint_state(t_ns, ("servo_x", "servo_y"),
                                                  (0.1, -0.1 if k % 2 else 0.1)),
                "/ball/true_position": cdr.stamped3(t_ns, "plate", rx + true_error_m, ry)}
        for name in topics:
            if k < first_step.get(name, 0):
                continue
            payload = data[name]
            if corrupt_at == (name, k):
                payload = payload[:10]
            w.write(index[name], payload, t_ns + 1_000, t_ns)
    w.close()
    return path


def test_a_recorded_run_gives_its_metrics_and_a_plot(tmp_path, capsys):
    bag = _run_bag(tmp_path / "run")
    inside = sorted((f.name, f.stat().st_mtime_ns) for f in bag.iterdir())
    assert bag_inspect.main([str(bag), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    m = out["metrics"]
    assert m["transient_s"] == 5.0 and m["duration_s"] == pytest.approx(8.0)
    assert m["rms_error_mm"] == pytest.approx(2.0) and m["max_error_mm"] == pytest.approx(2.0)
    assert m["true_rms_error_mm"] == pytest.approx(1.0)
    assert m["saturation_share"] == 0.0
    assert m["command_jitter_mrad"] == pytest.approx(200.0)  # y flips by 0.2 rad a step
    # The plot goes beside the bag, named after it; nothing in the bag changes.
    plot = tmp_path / "run.png"
    assert out["plot"] == str(plot) and plot.stat().st_size > 10_000
    assert sorted((f.name, f.stat().st_mtime_ns) for f in bag.iterdir()) == inside
    assert out["size_bytes"] == sum(f.stat().st_size for f in bag.glob("*.mcap"))
    assert {t["name"]: t["count"] for t in out["topics"]} == {n: STEPS + 1 for n in TYPES}
    assert all(t["rate_hz"] == pytest.approx(50.0) for t in out["topics"])


def test_the_transient_and_the_plot_path_are_the_users(tmp_path, capsys):
    bag = _run_bag(tmp_path / "run", custom={})
    plot = tmp_path / "elsewhere.png"
    assert bag_inspect.main([str(bag), "--json", "--transient", "7", "--plot", str(plot)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["metrics"]["transient_s"] == 7.0 and out["plot"] == str(plot) and plot.exists()
    # Without the recorded servo limit there is no saturation share to give, and the
    # text, the JSON and the plot all say so.
    assert out["metrics"]["saturation_share"] is None
    assert bag_inspect.main([str(bag), "--no-plot"]) == 0
    assert "saturation       n/a (no servo limit recorded)" in capsys.readouterr().out
    assert out["metrics"]["duration_s"] == pytest.approx(8.0)  # the last stamp


def test_no_plot_and_the_text_report(tmp_path, capsys):
    bag = _run_bag(tmp_path / "run")
    assert bag_inspect.main([str(bag), "--no-plot"]) == 0
    text = capsys.readouterr().out
    assert not (tmp_path / "run.png").exists() and "Plot:" not in text
    assert "saturation       0.0%" in text
    assert "/ball/position" in text and "2.0" in text


def test_a_bag_of_other_topics_has_facts_but_no_metrics(tmp_path, capsys):
    bag = _run_bag(tmp_path / "other", topics=("/reference", "/ball/true_position"))
    assert bag_inspect.main([str(bag), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert "metrics" not in out and "plot" not in out
    assert "ball/position, reference, servo/command" in out["no_metrics_because"]


def test_a_run_in_a_namespace_is_found_there(tmp_path, capsys):
    bag = _run_bag(tmp_path / "run")
    assert bag_inspect.main([str(bag), "--json", "--no-plot", "--namespace", "/plate2"]) == 0
    assert "metrics" not in json.loads(capsys.readouterr().out)


def test_a_message_that_cannot_be_read_is_a_clear_error(tmp_path, capsys):
    bag = _run_bag(tmp_path / "bad", corrupt_at=("/servo/command", 7))
    assert bag_inspect.main([str(bag), "--no-plot"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("inspect: /servo/command at log time 140001000 ns: ")
    assert "Traceback" not in err


def test_a_missing_bag_is_a_clear_error(tmp_path, capsys):
    assert bag_inspect.main([str(tmp_path / "nothing")]) == 2
    assert capsys.readouterr().err.startswith("inspect: ")


def test_a_bare_mcap_files_plot_goes_beside_it(tmp_path, capsys):
    bag = _run_bag(tmp_path / "run")
    (mcap,) = bag.glob("*.mcap")
    assert bag_inspect.main([str(mcap), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["plot"] == str(mcap.with_suffix(".png"))


def _killed_bag(path):
    """A bag as a recorder killed after a flush leaves it: chunks, no footer, no
    metadata.yaml."""
    w = bag_io.BagWriter(path, chunk_bytes=2_000)
    i = w.add_topic(bag_io.TopicInfo("/ball/position", TYPES["/ball/position"],
                                     [bag_schema.Qos()], "RIHS01_x",
                                     bag_schema.message_definition(TYPES["/ball/position"])))
    for k in range(200):
        w.write(i, cdr.stamped3(k * H_NS, "plate", 0.0, 0.0), k * H_NS, k * H_NS)
    w.flush()
    (mcap,) = path.glob("*.mcap")
    cut = mcap.read_bytes()
    w.close()
    (path / "metadata.yaml").unlink()
    mcap.write_bytes(cut)
    return mcap


def test_a_bag_whose_recorder_was_killed_says_so_first_and_names_repair(tmp_path, capsys):
    mcap = _killed_bag(tmp_path / "killed")
    size = mcap.stat().st_size
    assert bag_inspect.main([str(tmp_path / "killed"), "--no-plot"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == (f"UNFINISHED: {mcap.name} has no MCAP footer: its recorder did not "
                        f"close it (killed?). Readable data ends at byte {size} of {size}; "
                        "other readers refuse the file.")
    assert lines[1] == (f"  `ros2 run ballplate_bag inspect --repair {tmp_path / 'killed'}` "
                        "rewrites it as a bag every reader opens.")
    assert bag_inspect.main([str(tmp_path / "killed"), "--json", "--no-plot"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["unfinished_files"] == [
        {"file": mcap.name, "readable_bytes": size, "size_bytes": size}]
    assert out["message_count"] == 200
    assert bag_inspect.main([str(tmp_path / "killed"), "--repair", "--json", "--no-plot"]) == 0
    text = capsys.readouterr().out
    assert json.loads(text[text.index("{"):])["unfinished_files"] == []


def test_a_file_of_nothing_but_the_mcap_magic_is_unfinished_not_an_empty_bag(tmp_path, capsys):
    bare = tmp_path / "x.mcap"
    bare.write_bytes(b"\x89MCAP0\r\n")
    assert bag_inspect.main([str(bare), "--no-plot"]) == 0
    text = capsys.readouterr().out
    assert text.startswith("UNFINISHED: x.mcap has no MCAP footer") and "byte 8 of 8" in text


def test_a_finished_bag_has_no_unfinished_files(tmp_path, capsys):
    bag = _run_bag(tmp_path / "run")
    assert bag_inspect.main([str(bag), "--json", "--no-plot"]) == 0
    assert json.loads(capsys.readouterr().out)["unfinished_files"] == []


def _metrics_of(bag, capsys) -> dict:
    assert bag_inspect.main([str(bag), "--json", "--no-plot"]) == 0
    return json.loads(capsys.readouterr().out)["metrics"]


def test_a_bag_started_mid_run_gives_the_figures_of_the_samples_it_holds(tmp_path, capsys):
    """Recording began 1.5 s into the run: the transient counts from its first
    measurement, and the time before it is no lost contact."""
    late = {name: 75 for name in TYPES}  # 1.5 s
    m = _metrics_of(_run_bag(tmp_path / "late", first_step=late, custom={
        "ballplate.h": "0.02", "ballplate.u_limit_rad": "0.35"}), capsys)
    assert m["origin_ns"] == 75 * H_NS
    assert m["duration_s"] == pytest.approx((STEPS - 75) * 0.02)
    assert m["rms_error_mm"] == pytest.approx(2.0) and m["max_error_mm"] == pytest.approx(2.0)
    assert m["lost_contact_s"] == 0.0
    assert m["samples"] == STEPS - 75 + 1
    assert m["samples_used"] == STEPS - 75 + 1 - 250  # the first 5 s (250 samples) skipped


def test_a_bag_on_the_wall_clock_gives_the_same_figures_as_on_sim_time(tmp_path, capsys):
    wall_ns = 1_797_768_300_123_456_789
    sim = _metrics_of(_run_bag(tmp_path / "sim", custom={"ballplate.h": "0.02"}), capsys)
    wall = _metrics_of(_run_bag(tmp_path / "wall", custom={"ballplate.h": "0.02"},
                                offset_ns=wall_ns), capsys)
    assert wall["origin_ns"] == wall_ns and wall["duration_s"] == pytest.approx(8.0)
    for key in ("rms_error_mm", "max_error_mm", "true_rms_error_mm", "command_jitter_mrad",
                "lost_contact_s", "samples", "samples_used"):
        assert wall[key] == pytest.approx(sim[key]), key


def test_measurements_without_a_reference_are_counted_and_left_out(tmp_path, capsys):
    """The reference's recording began 6 s after the ball's, after the transient: the
    299 measurements more than a period before its first sample have nothing to be
    compared with (not the first reference's value)."""
    bag = _run_bag(tmp_path / "r", first_step={"/reference": 300},
                   custom={"ballplate.h": "0.02"})
    m = _metrics_of(bag, capsys)
    assert m["unmatched_samples"] == 299
    # k = 299 is one period before the first reference: compared with it, the nearest.
    errors = [math.dist((_reference(k)[0] + 0.002, _reference(k)[1]), _reference(max(k, 300)))
              for k in range(299, STEPS + 1)]
    assert m["rms_error_mm"] == pytest.approx(1e3 * math.sqrt(sum(e * e for e in errors)
                                                             / len(errors)))
    assert m["max_error_mm"] == pytest.approx(1e3 * max(errors))
    assert bag_inspect.main([str(bag), "--no-plot"]) == 0
    assert "; 102 of 401 samples, 299 without a reference left out):" in capsys.readouterr().out


def test_services_are_listed_apart_from_topics_and_silent_channels_with_zero(tmp_path, capsys):
    """What `ros2 bag info` on Jazzy shows: service events under the service's own
    name and type with its requests and responses; a channel that carried nothing
    (/rosout here) as a topic with count 0."""
    w = bag_io.BagWriter(tmp_path / "s")
    event = w.add_topic(bag_io.TopicInfo("/add/_service_event",
                                         "example_interfaces/srv/AddTwoInts_Event", [], "", ""))
    w.add_topic(bag_io.TopicInfo("/rosout", "rcl_interfaces/msg/Log", [], "", ""))
    point = w.add_topic(bag_io.TopicInfo("/p", TYPES["/ball/position"], [], "", ""))
    for k, kind in enumerate((0, 1, 2, 3, 0)):  # request sent/received, response …
        w.write(event, b"\x00\x01\x00\x00" + bytes([kind]) + bytes(40), k * H_NS, 0)
    w.write(point, cdr.stamped3(0, "plate", 0.0, 0.0), 0, 0)
    w.close()
    assert bag_inspect.main([str(tmp_path / "s"), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [(t["name"], t["count"]) for t in out["topics"]] == [("/p", 1), ("/rosout", 0)]
    assert out["services"] == [{
        "name": "/add", "type": "example_interfaces/srv/AddTwoInts", "events": 5,
        "requests": 3, "responses": 2, "serialization_format": "cdr"}]
    assert bag_inspect.main([str(tmp_path / "s")]) == 0
    text = capsys.readouterr().out
    assert "Services:          1\nService information:\n  /add  example_interfaces/srv/" \
           "AddTwoInts" in text and "requests      3  responses      2  cdr" in text


def test_a_run_window_noted_in_the_bag_is_the_window_of_its_figures(tmp_path, capsys):
    """A rig's graph runs before its reference starts, and its recorder with it: the
    runner notes the run's start stamp and length in custom_data, and the figures are
    those of the run alone, as if nothing before or after it had been recorded."""
    wall_ns = 1_797_768_300_123_456_789
    start_ns = wall_ns + 50 * H_NS
    length_s = (STEPS - 100) * H_NS * 1e-9  # 6 s; the last 50 steps come after the run
    noted = _metrics_of(_run_bag(tmp_path / "noted", offset_ns=wall_ns, custom={
        "ballplate.h": "0.02", "ballplate.start_ns": str(start_ns),
        "ballplate.duration_s": repr(length_s)}, first_step={"/reference": 40}), capsys)
    alone = _metrics_of(_run_bag(tmp_path / "alone", offset_ns=wall_ns, custom={
        "ballplate.h": "0.02",
        "ballplate.duration_s": repr(length_s)}, first_step={n: 50 for n in TYPES}), capsys)
    assert noted["origin_ns"] == start_ns == alone["origin_ns"]
    assert noted["origin"] == "the run's start" and alone["origin"] == "the first measurement"
    assert noted["duration_s"] == pytest.approx(length_s)
    assert noted["samples"] == STEPS - 100 + 1 and noted["unmatched_samples"] == 0
    assert noted["samples_used"] == STEPS - 100 + 1 - 250
    assert noted["rms_error_mm"] == pytest.approx(alone["rms_error_mm"])
    assert noted["command_jitter_mrad"] == pytest.approx(alone["command_jitter_mrad"])
    assert bag_inspect.main([str(tmp_path / "noted"), "--no-plot"]) == 0
    assert f"s from the run's start, {bag_inspect._iso(start_ns)};" in capsys.readouterr().out


def test_the_other_topics_of_a_bag_do_not_touch_its_figures(tmp_path, capsys):
    """A demo's bag holds /diagnostics, /clock, servo/state …: the metrics read the
    run's topics only."""
    bag = _run_bag(tmp_path / "run")
    alone = _metrics_of(bag, capsys)
    commands = [(m.data, m.log_time_ns, m.publish_time_ns)
                for m in bag_io.open_bag(bag).messages({"/servo/command"})]
    _with_servo_state(bag, tmp_path / "more", commands)
    assert _metrics_of(tmp_path / "more", capsys) == alone


def _with_servo_state(bag, path, states) -> None:
    """``bag`` copied to ``path`` with a /servo/state of ``states`` (data, log time,
    publish time) beside its topics."""
    w = bag_io.BagWriter(path, custom_data=dict(bag_io.open_bag(bag).metadata["custom_data"]))
    src = bag_io.open_bag(bag)
    index = {t.name: w.add_topic(bag_io.TopicInfo(t.name, t.type, [bag_schema.Qos()], "", ""))
             for t in src.topics.values()}
    for m in src.messages():
        w.write(index[m.topic], m.data, m.log_time_ns, m.publish_time_ns)
    state = w.add_topic(bag_io.TopicInfo("/servo/state", TYPES["/servo/command"],
                                         [bag_schema.Qos()], "", ""))
    for data, log_ns, publish_ns in states:
        w.write(state, data, log_ns, publish_ns)
    w.close()


@pytest.mark.parametrize("key", ["ballplate.start_ns", "ballplate.duration_s", "ballplate.h",
                                 "ballplate.u_limit_rad"])
def test_a_run_key_that_is_not_a_number_is_one_line_and_exit_2(tmp_path, capsys, key):
    bag = _run_bag(tmp_path / "r", custom={"ballplate.h": "0.02", key: "soon"})
    assert bag_inspect.main([str(bag), "--no-plot"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"inspect: {bag}: custom_data {key} = 'soon' in metadata.yaml is not "
                   f"a{'n integer' if key.endswith('_ns') else ' number'}"]


def test_a_channel_only_the_summary_holds_is_listed_with_zero(tmp_path, capsys):
    """A channel registered after the last chunk closed and never written to lives in
    the summary section alone (the `mcap` package's writer does that; so may any
    other): listed as `ros2 bag info` and the `mcap` reader's summary list it, count 0."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    path = tmp_path / "late_channel.mcap"
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=1)  # every message closes its chunk
        w.start("ros2", "test")
        schema = w.register_schema(TYPES["/ball/position"], "ros2msg",
                                   bag_schema.message_definition(TYPES["/ball/position"]).encode())
        point = w.register_channel("/p", "cdr", schema)
        w.add_message(point, 5, cdr.stamped3(5, "plate", 0.0, 0.0), 5)
        w.register_channel("/rosout", "cdr", schema)
        w.finish()
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert sorted(c.topic for c in summary.channels.values()) == ["/p", "/rosout"]
    assert bag_inspect.main([str(path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [(t["name"], t["count"]) for t in out["topics"]] == [("/p", 1), ("/rosout", 0)]
    assert out["unfinished_files"] == [] and out["message_count"] == 1


def test_servo_state_where_recorded_comes_into_the_series_stamped_as_written(tmp_path):
    """servo/state (the pulses a driver's device holds) is what an identification
    fits where it reports the commands; a bag without it gives empty arrays."""
    bag = _run_bag(tmp_path / "run")
    assert bag_inspect.run_series(bag_io.open_bag(bag)).t_state.size == 0
    # One sample after each of the first ten commands.
    _with_servo_state(bag, tmp_path / "more", [
        (cdr.joint_state(k * H_NS, ("servo_x", "servo_y"), (0.01 * k, -0.02)),
         k * H_NS + 1_000, k * H_NS) for k in range(1, 11)])
    series = bag_inspect.run_series(bag_io.open_bag(tmp_path / "more"))
    assert series.t_state == pytest.approx([k * H_NS * 1e-9 for k in range(1, 11)])
    assert series.u_state.tolist() == [[0.01 * k, -0.02] for k in range(1, 11)]
    assert series.u.shape == (STEPS + 1, 2)  # the commands are still the commands
