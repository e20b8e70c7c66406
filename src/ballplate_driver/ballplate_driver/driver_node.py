"""``driver`` node: the real rig behind the same topics as the simulated ``plant``.

``ros2 run ballplate_driver driver --ros-args -p port:=/dev/ttyACM0``

Serial side (docs/protocol.md): opens ``port`` exclusively, waits for the device's
hello (opening resets an Uno), sends the config and then answers each sample with a
servo command.  ROS side (docs/interfaces.md):

* ``ball/position`` — the screen counts through the calibration (``calibration.matrix``,
  written by ``calibrate``), only while the pressure says contact; stamped with the
  sample instant, the device clock mapped to host time.
* ``servo/state`` — the arm angles of the pulses the device reports it applied, while
  something subscribes (the plant's topics and way: ``node_common.RigTopics``).
* ``servo/command`` → pulses with per-servo trim, direction, limits and slew limit; a
  non-finite or wrong-length command is rejected, counted and never sent.
* ``/diagnostics`` — link, frame rate, codec errors, sequence gaps, command → sample
  round-trip latency, each sample's delays to the points it passes in the driver
  (``ballplate_common.hops``), the commands too late for their servo frame (count and
  share), the device's watchdog; ``plate/markers``.

A lost link (unplugged, read error) is reopened with backoff in the background; the
diagnostics say ERROR meanwhile.  Realtime only: the device's clock sets the pace.
"""

from __future__ import annotations

import collections
import math
import sys
import time

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import JointState
from visualization_msgs.msg import MarkerArray

from ballplate_common import node_common as nc
from ballplate_common import protocol as p
from ballplate_common.calibration import AffineCalibration
from ballplate_common.hops import DRIVER_MARKS, HopMarks
from ballplate_common.markers import RigPicture
from ballplate_common.validation import float_tuple, vec2
from ballplate_driver.clock_map import DeviceClock
from ballplate_driver.late_commands import LateCommands
from ballplate_driver.link import LinkError, SerialLink
from ballplate_driver.servo_map import ServoMap

# The default screen mapping until `calibrate` has run: a 10-bit ADC spanning the
# AST-150C (2750 / 3600 counts per metre, 512 at the centre).
DEFAULT_CALIBRATION = AffineCalibration.from_axes((2750.0, 3600.0), (512.0, 512.0))
_SERVO = ServoMap()

SPECS = (
    nc.ParamSpec("port", "/dev/ttyACM0", "serial port of the bridge", read_only=True),
    nc.ParamSpec("baud", 115200, "serial baud rate", 1200, 4_000_000, read_only=True),
    nc.ParamSpec("h", 0.02, "sample period the device is configured to (s)", 0.002, 1.0,
                 read_only=True),
    nc.ParamSpec("oversampling", 4, "ADC reads per axis on the device (median kept)", 1, 16,
                 read_only=True),
    nc.ParamSpec("watchdog_timeout_s", 0.2,
                 "device levels the plate after this long without a command (s)", 0.01, 10.0,
                 read_only=True),
    nc.ParamSpec("hello_timeout_s", 3.0, "wait this long for the device's hello (s)",
                 0.1, 60.0, read_only=True),
    nc.ParamSpec("link_timeout_s", 0.5, "no frame for this long: the link is down (s)",
                 0.05, 60.0, read_only=True),
    nc.ParamSpec("reconnect_backoff_max_s", 2.0, "longest wait between reopen attempts (s)",
                 0.05, 60.0, read_only=True),
    nc.ParamSpec("calibration.matrix",
                 [v for row in DEFAULT_CALIBRATION.matrix for v in row],
                 "counts → plate metres, [x_m, y_m] = M·[x_counts, y_counts, 1], "
                 "M row-major (written by calibrate)", read_only=True),
    nc.ParamSpec("contact_threshold_counts", 60,
                 "pressure below this is no contact (counts)", 1, 1023, read_only=True),
    nc.ParamSpec("servo.center_pulse_us", list(_SERVO.center_pulse_us),
                 "pulse at arm angle 0 (µs), per servo", read_only=True),
    nc.ParamSpec("servo.trim_us", list(_SERVO.trim_us),
                 "pulse trim that levels the plate (µs), per servo", read_only=True),
    nc.ParamSpec("servo.direction", list(_SERVO.direction),
                 "+1 or −1: pulse grows with the arm angle, per servo", read_only=True),
    nc.ParamSpec("servo.pulse_us_per_rad", list(_SERVO.pulse_us_per_rad),
                 "pulse width per arm angle (µs/rad), per servo", read_only=True),
    nc.ParamSpec("servo.angle_limit_rad", _SERVO.angle_limit_rad,
                 "arm angle limit around level (rad)", 0.01, 1.5, read_only=True),
    nc.ParamSpec("servo.slew_rad_s", _SERVO.slew_rad_s, "arm slew limit (rad/s)",
                 0.01, 100.0, read_only=True),
    nc.ParamSpec("markers_rate_hz", 10.0, "plate/markers rate (Hz); 0 = off", 0.0, 100.0),
    nc.ParamSpec("plate_half_size_m", [0.152, 0.114], "plate half sizes, for the markers (m)",
                 read_only=True),
    nc.ParamSpec("ball_radius_m", 0.015, "ball radius, for the markers (m)", 0.001, 0.1,
                 read_only=True),
    nc.ParamSpec("linkage_ratio", 0.2, "r_arm / L: sin(plate angle) = ratio · sin(arm angle), "
                 "for the markers", 0.01, 0.99, read_only=True),
)


def device_config(v: dict, servo: ServoMap) -> p.Config:
    """The config frame the device gets from the node's parameters (ValueError with
    the device's own reasons if it would refuse it)."""
    (lo_x, hi_x), (lo_y, hi_y) = servo.limits_us(0), servo.limits_us(1)
    config = p.Config(
        round(v["h"] * 1e6), v["oversampling"], 0, round(v["watchdog_timeout_s"] * 1e3),
        lo_x, lo_y, hi_x, hi_y, servo.level_pulse_us(0), servo.level_pulse_us(1),
        max(servo.slew_us_per_s(0), servo.slew_us_per_s(1)))
    problems = config.problems()
    if problems:
        raise ValueError("the device would refuse this config: " + "; ".join(problems))
    return config


def servo_map(v: dict) -> ServoMap:
    return ServoMap(tuple(v["servo.center_pulse_us"]), tuple(v["servo.trim_us"]),
                    tuple(v["servo.direction"]), tuple(v["servo.pulse_us_per_rad"]),
                    v["servo.angle_limit_rad"], v["servo.slew_rad_s"])


class DriverNode(Node):
    def __init__(self, tap=None, **node_options) -> None:
        # node_options: rclpy Node keywords (cli_args …) and tap, as `compose` passes them.
        super().__init__("driver", **node_options)
        v = nc.declare(self, SPECS)
        nc.declare(self, [nc.REALTIME_PRIORITY])
        try:
            flat = float_tuple("calibration.matrix", v["calibration.matrix"], 6)
            self._cal = AffineCalibration((flat[0:3], flat[3:6]))
            self._servo = servo_map(v)
            self._half = vec2("plate_half_size_m", v["plate_half_size_m"])
            self._config = device_config(v, self._servo)
        except ValueError as exc:
            raise nc.ConfigError(str(exc)) from exc
        self._h, self._port = v["h"], v["port"]
        self._threshold = v["contact_threshold_counts"]
        self._link_timeout_ns = round(v["link_timeout_s"] * 1e9)
        self._ball_radius, self._linkage = v["ball_radius_m"], v["linkage_ratio"]
        self._link = SerialLink(self._port, v["baud"], v["reconnect_backoff_max_s"],
                                v["link_timeout_s"])
        self._link.open()  # LinkError (busy, missing) ends the process with its message
        try:
            hello = self._link.wait_for_hello(v["hello_timeout_s"])
        except LinkError:
            self._link.close()
            raise
        self._init_state()
        self._init_ros(v["markers_rate_hz"], tap)
        self._on_status(hello)
        self._link.start(self._wake.trigger)
        self.get_logger().info(
            f"bridge on {self._port}: firmware {hello.firmware_major}.{hello.firmware_minor}, "
            f"h = {self._h * 1e3:g} ms, low-latency mode "
            f"{'on' if self._link.low_latency else 'not available'}")

    def _init_state(self) -> None:
        self._device_clock = DeviceClock()
        self._rx_seq = p.SequenceTracker()
        self._tx_seq = 0
        self._config_seq: int | None = None
        self._status: p.Status | None = None
        self._pulses: tuple[int, int] | None = None
        self._sent_ns: dict[int, int] = {}
        self._late = LateCommands()  # answers that missed the servo frame before the next sample
        # The most recent round trips and sample → command delays (ns), for percentiles.
        self._round_trips_ns: collections.deque[int] = collections.deque(maxlen=nc.LATENCY_WINDOW)
        # Each sample's way through this node, from its instant (hops.py).
        self._hops = HopMarks(DRIVER_MARKS)
        # Stamps of the last measurements published: a command answers one of them (a
        # levelling command after a lost ball answers none and is not timed).
        self._published_ns: collections.deque[int] = collections.deque(maxlen=64)
        self._frames = self._samples = self._commands = self._rejected = self._unsent = 0
        self._contact = False
        self._last_position: tuple[float, float] | None = None
        self._angles = (0.0, 0.0)
        self._diag_frames = 0
        self._diag_wall = time.monotonic()

    def _init_ros(self, markers_rate_hz: float, tap) -> None:
        self._rig_topics = nc.RigTopics(self, tap)  # ball/position and servo/state, as the plant's
        self._picture = RigPicture(
            self, nc.create_publisher(self, tap, MarkerArray, nc.PLATE_MARKERS, 1),
            self._half, self._ball_radius)
        diag_pub = nc.create_publisher(self, tap, nc.DiagnosticArray, nc.DIAGNOSTICS,
                                       nc.DIAGNOSTICS_QOS)
        self._health = nc.Health(self, "serial bridge", diag_pub)
        self.create_subscription(JointState, nc.SERVO_COMMAND, self._on_command, nc.CONTROL_QOS)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        # Four reports a second, like every node (docs/interfaces.md).
        self.create_timer(0.25, self._on_diagnostics, clock=steady)
        if markers_rate_hz > 0:
            self.create_timer(1.0 / markers_rate_hz, self._publish_markers, clock=steady)
        # The reader thread wakes the executor through this guard condition: no polling.
        self._wake = self.create_guard_condition(self._drain)

    def destroy_node(self) -> None:
        self._link.close()
        super().destroy_node()

    # ------------------------------------------------------------- from device
    def _drain(self) -> None:
        frames = self._link.frames
        while frames:
            received_ns, frame = frames.popleft()
            self._frames += 1
            m = frame.message
            if isinstance(m, p.Status) and m.boot:
                self._rx_seq.restart()  # the device rebooted: its numbering starts at 0
            self._rx_seq.update(frame.seq)
            if isinstance(m, p.Sample):
                self._on_sample(m, received_ns)
            elif isinstance(m, p.Status):
                self._on_status(m)

    def _on_status(self, status: p.Status) -> None:
        if status.boot:
            self._device_clock.restart()
            self._pulses = None
        self._status = status
        if not (status.flags & p.FLAG_CONFIGURED) or status.config_seq != self._config_seq:
            self._config_seq = self._send(self._config)

    def _on_sample(self, s: p.Sample, received_ns: int) -> None:
        self._samples += 1
        t_ns = self._device_clock.to_host_ns(s.t_us, received_ns)
        self._late.sample(t_ns, s.command_seq)
        sent = self._sent_ns.pop(s.command_seq, None)
        if sent is not None:
            self._round_trips_ns.append(received_ns - sent)
            for seq in [q for q in self._sent_ns if (s.command_seq - q) % p.SEQ_MODULO < 32768]:
                del self._sent_ns[seq]  # older commands that this sample supersedes
        self._contact = p.pressure_counts(s.z1_counts, s.z2_counts) >= self._threshold
        if self._contact:
            x, y = self._cal.to_position(s.x_counts, s.y_counts)
            self._last_position = (float(x), float(y))
            self._hops.mark("sample_to_read", t_ns, received_ns)
            self._rig_topics.publish_measurement(t_ns, self._last_position)
            self._hops.mark("sample_to_published", t_ns, time.time_ns())
            self._published_ns.append(t_ns)
        self._pulses = (s.pulse_x_us, s.pulse_y_us)
        self._angles = self._servo.to_angles(self._pulses)
        self._rig_topics.publish_servo_state(t_ns, self._angles)

    # --------------------------------------------------------------- to device
    def _send(self, message: p.Message) -> int | None:
        seq = self._tx_seq
        if not self._link.send(message, seq):
            self._unsent += 1
            return None
        self._tx_seq = (seq + 1) % p.SEQ_MODULO
        return seq

    def _on_command(self, msg: JointState) -> None:
        received_ns = time.time_ns()
        try:
            if len(msg.position) != 2:
                raise ValueError(f"{len(msg.position)} positions, expected 2")
            idx = [msg.name.index(j) for j in nc.SERVO_JOINTS] if msg.name else [0, 1]
            pulses = self._servo.to_pulses(
                (msg.position[idx[0]], msg.position[idx[1]]), self._pulses, self._h)
        except ValueError as exc:
            self._rejected += 1
            self.get_logger().warning(f"servo/command rejected, not sent: {exc}",
                                      throttle_duration_sec=5.0)
            return
        seq = self._send(p.ServoCommand(*pulses))
        if seq is not None:
            self._commands += 1
            # The command is stamped with the sample it answers (mapped device time).
            stamp_ns = nc.stamp_to_ns(msg.header.stamp)
            if stamp_ns in self._published_ns:
                self._hops.mark("sample_to_command_received", stamp_ns, received_ns)
                self._hops.mark("sample_to_command", stamp_ns, time.time_ns())
                self._late.answer(stamp_ns, seq)
            if len(self._sent_ns) > 1000:  # the device stopped echoing: do not grow
                self._sent_ns.clear()
            self._sent_ns[seq] = time.time_ns()
            self._pulses = pulses

    # ------------------------------------------------------------ diagnostics
    def _publish_markers(self) -> None:
        # The plate's tilt from the applied servo angles, through the linkage.
        plate = tuple(math.asin(self._linkage * math.sin(a)) for a in self._angles)
        self._picture.publish(plate, self._last_position if self._contact else None)

    def _on_diagnostics(self) -> None:
        now = time.monotonic()
        rate = (self._frames - self._diag_frames) / max(now - self._diag_wall, 1e-9)
        self._diag_frames, self._diag_wall = self._frames, now
        link = self._link
        st = link.deframer.stats
        silent_ns = time.time_ns() - link.last_rx_ns
        status = self._status
        watchdog = bool(status and status.watchdog_tripped)
        values = {
            "port": self._port,
            "link_up": link.up and silent_ns < self._link_timeout_ns,
            "low_latency": link.low_latency,
            "frames_per_s": f"{rate:.1f}",
            "samples": self._samples,
            "crc_errors": st.crc_errors,
            "framing_errors": st.framing + st.overruns,
            "version_mismatches": st.version_mismatches,
            "unknown_frames": st.unknown_types + st.bad_lengths,
            "sequence_gaps": self._rx_seq.gaps,
            "commands_sent": self._commands,
            # Answers the device had not applied by the next sample: they waited a
            # whole servo frame (late_commands.py).
            "late_commands": self._late.late,
            "late_command_share": f"{self._late.share:.4f}",
            "commands_rejected": self._rejected,
            "frames_not_sent": self._unsent,
            **nc.percentiles_ms("round_trip", self._round_trips_ns),
            **self._hops.values(),
            "contact": self._contact,
            "watchdog": watchdog,
            "device_watchdog_trips": status.watchdog_trips if status else 0,
            "device_crc_errors": status.crc_errors if status else 0,
            "device_rejected_frames": status.rejected_frames if status else 0,
            "link_stalls": link.stalls,
            "reconnects": link.reconnects,
        }
        if not link.up:
            level, message = nc.ERROR, f"link to {self._port} down ({link.last_error}); reopening"
        elif silent_ns >= self._link_timeout_ns:
            level, message = nc.ERROR, f"no frames from {self._port} for {silent_ns * 1e-9:.1f} s"
        elif watchdog:
            level, message = nc.WARN, "device watchdog: plate levelled, no commands arriving"
        elif not self._contact:
            level, message = nc.WARN, "no contact: the ball is off the plate"
        else:
            level, message = nc.OK, "link up, ball on the plate"
        # Once per change, like every node: a lasting condition is not logged again
        # (the condition leaves out the parts of the message that change every report).
        self._health.report(level, message, values,
                            condition=message.split(" (")[0].split(" for ")[0])


def main(args: list[str] | None = None) -> int:
    try:
        # executor "single": its reader thread wakes it
        return nc.run(DriverNode, args, executor="single",
                      specs=(*SPECS, nc.REALTIME_PRIORITY))
    except LinkError as exc:
        print(f"driver: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    raise SystemExit(main())
