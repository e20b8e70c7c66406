"""Reference trajectories r(t) and the reference model (2) of the paper.

Everything here is pure Python (no rclpy): the ``reference`` node, the tests and the
benchmarks share it.

Units are SI in the ``plate`` frame (origin at the plate centre, x and y along the
tilt axes): positions in m, time in s.  A trajectory is a function of the time τ
since it started; it returns position, velocity and acceleration (each ``(x, y)``),
all analytic.

=============  ==========================================================================
name           r(τ)
=============  ==========================================================================
setpoint       constant ``setpoint``
circle         the paper's eq. (31): x = c_x + R sin(ωτ), y = c_y + R sin(ωτ + π/2) (y leads x)
figure8        x = c_x + A sin(ωτ), y = c_y + (A/2) sin(2ωτ)
square         square of half side S with corner radius ρ_c, run at constant ``speed``
min_jerk       minimum-jerk segments through ``waypoints``, at rest at each waypoint,
               peak speed ``speed``; holds the last waypoint
=============  ==========================================================================

The reference model (2), Q_m(p) y_m = R_m(p) r with unit DC gain, is either ``none``
(y_m = r, which reproduces the paper's experiment (31)) or ``second_order``:
ÿ_m + 2ζ_m ω_m ẏ_m + ω_m² y_m = ω_m² r.

A live change of trajectory is bumpless and stays on the plate:
:class:`ReferenceGenerator` cross-fades from the old path, which keeps running, to
the new one with a minimum-jerk ramp, slow enough that the blend adds at most a
quarter of the new trajectory's peak speed.  A convex combination of two points on
the (rectangular, hence convex) plate is on the plate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from ballplate_common.validation import Vec2, finite, positive, vec2

TRAJECTORIES = ("setpoint", "circle", "figure8", "square", "min_jerk")
REFERENCE_MODELS = ("none", "second_order")

# Peak of the minimum-jerk speed profile 30 s²(1−s)² over its mean: 15/8.
MIN_JERK_PEAK_OVER_MEAN = 1.875


@dataclass(frozen=True)
class Kinematics:
    """Position, velocity and acceleration of a 2-D point (m, m/s, m/s²)."""

    position: Vec2
    velocity: Vec2 = (0.0, 0.0)
    acceleration: Vec2 = (0.0, 0.0)


def _min_jerk(s: float) -> tuple[float, float, float]:
    """Minimum-jerk profile p(s) = 10s³ − 15s⁴ + 6s⁵ and its first two derivatives."""
    if s <= 0.0:
        return 0.0, 0.0, 0.0
    if s >= 1.0:
        return 1.0, 0.0, 0.0
    s2 = s * s
    return (
        s2 * s * (10.0 - 15.0 * s + 6.0 * s2),
        30.0 * s2 * (1.0 - s) ** 2,
        60.0 * s * (1.0 - s) * (1.0 - 2.0 * s),
    )


# --------------------------------------------------------------------------- paths


class Trajectory:
    """A reference path r(τ); subclasses give it analytically."""

    #: Largest speed anywhere on the path (m/s); bounds the bumpless blend.
    peak_speed: float = 0.0

    def at(self, tau: float) -> Kinematics:  # pragma: no cover - abstract
        raise NotImplementedError

    def extent(self) -> tuple[Vec2, Vec2]:  # pragma: no cover - abstract
        """Axis-aligned bounding box ``((x_min, y_min), (x_max, y_max))`` of the path."""
        raise NotImplementedError


@dataclass(frozen=True)
class Setpoint(Trajectory):
    point: Vec2

    def at(self, tau: float) -> Kinematics:
        return Kinematics(self.point)

    def extent(self) -> tuple[Vec2, Vec2]:
        return self.point, self.point


@dataclass(frozen=True)
class Circle(Trajectory):
    """The paper's eq. (31) in the ``plate`` frame: radius R, rate ω, y leading x by π/2."""

    center: Vec2
    radius: float
    omega: float

    @property
    def peak_speed(self) -> float:  # type: ignore[override]
        return self.radius * self.omega

    def at(self, tau: float) -> Kinematics:
        r, w = self.radius, self.omega
        sx, cx = math.sin(w * tau), math.cos(w * tau)
        # sin(ωτ + π/2) = cos(ωτ): y leads x by a quarter turn, as in (31).
        sy, cy = math.sin(w * tau + math.pi / 2.0), math.cos(w * tau + math.pi / 2.0)
        return Kinematics(
            (self.center[0] + r * sx, self.center[1] + r * sy),
            (r * w * cx, r * w * cy),
            (-r * w * w * sx, -r * w * w * sy),
        )

    def extent(self) -> tuple[Vec2, Vec2]:
        c, r = self.center, self.radius
        return (c[0] - r, c[1] - r), (c[0] + r, c[1] + r)


@dataclass(frozen=True)
class FigureEight(Trajectory):
    """Lemniscate of Gerono: x = A sin(ωτ), y = (A/2) sin(2ωτ) about the centre."""

    center: Vec2
    half_width: float
    omega: float

    @property
    def peak_speed(self) -> float:  # type: ignore[override]
        # |v|² = A²ω²(cos²ωτ + cos²2ωτ) peaks at τ = 0.
        return self.half_width * self.omega * math.sqrt(2.0)

    def at(self, tau: float) -> Kinematics:
        a, w = self.half_width, self.omega
        s1, c1 = math.sin(w * tau), math.cos(w * tau)
        s2, c2 = math.sin(2.0 * w * tau), math.cos(2.0 * w * tau)
        return Kinematics(
            (self.center[0] + a * s1, self.center[1] + 0.5 * a * s2),
            (a * w * c1, a * w * c2),
            (-a * w * w * s1, -2.0 * a * w * w * s2),
        )

    def extent(self) -> tuple[Vec2, Vec2]:
        c, a = self.center, self.half_width
        return (c[0] - a, c[1] - a / 2.0), (c[0] + a, c[1] + a / 2.0)


@dataclass(frozen=True)
class RoundedSquare(Trajectory):
    """Square of half side S with corner arcs of radius ρ_c, counter-clockwise, at speed v.

    Straight edges join the arcs tangentially, so position and velocity are continuous
    (the acceleration steps to v²/ρ_c on each arc).  τ = 0 is the middle of the
    bottom edge.
    """

    center: Vec2
    half_side: float
    corner_radius: float
    speed: float
    _segments: tuple = field(init=False, repr=False, compare=False)
    _perimeter: float = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        s, rc = self.half_side, self.corner_radius
        straight = 2.0 * (s - rc)
        arc = 0.5 * math.pi * rc
        cx, cy = self.center
        segs = []
        # Start at the middle of the bottom edge heading +x; then four (half-edge,
        # arc, half-edge) groups, one per corner, turning left.
        heading = 0.0
        x, y = cx, cy - s
        for _ in range(4):
            segs.append(("line", straight / 2.0, (x, y), heading))
            x += math.cos(heading) * straight / 2.0
            y += math.sin(heading) * straight / 2.0
            centre = (x - math.sin(heading) * rc, y + math.cos(heading) * rc)
            segs.append(("arc", arc, centre, heading))
            heading += math.pi / 2.0
            x = centre[0] + math.sin(heading) * rc
            y = centre[1] - math.cos(heading) * rc
            segs.append(("line", straight / 2.0, (x, y), heading))
            x += math.cos(heading) * straight / 2.0
            y += math.sin(heading) * straight / 2.0
        object.__setattr__(self, "_segments", tuple(segs))
        object.__setattr__(self, "_perimeter", 4.0 * (straight + arc))

    @property
    def peak_speed(self) -> float:  # type: ignore[override]
        return self.speed

    def at(self, tau: float) -> Kinematics:
        v, rc = self.speed, self.corner_radius
        dist = math.fmod(v * tau, self._perimeter)
        if dist < 0.0:
            dist += self._perimeter
        for kind, length, anchor, heading in self._segments:
            if dist <= length or (kind, length, anchor, heading) == self._segments[-1]:
                break
            dist -= length
        if kind == "line":
            ch, sh = math.cos(heading), math.sin(heading)
            return Kinematics((anchor[0] + ch * dist, anchor[1] + sh * dist), (v * ch, v * sh))
        # On an arc the angle from the centre is heading − π/2 + dist/ρ_c.
        phi = heading - math.pi / 2.0 + dist / rc
        cp, sp = math.cos(phi), math.sin(phi)
        return Kinematics(
            (anchor[0] + rc * cp, anchor[1] + rc * sp),
            (-v * sp, v * cp),
            (-v * v / rc * cp, -v * v / rc * sp),
        )

    def extent(self) -> tuple[Vec2, Vec2]:
        c, s = self.center, self.half_side
        return (c[0] - s, c[1] - s), (c[0] + s, c[1] + s)


@dataclass(frozen=True)
class MinimumJerk(Trajectory):
    """Point-to-point minimum-jerk segments through ``waypoints`` at rest at each one.

    Each segment lasts 1.875·distance/speed, so its peak speed is ``speed``; after the
    last waypoint the path holds there.
    """

    waypoints: tuple[Vec2, ...]
    speed: float
    _starts: tuple[float, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        starts = [0.0]
        for a, b in zip(self.waypoints, self.waypoints[1:], strict=False):
            starts.append(starts[-1] + self._duration(a, b))
        object.__setattr__(self, "_starts", tuple(starts))

    def _duration(self, a: Vec2, b: Vec2) -> float:
        return MIN_JERK_PEAK_OVER_MEAN * math.dist(a, b) / self.speed

    @property
    def peak_speed(self) -> float:  # type: ignore[override]
        return self.speed if len(self.waypoints) > 1 else 0.0

    @property
    def duration(self) -> float:
        return self._starts[-1]

    def at(self, tau: float) -> Kinematics:
        pts, starts = self.waypoints, self._starts
        if tau >= starts[-1]:
            return Kinematics(pts[-1])
        i = 0
        while tau >= starts[i + 1]:
            i += 1
        a, b = pts[i], pts[i + 1]
        duration = starts[i + 1] - starts[i]
        if duration <= 0.0:  # repeated waypoint: a zero-length segment
            return Kinematics(a)
        p, dp, ddp = _min_jerk((tau - starts[i]) / duration)
        dx, dy = b[0] - a[0], b[1] - a[1]
        return Kinematics(
            (a[0] + p * dx, a[1] + p * dy),
            (dp * dx / duration, dp * dy / duration),
            (ddp * dx / duration**2, ddp * dy / duration**2),
        )

    def extent(self) -> tuple[Vec2, Vec2]:
        xs = [p[0] for p in self.waypoints]
        ys = [p[1] for p in self.waypoints]
        return (min(xs), min(ys)), (max(xs), max(ys))


# ------------------------------------------------------------------ configuration


@dataclass(frozen=True)
class ReferenceConfig:
    """Everything the reference generator needs, validated on construction.

    The ``reference`` node builds one of these from a proposed parameter set and
    rejects the set with ``str(error)`` as the reason if construction fails.
    """

    trajectory: str = "circle"
    h: float = 0.02
    center: Vec2 = (0.0, 0.0)
    setpoint: Vec2 = (0.0, 0.0)
    radius: float = 0.06
    omega: float = 1.0
    figure8_half_width: float = 0.06
    square_half_side: float = 0.06
    square_corner_radius: float = 0.015
    speed: float = 0.06
    waypoints: tuple[float, ...] = (-0.06, -0.06, 0.06, -0.06, 0.06, 0.06, -0.06, 0.06)
    model: str = "none"
    model_omega: float = 4.0
    model_zeta: float = 0.9
    plate_half_extent: Vec2 = (0.15, 0.115)
    transition_speed: float = 0.05

    def __post_init__(self) -> None:
        if self.trajectory not in TRAJECTORIES:
            raise ValueError(
                f"trajectory '{self.trajectory}' is unknown; "
                f"choose one of {', '.join(TRAJECTORIES)}"
            )
        if self.model not in REFERENCE_MODELS:
            raise ValueError(
                f"model '{self.model}' is unknown; choose one of {', '.join(REFERENCE_MODELS)}"
            )
        positive("h", self.h)
        for name in ("center", "setpoint", "plate_half_extent"):
            object.__setattr__(self, name, vec2(name, getattr(self, name)))
        for name in (
            "radius", "omega", "figure8_half_width", "square_half_side", "speed",
            "model_omega", "model_zeta", "transition_speed",
        ):
            object.__setattr__(self, name, positive(name, getattr(self, name)))
        positive("plate_half_extent[0]", self.plate_half_extent[0])
        positive("plate_half_extent[1]", self.plate_half_extent[1])
        rc = positive("square_corner_radius", self.square_corner_radius)
        if rc > self.square_half_side:
            raise ValueError(
                f"square_corner_radius = {rc} must not exceed square_half_side = "
                f"{self.square_half_side}"
            )
        wp = tuple(finite(f"waypoints[{i}]", v) for i, v in enumerate(self.waypoints))
        if len(wp) < 2 or len(wp) % 2:
            raise ValueError(
                f"waypoints must be a flat list x0, y0, x1, y1, …; got {len(wp)} numbers"
            )
        object.__setattr__(self, "waypoints", wp)
        self._check_on_plate()

    def waypoint_pairs(self) -> tuple[Vec2, ...]:
        w = self.waypoints
        return tuple((w[i], w[i + 1]) for i in range(0, len(w), 2))

    def build(self, trajectory: str | None = None) -> Trajectory:
        """The trajectory this configuration describes (or another of its paths)."""
        name = trajectory or self.trajectory
        if name == "setpoint":
            return Setpoint(self.setpoint)
        if name == "circle":
            return Circle(self.center, self.radius, self.omega)
        if name == "figure8":
            return FigureEight(self.center, self.figure8_half_width, self.omega)
        if name == "square":
            return RoundedSquare(
                self.center, self.square_half_side, self.square_corner_radius, self.speed
            )
        return MinimumJerk(self.waypoint_pairs(), self.speed)

    def _check_on_plate(self) -> None:
        # Every configured path, not only the active one, so that a later switch of
        # `trajectory` alone can never take the ball off the plate.
        hx, hy = self.plate_half_extent
        for name in TRAJECTORIES:
            (x0, y0), (x1, y1) = self.build(name).extent()
            if x0 < -hx or x1 > hx or y0 < -hy or y1 > hy:
                raise ValueError(
                    f"the {name} path spans x ∈ [{x0:.3f}, {x1:.3f}] m, "
                    f"y ∈ [{y0:.3f}, {y1:.3f}] m, which leaves the plate "
                    f"(|x| ≤ {hx} m, |y| ≤ {hy} m)"
                )


# ---------------------------------------------------------------- reference model


class SecondOrderModel:
    """Reference model (2) per axis: ÿ_m + 2ζω ẏ_m + ω² y_m = ω² r (unit DC gain).

    Integrated with RK4 on substeps of at most ``max_substep`` seconds, with r(t)
    evaluated analytically at each stage, so the output does not depend on how the
    caller's clock happens to be sampled.
    """

    def __init__(self, omega: float, zeta: float, max_substep: float = 1e-3) -> None:
        self.omega, self.zeta, self.max_substep = omega, zeta, max_substep
        self.position = [0.0, 0.0]
        self.velocity = [0.0, 0.0]

    def reset(self, position: Vec2, velocity: Vec2 = (0.0, 0.0)) -> None:
        self.position = list(position)
        self.velocity = list(velocity)

    def _accel(self, y: float, v: float, r: float) -> float:
        w = self.omega
        return w * w * (r - y) - 2.0 * self.zeta * w * v

    def acceleration(self, r: Vec2) -> Vec2:
        return (
            self._accel(self.position[0], self.velocity[0], r[0]),
            self._accel(self.position[1], self.velocity[1], r[1]),
        )

    def advance(self, r_of_t, t0: float, t1: float) -> None:
        """Integrate from t0 to t1; ``r_of_t(t)`` gives the model input (x, y)."""
        span = t1 - t0
        if span <= 0.0:
            return
        n = max(1, math.ceil(span / self.max_substep - 1e-9))
        dt = span / n
        for k in range(n):
            ta = t0 + k * dt
            ra, rm, rb = r_of_t(ta), r_of_t(ta + dt / 2.0), r_of_t(ta + dt)
            for i in (0, 1):
                y, v = self.position[i], self.velocity[i]
                k1y, k1v = v, self._accel(y, v, ra[i])
                k2y = v + dt / 2 * k1v
                k2v = self._accel(y + dt / 2 * k1y, k2y, rm[i])
                k3y = v + dt / 2 * k2v
                k3v = self._accel(y + dt / 2 * k2y, k3y, rm[i])
                k4y = v + dt * k3v
                k4v = self._accel(y + dt * k3y, k4y, rb[i])
                self.position[i] = y + dt / 6 * (k1y + 2 * k2y + 2 * k3y + k4y)
                self.velocity[i] = v + dt / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)


def step_overshoot(zeta: float) -> float:
    """Analytic fractional overshoot of the second-order step response (ζ < 1)."""
    if zeta >= 1.0:
        return 0.0
    return math.exp(-math.pi * zeta / math.sqrt(1.0 - zeta * zeta))


# -------------------------------------------------------------------- generator


class _Segment:
    """A trajectory started at ``origin``, cross-faded in from the previous output.

    During the blend r(t) = (1 − p)·r_old(t) + p·r_new(t − origin), p the minimum-jerk
    ramp over ``duration``.  Both paths keep running and both lie on the plate, and
    the plate is convex, so every blended point lies on it too; position, velocity
    and acceleration stay continuous at the switch (p, ṗ and p̈ start at 0).
    """

    def __init__(self, trajectory: Trajectory, origin: float,
                 previous: _Segment | None = None, duration: float = 0.0) -> None:
        self.trajectory, self.origin = trajectory, origin
        self.previous, self.duration = previous, duration

    def at(self, t: float) -> Kinematics:
        k = self.trajectory.at(t - self.origin)
        if self.previous is None:
            return k
        s = (t - self.origin) / self.duration
        if s >= 1.0:
            return k
        p, dp, ddp = _min_jerk(s)
        o = self.previous.at(t)
        d = self.duration
        dp, ddp = dp / d, ddp / (d * d)
        return Kinematics(
            tuple((1 - p) * a + p * b for a, b in zip(o.position, k.position, strict=True)),
            tuple((1 - p) * va + p * vb + dp * (b - a) for a, b, va, vb in zip(
                o.position, k.position, o.velocity, k.velocity, strict=True)),
            tuple((1 - p) * aa + p * ab + 2 * dp * (vb - va) + ddp * (b - a)
                  for a, b, va, vb, aa, ab in zip(
                      o.position, k.position, o.velocity, k.velocity,
                      o.acceleration, k.acceleration, strict=True)),
        )

    def settle(self, t: float) -> None:
        """Forget the old path once the blend is over (t is non-decreasing)."""
        if self.previous is not None and t - self.origin >= self.duration:
            self.previous = None


class ReferenceGenerator:
    """r(t) with bumpless switching, followed by the reference model (2).

    ``sample(t)`` must be called with non-decreasing t (s, the node's clock).  The
    first call sets the time origin of the first trajectory; after a
    :meth:`configure` the new trajectory starts at the switch time and the old one
    is cross-faded out (:class:`_Segment`), so the reference never leaves the plate.
    """

    #: Shortest blend after a switch (s), so even a tiny gap is removed smoothly.
    MIN_BLEND_S = 0.5
    #: Samples per blend window when sizing a blend to the paths' separation.
    _SIZING_SAMPLES = 200

    def __init__(self, config: ReferenceConfig, time_origin: float | None = None) -> None:
        self.config = config
        self.trajectory = config.build()
        self._segment: _Segment | None = (
            None if time_origin is None else _Segment(self.trajectory, time_origin)
        )
        self._model: SecondOrderModel | None = None
        self._last_t: float | None = None
        self._last_output: Kinematics | None = None

    @property
    def time_origin(self) -> float | None:
        return None if self._segment is None else self._segment.origin

    def _r(self, t: float) -> Kinematics:
        return self._segment.at(t)

    def sample(self, t: float) -> Kinematics:
        """y_m, ẏ_m and ÿ_m at time t (s)."""
        if self._segment is None:
            self._segment = _Segment(self.trajectory, t)
        if self.config.model == "none":
            self._model = None
            out = self._r(t)
        else:
            if self._model is None or (
                self._model.omega,
                self._model.zeta,
            ) != (self.config.model_omega, self.config.model_zeta):
                start = self._last_output or self._r(t)
                self._model = SecondOrderModel(self.config.model_omega, self.config.model_zeta)
                self._model.reset(start.position, start.velocity)
            elif self._last_t is not None:
                self._model.advance(lambda tt: self._r(tt).position, self._last_t, t)
            r = self._r(t).position
            out = Kinematics(
                tuple(self._model.position), tuple(self._model.velocity),
                self._model.acceleration(r),
            )
        self._segment.settle(t)
        self._last_t = t
        self._last_output = out
        return out

    def configure(self, config: ReferenceConfig, t: float) -> float:
        """Switch to a new (already validated) configuration at time t, bumplessly.

        Returns the blend duration (s); 0 when the path itself did not change.
        """
        new_trajectory = config.build()
        self.config = config
        if self._last_output is None or self._segment is None:
            self.trajectory = new_trajectory
            self._segment = None
            return 0.0
        if new_trajectory == self.trajectory:
            return 0.0  # only the model, h or limits changed: the path carries on
        self.trajectory = new_trajectory
        # Peak blend speed is 1.875·separation/T; cap it at a quarter of the new
        # path's peak speed (or the transition speed for a still target) so the
        # blended path never runs much faster than the two paths themselves.
        cap = config.transition_speed
        if new_trajectory.peak_speed > 0.0:
            cap = min(cap, 0.25 * new_trajectory.peak_speed)
        old = self._segment
        duration = self.MIN_BLEND_S
        # The separation of the two running paths varies over the blend: grow the
        # window until it covers the largest separation inside it (it converges,
        # since the separation is bounded by the plate).
        for _ in range(20):
            times = [t + duration * i / self._SIZING_SAMPLES
                     for i in range(self._SIZING_SAMPLES + 1)]
            separation = max(
                math.dist(old.at(tt).position, new_trajectory.at(tt - t).position)
                for tt in times
            )
            needed = max(self.MIN_BLEND_S, MIN_JERK_PEAK_OVER_MEAN * separation / cap)
            if needed <= duration:
                break
            duration = needed
        self._segment = _Segment(new_trajectory, t, old, duration)
        return duration
