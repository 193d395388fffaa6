"""The quadruped backend interface: what controllers and planners talk to (thesis §1.2.2).

LittleDog is commanded with desired joint angles at 100 Hz; an on-board PD loop turns them into
motor torques at 500 Hz; a Vicon motion-capture system localises the body with millimetre
accuracy (thesis §1.2.2). :class:`QuadrupedBackend` is exactly that boundary:

* :meth:`QuadrupedBackend.step` sends one :class:`JointCommand` (desired joint angles, optional
  desired rates, gains and feed-forward torques) and holds it for one command period (10 ms), in
  which the backend's PD runs 5 times;
* :meth:`QuadrupedBackend.state` returns a :class:`QuadrupedState`: time, the body pose and twist
  as motion capture gives them, joint angles and rates, the torques of the last PD tick, foot
  contacts where the backend knows them, and whether the robot has fallen.

Implementations: :class:`stack.dog.pybullet_backend.PyBulletQuadrupedBackend` (the simulated
robot on a terrain), :class:`stack.dog.fake_backend.FakeQuadrupedBackend` (kinematic, for unit
tests of controllers) and a real robot (subclass :class:`QuadrupedBackend`; ``docs/dog_backend.md``
shows the plug point). Everything here is plain numpy and dataclasses; no simulator is imported.

The PD law every backend implements (per joint, torques [N m], angles [rad], rates [rad/s])::

    tau = clip(kp * (q_des - q) + kd * (qd_des - qd) + tau_ff, -tau_max, tau_max)

with :func:`pd_torques` as the reference implementation, ``tau_max`` the robot's torque limits
(:meth:`stack.dog.model.DogParameters.torque_limits`).

The fall rule (:func:`tilt_exceeded`, ``docs/dog_backend.md``): the robot has fallen once its body
(the collision box) touches the terrain, or its roll or pitch leaves +-45 deg. It is latched until
the next :meth:`QuadrupedBackend.reset`.
"""

from __future__ import annotations

import abc
import math
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from stack.dog.model import (
    COMMAND_RATE_HZ,
    LEG_NAMES,
    NUM_JOINTS,
    PARAMETERS,
    PD_RATE_HZ,
    BodyPose,
    DogParameters,
    Posture,
)
from stack.errors import InvalidInputError

__all__ = [
    "COMMAND_PERIOD_S",
    "PD_PERIOD_S",
    "FALL_TILT_RAD",
    "FALL_BODY_CONTACT",
    "FALL_TILT",
    "JointCommand",
    "QuadrupedState",
    "QuadrupedBackend",
    "pd_torques",
    "roll_pitch_yaw",
    "tilt_rad",
    "tilt_exceeded",
]

COMMAND_PERIOD_S = 1.0 / COMMAND_RATE_HZ  # [s] one step() (thesis §1.2.2: 100 Hz)
PD_PERIOD_S = 1.0 / PD_RATE_HZ  # [s] one PD tick (thesis §1.2.2: 500 Hz)
FALL_TILT_RAD = math.radians(45.0)  # [rad] roll or pitch beyond this is a fall (issue 5 §4)

FALL_BODY_CONTACT = "body_contact"
"""``QuadrupedState.fall_reason``: the body's collision box touched the terrain."""
FALL_TILT = "tilt"
"""``QuadrupedState.fall_reason``: roll or pitch beyond the fall threshold."""


def _vector(value: Any, name: str, n: int = NUM_JOINTS) -> np.ndarray:
    a = np.array(value, dtype=np.float64)
    if a.shape != (n,):
        raise InvalidInputError(name, f"must have shape ({n},)", a.shape)
    if not np.isfinite(a).all():
        raise InvalidInputError(name, "must be finite", a.tolist())
    a.setflags(write=False)
    return a


# --------------------------------------------------------------------------- command
@dataclass(frozen=True, kw_only=True, eq=False)
class JointCommand:
    """What a controller sends every command period (thesis §1.2.2: desired joint angles at 100 Hz).

    Attributes:
        joint_angles_rad: ``(12,)`` desired joint angles [rad] in :data:`~stack.dog.model.JOINT_NAMES`
            order. Held constant over the period (zero-order hold, as the on-board PD receives it).
        joint_rates_rad_s: ``(12,)`` desired joint rates [rad/s] for the damping term; ``None`` = 0.
        kp_nm_per_rad: ``(12,)`` PD stiffness [N m/rad], >= 0; ``None`` = the robot's published gains.
        kd_nm_s_per_rad: ``(12,)`` PD damping [N m s/rad], >= 0; ``None`` = the robot's published gains.
        feedforward_torques_nm: ``(12,)`` torques [N m] added before the torque limit; ``None`` = 0.
    """

    joint_angles_rad: np.ndarray
    joint_rates_rad_s: np.ndarray | None = None
    kp_nm_per_rad: np.ndarray | None = None
    kd_nm_s_per_rad: np.ndarray | None = None
    feedforward_torques_nm: np.ndarray | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "joint_angles_rad", _vector(self.joint_angles_rad, "joint_angles_rad"))
        for name in ("joint_rates_rad_s", "kp_nm_per_rad", "kd_nm_s_per_rad", "feedforward_torques_nm"):
            value = getattr(self, name)
            if value is not None:
                value = _vector(value, name)
                if name.startswith("k") and np.any(value < 0.0):
                    raise InvalidInputError(name, "gains must be >= 0", value.tolist())
                object.__setattr__(self, name, value)

    @classmethod
    def hold(cls, joint_angles_rad: Any) -> "JointCommand":
        """Hold ``joint_angles_rad`` with the robot's default gains."""
        return cls(joint_angles_rad=joint_angles_rad)

    @classmethod
    def standing(cls, params: DogParameters = PARAMETERS) -> "JointCommand":
        """Hold the standing pose of the parameter table (flat ground)."""
        return cls(joint_angles_rad=params.standing_joint_angles())

    def resolved(self, params: DogParameters = PARAMETERS) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(q_des, qd_des, kp, kd, tau_ff)``, each ``(12,)``, with the defaults filled in."""
        zero = np.zeros(NUM_JOINTS)
        return (
            self.joint_angles_rad,
            zero if self.joint_rates_rad_s is None else self.joint_rates_rad_s,
            params.kp() if self.kp_nm_per_rad is None else self.kp_nm_per_rad,
            params.kd() if self.kd_nm_s_per_rad is None else self.kd_nm_s_per_rad,
            zero if self.feedforward_torques_nm is None else self.feedforward_torques_nm,
        )


def pd_torques(
    joint_angles_rad: np.ndarray,
    joint_rates_rad_s: np.ndarray,
    desired_angles_rad: np.ndarray,
    desired_rates_rad_s: np.ndarray,
    kp_nm_per_rad: np.ndarray,
    kd_nm_s_per_rad: np.ndarray,
    feedforward_torques_nm: np.ndarray,
    torque_limits_nm: np.ndarray,
) -> np.ndarray:
    """The on-board joint PD law [N m] (thesis §1.2.2), clipped at the torque limits:
    ``clip(kp (q_des - q) + kd (qd_des - qd) + tau_ff, -tau_max, tau_max)``."""
    tau = kp_nm_per_rad * (desired_angles_rad - joint_angles_rad) + kd_nm_s_per_rad * (desired_rates_rad_s - joint_rates_rad_s)
    return np.clip(tau + feedforward_torques_nm, -torque_limits_nm, torque_limits_nm)


# --------------------------------------------------------------------------- attitude
def roll_pitch_yaw(rotation_body_to_world: np.ndarray) -> np.ndarray:
    """``(roll, pitch, yaw)`` [rad] of ``R = Rz(yaw) Ry(pitch) Rx(roll)`` (PyBullet's convention);
    pitch in [-pi/2, pi/2], roll and yaw in (-pi, pi]. Upside down is roll = +-pi."""
    R = np.asarray(rotation_body_to_world, dtype=np.float64)
    pitch = -math.asin(max(-1.0, min(1.0, float(R[2, 0]))))
    roll = math.atan2(float(R[2, 1]), float(R[2, 2]))
    yaw = math.atan2(float(R[1, 0]), float(R[0, 0]))
    return np.array([roll, pitch, yaw])


def tilt_rad(rotation_body_to_world: np.ndarray) -> float:
    """Angle [rad] between the body's z axis and the world's z axis (0 = level, pi = upside down)."""
    return math.acos(max(-1.0, min(1.0, float(np.asarray(rotation_body_to_world)[2, 2]))))


def tilt_exceeded(rotation_body_to_world: np.ndarray, limit_rad: float = FALL_TILT_RAD) -> bool:
    """The tilt half of the fall rule: ``|roll| > limit`` or ``|pitch| > limit`` (roll, pitch as in
    :func:`roll_pitch_yaw`). A body upside down has ``|roll| = pi`` and counts."""
    roll, pitch, _ = roll_pitch_yaw(rotation_body_to_world)
    return abs(roll) > limit_rad or abs(pitch) > limit_rad


# --------------------------------------------------------------------------- state
def _rotation_from_quaternion(q: np.ndarray) -> np.ndarray:
    """Body-to-world rotation of a unit quaternion (x, y, z, w), scalar code (fast for one)."""
    x, y, z, w = (float(v) for v in q)
    return np.array([
        [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - z * w), 2.0 * (x * z + y * w)],
        [2.0 * (x * y + z * w), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - x * w)],
        [2.0 * (x * z - y * w), 2.0 * (y * z + x * w), 1.0 - 2.0 * (x * x + y * y)],
    ])


@dataclass(frozen=True, kw_only=True, eq=False)
class QuadrupedState:
    """The robot as the controller sees it after a command period (the 36-D state of thesis
    §1.2.2, plus torques, contacts and the fall flag). Arrays are read-only.

    Attributes:
        time_s: backend time since :meth:`QuadrupedBackend.reset` [s].
        body_position_in_world_m: ``(3,)`` body origin (centre of the hips = body centre of mass)
            in the world [m], as motion capture measures it.
        body_quaternion_xyzw: ``(4,)`` unit quaternion of the body-to-world rotation (x, y, z, w).
            :attr:`body` combines both into a :class:`~stack.dog.model.BodyPose`.
        body_velocity_in_world_m_s: ``(3,)`` linear velocity of the body origin, world axes [m/s].
        body_angular_velocity_in_world_rad_s: ``(3,)`` angular velocity, world axes [rad/s].
        joint_angles_rad: ``(12,)`` measured joint angles [rad] (:data:`~stack.dog.model.JOINT_NAMES` order).
        joint_rates_rad_s: ``(12,)`` measured joint rates [rad/s].
        joint_torques_nm: ``(12,)`` torques the PD applied in its last tick [N m]; ``None`` if unknown.
        foot_contacts: ``(4,)`` bool, foot touching the terrain (FL, FR, HL, HR); ``None`` if unknown.
        foot_normal_forces_n: ``(4,)`` total normal contact force per foot [N]; ``None`` if unknown.
        fallen: the fall rule has fired since the last reset (latched).
        fall_reason: ``""``, :data:`FALL_BODY_CONTACT` or :data:`FALL_TILT`.
        truth: the noise-free state where the backend knows it (simulators), else ``None``.
    """

    time_s: float
    body_position_in_world_m: np.ndarray
    body_quaternion_xyzw: np.ndarray
    body_velocity_in_world_m_s: np.ndarray
    body_angular_velocity_in_world_rad_s: np.ndarray
    joint_angles_rad: np.ndarray
    joint_rates_rad_s: np.ndarray
    joint_torques_nm: np.ndarray | None = None
    foot_contacts: np.ndarray | None = None
    foot_normal_forces_n: np.ndarray | None = None
    fallen: bool = False
    fall_reason: str = ""
    truth: "QuadrupedState | None" = field(default=None, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "time_s", float(self.time_s))
        if not math.isfinite(self.time_s):
            raise InvalidInputError("time_s", "must be finite", self.time_s)
        object.__setattr__(self, "body_position_in_world_m", _vector(self.body_position_in_world_m, "body_position_in_world_m", 3))
        q = _vector(self.body_quaternion_xyzw, "body_quaternion_xyzw", 4)
        norm = float(np.linalg.norm(q))
        if norm < 1e-9:
            raise InvalidInputError("body_quaternion_xyzw", "must not be all zero", q.tolist())
        q = q / norm
        q.setflags(write=False)
        object.__setattr__(self, "body_quaternion_xyzw", q)
        object.__setattr__(self, "body_velocity_in_world_m_s", _vector(self.body_velocity_in_world_m_s, "body_velocity_in_world_m_s", 3))
        object.__setattr__(self, "body_angular_velocity_in_world_rad_s",
                           _vector(self.body_angular_velocity_in_world_rad_s, "body_angular_velocity_in_world_rad_s", 3))
        object.__setattr__(self, "joint_angles_rad", _vector(self.joint_angles_rad, "joint_angles_rad"))
        object.__setattr__(self, "joint_rates_rad_s", _vector(self.joint_rates_rad_s, "joint_rates_rad_s"))
        if self.joint_torques_nm is not None:
            object.__setattr__(self, "joint_torques_nm", _vector(self.joint_torques_nm, "joint_torques_nm"))
        if self.foot_contacts is not None:
            c = np.array(self.foot_contacts, dtype=bool)
            if c.shape != (4,):
                raise InvalidInputError("foot_contacts", "must be 4 booleans (FL, FR, HL, HR)", c.shape)
            c.setflags(write=False)
            object.__setattr__(self, "foot_contacts", c)
        if self.foot_normal_forces_n is not None:
            object.__setattr__(self, "foot_normal_forces_n", _vector(self.foot_normal_forces_n, "foot_normal_forces_n", 4))
        object.__setattr__(self, "fallen", bool(self.fallen))
        if self.fall_reason not in ("", FALL_BODY_CONTACT, FALL_TILT):
            raise InvalidInputError("fall_reason", f"must be '', {FALL_BODY_CONTACT!r} or {FALL_TILT!r}", self.fall_reason)
        if self.truth is not None and not isinstance(self.truth, QuadrupedState):
            raise InvalidInputError("truth", "must be a QuadrupedState or None", type(self.truth).__name__)

    @classmethod
    def trusted(cls, **values: Any) -> "QuadrupedState":
        """Build without validation, for backends whose arrays are already finite float64 (and
        bool) arrays of the right shapes and a unit quaternion: skips ~30 us of checks per state.
        The arrays are made read-only (not copied: do not reuse them)."""
        state = object.__new__(cls)
        fields_ = dict(_STATE_DEFAULTS)
        fields_.update(values)
        if len(fields_) != len(_STATE_DEFAULTS):
            raise TypeError(f"unknown QuadrupedState fields: {sorted(set(values) - set(_STATE_DEFAULTS))}")
        for value in values.values():
            if isinstance(value, np.ndarray):
                value.setflags(write=False)
        state.__dict__.update(fields_)  # what object.__setattr__ per field does (no __slots__)
        return state

    @property
    def body(self) -> BodyPose:
        """The body pose as a :class:`~stack.dog.model.BodyPose` (built on first use)."""
        cached = self.__dict__.get("_body")
        if cached is None:
            cached = BodyPose._exact(self.body_position_in_world_m, self.body_quaternion_xyzw)
            object.__setattr__(self, "_body", cached)
        return cached

    @property
    def body_rotation(self) -> np.ndarray:
        """``(3, 3)`` body-to-world rotation (columns: body axes in world coordinates)."""
        cached = self.__dict__.get("_rotation")
        if cached is None:
            cached = _rotation_from_quaternion(self.body_quaternion_xyzw)
            cached.setflags(write=False)
            object.__setattr__(self, "_rotation", cached)
        return cached

    @property
    def roll_pitch_yaw_rad(self) -> np.ndarray:
        """``(3,)`` body roll, pitch, yaw [rad] (:func:`roll_pitch_yaw`)."""
        return roll_pitch_yaw(self.body_rotation)

    @property
    def tilt_rad(self) -> float:
        """Angle between body z and world z [rad]."""
        return tilt_rad(self.body_rotation)

    def posture(self) -> Posture:
        """The :class:`~stack.dog.model.Posture` (body, joints, stance = foot contacts; all four
        feet when contacts are unknown)."""
        stance = np.ones(4, dtype=bool) if self.foot_contacts is None else self.foot_contacts
        return Posture(body=self.body, joint_angles=self.joint_angles_rad, stance=stance)

    def as_dict(self) -> dict[str, Any]:
        """JSON-friendly summary (lists of floats; no ``truth``)."""
        out: dict[str, Any] = {
            "time_s": self.time_s,
            "body_position_in_world_m": self.body_position_in_world_m.tolist(),
            "body_quaternion_xyzw": self.body_quaternion_xyzw.tolist(),
            "body_velocity_in_world_m_s": self.body_velocity_in_world_m_s.tolist(),
            "body_angular_velocity_in_world_rad_s": self.body_angular_velocity_in_world_rad_s.tolist(),
            "joint_angles_rad": self.joint_angles_rad.tolist(),
            "joint_rates_rad_s": self.joint_rates_rad_s.tolist(),
            "fallen": self.fallen,
            "fall_reason": self.fall_reason,
        }
        if self.joint_torques_nm is not None:
            out["joint_torques_nm"] = self.joint_torques_nm.tolist()
        if self.foot_contacts is not None:
            out["foot_contacts"] = dict(zip(LEG_NAMES, self.foot_contacts.tolist()))
        if self.foot_normal_forces_n is not None:
            out["foot_normal_forces_n"] = dict(zip(LEG_NAMES, self.foot_normal_forces_n.tolist()))
        return out


_STATE_FIELDS: tuple[tuple[str, Any], ...] = tuple((f.name, f.default) for f in fields(QuadrupedState))
_STATE_DEFAULTS: dict[str, Any] = dict(_STATE_FIELDS)


# --------------------------------------------------------------------------- interface
class QuadrupedBackend(abc.ABC):
    """A LittleDog-like quadruped that can be reset, observed and commanded (thesis §1.2.2).

    Contract (every implementation, simulated or real):

    * time advances only in :meth:`step`, by :attr:`command_period_s` (10 ms);
    * :meth:`step` holds the command for the period; the joint PD (:func:`pd_torques`) runs at
      :attr:`pd_period_s` (2 ms) with the torque limits of :attr:`params`;
    * :meth:`state` returns the latest :class:`QuadrupedState` without advancing time;
    * after a fall (the rule in the module docstring) ``state().fallen`` stays True until
      :meth:`reset`; :meth:`step` then raises :class:`stack.errors.PlantError` unless the
      backend is configured to keep simulating;
    * commands and states use :data:`~stack.dog.model.JOINT_NAMES` / :data:`~stack.dog.model.LEG_NAMES`
      order and the frames of ``docs/littledog.md``.
    """

    #: The robot's parameter table (gains, torque limits, geometry).
    params: DogParameters
    #: Duration of one :meth:`step` [s] (1/100 s).
    command_period_s: float = COMMAND_PERIOD_S
    #: Period of the joint PD [s] (1/500 s).
    pd_period_s: float = PD_PERIOD_S

    @abc.abstractmethod
    def reset(self, *, body: BodyPose | None = None, joint_angles_rad: Any = None, seed: int | None = None) -> QuadrupedState:
        """Start an episode and return the first state.

        Simulators place the robot at rest at ``body`` with ``joint_angles_rad`` (defaults are the
        implementation's: e.g. standing on the terrain). A real robot cannot be teleported: it
        accepts only ``None`` for both (the operator places the robot) and raises
        :class:`~stack.errors.PlantError` otherwise. ``seed`` re-seeds noise and perturbations;
        ``None`` continues the configured stream.
        """

    @abc.abstractmethod
    def state(self) -> QuadrupedState:
        """The latest state (no time passes)."""

    @abc.abstractmethod
    def step(self, command: JointCommand) -> QuadrupedState:
        """Hold ``command`` for one command period; return the state at its end."""

    @property
    def fallen(self) -> bool:
        return self.state().fallen

    def close(self) -> None:
        """Release resources (simulator connection, hardware link)."""

    def __enter__(self) -> "QuadrupedBackend":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
