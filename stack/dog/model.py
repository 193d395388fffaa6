"""The LittleDog-like quadruped: names, the parameter table, poses and the URDF (thesis §1.2.2).

Boston Dynamics' LittleDog has four legs with three actuated joints each: hip roll (ab/adduction,
about the body x axis), hip pitch (flexion, about y) and knee (about y). This module is the robot
*description*, free of any simulator or kinematics library:

* names and order: legs ``FL, FR, HL, HR`` (front/hind, left/right; thesis fig. 1.6), joints
  ``hip_roll, hip_pitch, knee`` per leg, so the 12-vector of joint angles is
  ``[FL_hip_roll, FL_hip_pitch, FL_knee, FR_..., HL_..., HR_...]`` (:data:`JOINT_NAMES`);
* :class:`DogParameters`, the parameter table as a frozen dataclass; every field carries its unit
  and the source of its number in the field metadata (``docs/littledog.md`` prints the table);
* joint limits, the standing pose, PD gains and torque limits as 12-vectors in joint order;
* :class:`BodyPose` and :class:`Posture` (body pose + joint angles + stance), the plain data a
  stored step records;
* :func:`urdf_xml`, which writes ``urdf/littledog.urdf`` from the table (the committed file is
  this function's output; ``tests/test_dog_model.py`` keeps them equal).

Frames: x forward, y left, z up. The body frame's origin is the centre of the four hip roll joints
(also the body's centre of mass). In the zero pose the legs hang straight down. Positive rotations
follow the right-hand rule about +x (roll) and +y (pitch, knee): a positive hip pitch swings the
foot backwards, a positive hip roll swings it to the left. In the standing pose the front knees
point backwards and the hind knees forwards.

PyBullet must load the URDF with ``URDF_USE_INERTIA_FROM_FILE``: without it PyBullet recomputes
every link's inertia from its collision shapes (the body box alone gets 3x the file's inertia).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from stack.errors import InvalidInputError

__all__ = [
    "slerp_quaternion_xyzw",
    "LEG_NAMES",
    "JOINT_KINDS",
    "JOINT_NAMES",
    "NUM_JOINTS",
    "FOOT_FRAME_NAMES",
    "LINK_NAMES",
    "BODY_LINK",
    "COMMAND_RATE_HZ",
    "PD_RATE_HZ",
    "URDF_PATH",
    "DogParameters",
    "PARAMETERS",
    "LegGeometry",
    "BodyPose",
    "Posture",
    "leg_index",
    "leg_joint_slice",
    "rotation_from_rpy",
    "rotation_from_quaternion_xyzw",
    "quaternion_xyzw_from_rotation",
    "as_joint_angles",
    "urdf_xml",
    "write_urdf",
]

LEG_NAMES: tuple[str, ...] = ("FL", "FR", "HL", "HR")
"""Front left, front right, hind left, hind right: the order of legs everywhere."""

JOINT_KINDS: tuple[str, ...] = ("hip_roll", "hip_pitch", "knee")
"""The three joints of a leg, proximal to distal."""

JOINT_NAMES: tuple[str, ...] = tuple(f"{leg}_{kind}" for leg in LEG_NAMES for kind in JOINT_KINDS)
"""The 12 actuated joints in the order of every joint-angle vector (URDF joint names)."""

NUM_JOINTS = len(JOINT_NAMES)

BODY_LINK = "body"
LINK_SUFFIXES: tuple[str, ...] = ("hip", "upper_leg", "lower_leg", "foot")
LINK_NAMES: tuple[str, ...] = (BODY_LINK,) + tuple(f"{leg}_{s}" for leg in LEG_NAMES for s in LINK_SUFFIXES)
"""Every URDF link. ``<leg>_foot`` is a massless link whose frame is the foot-sphere centre."""

FOOT_FRAME_NAMES: tuple[str, ...] = tuple(f"{leg}_foot" for leg in LEG_NAMES)

COMMAND_RATE_HZ = 100.0  # [Hz] desired joint angles sent to the robot (thesis §1.2.2)
PD_RATE_HZ = 500.0  # [Hz] on-board joint PD loop (thesis §1.2.2)

URDF_PATH = Path(__file__).resolve().parents[2] / "urdf" / "littledog.urdf"

# Sources of the numbers (full references in docs/littledog.md).
_SRC_PUBLIC = "public LittleDog model (Drake examples/LittleDog/LittleDog.urdf, converted from MIT's little_dog.sd)"
_SRC_ISSUE = "issue 5 §1 (LittleDog user guide and public models)"
_SRC_BOTH = "issue 5 §1; exact value from the " + _SRC_PUBLIC
_SRC_HOME = "issue 5 §1; same as the public model's home() pose (Drake examples/LittleDog/LittleDog.m)"
_SRC_CHOICE = "our choice (docs/littledog.md)"


def leg_index(leg: str | int) -> int:
    """Index 0-3 of a leg given by name (``"FL"``...) or index."""
    if isinstance(leg, str):
        key = leg.upper()
        if key in LEG_NAMES:
            return LEG_NAMES.index(key)
    elif isinstance(leg, (int, np.integer)) and not isinstance(leg, bool) and 0 <= int(leg) < 4:
        return int(leg)
    raise InvalidInputError("leg", f"must be one of {', '.join(LEG_NAMES)} or an index 0-3", leg)


def leg_joint_slice(leg: str | int) -> slice:
    """The slice of a leg's three joints in a 12-vector."""
    i = leg_index(leg)
    return slice(3 * i, 3 * i + 3)


def _p(default: Any, unit: str, source: str) -> Any:
    return field(default=default, metadata={"unit": unit, "source": source})


@dataclass(frozen=True, kw_only=True)
class DogParameters:
    """The robot's parameter table. Lengths [m], masses [kg], inertias [kg m^2] about the link's
    centre of mass in link axes (principal axes = link axes), angles [rad].

    Per-leg signs are applied by :meth:`leg`: left/right mirror y, front/hind mirror the fore-aft
    foot offset, the knee bending direction and the pitch/knee limits.
    """

    body_mass_kg: float = _p(1.8, "kg", _SRC_BOTH + " (issue: body about 1.8-2.2 kg)")
    body_size_m: tuple[float, float, float] = _p((0.34, 0.12, 0.14), "m", _SRC_ISSUE + "; collision box, centred on the body origin")
    body_inertia_kg_m2: tuple[float, float, float] = _p((0.001625, 0.009178, 0.008794), "kg m^2", _SRC_PUBLIC)
    hip_roll_x_m: float = _p(0.101, "m", _SRC_BOTH)
    hip_roll_y_m: float = _p(0.03625, "m", _SRC_BOTH + " (issue: 0.036)")
    hip_pitch_lateral_m: float = _p(0.0236, "m", _SRC_PUBLIC + " (issue: 'about 0.03'; see docs/littledog.md)")
    upper_leg_length_m: float = _p(0.0751, "m", _SRC_BOTH + " (issue: 0.075)")
    foot_below_knee_m: float = _p(0.0985, "m", _SRC_BOTH)
    foot_fore_aft_m: float = _p(0.0265, "m", _SRC_BOTH + "; towards the rear on front legs, forward on hind legs")
    foot_radius_m: float = _p(0.0103, "m", _SRC_ISSUE)
    hip_mass_kg: float = _p(0.0623, "kg", _SRC_PUBLIC + " (issue: 0.06)")
    hip_com_lateral_m: float = _p(0.0029, "m", _SRC_PUBLIC + "; outwards")
    hip_inertia_kg_m2: tuple[float, float, float] = _p((4e-6, 1.5e-5, 1.5e-5), "kg m^2", _SRC_PUBLIC)
    upper_leg_mass_kg: float = _p(0.1279, "kg", _SRC_PUBLIC + " (issue: 0.13)")
    upper_leg_com_z_m: float = _p(-0.0166, "m", _SRC_PUBLIC)
    upper_leg_inertia_kg_m2: tuple[float, float, float] = _p((8.2e-5, 8.9e-5, 1.5e-5), "kg m^2", _SRC_PUBLIC)
    lower_leg_mass_kg: float = _p(0.0464, "kg", _SRC_PUBLIC + " (issue: 0.05)")
    lower_leg_com_z_m: float = _p(-0.0202, "m", _SRC_PUBLIC)
    lower_leg_inertia_kg_m2: tuple[float, float, float] = _p((3.8e-5, 3.5e-5, 4e-6), "kg m^2", _SRC_PUBLIC)
    hip_roll_limits_rad: tuple[float, float] = _p((-0.6, 0.6), "rad", _SRC_BOTH)
    front_hip_pitch_limits_rad: tuple[float, float] = _p((-3.5, 2.4), "rad", _SRC_BOTH)
    hind_hip_pitch_limits_rad: tuple[float, float] = _p((-2.4, 3.5), "rad", _SRC_BOTH)
    front_knee_limits_rad: tuple[float, float] = _p((-3.1, 1.0), "rad", _SRC_BOTH)
    hind_knee_limits_rad: tuple[float, float] = _p((-1.0, 3.1), "rad", _SRC_BOTH)
    stand_hip_roll_rad: float = _p(0.1, "rad", _SRC_HOME + "; +0.1 left, -0.1 right (feet outwards)")
    stand_hip_pitch_rad: float = _p(1.0, "rad", _SRC_HOME + "; +1.0 front, -1.0 hind")
    stand_knee_rad: float = _p(1.55, "rad", _SRC_HOME + "; -1.55 front, +1.55 hind")
    kp_nm_per_rad: tuple[float, float, float] = _p((7.5, 7.5, 6.7), "N m/rad", _SRC_ISSUE + " (published example gains; roll, pitch, knee)")
    kd_nm_s_per_rad: tuple[float, float, float] = _p((0.32, 0.32, 0.32), "N m s/rad", _SRC_ISSUE + " (published example gain)")
    torque_limit_nm: tuple[float, float, float] = _p(
        (3.0, 3.0, 1.5), "N m",
        _SRC_CHOICE + "; not published: estimated from the public BDI hardware config, checked against the static stance torques",
    )
    reflected_inertia_kg_m2: tuple[float, float, float] = _p(
        (2e-3, 2e-3, 8e-4), "kg m^2",
        _SRC_CHOICE + "; motor rotor inertia seen at the joint (not in the URDF, which has no armature): "
        "assumed 5e-8 kg m^2 rotor through the public hardware config's gear ratios (hips 210:1, knee 126:1)",
    )
    velocity_limit_rad_s: float = _p(12.0, "rad/s", _SRC_CHOICE + "; not published, URDF bookkeeping only (enforced by nobody)")
    upper_leg_capsule_radius_m: float = _p(0.011, "m", _SRC_CHOICE + "; capsule hip pitch -> knee")
    lower_leg_capsule_radius_m: float = _p(0.008, "m", _SRC_CHOICE + "; capsule knee -> foot, thinner than the foot sphere")
    lower_leg_capsule_foot_gap_m: float = _p(0.02, "m", _SRC_CHOICE + "; the capsule's lower segment end stops this far short of the foot centre")

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            values = value if isinstance(value, tuple) else (value,)
            for v in values:
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                    raise InvalidInputError(f.name, "must be finite numbers", value)
        positive = ("body_mass_kg", "hip_roll_x_m", "hip_roll_y_m", "upper_leg_length_m", "foot_below_knee_m",
                    "foot_radius_m", "hip_mass_kg", "upper_leg_mass_kg", "lower_leg_mass_kg", "velocity_limit_rad_s",
                    "upper_leg_capsule_radius_m", "lower_leg_capsule_radius_m")
        for name in positive:
            if not getattr(self, name) > 0:
                raise InvalidInputError(name, "must be positive", getattr(self, name))
        for name in ("hip_pitch_lateral_m", "foot_fore_aft_m", "lower_leg_capsule_foot_gap_m"):
            if getattr(self, name) < 0:
                raise InvalidInputError(name, "must be non-negative (signs are applied per leg)", getattr(self, name))
        for name in ("body_size_m", "body_inertia_kg_m2", "hip_inertia_kg_m2", "upper_leg_inertia_kg_m2",
                     "lower_leg_inertia_kg_m2", "kp_nm_per_rad", "kd_nm_s_per_rad", "torque_limit_nm"):
            value = getattr(self, name)
            if len(value) != 3 or min(value) <= 0:
                raise InvalidInputError(name, "must be three positive numbers", value)
        if len(self.reflected_inertia_kg_m2) != 3 or min(self.reflected_inertia_kg_m2) < 0:
            raise InvalidInputError("reflected_inertia_kg_m2", "must be three non-negative numbers", self.reflected_inertia_kg_m2)
        for name in ("body_inertia_kg_m2", "hip_inertia_kg_m2", "upper_leg_inertia_kg_m2", "lower_leg_inertia_kg_m2"):
            a, b, c = getattr(self, name)
            if a + b < c or b + c < a or a + c < b:
                raise InvalidInputError(name, "principal moments violate the triangle inequality", (a, b, c))
        for name in ("hip_roll_limits_rad", "front_hip_pitch_limits_rad", "hind_hip_pitch_limits_rad",
                     "front_knee_limits_rad", "hind_knee_limits_rad"):
            lo, hi = getattr(self, name)
            if not lo < hi:
                raise InvalidInputError(name, "lower limit must be below the upper limit", (lo, hi))
        if self.lower_leg_capsule_foot_gap_m >= self.lower_leg_length_m:
            raise InvalidInputError("lower_leg_capsule_foot_gap_m", "must be shorter than the lower leg", self.lower_leg_capsule_foot_gap_m)
        stand = self.standing_joint_angles()
        if np.any(stand < self.lower_limits()) or np.any(stand > self.upper_limits()):
            raise InvalidInputError("stand_*", "the standing pose must lie within the joint limits", stand.tolist())

    # ----------------------------------------------------------------- derived quantities
    @property
    def lower_leg_length_m(self) -> float:
        """Knee to foot-sphere centre [m] (the straight line, ~0.102 m)."""
        return math.hypot(self.foot_fore_aft_m, self.foot_below_knee_m)

    @property
    def leg_mass_kg(self) -> float:
        return self.hip_mass_kg + self.upper_leg_mass_kg + self.lower_leg_mass_kg

    @property
    def total_mass_kg(self) -> float:
        return self.body_mass_kg + 4.0 * self.leg_mass_kg

    def leg(self, leg: str | int) -> "LegGeometry":
        """The geometry, limits and standing angles of one leg, with its signs applied."""
        i = leg_index(leg)
        name = LEG_NAMES[i]
        front = name[0] == "F"
        side = 1.0 if name[1] == "L" else -1.0
        fore = 1.0 if front else -1.0
        pitch_lim = self.front_hip_pitch_limits_rad if front else self.hind_hip_pitch_limits_rad
        knee_lim = self.front_knee_limits_rad if front else self.hind_knee_limits_rad
        return LegGeometry(
            name=name,
            index=i,
            is_front=front,
            side=side,
            position_hip_roll_in_body=np.array([fore * self.hip_roll_x_m, side * self.hip_roll_y_m, 0.0]),
            position_hip_pitch_in_hip=np.array([0.0, side * self.hip_pitch_lateral_m, 0.0]),
            position_knee_in_upper_leg=np.array([0.0, 0.0, -self.upper_leg_length_m]),
            position_foot_in_lower_leg=np.array([-fore * self.foot_fore_aft_m, 0.0, -self.foot_below_knee_m]),
            lower_limits=np.array([self.hip_roll_limits_rad[0], pitch_lim[0], knee_lim[0]]),
            upper_limits=np.array([self.hip_roll_limits_rad[1], pitch_lim[1], knee_lim[1]]),
            knee_bend=-1.0 if front else 1.0,
            standing_angles=np.array([side * self.stand_hip_roll_rad, fore * self.stand_hip_pitch_rad,
                                      -fore * self.stand_knee_rad]),
        )

    def legs(self) -> tuple["LegGeometry", ...]:
        return tuple(self.leg(i) for i in range(4))

    def lower_limits(self) -> np.ndarray:
        """``(12,)`` lower joint limits [rad] in :data:`JOINT_NAMES` order."""
        return np.concatenate([g.lower_limits for g in self.legs()])

    def upper_limits(self) -> np.ndarray:
        """``(12,)`` upper joint limits [rad]."""
        return np.concatenate([g.upper_limits for g in self.legs()])

    def standing_joint_angles(self) -> np.ndarray:
        """``(12,)`` joint angles of the standing pose [rad]."""
        return np.concatenate([g.standing_angles for g in self.legs()])

    def kp(self) -> np.ndarray:
        """``(12,)`` PD stiffness [N m/rad]."""
        return np.tile(np.asarray(self.kp_nm_per_rad, dtype=np.float64), 4)

    def kd(self) -> np.ndarray:
        """``(12,)`` PD damping [N m s/rad]."""
        return np.tile(np.asarray(self.kd_nm_s_per_rad, dtype=np.float64), 4)

    def torque_limits(self) -> np.ndarray:
        """``(12,)`` symmetric joint torque limits [N m] (our choice, ``docs/littledog.md``)."""
        return np.tile(np.asarray(self.torque_limit_nm, dtype=np.float64), 4)

    def reflected_inertia(self) -> np.ndarray:
        """``(12,)`` reflected motor inertia per joint [kg m^2] (joint-space armature)."""
        return np.tile(np.asarray(self.reflected_inertia_kg_m2, dtype=np.float64), 4)

    @classmethod
    def table(cls) -> list[tuple[str, Any, str, str]]:
        """``(name, default, unit, source)`` for every parameter (for documentation)."""
        return [(f.name, f.default, f.metadata["unit"], f.metadata["source"]) for f in fields(cls)]


@dataclass(frozen=True, eq=False)
class LegGeometry:
    """One leg with its signs applied (built by :meth:`DogParameters.leg`). Positions [m] are
    joint-frame offsets in the parent link's frame, angles [rad] in (roll, pitch, knee) order.

    Attributes:
        side: +1 for left legs, -1 for right legs (mirrors y).
        knee_bend: -1 on front legs (knee points backwards: the knee angle decreases from the
            straight leg), +1 on hind legs. The inverse kinematics returns only this branch.
    """

    name: str
    index: int
    is_front: bool
    side: float
    position_hip_roll_in_body: np.ndarray
    position_hip_pitch_in_hip: np.ndarray
    position_knee_in_upper_leg: np.ndarray
    position_foot_in_lower_leg: np.ndarray
    lower_limits: np.ndarray
    upper_limits: np.ndarray
    knee_bend: float
    standing_angles: np.ndarray

    @property
    def joint_names(self) -> tuple[str, str, str]:
        return tuple(f"{self.name}_{kind}" for kind in JOINT_KINDS)  # type: ignore[return-value]


PARAMETERS = DogParameters()
"""The default parameter table (the one ``urdf/littledog.urdf`` is written from)."""


def as_joint_angles(joint_angles: Any, field_name: str = "joint_angles") -> np.ndarray:
    """``joint_angles`` as a float array of shape ``(..., 12)`` with finite entries."""
    q = np.asarray(joint_angles, dtype=np.float64)
    if q.ndim < 1 or q.shape[-1] != NUM_JOINTS:
        raise InvalidInputError(field_name, f"must have shape (..., {NUM_JOINTS})", q.shape)
    if not np.isfinite(q).all():
        raise InvalidInputError(field_name, "must be finite", None)
    return q


# --------------------------------------------------------------------------- rotations
def rotation_from_rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """``R = Rz(yaw) Ry(pitch) Rx(roll)`` (the convention of PyBullet's and Pinocchio's rpy)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def rotation_from_quaternion_xyzw(quaternion_xyzw: Any) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` from quaternions ``(..., 4)`` in x, y, z, w order (normalised here)."""
    q = np.asarray(quaternion_xyzw, dtype=np.float64)
    if q.shape == (4,):  # one quaternion: scalar arithmetic (the control loop's case, ~10x faster)
        x, y, z, w = (float(v) for v in q)
        n = math.sqrt(x * x + y * y + z * z + w * w)
        if not math.isfinite(n) or n < 1e-9:
            raise InvalidInputError("quaternion_xyzw", "must be non-zero finite quaternions of shape (..., 4)", q.shape)
        x, y, z, w = x / n, y / n, z / n, w / n
        return np.array([
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ])
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    if q.shape[-1] != 4 or not np.all(np.isfinite(q)) or np.any(n < 1e-9):
        raise InvalidInputError("quaternion_xyzw", "must be non-zero finite quaternions of shape (..., 4)", q.shape)
    x, y, z, w = np.moveaxis(q / n, -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], axis=-1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], axis=-1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], axis=-1),
    ], axis=-2)


def slerp_quaternion_xyzw(q0: Any, q1: Any, fraction: float) -> np.ndarray:
    """Spherical linear interpolation of unit quaternions (x, y, z, w) along the shorter arc:
    ``fraction = 0`` gives ``q0``, ``1`` gives ``q1`` (up to sign); normalised."""
    a = np.asarray(q0, dtype=np.float64)
    b = np.asarray(q1, dtype=np.float64)
    a = a / np.linalg.norm(a)
    b = b / np.linalg.norm(b)
    dot = float(a @ b)
    if dot < 0.0:
        b, dot = -b, -dot
    f = float(fraction)
    if dot > 1.0 - 1e-12:
        q = a + f * (b - a)
    else:
        theta = math.acos(min(1.0, dot))
        st = math.sin(theta)
        q = (math.sin((1.0 - f) * theta) / st) * a + (math.sin(f * theta) / st) * b
    return q / np.linalg.norm(q)


def quaternion_xyzw_from_rotation(rotation: Any) -> np.ndarray:
    """The unit quaternion ``(4,)`` (x, y, z, w; w >= 0) of a rotation matrix."""
    R = np.asarray(rotation, dtype=np.float64)
    if R.shape != (3, 3) or not np.isfinite(R).all():
        raise InvalidInputError("rotation", "must be a finite 3x3 matrix", R.shape)
    t = np.trace(R)
    if t > 0:
        s = 2.0 * math.sqrt(t + 1.0)
        q = np.array([(R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, 0.25 * s])
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(max(1.0 + R[i, i] - R[j, j] - R[k, k], 1e-300))
        q = np.empty(4)
        q[i] = 0.25 * s
        q[j] = (R[j, i] + R[i, j]) / s
        q[k] = (R[k, i] + R[i, k]) / s
        q[3] = (R[k, j] - R[j, k]) / s
    q /= np.linalg.norm(q)
    return -q if q[3] < 0 else q


# --------------------------------------------------------------------------- poses
_pose_kernel: Any = None  # stack.dog.rotations_compiled.pose_kernel, imported on first use (numba)


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=np.float64)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, kw_only=True, eq=False)
class BodyPose:
    """Pose of the body frame in the world.

    Attributes:
        position_in_world: ``(3,)`` body origin (centre of the hips) in world coordinates [m].
        quaternion_xyzw: ``(4,)`` unit quaternion of the body-to-world rotation, x, y, z, w order
            (as PyBullet and Pinocchio's free flyer use it); normalised on construction.
    """

    position_in_world: np.ndarray
    quaternion_xyzw: np.ndarray
    _rotation: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        p = np.array(self.position_in_world, dtype=np.float64)
        if p.shape != (3,) or not np.isfinite(p).all():
            raise InvalidInputError("position_in_world", "must be 3 finite numbers [m]", p.shape)
        q = np.array(self.quaternion_xyzw, dtype=np.float64)
        n = math.sqrt(float(q @ q)) if q.shape == (4,) else 0.0
        if q.shape != (4,) or not math.isfinite(n) or n < 1e-9:
            raise InvalidInputError("quaternion_xyzw", "must be 4 finite numbers, not all zero", q.tolist() if q.size == 4 else q.shape)
        q /= n
        R = rotation_from_quaternion_xyzw(q)
        for a in (p, q, R):
            a.setflags(write=False)
        object.__setattr__(self, "position_in_world", p)
        object.__setattr__(self, "quaternion_xyzw", q)
        object.__setattr__(self, "_rotation", R)

    @classmethod
    def _trusted(cls, position_in_world: np.ndarray, quaternion_xyzw: np.ndarray, rotation: np.ndarray) -> "BodyPose":
        """Internal: a pose from float64 arrays exactly as ``__post_init__`` makes them (a finite
        position, the normalised quaternion and its rotation matrix, e.g. from
        :func:`stack.dog.rotations_compiled.pose_rotation_kernel`): no checks, not copied (the
        arrays become read-only)."""
        pose = object.__new__(cls)
        for name, a in (("position_in_world", position_in_world), ("quaternion_xyzw", quaternion_xyzw), ("_rotation", rotation)):
            a.setflags(write=False)
            object.__setattr__(pose, name, a)
        return pose

    @classmethod
    def _exact(cls, position_in_world: np.ndarray, quaternion_xyzw: np.ndarray) -> "BodyPose":
        """Internal, for the control loop: ``BodyPose(position_in_world=..., quaternion_xyzw=...)``
        bit for bit (the same checks and errors, the same stored arrays) in one compiled call
        (:func:`stack.dog.rotations_compiled.pose_kernel`) when both are float64 arrays of shapes
        ``(3,)`` and ``(4,)``; any other input, or one the checks reject, goes through the
        constructor."""
        if (type(position_in_world) is np.ndarray and type(quaternion_xyzw) is np.ndarray
                and position_in_world.shape == (3,) and quaternion_xyzw.shape == (4,)
                and position_in_world.dtype == np.float64 and quaternion_xyzw.dtype == np.float64):
            global _pose_kernel
            if _pose_kernel is None:
                from stack.dog.rotations_compiled import pose_kernel as _pose_kernel
            p, q, R = np.empty(3), np.empty(4), np.empty((3, 3))
            if _pose_kernel(position_in_world, quaternion_xyzw, p, q, R):
                return cls._trusted(p, q, R)
        return cls(position_in_world=position_in_world, quaternion_xyzw=quaternion_xyzw)

    @classmethod
    def identity(cls) -> "BodyPose":
        return cls(position_in_world=np.zeros(3), quaternion_xyzw=np.array([0.0, 0.0, 0.0, 1.0]))

    @classmethod
    def from_rpy(cls, position_in_world: Any, roll: float = 0.0, pitch: float = 0.0, yaw: float = 0.0) -> "BodyPose":
        """From a position [m] and roll, pitch, yaw [rad] (``R = Rz Ry Rx``)."""
        return cls.from_rotation(position_in_world, rotation_from_rpy(roll, pitch, yaw))

    @classmethod
    def from_rotation(cls, position_in_world: Any, rotation_body_to_world: Any) -> "BodyPose":
        return cls(position_in_world=np.asarray(position_in_world, dtype=np.float64),
                   quaternion_xyzw=quaternion_xyzw_from_rotation(rotation_body_to_world))

    @classmethod
    def from_array(cls, array: Any) -> "BodyPose":
        """From ``[x, y, z, qx, qy, qz, qw]`` (the layout of :meth:`as_array`)."""
        a = np.asarray(array, dtype=np.float64)
        if a.shape != (7,):
            raise InvalidInputError("body_pose", "must be [x, y, z, qx, qy, qz, qw]", a.shape)
        return cls(position_in_world=a[:3], quaternion_xyzw=a[3:])

    @property
    def rotation(self) -> np.ndarray:
        """``(3, 3)`` body-to-world rotation (columns: body axes in world coordinates; read-only)."""
        return self._rotation

    def as_array(self) -> np.ndarray:
        """``[x, y, z, qx, qy, qz, qw]`` (7,): Pinocchio's free-flyer configuration layout."""
        return np.concatenate([self.position_in_world, self.quaternion_xyzw])

    def to_world(self, positions_in_body: Any) -> np.ndarray:
        """Points ``(..., 3)`` in the body frame -> world frame [m]."""
        return np.asarray(positions_in_body, dtype=np.float64) @ self._rotation.T + self.position_in_world

    def to_body(self, positions_in_world: Any) -> np.ndarray:
        """Points ``(..., 3)`` in the world frame -> body frame [m]."""
        return (np.asarray(positions_in_world, dtype=np.float64) - self.position_in_world) @ self._rotation


@dataclass(frozen=True, kw_only=True, eq=False)
class Posture:
    """The robot at one instant, as a stored step records it: body pose, the 12 joint angles and
    which feet are in support.

    Attributes:
        body: the body pose in the world.
        joint_angles: ``(12,)`` [rad] in :data:`JOINT_NAMES` order.
        stance: ``(4,)`` bool in :data:`LEG_NAMES` order, True for a foot on the ground.
    """

    body: BodyPose
    joint_angles: np.ndarray
    stance: np.ndarray = field(default_factory=lambda: np.ones(4, dtype=bool))

    def __post_init__(self) -> None:
        if not isinstance(self.body, BodyPose):
            raise InvalidInputError("body", "must be a BodyPose", type(self.body).__name__)
        q = as_joint_angles(self.joint_angles)
        if q.shape != (NUM_JOINTS,):
            raise InvalidInputError("joint_angles", f"must have shape ({NUM_JOINTS},)", q.shape)
        s = np.asarray(self.stance)
        if s.shape != (4,) or s.dtype.kind not in "bi":
            raise InvalidInputError("stance", "must be 4 booleans (FL, FR, HL, HR)", s.tolist() if s.size <= 8 else s.shape)
        object.__setattr__(self, "joint_angles", _readonly(q))
        s = np.array(s, dtype=bool)
        s.setflags(write=False)
        object.__setattr__(self, "stance", s)

    def as_array(self) -> np.ndarray:
        """``(23,)``: body pose (7, :meth:`BodyPose.as_array`), joint angles (12), stance (4, as 0/1)."""
        return np.concatenate([self.body.as_array(), self.joint_angles, self.stance.astype(np.float64)])

    @classmethod
    def from_array(cls, array: Any) -> "Posture":
        a = np.asarray(array, dtype=np.float64)
        if a.shape != (23,):
            raise InvalidInputError("posture", "must have 23 entries (pose 7, joints 12, stance 4)", a.shape)
        return cls(body=BodyPose.from_array(a[:7]), joint_angles=a[7:19], stance=a[19:] > 0.5)


# --------------------------------------------------------------------------- URDF
def _f(x: float) -> str:
    """Shortest round-trip text of a float ("0.0751", "-1e-05")."""
    x = float(x)
    return "0" if x == 0.0 else repr(x)


def _v(values: Any) -> str:
    return " ".join(_f(v) for v in values)


def _inertial(mass: float, com: Any, diag: Any, indent: str) -> str:
    ixx, iyy, izz = diag
    return (f'{indent}<inertial>\n'
            f'{indent}  <origin xyz="{_v(com)}" rpy="0 0 0"/>\n'
            f'{indent}  <mass value="{_f(mass)}"/>\n'
            f'{indent}  <inertia ixx="{_f(ixx)}" ixy="0" ixz="0" iyy="{_f(iyy)}" iyz="0" izz="{_f(izz)}"/>\n'
            f'{indent}</inertial>\n')


def _shape(kind: str, geometry: str, xyz: Any, rpy: Any, material: str | None, indent: str) -> str:
    mat = f'\n{indent}  <material name="{material}"/>' if material else ""
    return (f'{indent}<{kind}>\n'
            f'{indent}  <origin xyz="{_v(xyz)}" rpy="{_v(rpy)}"/>\n'
            f'{indent}  <geometry>{geometry}</geometry>{mat}\n'
            f'{indent}</{kind}>\n')


def _both(geometry: str, xyz: Any, rpy: Any, material: str, indent: str) -> str:
    return _shape("visual", geometry, xyz, rpy, material, indent) + _shape("collision", geometry, xyz, rpy, None, indent)


def urdf_xml(params: DogParameters = PARAMETERS) -> str:
    """The URDF text of the robot described by ``params`` (``urdf/littledog.urdf`` is its output
    for :data:`PARAMETERS`).

    Links per leg: ``<leg>_hip`` (after the roll joint), ``<leg>_upper_leg`` (after the pitch joint;
    capsule hip pitch -> knee), ``<leg>_lower_leg`` (after the knee; capsule along the knee -> foot
    line), ``<leg>_foot`` (fixed joint at the foot-sphere centre; the foot sphere; explicit zero
    mass, because PyBullet gives a link without ``<inertial>`` 1 kg). Capsules are PyBullet's URDF
    extension; Pinocchio's URDF parser (urdfdom) does not know them, see
    :func:`stack.dog.kinematics.load_pinocchio_models`.
    """
    p = params
    i2 = "    "
    out = [
        '<?xml version="1.0"?>\n',
        "<!-- LittleDog-like quadruped (Stolle 2008, thesis §1.2.2), written by stack.dog.model.urdf_xml().\n",
        "     Do not edit by hand: change stack/dog/model.py and run\n",
        "       .venv/bin/python -c 'from stack.dog.model import write_urdf; write_urdf()'\n",
        "     Parameters and their sources: docs/littledog.md. Frames: x forward, y left, z up; zero pose =\n",
        "     legs straight down. PyBullet: load with URDF_USE_INERTIA_FROM_FILE. -->\n",
        '<robot name="littledog">\n',
        '  <material name="body_grey"><color rgba="0.3 0.3 0.33 1"/></material>\n',
        '  <material name="hip_dark"><color rgba="0.15 0.15 0.15 1"/></material>\n',
        '  <material name="leg_blue"><color rgba="0.2 0.35 0.6 1"/></material>\n',
        '  <material name="foot_red"><color rgba="0.75 0.2 0.15 1"/></material>\n',
        '\n',
        f'  <link name="{BODY_LINK}">\n',
        _inertial(p.body_mass_kg, (0, 0, 0), p.body_inertia_kg_m2, i2),
        _both(f'<box size="{_v(p.body_size_m)}"/>', (0, 0, 0), (0, 0, 0), "body_grey", i2),
        "  </link>\n",
    ]
    r_up, r_low = p.upper_leg_capsule_radius_m, p.lower_leg_capsule_radius_m
    l1 = p.upper_leg_length_m
    for g in p.legs():
        n = g.name
        foot = g.position_foot_in_lower_leg
        # lower-leg capsule: along the knee -> foot line, from the knee to `gap` short of the foot centre
        length = p.lower_leg_length_m - p.lower_leg_capsule_foot_gap_m
        direction = foot / p.lower_leg_length_m
        centre = direction * (length / 2.0)
        capsule_pitch = math.atan2(-direction[0], -direction[2])  # Ry(pitch) maps +z onto -direction
        lo, hi, eff = g.lower_limits, g.upper_limits, p.torque_limit_nm
        joints = [
            (f"{n}_hip_roll", BODY_LINK, f"{n}_hip", g.position_hip_roll_in_body, "1 0 0", 0),
            (f"{n}_hip_pitch", f"{n}_hip", f"{n}_upper_leg", g.position_hip_pitch_in_hip, "0 1 0", 1),
            (f"{n}_knee", f"{n}_upper_leg", f"{n}_lower_leg", g.position_knee_in_upper_leg, "0 1 0", 2),
        ]
        bodies = {
            f"{n}_hip": _inertial(p.hip_mass_kg, (0, g.side * p.hip_com_lateral_m, 0), p.hip_inertia_kg_m2, i2)
            + _shape("visual", '<cylinder radius="0.016" length="0.03"/>', (0, g.side * 0.015, 0),
                     (math.pi / 2, 0, 0), "hip_dark", i2),
            f"{n}_upper_leg": _inertial(p.upper_leg_mass_kg, (0, 0, p.upper_leg_com_z_m), p.upper_leg_inertia_kg_m2, i2)
            + _both(f'<capsule radius="{_f(r_up)}" length="{_f(l1)}"/>', (0, 0, -l1 / 2.0), (0, 0, 0), "leg_blue", i2),
            f"{n}_lower_leg": _inertial(p.lower_leg_mass_kg, (0, 0, p.lower_leg_com_z_m), p.lower_leg_inertia_kg_m2, i2)
            + _both(f'<capsule radius="{_f(r_low)}" length="{_f(length)}"/>', centre, (0, capsule_pitch, 0), "leg_blue", i2),
        }
        out.append(f"\n  <!-- {n}: {'front' if g.is_front else 'hind'} {'left' if g.side > 0 else 'right'} leg -->\n")
        for joint, parent, child, xyz, axis, k in joints:
            out.append(
                f'  <joint name="{joint}" type="revolute">\n'
                f'    <origin xyz="{_v(xyz)}" rpy="0 0 0"/>\n'
                f'    <parent link="{parent}"/>\n'
                f'    <child link="{child}"/>\n'
                f'    <axis xyz="{axis}"/>\n'
                f'    <limit lower="{_f(lo[k])}" upper="{_f(hi[k])}" effort="{_f(eff[k])}" velocity="{_f(p.velocity_limit_rad_s)}"/>\n'
                f'  </joint>\n'
                f'  <link name="{child}">\n{bodies[child]}  </link>\n'
            )
        out.append(
            f'  <joint name="{n}_foot_fixed" type="fixed">\n'
            f'    <origin xyz="{_v(foot)}" rpy="0 0 0"/>\n'
            f'    <parent link="{n}_lower_leg"/>\n'
            f'    <child link="{n}_foot"/>\n'
            f'  </joint>\n'
            f'  <link name="{n}_foot">\n'
            + _inertial(0.0, (0, 0, 0), (0, 0, 0), i2)
            + _both(f'<sphere radius="{_f(p.foot_radius_m)}"/>', (0, 0, 0), (0, 0, 0), "foot_red", i2)
            + "  </link>\n"
        )
    out.append("</robot>\n")
    return "".join(out)


def write_urdf(path: Path | str = URDF_PATH, params: DogParameters = PARAMETERS) -> Path:
    """Write :func:`urdf_xml` to ``path`` (default ``urdf/littledog.urdf``)."""
    path = Path(path)
    path.write_text(urdf_xml(params))
    return path
