"""Step execution (thesis appendix A): the body and flight-foot trajectories of one step, their
timing, and the joint angles that realise them.

:func:`plan_step` builds a :class:`StepTrajectory` for a step of ``leg`` from ``stance`` to
``target``:

* body targets B0, B1, B1', B2, B2' (:mod:`stack.walk.body_targets`);
* body position: a cubic spline through B0 (t = 0), B1' (end of the stance phase) and B2' (end
  of the flight phase); C2 at B1'; start velocity given (default at rest); natural end (zero
  acceleration, the body moving on towards B2 into the next step) or at rest;
* body orientation: slerp B0 -> B1' during the stance phase, B1' -> B2' during the flight
  phase, each at a constant rate;
* flight foot: :func:`stack.walk.foot_path.flight_foot_path`, its parameter running linearly in
  time over the flight phase; the other feet stay where they stand;
* timing (appendix A.2): stance phase = max(|B1' - B0| / body speed, angle(B0, B1') / rotation
  speed); flight phase = max(foot path length / foot speed, |B2' - B1'| / body speed,
  angle(B1', B2') / rotation speed); each at least a minimum duration; then (our addition)
  stretched until the zero-moment point stays over the support (:class:`StepTimingConfig`);
* joint angles (appendix A.1): the four world foot targets in the body frame of the desired body
  pose, through the closed-form leg IK.

During execution the executor may run the step's clock slower than real time
(:meth:`StepTrajectory.flight_slowdown_rate`): appendix A.2's slow-down when the flight foot is
too close to the ground or not over its target when the path starts to descend.

Times [s] are measured from the start of the step and clamped to ``[0, duration_s]``. Every
``*_at`` method takes a scalar time or an array of times (results ``(..., n)`` follow the times'
shape). Per-tick use: :meth:`StepTrajectory.command_at` evaluates everything for one time in
plain Python floats (~50 us); the array methods and :meth:`StepTrajectory.sample` are
vectorised (storage, plots, tests).
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from stack.dog.kinematics import IK_OK, _ik_scalar, stance_ik
from stack.dog.model import NUM_JOINTS, PARAMETERS, BodyPose, DogParameters, leg_index, rotation_from_quaternion_xyzw
from stack.errors import InvalidInputError
from stack.terrain.heightmap import Heightmap
from stack.walk.body_targets import BodyTargetConfig, StepBodyTargets, rotation_angle_rad, step_body_targets
from stack.walk.foot_path import FootPath, flight_foot_path
from stack.walk.stance import as_stance, convex_polygon, polygon_edge_lines, polygon_margin, support_legs, triangle_margin

__all__ = [
    "DEFAULT_LIFT_HEIGHT_M",
    "GRAVITY_M_S2",
    "StepTimingConfig",
    "StepCommand",
    "StepTrajectory",
    "plan_step",
    "flight_slowdown_rate",
]

#: Default clearance [m] of the flight foot over the hull of the terrain (appendix A.2's "fixed
#: height"): 3 cm, enough for the 5 mm terrain sampling and servo errors of a few mm, low enough
#: to keep the flight short.
DEFAULT_LIFT_HEIGHT_M = 0.03

GRAVITY_M_S2 = 9.81

_FLIGHT_MARGIN_SAMPLES = 48  # body samples of the flight phase for flight_min_margin_m
_SPEED_SAMPLES = 200  # samples for the peak speeds
_ZMP_SAMPLES = 24  # ZMP samples per phase
_STRETCH = 1.1  # phase stretch per iteration of the ZMP / acceleration rule
_ZMP_SCALE_M = 0.01  # a ZMP deficit of this much counts like a 100 % acceleration excess


def _positive(name: str, v: Any, *, allow_zero: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) or not math.isfinite(v) \
            or (v < 0 if allow_zero else v <= 0):
        raise InvalidInputError(name, "must be a finite non-negative number" if allow_zero else "must be a finite positive number", v)
    return float(v)


@dataclass(frozen=True, kw_only=True)
class StepTimingConfig:
    """Speed limits that set a step's duration (appendix A.2), and our dynamic safeguard.
    Defaults for FAST walking (the project needs >= 11 cm/s over rocks with a statically stable
    crawl); all are parameters to tune on the simulator (``docs/step_execution.md`` has the
    flat-ground speeds they give).

    The speeds are *nominal*: a phase lasts (distance / speed); the splines' peak speeds are
    higher (they start and end smoothly; :attr:`StepTrajectory.peak_body_speed_m_s`).

    Attributes:
        max_body_speed_m_s: body speed [m/s]: 0.3 m/s crosses the 3 cm (2 x 1.5 cm margin)
            between two support triangles in 0.1 s.
        max_body_rotation_rad_s: body rotation speed [rad/s]: 1 rad/s (a step turns the body by
            a few degrees, so this rarely binds).
        max_foot_speed_m_s: flight-foot speed along its path [m/s]: 1 m/s flies a 12 cm step
            with 3 cm lift (~0.18 m of path) in ~0.18 s.
        min_stance_duration_s: shortest stance (four-foot) phase [s]: 0.04 s (4 control ticks)
            for the load to move off the next flight foot even when B0 is already inside the
            triangle.
        min_flight_duration_s: shortest flight phase [s]: 0.1 s (10 ticks; the joint PD servos
            do not track faster lifts).
        min_zmp_margin_m: *our addition* (not in the thesis): after the speed rule, the phase
            with the worse violation is stretched by 10 % at a time until the zero-moment point
            of the body spline (cart-table model: ``p_xy - (z - ground) / g a_xy``, body origin =
            centre of mass) is inside the four-foot support polygon during the stance phase and
            inside the support triangle during the flight phase by at least this margin [m].
            Default 0: the speed rule alone gives 10-40 m/s^2 at the stance/flight switch of a
            fast crawl (a short, fast stance phase against a slow flight phase), a centre of
            pressure up to 30 cm outside the feet. ``-math.inf`` switches it off (pure thesis).
        max_body_acceleration_m_s2: *our addition*: the same stretching until the body spline's
            peak acceleration is at most this [m/s^2]; default ``math.inf`` (off; the ZMP rule
            is the one that matters for balance, it lets 4-5 m/s^2 through on a fast crawl).
        max_stretch_iterations: bound on those 10 % stretches (the last one is kept).
    """

    max_body_speed_m_s: float = 0.3
    max_body_rotation_rad_s: float = 1.0
    max_foot_speed_m_s: float = 1.0
    min_stance_duration_s: float = 0.04
    min_flight_duration_s: float = 0.1
    min_zmp_margin_m: float = 0.0
    max_body_acceleration_m_s2: float = math.inf
    max_stretch_iterations: int = 40

    def __post_init__(self) -> None:
        for name in ("max_body_speed_m_s", "max_body_rotation_rad_s", "max_foot_speed_m_s",
                     "min_stance_duration_s", "min_flight_duration_s"):
            _positive(name, getattr(self, name))
        a = self.max_body_acceleration_m_s2
        if isinstance(a, bool) or not isinstance(a, (int, float)) or math.isnan(a) or a <= 0:
            raise InvalidInputError("max_body_acceleration_m_s2", "must be a positive number (math.inf: no limit)", a)
        z = self.min_zmp_margin_m
        if isinstance(z, bool) or not isinstance(z, (int, float)) or math.isnan(z) or z == math.inf:
            raise InvalidInputError("min_zmp_margin_m", "must be a number [m] (-math.inf: no check)", z)
        n = self.max_stretch_iterations
        if isinstance(n, bool) or not isinstance(n, int) or n < 0:
            raise InvalidInputError("max_stretch_iterations", "must be a non-negative integer", n)


# --------------------------------------------------------------------------- helpers
def _qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of quaternions (x, y, z, w), broadcasting."""
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack([
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    ], axis=-1)


def _relative_axis_angle(qa: np.ndarray, qb: np.ndarray) -> tuple[np.ndarray, float]:
    """Axis (body frame of ``qa``) and angle [rad] of the shortest rotation from ``qa`` to ``qb``."""
    conj = np.array([-qa[0], -qa[1], -qa[2], qa[3]])
    r = _qmul(conj, qb)
    if r[3] < 0.0:
        r = -r
    v = r[:3]
    n = float(np.linalg.norm(v))
    if n < 1e-15:
        return np.array([1.0, 0.0, 0.0]), 0.0
    return v / n, 2.0 * math.atan2(n, float(r[3]))


def _ppoly_eval(breaks: np.ndarray, coeffs: np.ndarray, t: Any, derivative: int = 0) -> np.ndarray:
    """Evaluate a piecewise cubic ``coeffs (4, m, d)`` (highest power first) on ``breaks (m+1,)``
    at ``t`` clamped to the breaks' range; returns ``(..., d)``."""
    tc = np.clip(t, breaks[0], breaks[-1])
    k = np.clip(np.searchsorted(breaks, tc, side="right") - 1, 0, len(breaks) - 2)
    d = (tc - breaks[k])[..., None]
    c = coeffs
    if derivative == 0:
        return ((c[0, k] * d + c[1, k]) * d + c[2, k]) * d + c[3, k]
    if derivative == 1:
        return (3.0 * c[0, k] * d + 2.0 * c[1, k]) * d + c[2, k]
    return 6.0 * c[0, k] * d + 2.0 * c[1, k]


def _vector3(x: Any, name: str) -> np.ndarray:
    v = np.asarray(x, dtype=np.float64)
    if v.shape != (3,) or not np.isfinite(v).all():
        raise InvalidInputError(name, "must be 3 finite numbers", v.tolist() if v.size <= 6 else v.shape)
    return v


def _readonly(x: Any) -> np.ndarray:
    a = np.array(x, dtype=np.float64)
    a.setflags(write=False)
    return a


def _zmp_margins(breaks: np.ndarray, coeffs: np.ndarray, stance_s: float, flight_s: float,
                 stance_lines: Any, flight_lines: Any, ground_z: float) -> tuple[float, float]:
    """Smallest margins [m] of the cart-table zero-moment point ``p_xy - (z - ground) / g a_xy``
    (body origin = centre of mass, legs massless) in the four-foot support polygon during the
    stance phase and in the support triangle during the flight phase."""
    total = stance_s + flight_s
    t = np.concatenate([np.linspace(0.0, stance_s, _ZMP_SAMPLES), np.linspace(stance_s, total, _ZMP_SAMPLES)])
    p = _ppoly_eval(breaks, coeffs, t)
    a = _ppoly_eval(breaks, coeffs, t, derivative=2)
    a[t > breaks[-1]] = 0.0
    zmp = p[:, :2] - ((p[:, 2] - ground_z) / GRAVITY_M_S2)[:, None] * a[:, :2]
    return (float(np.min(polygon_margin(zmp[:_ZMP_SAMPLES], stance_lines))),
            float(np.min(polygon_margin(zmp[_ZMP_SAMPLES:], flight_lines))))


def _body_spline(p0: np.ndarray, p1: np.ndarray, p2: np.ndarray, v0: np.ndarray, stance_s: float, flight_s: float,
                 end_at_rest: bool) -> tuple[np.ndarray, np.ndarray, list[float], list[np.ndarray], tuple[float, float]]:
    """The body's cubic spline through B0 (t = 0, velocity ``v0``), B1' (t = stance_s) and B2'
    (t = stance_s + flight_s): C2 at B1', natural (zero acceleration) or at-rest end. Coincident
    consecutive points are dropped (B2' = B1': stop at B1' and hold). Returns the breaks and
    coefficients ``(4, m, 3)`` (highest power first), the knots, and the peak acceleration
    [m/s^2] in the stance and flight phases (exact: the acceleration is linear on each piece)."""
    total = stance_s + flight_s
    knots_t, knots_p = [0.0], [p0]
    for t, p in ((stance_s, p1), (total, p2)):
        if float(np.linalg.norm(p - knots_p[-1])) > 1e-9:
            knots_t.append(t)
            knots_p.append(p)
    if len(knots_t) == 1:
        coeffs = np.zeros((4, 1, 3))
        coeffs[3, 0] = p0
        return np.array([0.0, total]), coeffs, knots_t, knots_p, (0.0, 0.0)
    at_rest = end_at_rest or knots_t[-1] < total - 1e-12
    T = np.asarray(knots_t)
    P = np.asarray(knots_p)
    K = len(T)
    h = np.diff(T)
    delta = np.diff(P, axis=0) / h[:, None]
    # slopes m_k of the Hermite form: m_0 = v0; C2 at the interior knot; natural or at-rest end
    A = np.zeros((K, K))
    rhs = np.zeros((K, 3))
    A[0, 0] = 1.0
    rhs[0] = v0
    for k in range(1, K - 1):
        A[k, k - 1], A[k, k], A[k, k + 1] = h[k], 2.0 * (h[k - 1] + h[k]), h[k - 1]
        rhs[k] = 3.0 * (h[k] * delta[k - 1] + h[k - 1] * delta[k])
    if at_rest:
        A[K - 1, K - 1] = 1.0
    else:
        A[K - 1, K - 2], A[K - 1, K - 1] = 1.0, 2.0
        rhs[K - 1] = 3.0 * delta[K - 2]
    m = np.linalg.solve(A, rhs)
    hh = h[:, None]
    c3 = (m[:-1] + m[1:] - 2.0 * delta) / hh ** 2
    c2 = (3.0 * delta - 2.0 * m[:-1] - m[1:]) / hh
    coeffs = np.stack([c3, c2, m[:-1], P[:-1]])
    peak = np.maximum(np.linalg.norm(2.0 * c2, axis=-1), np.linalg.norm(6.0 * c3 * hh + 2.0 * c2, axis=-1))
    stance_acc = max((float(peak[j]) for j in range(K - 1) if T[j] < stance_s - 1e-12), default=0.0)
    flight_acc = max((float(peak[j]) for j in range(K - 1) if T[j + 1] > stance_s + 1e-12), default=0.0)
    return T, coeffs, knots_t, knots_p, (stance_acc, flight_acc)


# --------------------------------------------------------------------------- trajectory
@dataclass(frozen=True, eq=False)
class StepCommand:
    """Everything the executor needs at one instant of a step (:meth:`StepTrajectory.command_at`).

    Attributes:
        time_s: the (clamped) step time [s].
        in_flight: the flight foot is off the ground.
        body_position_in_world: ``(3,)`` desired body origin [m].
        body_quaternion_xyzw: ``(4,)`` desired body orientation.
        body_rotation: ``(3, 3)`` the same as a body-to-world rotation.
        feet_in_world: ``(4, 3)`` desired foot-sphere centres [m].
        joint_angles: ``(12,)`` appendix A.1 joint angles [rad] (NaN for unreachable legs).
        reachable: ``(4,)`` bool per leg.
    """

    time_s: float
    in_flight: bool
    body_position_in_world: np.ndarray
    body_quaternion_xyzw: np.ndarray
    body_rotation: np.ndarray
    feet_in_world: np.ndarray
    joint_angles: np.ndarray
    reachable: np.ndarray


@dataclass(frozen=True, kw_only=True, eq=False)
class StepTrajectory:
    """One step's desired motion (appendix A); build with :func:`plan_step`.

    Attributes:
        leg: flight leg (index, ``LEG_NAMES`` order).
        stance_start: ``(4, 3)`` foot-sphere centres at the start of the step [m].
        target: ``(3,)`` the flight foot's foothold (foot-sphere centre) [m].
        stance_duration_s: four-foot phase, the body moves B0 -> B1' [s].
        flight_duration_s: the flight foot moves, the body moves B1' -> B2' [s].
        body_targets: the B0, B1, B1', B2, B2' poses.
        foot_path: the flight foot's path.
        body_breaks_s, body_coeffs: the body spline as a piecewise cubic: breaks ``(m+1,)`` [s]
            and coefficients ``(4, m, 3)``, highest power first (``scipy.interpolate.PPoly``
            layout); the knots are B0, B1', B2' with coincident points dropped.
        body_start_velocity_m_s: ``(3,)`` body velocity at t = 0 [m/s].
        key_quaternions_xyzw: ``(3, 4)`` orientations at B0, B1', B2'.
        params: the robot's parameter table (for the IK).

    Derived on construction:
        body_end_velocity_m_s: ``(3,)`` at touch-down (pass it to the next :func:`plan_step`).
        flight_min_margin_m: smallest x-y margin of the body in the support triangle during the
            flight phase (the spline bows a little off the straight B1' -> B2').
        stance_zmp_margin_m, flight_zmp_margin_m: smallest margins of the cart-table ZMP in the
            four-foot polygon (stance) and the support triangle (flight) [m].
        peak_body_speed_m_s, peak_foot_speed_m_s [m/s], peak_body_acceleration_m_s2 [m/s^2].
    """

    leg: int
    stance_start: np.ndarray
    target: np.ndarray
    stance_duration_s: float
    flight_duration_s: float
    body_targets: StepBodyTargets
    foot_path: FootPath
    body_breaks_s: np.ndarray
    body_coeffs: np.ndarray
    body_start_velocity_m_s: np.ndarray
    key_quaternions_xyzw: np.ndarray
    params: DogParameters = PARAMETERS
    body_end_velocity_m_s: np.ndarray = field(init=False)
    flight_min_margin_m: float = field(init=False)
    stance_zmp_margin_m: float = field(init=False)
    flight_zmp_margin_m: float = field(init=False)
    peak_body_speed_m_s: float = field(init=False)
    peak_foot_speed_m_s: float = field(init=False)
    peak_body_acceleration_m_s2: float = field(init=False)
    _axes: np.ndarray = field(init=False, repr=False)
    _angles: np.ndarray = field(init=False, repr=False)
    _py: tuple = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if not (self.stance_duration_s > 0 and self.flight_duration_s > 0):
            raise InvalidInputError("stance_duration_s", "both phases must last a positive time [s]",
                                    (self.stance_duration_s, self.flight_duration_s))
        set_ = object.__setattr__
        set_(self, "leg", leg_index(self.leg))
        for name in ("stance_start", "target", "body_breaks_s", "body_coeffs", "body_start_velocity_m_s",
                     "key_quaternions_xyzw"):
            set_(self, name, _readonly(getattr(self, name)))
        q = self.key_quaternions_xyzw
        a1, th1 = _relative_axis_angle(q[0], q[1])
        a2, th2 = _relative_axis_angle(q[1], q[2])
        set_(self, "_axes", _readonly(np.stack([a1, a2])))
        set_(self, "_angles", _readonly([th1, th2]))
        # plain-Python copies for command_at
        set_(self, "_py", (
            self.body_breaks_s.tolist(),
            np.moveaxis(self.body_coeffs, 1, 0).tolist(),  # [piece][power][xyz]
            q.tolist(), self._axes.tolist(), [th1, th2], self.stance_start.tolist(),
        ))
        # derived checks
        t_end = self.duration_s
        set_(self, "body_end_velocity_m_s", _readonly(self.body_velocities_at(t_end)))
        tf = np.linspace(self.stance_duration_s, t_end, _FLIGHT_MARGIN_SAMPLES)
        set_(self, "flight_min_margin_m", float(np.min(triangle_margin(
            self.body_positions_at(tf), self.body_targets.support_triangle[None]))))
        s = self.stance_start
        ground_z = float(np.mean(s[list(support_legs(self.leg)), 2])) - self.params.foot_radius_m
        zs, zf = _zmp_margins(self.body_breaks_s, self.body_coeffs, self.stance_duration_s, self.flight_duration_s,
                              polygon_edge_lines(convex_polygon(s[:, :2])),
                              polygon_edge_lines(convex_polygon(self.body_targets.support_triangle[:, :2])), ground_z)
        set_(self, "stance_zmp_margin_m", zs)
        set_(self, "flight_zmp_margin_m", zf)
        ts = np.linspace(0.0, t_end, _SPEED_SAMPLES)
        set_(self, "peak_body_speed_m_s", float(np.max(np.linalg.norm(self.body_velocities_at(ts), axis=-1))))
        acc = _ppoly_eval(self.body_breaks_s, self.body_coeffs, self.body_breaks_s, derivative=2)
        acc_left = 6.0 * self.body_coeffs[0] * np.diff(self.body_breaks_s)[:, None] + 2.0 * self.body_coeffs[1]
        set_(self, "peak_body_acceleration_m_s2", float(max(np.max(np.linalg.norm(acc, axis=-1)),
                                                                np.max(np.linalg.norm(acc_left, axis=-1)))))
        us = np.linspace(0.0, 1.0, _SPEED_SAMPLES)
        set_(self, "peak_foot_speed_m_s",
             float(np.max(np.linalg.norm(self.foot_path.velocity(us), axis=-1))) / self.flight_duration_s)

    # ------------------------------------------------------------------ timing
    @property
    def duration_s(self) -> float:
        """Stance plus flight phase [s]."""
        return self.stance_duration_s + self.flight_duration_s

    def phase_at(self, t_s: float) -> str:
        """``"stance"`` before lift-off (t < stance_duration_s), ``"flight"`` from lift-off to
        touch-down at ``duration_s`` (inclusive)."""
        return "stance" if float(t_s) < self.stance_duration_s else "flight"

    def in_flight(self, times_s: Any) -> np.ndarray:
        """Bool per time: the flight foot is off the ground (``stance_duration_s <= t < duration_s``)."""
        t = np.asarray(times_s, dtype=np.float64)
        return (t >= self.stance_duration_s) & (t < self.duration_s)

    def _clock(self, times_s: Any) -> np.ndarray:
        t = np.asarray(times_s, dtype=np.float64)
        if not np.all(np.isfinite(t)):
            raise InvalidInputError("times_s", "must be finite [s]", None)
        return np.clip(t, 0.0, self.duration_s)

    def flight_fraction(self, times_s: Any) -> np.ndarray:
        """The foot path's parameter ``u`` in [0, 1] at the given times (0 during the stance phase)."""
        if isinstance(times_s, (float, int)) and not isinstance(times_s, bool):
            # one time (the control tick): the same clips in Python floats
            t = float(times_s)
            if not math.isfinite(t):
                raise InvalidInputError("times_s", "must be finite [s]", None)
            d = self.duration_s
            t = 0.0 if t < 0.0 else (d if t > d else t)
            u = (t - self.stance_duration_s) / self.flight_duration_s
            return np.float64(0.0 if u < 0.0 else (1.0 if u > 1.0 else u))
        t = self._clock(times_s)
        return np.clip((t - self.stance_duration_s) / self.flight_duration_s, 0.0, 1.0)

    # ------------------------------------------------------------------ body
    def body_positions_at(self, times_s: Any) -> np.ndarray:
        """``(..., 3)`` desired body origin(s) [m]."""
        return _ppoly_eval(self.body_breaks_s, self.body_coeffs, self._clock(times_s))

    def body_velocities_at(self, times_s: Any) -> np.ndarray:
        """``(..., 3)`` desired body velocity [m/s] (zero after the spline's last knot)."""
        t = self._clock(times_s)
        v = _ppoly_eval(self.body_breaks_s, self.body_coeffs, t, derivative=1)
        return np.where((t > self.body_breaks_s[-1])[..., None], 0.0, v)

    def body_accelerations_at(self, times_s: Any) -> np.ndarray:
        """``(..., 3)`` desired body acceleration [m/s^2] (zero after the spline's last knot)."""
        t = self._clock(times_s)
        a = _ppoly_eval(self.body_breaks_s, self.body_coeffs, t, derivative=2)
        return np.where((t > self.body_breaks_s[-1])[..., None], 0.0, a)

    def body_quaternions_at(self, times_s: Any) -> np.ndarray:
        """``(..., 4)`` desired body orientation(s) (x, y, z, w): slerp B0 -> B1' in the stance
        phase, B1' -> B2' in the flight phase, each at a constant rate."""
        t = self._clock(times_s)
        flight = t >= self.stance_duration_s
        f = np.where(flight, (t - self.stance_duration_s) / self.flight_duration_s, t / self.stance_duration_s)
        f = np.clip(f, 0.0, 1.0)
        k = flight.astype(np.intp)
        half = 0.5 * f * self._angles[k]
        rel = np.concatenate([self._axes[k] * np.sin(half)[..., None], np.cos(half)[..., None]], axis=-1)
        return _qmul(self.key_quaternions_xyzw[k], rel)

    def body_poses_at(self, times_s: Any) -> tuple[np.ndarray, np.ndarray]:
        """Vectorised body poses: positions ``(..., 3)`` [m], body-to-world rotations ``(..., 3, 3)``."""
        return self.body_positions_at(times_s), rotation_from_quaternion_xyzw(self.body_quaternions_at(times_s))

    def body_pose_at(self, t_s: float) -> BodyPose:
        """The desired body pose at one time."""
        c = self.command_at(t_s, solve_ik=False)
        return BodyPose(position_in_world=c.body_position_in_world, quaternion_xyzw=c.body_quaternion_xyzw)

    # ------------------------------------------------------------------ feet and joints
    def flight_foot_at(self, times_s: Any) -> np.ndarray:
        """``(..., 3)`` the flight foot's world target [m] (its lift-off point during the stance phase)."""
        return self.foot_path.position(self.flight_fraction(times_s))

    def feet_at(self, times_s: Any) -> np.ndarray:
        """``(..., 4, 3)`` world foot targets [m]: stance feet where they stand, the flight foot on
        its path during the flight phase (at the target at ``duration_s``)."""
        t = np.asarray(times_s, dtype=np.float64)
        feet = np.broadcast_to(self.stance_start, t.shape + (4, 3)).copy()
        feet[..., self.leg, :] = self.flight_foot_at(t)
        return feet

    def joint_angles_at(self, times_s: Any) -> tuple[np.ndarray, np.ndarray]:
        """Appendix A.1: ``(..., 12)`` joint angles [rad] putting the feet at :meth:`feet_at` with
        the body at :meth:`body_poses_at`, and the ``(..., 4)`` bool reachable mask (unreachable
        legs get NaN angles; nothing is clipped). A scalar time takes the fast path of
        :meth:`command_at`."""
        if np.ndim(times_s) == 0:
            c = self.command_at(float(times_s))
            return c.joint_angles, c.reachable
        positions, rotations = self.body_poses_at(times_s)
        ik = stance_ik(positions, rotations, self.feet_at(times_s), self.params)
        return ik.joint_angles, ik.reachable

    def command_at(self, t_s: float, *, solve_ik: bool = True) -> StepCommand:
        """Body pose, feet and appendix A.1 joint angles at one step time ``t_s`` [s] (clamped to
        the step), evaluated in plain Python floats for the 10 ms control tick."""
        t = float(t_s)
        if not math.isfinite(t):
            raise InvalidInputError("t_s", "must be finite [s]", t_s)
        ts, tf = self.stance_duration_s, self.flight_duration_s
        t = 0.0 if t < 0.0 else (ts + tf if t > ts + tf else t)
        breaks, coeffs, keys, axes, angles, stance = self._py
        # body position (Horner on the spline piece)
        tc = breaks[-1] if t > breaks[-1] else t
        k = min(max(bisect.bisect_right(breaks, tc) - 1, 0), len(breaks) - 2)
        d = tc - breaks[k]
        c3, c2, c1, c0 = coeffs[k]
        bx = ((c3[0] * d + c2[0]) * d + c1[0]) * d + c0[0]
        by = ((c3[1] * d + c2[1]) * d + c1[1]) * d + c0[1]
        bz = ((c3[2] * d + c2[2]) * d + c1[2]) * d + c0[2]
        # body orientation (slerp within the phase)
        flight = t >= ts
        j = 1 if flight else 0
        f = (t - ts) / tf if flight else t / ts
        f = 0.0 if f < 0.0 else (1.0 if f > 1.0 else f)
        half = 0.5 * f * angles[j]
        sh, ch = math.sin(half), math.cos(half)
        rx, ry, rz = axes[j][0] * sh, axes[j][1] * sh, axes[j][2] * sh
        ax, ay, az, aw = keys[j]
        qx = aw * rx + ax * ch + ay * rz - az * ry
        qy = aw * ry - ax * rz + ay * ch + az * rx
        qz = aw * rz + ax * ry - ay * rx + az * ch
        qw = aw * ch - ax * rx - ay * ry - az * rz
        n = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
        qx, qy, qz, qw = qx / n, qy / n, qz / n, qw / n
        R = ((1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qz * qw), 2 * (qx * qz + qy * qw)),
             (2 * (qx * qy + qz * qw), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qx * qw)),
             (2 * (qx * qz - qy * qw), 2 * (qy * qz + qx * qw), 1 - 2 * (qx * qx + qy * qy)))
        # feet
        feet = [list(p) for p in stance]
        if flight:
            feet[self.leg] = list(self.foot_path._position_scalar(f))
        q = [math.nan] * NUM_JOINTS
        ok = [False] * 4
        if solve_ik:
            for i in range(4):
                wx, wy, wz = feet[i][0] - bx, feet[i][1] - by, feet[i][2] - bz
                px = R[0][0] * wx + R[1][0] * wy + R[2][0] * wz
                py = R[0][1] * wx + R[1][1] * wy + R[2][1] * wz
                pz = R[0][2] * wx + R[1][2] * wy + R[2][2] * wz
                q0, q1, q2, reason = _ik_scalar(i, px, py, pz, self.params)
                q[3 * i:3 * i + 3] = (q0, q1, q2)
                ok[i] = reason == IK_OK
        return StepCommand(
            time_s=t, in_flight=bool(flight and t < ts + tf),
            body_position_in_world=np.array((bx, by, bz)), body_quaternion_xyzw=np.array((qx, qy, qz, qw)),
            body_rotation=np.array(R), feet_in_world=np.array(feet), joint_angles=np.array(q),
            reachable=np.array(ok),
        )

    def sample(self, dt_s: float = 0.01) -> dict[str, np.ndarray]:
        """The stored step data (for a step library): the trajectory every ``dt_s`` [s] from 0 to
        ``duration_s`` (the last sample exactly at the end).

        Keys: ``times_s (T,)``, ``body_positions_in_world (T, 3)``, ``body_quaternions_xyzw (T, 4)``,
        ``feet_in_world (T, 4, 3)``, ``joint_angles (T, 12)``, ``reachable (T, 4)``,
        ``in_flight (T,)``, ``feet_in_contact (T, 4)``, and the step: ``leg``, ``stance_start
        (4, 3)``, ``target (3,)``, ``stance_duration_s``, ``flight_duration_s`` (0-d arrays).
        """
        dt = _positive("dt_s", dt_s)
        n = int(math.floor(self.duration_s / dt + 1e-9))
        times = np.arange(n + 1) * dt
        if self.duration_s - times[-1] > 1e-9:
            times = np.append(times, self.duration_s)
        else:
            times[-1] = self.duration_s
        positions = self.body_positions_at(times)
        quats = self.body_quaternions_at(times)
        feet = self.feet_at(times)
        ik = stance_ik(positions, rotation_from_quaternion_xyzw(quats), feet, self.params)
        flight = self.in_flight(times)
        contact = np.ones((len(times), 4), dtype=bool)
        contact[:, self.leg] = ~flight
        return {
            "times_s": times,
            "body_positions_in_world": positions,
            "body_quaternions_xyzw": quats,
            "feet_in_world": feet,
            "joint_angles": ik.joint_angles,
            "reachable": ik.reachable,
            "in_flight": flight,
            "feet_in_contact": contact,
            "leg": np.array(self.leg),
            "stance_start": np.array(self.stance_start),
            "target": np.array(self.target),
            "stance_duration_s": np.array(self.stance_duration_s),
            "flight_duration_s": np.array(self.flight_duration_s),
        }

    # ------------------------------------------------------------------ execution-time slow-down
    def flight_slowdown_rate(
        self,
        measured_foot_world: Any,
        t_s: float,
        *,
        min_clearance_m: float = 0.01,
        clearance_span_m: float = 0.01,
        target_tolerance_m: float = 0.01,
        target_span_m: float = 0.02,
        min_rate: float = 0.1,
    ) -> float:
        """Appendix A.2: the rate in ``(0, 1]`` at which the executor should advance this step's
        clock, given the measured flight-foot centre ``(3,)`` [m] at step time ``t_s`` [s].

        1 outside the flight phase. During it, the smaller of

        * *too low*: the measured foot's height over the path's terrain hull (terrain + foot
          radius, :meth:`FootPath.hull_height_at`) should be at least
          ``min(min_clearance_m, planned height over the hull)`` (near lift-off and touch-down the
          plan itself is close to the ground); each metre of deficit costs
          ``1 / clearance_span_m`` of the rate;
        * *not over the target*: once the plan starts its final descent (``u >=
          descent_start_u``), a horizontal distance to the target beyond ``target_tolerance_m``
          costs ``1 / target_span_m`` per metre;

        never below ``min_rate`` (the clock never stops).
        """
        if (min_clearance_m, clearance_span_m, target_tolerance_m, target_span_m, min_rate) != _SLOWDOWN_DEFAULTS:
            for name, v in (("min_clearance_m", min_clearance_m), ("target_tolerance_m", target_tolerance_m)):
                _positive(name, v, allow_zero=True)
            for name, v in (("clearance_span_m", clearance_span_m), ("target_span_m", target_span_m), ("min_rate", min_rate)):
                _positive(name, v)
            if min_rate > 1.0:
                raise InvalidInputError("min_rate", "must be in (0, 1]", min_rate)
        m = np.asarray(measured_foot_world, dtype=np.float64)
        if m.shape != (3,) or not np.isfinite(m).all():
            raise InvalidInputError("measured_foot_world", "must be 3 finite numbers [m]", m.tolist() if m.size <= 6 else m.shape)
        t = float(t_s)
        if not math.isfinite(t):
            raise InvalidInputError("t_s", "must be finite [s]", t_s)
        if t < self.stance_duration_s or t >= self.duration_s:
            return 1.0
        path = self.foot_path
        u = (t - self.stance_duration_s) / self.flight_duration_s
        planned = path.position(u)
        planned_clear = float(planned[2] - path.hull_height_at(planned))
        measured_clear = float(m[2] - path.hull_height_at(m))
        deficit = min(min_clearance_m, max(planned_clear, 0.0)) - measured_clear
        rate = 1.0 - max(deficit, 0.0) / clearance_span_m
        if u >= path.descent_start_u:
            miss = math.hypot(m[0] - path.end[0], m[1] - path.end[1]) - target_tolerance_m
            rate = min(rate, 1.0 - max(miss, 0.0) / target_span_m)
        return float(min(1.0, max(min_rate, rate)))


#: :meth:`StepTrajectory.flight_slowdown_rate`'s default settings (valid: not checked again per tick)
_SLOWDOWN_DEFAULTS = (0.01, 0.01, 0.01, 0.02, 0.1)


def flight_slowdown_rate(trajectory: StepTrajectory, measured_foot_world: Any, t_s: float, **kwargs: Any) -> float:
    """:meth:`StepTrajectory.flight_slowdown_rate` as a function."""
    if not isinstance(trajectory, StepTrajectory):
        raise InvalidInputError("trajectory", "must be a StepTrajectory", type(trajectory).__name__)
    return trajectory.flight_slowdown_rate(measured_foot_world, t_s, **kwargs)


# --------------------------------------------------------------------------- planning
def plan_step(
    heightmap: Heightmap,
    stance: Any,
    leg: Any,
    target: Any,
    *,
    body_start: BodyPose,
    next_target: Any = None,
    body_config: BodyTargetConfig = BodyTargetConfig(),
    timing: StepTimingConfig = StepTimingConfig(),
    lift_height_m: float = DEFAULT_LIFT_HEIGHT_M,
    body_start_velocity_m_s: Any = None,
    body_end_at_rest: bool = False,
    shape_preserving_foot_path: bool = True,
    params: DogParameters = PARAMETERS,
) -> StepTrajectory:
    """Appendix A.2: the trajectory of a step of ``leg`` from ``stance (4, 3)`` to ``target (3,)``
    (foot-sphere centres [m]) starting from body pose ``body_start``.

    Args:
        next_target: the likely next step's foothold, if the plan knows it (for B2).
        body_start_velocity_m_s: ``(3,)`` body velocity at the start [m/s] (default: at rest).
            **When chaining steps pass the previous step's**
            :attr:`StepTrajectory.body_end_velocity_m_s` (with ``body_start`` = its end pose):
            the default natural end leaves the body moving, so starting the next step at rest
            would make the desired body velocity jump at every step boundary.
        body_end_at_rest: end the step with the body at rest (the last step of a walk, or when
            the next step will not be chained); default a natural end (zero acceleration,
            moving on towards B2; 16-23 % faster walking than stopping at every step).
        shape_preserving_foot_path: see :mod:`stack.walk.foot_path`.
    """
    if not isinstance(timing, StepTimingConfig):
        raise InvalidInputError("timing", "must be a StepTimingConfig", type(timing).__name__)
    s = as_stance(stance)
    i = leg_index(leg)
    tgt = _vector3(target, "target")
    v0 = np.zeros(3) if body_start_velocity_m_s is None else _vector3(body_start_velocity_m_s, "body_start_velocity_m_s")
    bt = step_body_targets(heightmap, s, i, tgt, body_start=body_start, next_target=next_target, config=body_config)
    path = flight_foot_path(heightmap, s[i], tgt, lift_height_m=lift_height_m, foot_radius_m=params.foot_radius_m,
                            shape_preserving=shape_preserving_foot_path)

    p0, p1, p2 = bt.b0.position_in_world, bt.b1_prime.position_in_world, bt.b2_prime.position_in_world
    q0, q1, q2 = bt.b0.quaternion_xyzw, bt.b1_prime.quaternion_xyzw, bt.b2_prime.quaternion_xyzw
    vb, wb = timing.max_body_speed_m_s, timing.max_body_rotation_rad_s
    stance_s = max(float(np.linalg.norm(p1 - p0)) / vb, rotation_angle_rad(q0, q1) / wb, timing.min_stance_duration_s)
    flight_s = max(path.length_m / timing.max_foot_speed_m_s, float(np.linalg.norm(p2 - p1)) / vb,
                   rotation_angle_rad(q1, q2) / wb, timing.min_flight_duration_s)

    # body spline through B0, B1', B2' (coincident points dropped), stretched until it is gentle enough
    stance_lines = polygon_edge_lines(convex_polygon(s[:, :2]))
    flight_lines = polygon_edge_lines(convex_polygon(bt.support_triangle[:, :2]))
    ground_z = float(np.mean(s[list(support_legs(i)), 2])) - params.foot_radius_m
    check_zmp = timing.min_zmp_margin_m > -math.inf
    for _ in range(timing.max_stretch_iterations + 1):
        breaks, coeffs, _, _, phase_acc = _body_spline(p0, p1, p2, v0, stance_s, flight_s, body_end_at_rest)
        bad = [phase_acc[k] / timing.max_body_acceleration_m_s2 - 1.0 for k in (0, 1)]
        if check_zmp:
            zmp = _zmp_margins(breaks, coeffs, stance_s, flight_s, stance_lines, flight_lines, ground_z)
            bad = [max(bad[k], (timing.min_zmp_margin_m - zmp[k]) / _ZMP_SCALE_M) for k in (0, 1)]
        if max(bad) <= 1e-9:
            break
        if bad[0] >= bad[1]:
            stance_s *= _STRETCH
        else:
            flight_s *= _STRETCH

    return StepTrajectory(
        leg=i, stance_start=s, target=tgt, stance_duration_s=float(stance_s), flight_duration_s=float(flight_s),
        body_targets=bt, foot_path=path, body_breaks_s=breaks, body_coeffs=coeffs, body_start_velocity_m_s=v0,
        key_quaternions_xyzw=np.stack([q0, q1, q2]), params=params,
    )
