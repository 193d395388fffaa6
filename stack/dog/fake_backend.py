"""A tiny kinematic stand-in for the quadruped, for unit tests of controllers (no simulator).

:class:`FakeQuadrupedBackend` keeps the :class:`~stack.dog.backend.QuadrupedBackend` contract
(100 Hz steps of 5 PD ticks, states, latched falls) with no physics:

* **joints** track the commanded angles with a first-order lag (time constant
  ``time_constant_s``, updated every PD tick, clipped to the joint limits); rates are the
  per-tick differences; the reported torques are the PD law (:func:`~stack.dog.backend.pd_torques`)
  evaluated on that state, clipped at the torque limits — what the PD *would* apply;
* **body**: ``"fixed"`` stays at the reset pose; ``"feet"`` follows the feet on flat ground at
  ``ground_height_m``: a foot that reaches the ground is pinned there (a stance foot), and the
  body translates so that the pinned feet stay where they are (the mean over stance feet of
  ``pin - R foot_in_body``); a pinned foot that the leg pulls up by more than
  ``contact_tolerance_m`` leaves the ground. The orientation never changes (no tipping);
* **contacts** are the pinned feet (``"feet"``) or the feet within ``contact_tolerance_m`` of the
  ground (``"fixed"``); **falls**: the fall rule's tilt half on the reset orientation, and the
  body box below the ground.

Optional Gaussian joint-angle noise comes from a numpy Generator seeded from ``seed``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from stack.dog.backend import (
    COMMAND_PERIOD_S,
    FALL_BODY_CONTACT,
    FALL_TILT,
    FALL_TILT_RAD,
    PD_PERIOD_S,
    JointCommand,
    QuadrupedBackend,
    QuadrupedState,
    pd_torques,
    tilt_exceeded,
)
from stack.dog.kinematics import foot_positions_in_body, standing_body_height_m
from stack.dog.model import NUM_JOINTS, PARAMETERS, BodyPose, DogParameters, as_joint_angles
from stack.errors import InvalidInputError, PlantError

__all__ = ["FakeBackendConfig", "FakeQuadrupedBackend"]


@dataclass(frozen=True, kw_only=True)
class FakeBackendConfig:
    """Settings of :class:`FakeQuadrupedBackend`.

    Attributes:
        seed: seeds the joint-angle noise Generator; 0.
        time_constant_s: first-order lag of every joint towards its commanded angle [s]; 0.02.
        body_mode: ``"fixed"`` (the body stays at the reset pose) or ``"feet"`` (it follows the
            stance feet on flat ground); ``"fixed"``.
        ground_height_m: flat ground height [m]; 0.
        contact_tolerance_m: a foot-sphere centre within this of one radius above the ground is in
            contact [m]; 0.001.
        joint_angle_noise_std_rad: Gaussian noise on the reported joint angles [rad]; 0.
        stop_on_fall: ``step`` after a fall raises :class:`~stack.errors.PlantError`; True.
        fall_tilt_rad: the fall rule's roll / pitch limit; 45 deg.
    """

    seed: int | None = 0
    time_constant_s: float = 0.02
    body_mode: str = "fixed"
    ground_height_m: float = 0.0
    contact_tolerance_m: float = 0.001
    joint_angle_noise_std_rad: float = 0.0
    stop_on_fall: bool = True
    fall_tilt_rad: float = FALL_TILT_RAD

    def __post_init__(self) -> None:
        if self.body_mode not in ("fixed", "feet"):
            raise InvalidInputError("config.body_mode", "must be 'fixed' or 'feet'", self.body_mode)
        if self.seed is not None and (isinstance(self.seed, bool) or not isinstance(self.seed, int)):
            raise InvalidInputError("config.seed", "must be an integer or None", self.seed)
        if not isinstance(self.stop_on_fall, bool):
            raise InvalidInputError("config.stop_on_fall", "must be True or False", self.stop_on_fall)
        for name in ("time_constant_s", "ground_height_m", "contact_tolerance_m", "joint_angle_noise_std_rad", "fall_tilt_rad"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise InvalidInputError(f"config.{name}", "must be a finite number", value)
        for name in ("time_constant_s", "fall_tilt_rad"):
            if getattr(self, name) <= 0:
                raise InvalidInputError(f"config.{name}", "must be positive", getattr(self, name))
        for name in ("contact_tolerance_m", "joint_angle_noise_std_rad"):
            if getattr(self, name) < 0:
                raise InvalidInputError(f"config.{name}", "must be >= 0", getattr(self, name))


class FakeQuadrupedBackend(QuadrupedBackend):
    """Kinematic fake of the robot (see the module docstring). Starts standing on the ground."""

    def __init__(self, config: FakeBackendConfig | None = None, params: DogParameters = PARAMETERS) -> None:
        self.config = config if config is not None else FakeBackendConfig()
        self.params = params
        self.command_period_s = COMMAND_PERIOD_S
        self.pd_period_s = PD_PERIOD_S
        self._ticks = int(round(COMMAND_PERIOD_S / PD_PERIOD_S))
        self._alpha = 1.0 - math.exp(-PD_PERIOD_S / self.config.time_constant_s)
        self._lo, self._hi = params.lower_limits(), params.upper_limits()
        self._rng = np.random.default_rng(np.random.SeedSequence(self.config.seed))
        self._closed = False
        self.reset()

    # ------------------------------------------------------------------ interface
    def reset(self, *, body: BodyPose | None = None, joint_angles_rad: Any = None, seed: int | None = None) -> QuadrupedState:
        """At rest at ``body`` (default: level, standing height above the ground, at the origin)
        with ``joint_angles_rad`` (default: the standing pose)."""
        self._check_open()
        if seed is not None:
            self._rng = np.random.default_rng(np.random.SeedSequence(seed))
        if body is None:
            body = BodyPose(position_in_world=np.array([0.0, 0.0, self.config.ground_height_m + standing_body_height_m(self.params)]),
                            quaternion_xyzw=np.array([0.0, 0.0, 0.0, 1.0]))
        if not isinstance(body, BodyPose):
            raise InvalidInputError("body", "must be a BodyPose", type(body).__name__)
        q = self.params.standing_joint_angles() if joint_angles_rad is None else as_joint_angles(joint_angles_rad, "joint_angles_rad")
        if q.shape != (NUM_JOINTS,):
            raise InvalidInputError("joint_angles_rad", f"must have shape ({NUM_JOINTS},)", q.shape)
        self._q = np.clip(q, self._lo, self._hi)
        self._dq = np.zeros(NUM_JOINTS)
        self._tau = np.zeros(NUM_JOINTS)
        self._rotation = body.rotation.copy()
        self._quaternion = body.quaternion_xyzw.copy()
        self._position = body.position_in_world.copy()
        self._velocity = np.zeros(3)
        self._pins: list[np.ndarray | None] = [None] * 4
        self._ticks_done = 0
        self._fallen = False
        self._fall_reason = ""
        self._update_contacts_and_body()
        self._check_fall()
        self._state = self._measure()
        return self._state

    def state(self) -> QuadrupedState:
        self._check_open()
        return self._state

    def step(self, command: JointCommand) -> QuadrupedState:
        self._check_open()
        if not isinstance(command, JointCommand):
            raise InvalidInputError("command", "must be a JointCommand", type(command).__name__)
        if self._fallen and self.config.stop_on_fall:
            raise PlantError(f"the robot has fallen ({self._fall_reason}); reset() first")
        q_des, qd_des, kp, kd, tau_ff = command.resolved(self.params)
        limits = self.params.torque_limits()
        target = np.clip(q_des, self._lo, self._hi)
        start = self._position.copy()
        for _ in range(self._ticks):
            self._tau = pd_torques(self._q, self._dq, q_des, qd_des, kp, kd, tau_ff, limits)
            q_new = self._q + self._alpha * (target - self._q)
            self._dq = (q_new - self._q) / self.pd_period_s
            self._q = q_new
            self._ticks_done += 1
            self._update_contacts_and_body()
            self._check_fall()
            if self._fallen and self.config.stop_on_fall:
                break
        self._velocity = (self._position - start) / self.command_period_s
        self._state = self._measure()
        return self._state

    def close(self) -> None:
        self._closed = True

    # ------------------------------------------------------------------ internals
    def _check_open(self) -> None:
        if self._closed:
            raise PlantError("the backend is closed")

    def _feet_in_world(self) -> np.ndarray:
        return self._position + foot_positions_in_body(self._q, self.params) @ self._rotation.T

    def _update_contacts_and_body(self) -> None:
        cfg = self.config
        radius = self.params.foot_radius_m
        ground = cfg.ground_height_m + radius
        feet_body = foot_positions_in_body(self._q, self.params) @ self._rotation.T  # world-axis offsets
        if cfg.body_mode == "feet":
            for _ in range(2):  # pins -> body -> release lifted / pin landed feet -> body again
                pinned = [i for i in range(4) if self._pins[i] is not None]
                if pinned:
                    self._position = np.mean([self._pins[i] - feet_body[i] for i in pinned], axis=0)
                feet = self._position + feet_body
                for i in range(4):
                    pin = self._pins[i]
                    if pin is not None and feet[i, 2] > pin[2] + cfg.contact_tolerance_m:
                        self._pins[i] = None
                    elif pin is None and feet[i, 2] <= ground + cfg.contact_tolerance_m:
                        self._pins[i] = np.array([feet[i, 0], feet[i, 1], ground])
            self._contacts = np.array([pin is not None for pin in self._pins])
        else:
            feet = self._position + feet_body
            self._contacts = feet[:, 2] <= ground + cfg.contact_tolerance_m

    def _check_fall(self) -> None:
        if self._fallen:
            return
        if tilt_exceeded(self._rotation, self.config.fall_tilt_rad):
            self._fallen, self._fall_reason = True, FALL_TILT
            return
        half = 0.5 * np.asarray(self.params.body_size_m)
        lowest = self._position[2] - float(np.abs(self._rotation[2]) @ half)
        if lowest <= self.config.ground_height_m:
            self._fallen, self._fall_reason = True, FALL_BODY_CONTACT

    def _measure(self) -> QuadrupedState:
        time_s = self._ticks_done * self.pd_period_s
        common = dict(time_s=time_s, body_position_in_world_m=self._position.copy(), body_quaternion_xyzw=self._quaternion.copy(),
                      body_velocity_in_world_m_s=self._velocity.copy(), body_angular_velocity_in_world_rad_s=np.zeros(3),
                      joint_rates_rad_s=self._dq.copy(), joint_torques_nm=self._tau.copy(),
                      foot_contacts=self._contacts.copy(), fallen=self._fallen, fall_reason=self._fall_reason)
        truth = QuadrupedState(joint_angles_rad=self._q.copy(), **common)
        q = self._q
        if self.config.joint_angle_noise_std_rad > 0:
            q = q + self._rng.normal(0.0, self.config.joint_angle_noise_std_rad, NUM_JOINTS)
        return QuadrupedState(joint_angles_rad=q.copy(), truth=truth, **common)
