"""Mutation check: break the code the plausible way and see the suite go red.

Each mutant replaces one exact piece of source text, runs the tests that must
catch it, and puts the file back, whatever happens.  Run it in a shell set up by
`source env.sh`, on a clean tree (it refuses to touch a file with uncommitted
changes)::

    python tools/mutate.py            # every mutant
    python tools/mutate.py 3 7        # mutants 3 and 7 (numbers from --list)
    python tools/mutate.py --list

It exits 1 if any mutant survives.  docs/testing.md lists the mutants and why.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MUTANT_TIMEOUT_S = 600
CONTROL = "src/ballplate_control/ballplate_control/"
SIM = "src/ballplate_sim/ballplate_sim/"
COMMON = "src/ballplate_common/ballplate_common/"
NODE_LAYER = "tests/integration/test_node_layer.py::"
LOCKSTEP = "tests/unit/test_lockstep.py::"
DRIVER = "src/ballplate_driver/ballplate_driver/"
SERIAL = "tests/integration/test_serial_path.py::"
STUDIES = "src/ballplate_studies/ballplate_studies/"
REALTIME = "tests/integration/test_realtime_priority.py::"
FIFO = REALTIME + "test_every_thread_of_a_loop_node_runs_fifo_at_its_priority["
BAG = "src/ballplate_bag/ballplate_bag/"
LIVE = "src/ballplate_live/ballplate_live/"
LIVE_VIEW = "tests/integration/test_live_view.py::"

# (what the mutant breaks, file, original text, mutated text, tests that must fail)
MUTANTS = [
    ("the saturated flag is never set", CONTROL + "compensator.py",
     "saturated = (theta_raw > lim) | (theta_raw < -lim)",
     "saturated = (theta_raw > lim) & (theta_raw < -lim)",
     ["tests/unit/test_compensator.py"]),
    ("the lockstep plant takes a command for any stamp", SIM + "lockstep.py",
     "if self.awaiting and stamp_ns == self.t_ns:", "if self.awaiting:",
     [LOCKSTEP + "test_only_the_command_stamped_with_the_offered_time_steps_the_plant"]),
    ("reference/accel is never subscribed", CONTROL + "controller_node.py",
     "if self._needs_accel() and self._accel_sub is None:",
     "if False and self._accel_sub is None:",
     [NODE_LAYER + "test_feedforward_uses_reference_accel"]),
    ("~/reset does not touch the rig", SIM + "lockstep.py",
     "        self.rig.reset(self.settings.initial_position)\n", "",
     [LOCKSTEP + "test_reset_puts_the_ball_at_the_initial_position_at_rest_with_the_servos_level"]),
    ("realtime mode ignores commands", SIM + "lockstep.py",
     "        if not self.lockstep:\n            self.held_command = command\n",
     "        if not self.lockstep:\n",
     [LOCKSTEP + "test_realtime_holds_the_latest_command_whatever_its_stamp"]),
    ("the reference ignores a /clock that goes back", CONTROL + "reference_node.py",
     "if self._last_ns is not None and t_ns < self._last_ns:", "if False:",
     [NODE_LAYER + "test_reference_starts_again_when_clock_goes_back"]),
    ("a re-offered measurement is not answered again", CONTROL + "controller_node.py",
     "                self._cmd_pub.publish(self._last_answer)", "                pass",
     [NODE_LAYER + "test_controller_answers_with_the_paper_law_and_repeats_a_re_offered_answer"]),
    ("an absolute topic name", COMMON + "topics.py",
     'SERVO_STATE = "servo/state"', 'SERVO_STATE = "/servo/state"',
     [NODE_LAYER + "test_every_topic_follows_the_namespace"]),
    ("accepted gains of an inactive law are not applied", CONTROL + "controller_node.py",
     "            if new.params[algo] != self._config.params[algo]:",
     "            if algo == self._active and new.params[algo] != self._config.params[algo]:",
     ["tests/integration/test_controller_node.py::"
      "test_gains_set_for_an_inactive_law_apply_when_it_takes_over"]),
    ("the observer's sign is flipped", CONTROL + "compensator.py",
     "        acc = g * e\n", "        acc = -g * e\n",
     [NODE_LAYER + "test_controller_answers_with_the_paper_law_and_repeats_a_re_offered_answer"]),
    ("a stamp going back is not a restart", CONTROL + "pairing.py",
     "        if t_ns < self._last_answered_ns:\n"
     "            restarted_from_ns = self._last_answered_ns\n"
     "            self._restart(t_ns)\n", "",
     ["tests/unit/test_pairing.py",
      NODE_LAYER + "test_a_restarted_plant_resumes_the_loop_without_restarting_the_others"]),
    ("a stall never goes STALE", COMMON + "node_common.py",
     "        return STALE if age >= stale_after_s else WARN", "        return WARN",
     [NODE_LAYER + "test_a_stopped_clock_goes_warn_then_stale_and_recovers"]),
    ("period mismatches go unreported", COMMON + "node_common.py",
     "    if abs(median_s - h) <= 0.05 * h:", "    if True:",
     [NODE_LAYER + "test_sample_period_mismatch_is_reported"]),
    ("off-plate measurements reach the law", CONTROL + "pairing.py",
     "        if abs(y[0]) > bound_x_m or abs(y[1]) > bound_y_m:", "        if False:",
     ["tests/unit/test_pairing.py",
      NODE_LAYER + "test_off_plate_and_non_finite_inputs_are_dropped_counted_and_logged"]),
    ("choices are not checked at start-up", COMMON + "params.py",
     "    if spec.choices and value not in spec.choices:", "    if False:",
     [NODE_LAYER + "test_bad_start_up_values_exit_2_with_one_line_naming_the_parameter"]),
    ("the switch blend is the old gap removal", CONTROL + "trajectories.py",
     "        o = self.previous.at(t)\n",
     "        o0, n0 = self.previous.at(self.origin), self.trajectory.at(0.0)\n"
     "        o = Kinematics(tuple(b + a - c for b, a, c in zip(\n"
     "            k.position, o0.position, n0.position, strict=True)),\n"
     "            k.velocity, k.acceleration)\n",
     ["tests/unit/test_trajectories.py::test_every_switch_stays_on_the_plate"]),
    ("the deframer delivers frames whose CRC fails", COMMON + "protocol.py",
     "    if crc != crc16_ccitt_false(body[:-CRC.size]):", "    if False:",
     ["tests/unit/test_protocol.py"]),
    ("an overlong run is not skipped to its delimiter", COMMON + "protocol.py",
     "            self._overrun = True", "            self._overrun = False",
     ["tests/unit/test_protocol.py"]),
    ("COBS closes a final 254-byte run with an extra block", COMMON + "protocol.py",
     "            open_block = i < last", "            open_block = True",
     ["tests/unit/test_protocol.py"]),
    ("frames of another protocol version are accepted", COMMON + "protocol.py",
     "    if version != PROTOCOL_VERSION:", "    if False:",
     ["tests/unit/test_protocol.py"]),
    ("the port is not opened exclusively", DRIVER + "link.py",
     "write_timeout=0.5, exclusive=True", "write_timeout=0.5, exclusive=False",
     [SERIAL + "test_a_second_driver_on_the_same_port_exits_nonzero_naming_the_port"]),
    ("the reader gives up after a read error", DRIVER + "link.py",
     '{text}")\n                continue', '{text}")\n                return',
     [SERIAL + "test_pty_disconnect_and_reconnect_is_recovered_without_a_restart"]),
    ("measurements are published without contact", DRIVER + "driver_node.py",
     "        if self._contact:\n", "        if True:\n",
     [SERIAL + "test_measurements_stop_while_the_screen_reports_no_contact"]),
    ("a one-element servo command is accepted", DRIVER + "driver_node.py",
     "            if len(msg.position) != 2:", "            if len(msg.position) > 2:",
     [SERIAL + "test_bad_commands_are_rejected_counted_and_never_sent"]),
    ("the emulated watchdog trips but does not level the plate", SIM + "emulator.py",
     "        if self.watchdog:  # slew towards level", "        if False:  # slew towards level",
     ["tests/unit/test_emulator_firmware.py"]),
    ("the emulated firmware ignores the slew limit", SIM + "emulator.py",
     "            out.append(round(min(max(want, prev - step), prev + step)))",
     "            out.append(round(want))",
     ["tests/unit/test_emulator_firmware.py"]),
    ("the hardware graph keeps the simulated rig's gains", "src/ballplate_bringup/"
     "ballplate_bringup/rigs.py", "*_wall_clock(sim, keep_parameters=False)",
     "*_wall_clock(sim, keep_parameters=True)", ["tests/unit/test_rigs.py"]),
    ("CDR fields are read without alignment", COMMON + "cdr.py",
     "start = self.offset + (_pad(self.offset, size) if count else 0)",
     "start = self.offset", ["tests/unit/test_cdr.py"]),
    ("a CDR string is taken without checking its NUL", COMMON + "cdr.py",
     "if length == 0 or end > len(self.data) or self.data[end - 1] != 0:",
     "if end > len(self.data):", ["tests/unit/test_cdr.py"]),
    ("undecodable bytes are not counted", COMMON + "node_common.py",
     "            if on_undecodable is not None:\n                on_undecodable()\n", "",
     [NODE_LAYER + "test_off_plate_and_non_finite_inputs_are_dropped_counted_and_logged"]),
    ("a realtime sample never answered is not a deadline miss", SIM + "lockstep.py",
     "            self.deadline_misses += 1\n", "            pass\n",
     [LOCKSTEP + "test_realtime_counts_every_unanswered_sample_as_a_deadline_miss"]),
    ("the sample -> command delay is timed from the wrong end", SIM + "lockstep.py",
     "self.answer_delays_ns.append(self._stamp_clock_ns() - stamp_ns)",
     "self.answer_delays_ns.append(stamp_ns - self._stamp_clock_ns())",
     [LOCKSTEP + "test_realtime_counts_every_unanswered_sample_as_a_deadline_miss"]),
    ("launch mode:=lockstep puts a hardware rig on sim time", "src/ballplate_bringup/"
     "ballplate_bringup/rigs.py", "if has_plant and n.executable != \"plant\"",
     "if n.executable != \"plant\"", ["tests/unit/test_rigs.py"]),
    ("compose gives a node's own --ros-args block to the process", "src/ballplate_bringup/"
     "ballplate_bringup/compose.py", "        elif argv[i] in NODE_CLASSES:",
     "        elif False:", ["tests/unit/test_rigs.py"]),
    ("the device clock map steps instead of slewing", DRIVER + "clock_map.py",
     "if self._offset_ns is None or self._n < self.settle:", "if True:",
     ["tests/unit/test_driver_math.py"]),
    ("the outlier gate believes every reading", CONTROL + "shaping.py",
     "far = abs(residual) > gate_m", "far = abs(residual) < 0.0",
     ["tests/unit/test_shaping.py"]),
    ("the approach path is ignored", CONTROL + "law.py",
     "            e, ydd_m = approach.shape(t, e, ydd_m)\n", "",
     ["tests/unit/test_shaping.py"]),
    ("the approach path's acceleration is not fed forward", CONTROL + "shaping.py",
     "ops.where(on, ydd_m + offset * s_dd, ydd_m)", "ops.where(on, ydd_m, ydd_m)",
     ["tests/unit/test_shaping.py"]),
    ("level trims move the pulse the wrong way", DRIVER + "leveling.py",
     "servo.trim_us[a] + servo.direction[a]", "servo.trim_us[a] - servo.direction[a]",
     ["tests/unit/test_leveling.py"]),
    ("level averages a ball that is not held", DRIVER + "leveling.py",
     "        if math.hypot(self._smoothed[1], self._smoothed[2]) > self.band_m:\n",
     "        if False:\n", ["tests/unit/test_leveling.py"]),
    ("the simulator's true position is the measured one", SIM + "plant_node.py",
     "            x, y = s.true_position_m\n", "            x, y = s.position_m\n",
     ["tests/integration/test_sim_graph.py::"
      "test_paper_circle_closed_loop_meets_the_tracking_goal"]),
    ("a ρ change alone keeps a c of the wrong length", CONTROL + "controller_node.py",
     'for name, length in (("c", p.value - 1), ("d", p.value)):',
     'for name, length in (("c", p.value), ("d", p.value)):',
     [NODE_LAYER + "test_rho_change_through_set_parameters_applies_a_valid_set"]),
    # Plausible bugs beyond mutmut's operators (tools/mutation.py), each once seen to
    # survive, now caught by a unit test.
    ("CVaR takes the best tail of the costs", STUDIES + "tune.py",
     "return float(np.sort(costs)[-k:].mean())", "return float(np.sort(costs)[:k].mean())",
     ["tests/unit/test_tune.py::test_cvar_is_the_mean_of_the_worst_tail_of_the_costs"]),
    ("the test plants are drawn with the training seed", STUDIES + "tune.py",
     "sample_xi(train_seed, n_train), sample_xi(test_seed, n_test)",
     "sample_xi(train_seed, n_train), sample_xi(train_seed, n_test)",
     ["tests/unit/test_tune.py::test_the_test_plants_are_not_the_training_plants"]),
    ("stable means only on the plate", STUDIES + "robustness.py",
     "stable=on_plate & (max_err < DELTA_M),", "stable=on_plate,",
     ["tests/unit/test_robustness.py::"
      "test_a_ball_held_on_the_plate_far_from_its_reference_is_not_stable"]),
    ("command jitter is the mean of |du|", STUDIES + "metrics.py",
     "return float(np.sqrt(np.mean(np.sum(du**2, axis=1))) * 1e3)",
     "return float(np.mean(np.sqrt(np.sum(du**2, axis=1))) * 1e3)",
     ["tests/unit/test_metrics_and_graph.py"]),
    ("the transient is not cut from the commands", STUDIES + "metrics.py",
     "uk = series.u[cmd_keep] if cmd_keep.any() else series.u", "uk = series.u",
     ["tests/unit/test_metrics_and_graph.py"]),
    ("a batched write splits by duration from its batch's first message", BAG + "bag_io.py",
     "first = int(log_times[begin]) if f.start_ns is None else f.start_ns",
     "first = int(log_times[begin])", ["tests/unit/test_bag_format.py"]),
    ("play --rate multiplies the delays", BAG + "bag_schedule.py",
     "round((self.log_times_ns[index] - self.t0_bag_ns) / self.rate)",
     "round((self.log_times_ns[index] - self.t0_bag_ns) * self.rate)",
     ["tests/unit/test_bag_play_schedule.py"]),
    ("the emulator swaps the x and y pulse limits", SIM + "emulator.py",
     "bounds = ((c.pulse_min_x_us, c.pulse_max_x_us), (c.pulse_min_y_us, c.pulse_max_y_us))",
     "bounds = ((c.pulse_min_y_us, c.pulse_max_y_us), (c.pulse_min_x_us, c.pulse_max_x_us))",
     ["tests/unit/test_emulator_firmware.py::test_each_servo_is_clipped_to_its_own_pulse_range"]),
    # The compiled plant (ballplate_sim.plant_ode), which mutmut cannot reach.
    ("gravity pushes the ball up the slope", SIM + "plant_ode.py",
     "ax = k * (ra * lam - g * sa)", "ax = k * (ra * lam + g * sa)",
     ["tests/unit/test_plant.py"]),
    ("RK4 weighs the third stage once", SIM + "plant_ode.py",
     "tx, wx = (tx + h6 * (wx + 2.0 * (wx2 + wx3) + wx4),",
     "tx, wx = (tx + h6 * (wx + 2.0 * wx2 + wx3 + wx4),", ["tests/unit/test_plant.py"]),
    ("a fallen ball keeps rolling", SIM + "plant_ode.py",
     "        if contact:  # a fallen ball's row freezes\n", "        if True:\n",
     ["tests/unit/test_plant.py"]),
    ("rolling resistance pushes the ball on", SIM + "plant_ode.py",
     "ax = ax - c[_FRICTION] * math.tanh(vx / ROLLING_SMOOTHING_M_S)",
     "ax = ax + c[_FRICTION] * math.tanh(vx / ROLLING_SMOOTHING_M_S)",
     ["tests/unit/test_plant.py"]),
    ("the servos carry the ball's weight after it fell", SIM + "plant_ode.py",
     "    m = c[_M] * on\n", "    m = c[_M]\n", ["tests/unit/test_plant.py"]),
    ("the plant's deadline timer shares the clock of its periodic timers",
     SIM + "plant_node.py",
     "nc.create_rearmed_timer(\n                self, _REOFFER_NS * 1e-9, self._on_lockstep_tick)",
     "self.create_timer(_REOFFER_NS * 1e-9, self._on_lockstep_tick, clock=steady)",
     [NODE_LAYER
      + "test_a_free_running_lockstep_plant_keeps_its_diagnostics_and_markers_periodic"]),
    ("the live view reports every parameter set as accepted", LIVE + "live_node.py",
     "return None if result.successful else result.reason", "return None",
     [LIVE_VIEW + "test_kappa_set_from_foxglove_meets_the_controllers_validation"]),
    ("the live view's time is the wall clock, not /clock", LIVE + "live_node.py",
     "self._server.broadcast_time(cdr.read_clock(data))",
     "self._server.broadcast_time(time.time_ns())",
     [LIVE_VIEW
      + "test_a_foxglove_client_gets_every_topic_with_its_schema_and_the_bytes_ros_sends"]),
    ("the lockstep plant ignores lockstep_pace", SIM + "plant_node.py",
     'lockstep.Pacer(values["lockstep_pace"] if self._lockstep else 0.0)',
     "lockstep.Pacer(0.0)",
     [LIVE_VIEW
      + "test_demo_live_paces_the_lockstep_graph_and_serves_it_without_changing_a_value"]),
    ("the drawn plate tilts the ball uphill", COMMON + "markers.py",
     "qx, qy = math.sin(beta / 2), -math.sin(alpha / 2)",
     "qx, qy = -math.sin(beta / 2), math.sin(alpha / 2)", ["tests/unit/test_markers.py"]),
    ("real-time priority for the calling thread only", COMMON + "realtime.py",
     "for tid in thread_ids():", "for tid in thread_ids()[:1]:",
     ["tests/unit/test_realtime.py", FIFO + "ballplate_control-controller]"]),
    ("real-time priority taken on sim time", COMMON + "node_common.py",
     'if node.get_parameter("use_sim_time").value:', "if False:",
     [REALTIME + "test_on_sim_time_the_priority_is_ignored_with_a_warning"]),
    ("the controller without realtime_priority", CONTROL + "controller_node.py",
     "        nc.declare(self, [nc.REALTIME_PRIORITY])\n", "",
     [FIFO + "ballplate_control-controller]"]),
    ("the hardware graph's loop at normal priority", "src/ballplate_bringup/ballplate_bringup/"
     "rigs.py", "            params.update(LOOP_PRIORITY)", "            pass",
     ["tests/unit/test_rigs.py"]),
    ("an emulated device at the host's priority", COMMON + "realtime.py",
     "threads, refusal = use_fifo(DEVICE_PRIORITY)", "threads, refusal = use_fifo(HOST_PRIORITY)",
     ["tests/unit/test_realtime.py"]),
    ("the plant without realtime_priority", SIM + "plant_node.py",
     "        nc.declare(self, [nc.REALTIME_PRIORITY])  # the device's, in realtime mode\n",
     "", [FIFO + "ballplate_sim-plant]"]),
    ("the lockstep plant takes real-time priority", SIM + "plant_node.py",
     "self.makes_sim_time = self._lockstep", "self.makes_sim_time = False",
     [REALTIME + "test_the_lockstep_plant_that_makes_sim_time_ignores_it_with_a_warning"]),
]


def run(index: int) -> bool:
    what, rel, original, mutated, tests = MUTANTS[index]
    path = ROOT / rel
    dirty = subprocess.run(["git", "diff", "--quiet", "--", rel], cwd=ROOT).returncode
    if dirty:
        sys.exit(f"{rel} has uncommitted changes; commit or stash them first")
    text = path.read_text()
    if text.count(original) != 1:
        sys.exit(f"mutant {index} ({what}): its source text is not found once in {rel}")
    path.write_text(text.replace(original, mutated))
    try:
        # pytest in a session of its own, so that on a hang the node processes it
        # started go with it.
        proc = subprocess.Popen([sys.executable, "-m", "pytest", "-x", "-q",
                                 "-p", "no:cacheprovider", *tests], cwd=ROOT,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                start_new_session=True)
        try:
            killed, how = proc.wait(timeout=MUTANT_TIMEOUT_S) != 0, ""
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
            killed, how = True, f" (the tests hung > {MUTANT_TIMEOUT_S} s)"
    finally:
        path.write_text(text)
    print(f"[{index:2d}] {'killed  ' if killed else 'SURVIVED'} {what}{how}", flush=True)
    return killed


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("numbers", nargs="*", type=int, help="mutants to run (default: all)")
    parser.add_argument("--list", action="store_true", help="list the mutants and exit")
    args = parser.parse_args()
    if args.list:
        for i, (what, rel, *_rest) in enumerate(MUTANTS):
            print(f"[{i:2d}] {what}  ({rel})")
        return 0
    chosen = args.numbers or range(len(MUTANTS))
    bad = [i for i in chosen if i not in range(len(MUTANTS))]
    if bad:
        parser.error(f"no mutant numbered {bad}; see --list")
    try:
        survivors = [i for i in chosen if not run(i)]
    except KeyboardInterrupt:
        print("interrupted; every file was put back", file=sys.stderr)
        return 130
    print(f"{len(chosen) - len(survivors)} of {len(chosen)} mutants killed")
    return 1 if survivors else 0


if __name__ == "__main__":
    raise SystemExit(main())
