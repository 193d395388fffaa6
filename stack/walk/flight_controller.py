"""The global flight-foot controller: an integrator that keeps the flight foot on its desired
trajectory in world coordinates even when the body is off its desired pose (thesis §3.4.1,
appendix D).

The flight foot's body-relative target comes from the desired body pose and the desired world
position of the foot, ``x = POSE_d^-1(X_d)``; the controller adds its integrator, ``x' = x + I``,
before the inverse kinematics (:meth:`FlightFootController.foot_target_in_body`). The update
re-expresses the desired world position in the *measured* body frame, ``x_new = POSE^-1(X_d)``:
servoing to ``x'`` puts the foot ``e = x' - x_new`` (body axes) away from where it should be, and
``I' = I - k e``.

**The z rule against wind-up.** A target a millimetre or two underground cannot be reached: the
foot stops on the ground and lifts the body, so ``x_new`` drops and the plain update lowers the
foot further, lifting the body more -- the integrator winds up and tilts the body (appendix D).
The thesis: "rotating the error e into global coordinates and examining its z-component. If the
z-component is smaller than zero (thereby causing the foot to lower its height), we set the
z-component to zero, unless it would decrease the size of the integrator to keep the
z-component." How we read it (``docs/walk_controllers.md``):

* the sign: with ``I' = I - k e`` it is the *update* ``delta = -k R e`` (``R`` the measured
  body-to-world rotation) whose negative world z lowers the foot; the thesis' "error" is the
  correction. So the rule acts on ``delta_z < 0``, i.e. on ``(R e)_z > 0``;
* "unless it would decrease the size of the integrator to keep the z-component": the lowering
  part is kept only if the integrator *with* it is shorter than *without* it. Both candidates
  differ only in their world z, so this is ``|I_wz + delta_z| < |I_wz|`` with ``I_w = R I``:
  lowering is allowed exactly while it unwinds a raised integrator;
* the other components (and raising updates) always integrate.

Gains are per 100 Hz tick (scaled by ``dt_s / 0.01``). Reset at the start of every step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numba as nb
import numpy as np

from stack._blas_order import dot3, gemv3
from stack.dog.model import BodyPose
from stack.errors import InvalidInputError
from stack.walk.body_controller import NOMINAL_TICK_S, check_dt, check_points, check_pose, tick_gain

__all__ = ["FlightFootConfig", "FlightFootController"]


@dataclass(frozen=True, kw_only=True)
class FlightFootConfig:
    """Settings of the global flight-foot controller (appendix D).

    Attributes:
        gain: ``k`` per 100 Hz tick, in (0, 1]; 0.05 (time constant ~0.2 s: it removes a steady
            body offset within a typical 0.5-1 s flight, and averages the motion-capture noise
            that the moment arm of the leg magnifies, the reason the thesis integrates).
        max_offset_m: the integrator's length is clipped to this [m]; 0.04.
        z_rule: apply the anti-wind-up rule (module docstring); True.
    """

    gain: float = 0.05
    max_offset_m: float = 0.04
    z_rule: bool = True

    def __post_init__(self) -> None:
        g = self.gain
        if isinstance(g, bool) or not isinstance(g, (int, float)) or not math.isfinite(g) or not 0.0 < g <= 1.0:
            raise InvalidInputError("config.gain", "must be a number in (0, 1]", g)
        m = self.max_offset_m
        if isinstance(m, bool) or not isinstance(m, (int, float)) or not math.isfinite(m) or m <= 0.0:
            raise InvalidInputError("config.max_offset_m", "must be a positive number [m]", m)
        if not isinstance(self.z_rule, bool):
            raise InvalidInputError("config.z_rule", "must be True or False", self.z_rule)


class FlightFootController:
    """Appendix D's integrator ``I`` (body frame) for the flight foot. Keyword arguments as in
    :class:`FlightFootConfig`.

    Attributes:
        last_error_in_world_m: ``(3,)`` ``R e`` of the last update [m].
        last_z_suppressed: whether the last update's lowering z part was dropped by the z rule.
    """

    def __init__(self, *, gain: float = FlightFootConfig.gain, max_offset_m: float = FlightFootConfig.max_offset_m,
                 z_rule: bool = FlightFootConfig.z_rule) -> None:
        self.config = FlightFootConfig(gain=gain, max_offset_m=max_offset_m, z_rule=z_rule)
        self._offset = np.zeros(3)
        self.last_error_in_world_m = np.zeros(3)
        self.last_z_suppressed = False

    @classmethod
    def from_config(cls, config: FlightFootConfig) -> "FlightFootController":
        return cls(gain=config.gain, max_offset_m=config.max_offset_m, z_rule=config.z_rule)

    def reset(self) -> None:
        """Zero the integrator (at the start of every step)."""
        self._offset[:] = 0.0
        self.last_error_in_world_m = np.zeros(3)
        self.last_z_suppressed = False

    @property
    def offset_in_body(self) -> np.ndarray:
        """``(3,)`` the integrator ``I`` [m], body frame (a copy)."""
        return self._offset.copy()

    def apply(self, foot_in_body: Any) -> np.ndarray:
        """``x' = x + I`` for a body-relative flight-foot target ``x (3,)`` [m]."""
        return check_points(foot_in_body, "foot_in_body", (3,)) + self._offset

    def foot_target_in_body(self, desired_body: BodyPose, desired_foot_in_world: Any) -> np.ndarray:
        """``x' = POSE_d^-1(X_d) + I`` [m]: the flight foot's corrected body-relative target."""
        body = check_pose(desired_body, "desired_body")
        return body.to_body(check_points(desired_foot_in_world, "desired_foot_in_world", (3,))) + self._offset

    def update(self, *, desired_body: BodyPose, measured_body: BodyPose, desired_foot_in_world: Any,
               dt_s: float = NOMINAL_TICK_S, commanded_foot_in_body: Any = None) -> None:
        """One control tick (appendix D).

        Args:
            desired_body: ``POSE_d``.
            measured_body: ``POSE`` (motion capture).
            desired_foot_in_world: ``X_d (3,)``, the flight foot's desired world position now [m].
            dt_s: tick length [s].
            commanded_foot_in_body: ``x'``, the body-relative position the foot was actually servoed
                to this tick, integrator included (default ``POSE_d^-1(X_d) + I``). Pass it when the
                command also held other terms (a body-controller offset, appendix E's touch-down
                blend), so that ``e`` is the error of what was commanded.
        """
        desired = check_pose(desired_body, "desired_body")
        measured = check_pose(measured_body, "measured_body")
        X_d = check_points(desired_foot_in_world, "desired_foot_in_world", (3,))
        dt = check_dt(dt_s)
        if commanded_foot_in_body is None:
            x_prime = desired.to_body(X_d) + self._offset
        else:
            x_prime = check_points(commanded_foot_in_body, "commanded_foot_in_body", (3,))
        e_world = np.empty(3)
        suppressed = _update_kernel(x_prime, X_d, measured.position_in_world, measured.rotation, -tick_gain(self.config.gain, dt),
                                    self.config.z_rule, float(self.config.max_offset_m), self._offset, e_world)
        self.last_error_in_world_m = e_world
        self.last_z_suppressed = bool(suppressed)

    def _update_numpy(self, *, desired_body: BodyPose, measured_body: BodyPose, desired_foot_in_world: Any,
                      dt_s: float = NOMINAL_TICK_S, commanded_foot_in_body: Any = None) -> None:
        """:meth:`update` in numpy (the reference of its compiled update)."""
        desired = check_pose(desired_body, "desired_body")
        measured = check_pose(measured_body, "measured_body")
        X_d = check_points(desired_foot_in_world, "desired_foot_in_world", (3,))
        dt = check_dt(dt_s)
        if commanded_foot_in_body is None:
            x_prime = desired.to_body(X_d) + self._offset
        else:
            x_prime = check_points(commanded_foot_in_body, "commanded_foot_in_body", (3,))
        x_new = measured.to_body(X_d)
        e = x_prime - x_new
        R = measured.rotation
        e_world = R @ e
        delta_world = -tick_gain(self.config.gain, dt) * e_world
        suppressed = False
        if self.config.z_rule and delta_world[2] < 0.0:
            i_world_z = float(R[2] @ self._offset)
            if not abs(i_world_z + delta_world[2]) < abs(i_world_z):
                delta_world[2] = 0.0
                suppressed = True
        self._offset += R.T @ delta_world
        n = float(np.linalg.norm(self._offset))
        if n > self.config.max_offset_m:
            self._offset *= self.config.max_offset_m / n
        self.last_error_in_world_m = e_world
        self.last_z_suppressed = suppressed


@nb.njit(cache=True)
def _update_kernel(x_prime, X_d, mp, R, step_gain, z_rule, max_offset, offset, e_world):  # pragma: no cover - compiled
    """Appendix D's update (:meth:`FlightFootController.update`) in scalar arithmetic rounded in
    numpy's order (:mod:`stack._blas_order`): ``e = x' - POSE^-1(X_d)``, ``delta = step_gain R e``
    (``step_gain = -k``), the z rule, ``I += R^T delta`` clipped to ``max_offset``. Updates
    ``offset`` in place, fills ``e_world = R e``; returns whether the z rule dropped ``delta_z``."""
    dx, dy, dz = X_d[0] - mp[0], X_d[1] - mp[1], X_d[2] - mp[2]
    e = np.empty(3)
    for j in range(3):
        e[j] = x_prime[j] - dot3(dx, dy, dz, R[0, j], R[1, j], R[2, j])
    for i in range(3):
        e_world[i] = gemv3(R[i, 0], R[i, 1], R[i, 2], e[0], e[1], e[2])
    d0, d1, d2 = step_gain * e_world[0], step_gain * e_world[1], step_gain * e_world[2]
    suppressed = False
    if z_rule and d2 < 0.0:
        iz = dot3(R[2, 0], R[2, 1], R[2, 2], offset[0], offset[1], offset[2])
        if not abs(iz + d2) < abs(iz):
            d2 = 0.0
            suppressed = True
    u = np.empty(3)
    for i in range(3):
        u[i] = dot3(R[0, i], R[1, i], R[2, i], d0, d1, d2)
    for i in range(3):
        offset[i] += u[i]
    n = math.sqrt(dot3(offset[0], offset[1], offset[2], offset[0], offset[1], offset[2]))
    if n > max_offset:
        f = max_offset / n
        for i in range(3):
            offset[i] *= f
    return suppressed
