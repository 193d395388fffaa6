"""Body controllers of the LittleDog step execution: integrators on the feet that keep the body on
its desired pose even when stance feet slip (thesis §3.4.1, appendices B and C).

Every foot ``f`` has a 3-D integrator ``I_f`` in the body frame. The step execution computes the
body-relative foot targets ``x_f`` from the desired body pose and adds the integrators before the
inverse kinematics (``x'_f = x_f + I_f``, :meth:`BodyController.apply`). The update compares where
the feet are with where they would be, in body coordinates, if the body had its desired pose:

* **Body controller I** (appendix B, :class:`BodyControllerI`): ``x_f = FK_f(measured joints)``,
  ``X_f = POSE(x_f)`` with the measured body pose, ``x_d_f = POSE_d^-1(X_f)`` and
  ``I_f += k (x_d_f - x_f)``. With ``k < 1`` and an orientation error the corrected feet are a
  blend of two rigidly related point sets, which changes the distances between the feet: internal
  forces and slipping (fig. C.1).
* **Body controller II** (appendix C, :class:`BodyControllerII`): the gain interpolates the pose
  instead, ``POSE_d' = k POSE_d + (1 - k) POSE`` (position lerp, rotation slerp), and the full
  correction towards that pose is applied: ``x_d = POSE_d'^-1(X_f)``, ``I_f += x_d - x_f``. Every
  update is the body-relative picture of some rigid body pose, so no internal forces.

In both, only stance feet are updated; a flight foot's integrator decays to zero (time constant
``flight_decay_time_s``) so that it steps into its intended location (appendix B).

Gains are per control tick at the nominal 100 Hz (``COMMAND_PERIOD_S``); a different ``dt_s``
scales them proportionally (clipped at 1). Plain numpy; see ``docs/walk_controllers.md``.
"""

from __future__ import annotations

import abc
import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numba as nb
import numpy as np

from stack._blas_order import dot3, dot4
from stack.dog.kinematics import _fk_constant_array, _fk_feet_kernel, foot_positions_in_body
from stack.dog.model import COMMAND_RATE_HZ, NUM_JOINTS, PARAMETERS, BodyPose, DogParameters, as_joint_angles, slerp_quaternion_xyzw
from stack.errors import InvalidInputError

__all__ = [
    "NOMINAL_TICK_S",
    "BODY_CONTROLLER_KINDS",
    "BodyControllerConfig",
    "BodyController",
    "NullBodyController",
    "BodyControllerI",
    "BodyControllerII",
    "make_body_controller",
    "slerp_quaternion_xyzw",
    "interpolate_poses",
    "check_pose",
    "check_dt",
    "check_stance_mask",
    "tick_gain",
]

NOMINAL_TICK_S = 1.0 / COMMAND_RATE_HZ  # [s] the 100 Hz control tick the gains are given for
BODY_CONTROLLER_KINDS: tuple[str, ...] = ("none", "I", "II")


# --------------------------------------------------------------------------- helpers
def check_pose(value: Any, name: str) -> BodyPose:
    if not isinstance(value, BodyPose):
        raise InvalidInputError(name, "must be a BodyPose", type(value).__name__)
    return value


def check_dt(dt_s: Any) -> float:
    if isinstance(dt_s, bool) or not isinstance(dt_s, (int, float, np.floating)) or not math.isfinite(dt_s) or dt_s <= 0:
        raise InvalidInputError("dt_s", "must be a positive finite number [s]", dt_s)
    return float(dt_s)


def check_stance_mask(value: Any, name: str = "stance_mask") -> np.ndarray:
    s = np.asarray(value)
    if s.shape != (4,) or s.dtype.kind not in "bi":
        raise InvalidInputError(name, "must be 4 booleans (FL, FR, HL, HR)", s.tolist() if s.size <= 8 else s.shape)
    return s.astype(bool)


def check_points(value: Any, name: str, shape: tuple[int, ...]) -> np.ndarray:
    a = np.asarray(value, dtype=np.float64)
    if a.shape != shape or not np.isfinite(a).all():
        raise InvalidInputError(name, f"must be finite with shape {shape} [m]", a.shape)
    return a


def tick_gain(gain: float, dt_s: float) -> float:
    """A per-100-Hz-tick gain for an update of ``dt_s`` seconds: ``min(1, gain dt / 10 ms)``."""
    return min(1.0, gain * dt_s / NOMINAL_TICK_S)


def _check_number(value: Any, name: str, *, low: float, high: float = math.inf, low_open: bool = False) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise InvalidInputError(name, "must be a finite number", value)
    if value < low or (low_open and value == low) or value > high:
        bound = f"{'>' if low_open else '>='} {low}" + ("" if high == math.inf else f" and <= {high}")
        raise InvalidInputError(name, f"must be {bound}", value)


def _rotation_from_unit_quaternion(q: np.ndarray) -> np.ndarray:
    x, y, z, w = (float(v) for v in q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def interpolate_poses(start: BodyPose, end: BodyPose, weight: float) -> BodyPose:
    """``weight * end + (1 - weight) * start`` for poses: position lerp, rotation slerp
    (appendix C's ``POSE_d' = k POSE_d + (1 - k) POSE``; appendix E's touch-down blend)."""
    w = float(weight)
    p = start.position_in_world + w * (end.position_in_world - start.position_in_world)
    return BodyPose(position_in_world=p, quaternion_xyzw=slerp_quaternion_xyzw(start.quaternion_xyzw, end.quaternion_xyzw, w))


# --------------------------------------------------------------------------- config
@dataclass(frozen=True, kw_only=True)
class BodyControllerConfig:
    """Settings of the body controller (appendices B, C; defaults in ``docs/walk_controllers.md``).

    Attributes:
        kind: ``"none"`` (integrators stay zero), ``"I"`` (appendix B) or ``"II"`` (appendix C);
            ``"II"``, the thesis' fix for controller I's internal forces.
        gain: ``k`` per 100 Hz tick, in (0, 1]; 0.02 (time constant ~0.5 s: conservative, the
            thesis found undamped body integrators hard to keep stable, appendix D).
        flight_decay_time_s: time constant of the exponential decay of a flight foot's
            integrator [s]; 0.1 (e^-5 ~ 0.7 % is left after 0.5 s, a short flight phase).
        max_offset_m: each integrator's length is clipped to this [m]; 0.04 (slips of a few cm).
    """

    kind: str = "II"
    gain: float = 0.02
    flight_decay_time_s: float = 0.1
    max_offset_m: float = 0.04

    def __post_init__(self) -> None:
        if self.kind not in BODY_CONTROLLER_KINDS:
            raise InvalidInputError("config.kind", "must be 'none', 'I' or 'II'", self.kind)
        _check_number(self.gain, "config.gain", low=0.0, high=1.0, low_open=True)
        _check_number(self.flight_decay_time_s, "config.flight_decay_time_s", low=0.0, low_open=True)
        _check_number(self.max_offset_m, "config.max_offset_m", low=0.0, low_open=True)


# --------------------------------------------------------------------------- controllers
def _update_arguments(desired_body: Any, measured_body: Any, measured_joint_angles_rad: Any, stance_mask: Any,
                      dt_s: Any) -> tuple[BodyPose, BodyPose, np.ndarray, np.ndarray, float]:
    """The checked arguments of :meth:`BodyController.update` (one-line errors naming the field)."""
    desired = check_pose(desired_body, "desired_body")
    measured = check_pose(measured_body, "measured_body")
    q = as_joint_angles(measured_joint_angles_rad, "measured_joint_angles_rad")
    if q.shape != (NUM_JOINTS,):
        raise InvalidInputError("measured_joint_angles_rad", f"must have shape ({NUM_JOINTS},)", q.shape)
    return desired, measured, q, check_stance_mask(stance_mask), check_dt(dt_s)


class BodyController(abc.ABC):
    """Per-foot integrators ``I_f`` (body frame) that correct the body pose (appendices B, C)."""

    kind: str = ""

    def __init__(self, config: BodyControllerConfig, params: DogParameters = PARAMETERS) -> None:
        self.config = config
        self.params = params
        self._offsets = np.zeros((4, 3))

    def reset(self) -> None:
        """Zero every integrator."""
        self._offsets[:] = 0.0

    def shift(self, delta_in_body: Any) -> None:
        """``I_f += delta_f`` (``(4, 3)`` [m], body frame), clipped like an update: the executor
        rebases the integrators when a new step re-anchors the foot targets at the measured feet,
        so that the corrected targets ``x_f + I_f`` (and the joint command) stay continuous."""
        d = check_points(delta_in_body, "delta_in_body", (4, 3))
        if self.kind == "none":
            return
        self._offsets += d
        norms = np.linalg.norm(self._offsets, axis=1)
        too_long = norms > self.config.max_offset_m
        self._offsets[too_long] *= (self.config.max_offset_m / norms[too_long])[:, None]

    @property
    def offsets_in_body(self) -> np.ndarray:
        """``(4, 3)`` the integrators ``I_f`` [m], body frame, legs FL, FR, HL, HR (a copy)."""
        return self._offsets.copy()

    def apply(self, desired_feet_in_body: Any) -> np.ndarray:
        """``x'_f = x_f + I_f``: the corrected body-relative foot targets ``(4, 3)`` [m]."""
        x = check_points(desired_feet_in_body, "desired_feet_in_body", (4, 3))
        return x + self._offsets

    def update(self, *, desired_body: BodyPose, measured_body: BodyPose, measured_joint_angles_rad: Any,
               stance_mask: Any, dt_s: float = NOMINAL_TICK_S) -> None:
        """One control tick: integrate the stance feet's errors, decay the flight feet's integrators.

        Args:
            desired_body: the body pose the step execution wants now (``POSE_d``).
            measured_body: the body pose motion capture reports (``POSE``).
            measured_joint_angles_rad: ``(12,)`` measured joint angles (``x_f = FK_f(j_f)``).
            stance_mask: ``(4,)`` True for feet on the ground.
            dt_s: the tick length [s] (gains are per 10 ms tick, scaled by ``dt_s / 0.01``).
        """
        desired, measured, q, stance, dt = _update_arguments(desired_body, measured_body, measured_joint_angles_rad,
                                                             stance_mask, dt_s)
        x_f = foot_positions_in_body(q, self.params)  # (4, 3) body frame
        X_f = measured.to_world(x_f)
        increments = self._increments(desired, measured, x_f, X_f, tick_gain(self.config.gain, dt))
        self._offsets[stance] += increments[stance]
        self._offsets[~stance] *= math.exp(-dt / self.config.flight_decay_time_s)
        norms = np.linalg.norm(self._offsets, axis=1)
        too_long = norms > self.config.max_offset_m
        self._offsets[too_long] *= (self.config.max_offset_m / norms[too_long])[:, None]

    @abc.abstractmethod
    def _increments(self, desired: BodyPose, measured: BodyPose, x_f: np.ndarray, X_f: np.ndarray, k: float) -> np.ndarray:
        """``(4, 3)`` integrator increments for stance feet."""


class NullBodyController(BodyController):
    """``kind="none"``: the integrators stay zero (inputs are still checked)."""

    kind = "none"

    def __init__(self, config: BodyControllerConfig | None = None, params: DogParameters = PARAMETERS) -> None:
        super().__init__(config if config is not None else BodyControllerConfig(kind="none"), params)

    def _increments(self, desired, measured, x_f, X_f, k):
        return np.zeros((4, 3))


class BodyControllerI(BodyController):
    """Appendix B: ``I_f += k (POSE_d^-1(X_f) - x_f)`` for stance feet (gain on the foot vectors)."""

    kind = "I"

    def __init__(self, *, gain: float = BodyControllerConfig.gain,
                 flight_decay_time_s: float = BodyControllerConfig.flight_decay_time_s,
                 max_offset_m: float = BodyControllerConfig.max_offset_m, params: DogParameters = PARAMETERS) -> None:
        super().__init__(BodyControllerConfig(kind="I", gain=gain, flight_decay_time_s=flight_decay_time_s,
                                              max_offset_m=max_offset_m), params)

    def _increments(self, desired, measured, x_f, X_f, k):
        return k * (desired.to_body(X_f) - x_f)


class BodyControllerII(BodyController):
    """Appendix C: ``POSE_d' = k POSE_d + (1-k) POSE``, ``I_f += POSE_d'^-1(X_f) - x_f`` (gain on the pose)."""

    kind = "II"

    def __init__(self, *, gain: float = BodyControllerConfig.gain,
                 flight_decay_time_s: float = BodyControllerConfig.flight_decay_time_s,
                 max_offset_m: float = BodyControllerConfig.max_offset_m, params: DogParameters = PARAMETERS) -> None:
        super().__init__(BodyControllerConfig(kind="II", gain=gain, flight_decay_time_s=flight_decay_time_s,
                                              max_offset_m=max_offset_m), params)

    def update(self, *, desired_body: BodyPose, measured_body: BodyPose, measured_joint_angles_rad: Any,
               stance_mask: Any, dt_s: float = NOMINAL_TICK_S) -> None:
        """:meth:`BodyController.update` (same arguments) in one compiled call
        (:func:`_update_ii_kernel`: the same algorithm in scalar arithmetic, rounded in numpy's
        order; tests: bit for bit against :meth:`_update_numpy`)."""
        desired, measured, q, stance, dt = _update_arguments(desired_body, measured_body, measured_joint_angles_rad,
                                                             stance_mask, dt_s)
        _update_ii_kernel(_fk_constant_array(self.params), np.ascontiguousarray(q, dtype=np.float64),
                          measured.position_in_world, measured.rotation, measured.quaternion_xyzw,
                          desired.position_in_world, desired.quaternion_xyzw, tick_gain(self.config.gain, dt), stance,
                          math.exp(-dt / self.config.flight_decay_time_s), float(self.config.max_offset_m), self._offsets)

    def _update_numpy(self, **kwargs: Any) -> None:
        """:meth:`BodyController.update` in numpy (the reference of the compiled update)."""
        BodyController.update(self, **kwargs)

    def _increments(self, desired, measured, x_f, X_f, k):
        # POSE_d' = k POSE_d + (1 - k) POSE (lerp, slerp), as interpolate_poses, without building a BodyPose
        p = measured.position_in_world + k * (desired.position_in_world - measured.position_in_world)
        R = _rotation_from_unit_quaternion(slerp_quaternion_xyzw(measured.quaternion_xyzw, desired.quaternion_xyzw, k))
        return (X_f - p) @ R - x_f


@nb.njit(cache=True)
def _update_ii_kernel(C, q, mp, mR, mq, dp, dq, k, stance, decay, max_offset, offsets):  # pragma: no cover - compiled
    """Appendix C's update in scalar arithmetic, rounded in numpy's order (:mod:`stack._blas_order`):
    ``x_f = FK(q)``, ``X_f = POSE(x_f)``, ``POSE_d' = k POSE_d + (1 - k) POSE`` (lerp, and
    :func:`slerp_quaternion_xyzw`), ``I_f += POSE_d'^-1(X_f) - x_f`` for stance feet, flight feet's
    ``I_f *= decay``, each clipped to ``max_offset`` [m]. ``offsets (4, 3)`` is updated in place."""
    x = np.empty((4, 3))
    _fk_feet_kernel(C, q, x)
    # slerp(measured, desired, k) along the shorter arc, normalised
    na = math.sqrt(dot4(mq[0], mq[1], mq[2], mq[3], mq[0], mq[1], mq[2], mq[3]))
    nb_ = math.sqrt(dot4(dq[0], dq[1], dq[2], dq[3], dq[0], dq[1], dq[2], dq[3]))
    a = np.empty(4)
    b = np.empty(4)
    for i in range(4):
        a[i] = mq[i] / na
        b[i] = dq[i] / nb_
    dot = dot4(a[0], a[1], a[2], a[3], b[0], b[1], b[2], b[3])
    if dot < 0.0:
        for i in range(4):
            b[i] = -b[i]
        dot = -dot
    s = np.empty(4)
    if dot > 1.0 - 1e-12:
        for i in range(4):
            s[i] = a[i] + k * (b[i] - a[i])
    else:
        theta = math.acos(min(1.0, dot))
        st = math.sin(theta)
        wa, wb = math.sin((1.0 - k) * theta) / st, math.sin(k * theta) / st
        for i in range(4):
            s[i] = wa * a[i] + wb * b[i]
    n = math.sqrt(dot4(s[0], s[1], s[2], s[3], s[0], s[1], s[2], s[3]))
    qx, qy, qz, qw = s[0] / n, s[1] / n, s[2] / n, s[3] / n
    R = np.empty((3, 3))
    R[0, 0], R[0, 1], R[0, 2] = 1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qz * qw), 2 * (qx * qz + qy * qw)
    R[1, 0], R[1, 1], R[1, 2] = 2 * (qx * qy + qz * qw), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qx * qw)
    R[2, 0], R[2, 1], R[2, 2] = 2 * (qx * qz - qy * qw), 2 * (qy * qz + qx * qw), 1 - 2 * (qx * qx + qy * qy)
    p = np.empty(3)
    for j in range(3):
        p[j] = mp[j] + k * (dp[j] - mp[j])
    X = np.empty(3)
    for i in range(4):
        if stance[i]:
            for j in range(3):
                X[j] = (dot3(x[i, 0], x[i, 1], x[i, 2], mR[j, 0], mR[j, 1], mR[j, 2]) + mp[j]) - p[j]
            for j in range(3):
                offsets[i, j] += dot3(X[0], X[1], X[2], R[0, j], R[1, j], R[2, j]) - x[i, j]
        else:
            for j in range(3):
                offsets[i, j] *= decay
    for i in range(4):
        n = math.sqrt((offsets[i, 0] * offsets[i, 0] + offsets[i, 1] * offsets[i, 1]) + offsets[i, 2] * offsets[i, 2])
        if n > max_offset:
            f = max_offset / n
            for j in range(3):
                offsets[i, j] *= f


def make_body_controller(kind: str | BodyControllerConfig = "II", *, gain: float | None = None,
                         flight_decay_time_s: float | None = None, max_offset_m: float | None = None,
                         params: DogParameters = PARAMETERS) -> BodyController:
    """The body controller of a kind (``"none"``, ``"I"``, ``"II"``) or of a config; keyword
    arguments override the config's (default) gain, decay time and clip."""
    config = kind if isinstance(kind, BodyControllerConfig) else BodyControllerConfig(kind=kind)
    overrides = {k: v for k, v in (("gain", gain), ("flight_decay_time_s", flight_decay_time_s),
                                   ("max_offset_m", max_offset_m)) if v is not None}
    if overrides:
        config = dataclasses.replace(config, **overrides)
    if config.kind == "none":
        return NullBodyController(config, params)
    cls = BodyControllerI if config.kind == "I" else BodyControllerII
    return cls(gain=config.gain, flight_decay_time_s=config.flight_decay_time_s, max_offset_m=config.max_offset_m, params=params)
