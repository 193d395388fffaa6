"""Kinematics of the LittleDog-like quadruped: Pinocchio model, foot FK, leg Jacobians, closed-form
leg IK and the appendix A.1 joint-angle solve (thesis §1.2.2, appendix A.1, appendix B).

Two implementations of the same kinematics, checked against each other in the tests:

* :class:`DogKinematics` — the floating-base Pinocchio model read from ``urdf/littledog.urdf``
  (FK of every link frame, the four foot frames, frame Jacobians, mass and inertia).
* closed-form numpy functions over the parameter table (:mod:`stack.dog.model`), vectorised over
  any number of configurations or targets: :func:`foot_positions_in_body` (FK) and
  :func:`leg_ik` (IK).
* the control loop's statics in compiled closed form (:func:`_statics_kernel`): the whole-body
  centre of mass and the static stance forces and joint torques of
  :meth:`DogKinematics.stance_forces_and_torques`, ~10x cheaper than Pinocchio's gravity and
  frame Jacobians; used only when a self-check against Pinocchio at construction passes.

Appendix A.1 imagines each foot centre pinned to the ground and the body moved by hand: for a
body pose and the world positions of the four foot-sphere centres, each foot is expressed in the
body frame and the leg's IK gives its three joint angles (:func:`stance_ik`,
:func:`joint_angles_for_feet`). The reference point is the foot-sphere centre, as in the thesis.

Leg IK (closed form, per leg, 3 DOF). With ``v`` the target relative to the hip roll joint:

1. hip roll ``q0``: in the hip frame the leg's plane sits at the signed lateral offset ``e`` of
   the pitch joint, so ``vy cos q0 + vz sin q0 = e``: two solutions ``atan2(vz, vy) ± acos(e/r)``
   (``r = |(vy, vz)|``; none if ``r < |e|``: the target is *inside the hip*);
2. knee ``q2``: the hip-pitch-to-foot distance ``|w|`` (``|w|^2 = |v|^2 - e^2``) fixes the knee by
   the law of cosines; of its two solutions only the leg's natural bend is used (front knees
   point backwards, hind knees forwards: ``LegGeometry.knee_bend``); ``|w|`` beyond the reach
   is *too far*, below the folded length *too close*;
3. hip pitch ``q1``: the angle between the knee-to-foot chain and ``w`` in the leg plane, taken
   as the one representative inside the pitch range (which is narrower than 2 pi).

Of the two roll branches the one with the foot lower in the hip frame is preferred (the walking
posture); the other is used only when the preferred one violates a joint limit. Every returned
solution lies within the joint limits; a target without one is reported with a reason code and
NaN angles, never clipped onto the workspace. Accuracy: the round trip through Pinocchio's FK is
exact to ~1e-15 m (tests require 1e-6 m).

Conventions: joint order :data:`stack.dog.model.JOINT_NAMES`; body pose = position of the body
origin (centre of the hips) [m] and body-to-world rotation; Pinocchio's free-flyer velocity is
``[v_body, omega_body]`` in body axes followed by the 12 joint rates.
"""

from __future__ import annotations

import functools
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numba as nb
import numpy as np
import pinocchio as pin

from stack.dog.model import (
    FOOT_FRAME_NAMES,
    JOINT_NAMES,
    LEG_NAMES,
    LINK_NAMES,
    NUM_JOINTS,
    PARAMETERS,
    URDF_PATH,
    BodyPose,
    DogParameters,
    as_joint_angles,
    leg_index,
)
from stack.errors import InvalidInputError, NoSolutionError

__all__ = [
    "IK_OK",
    "IK_TOO_FAR",
    "IK_TOO_CLOSE",
    "IK_INSIDE_HIP",
    "IK_ROLL_LIMIT",
    "IK_PITCH_LIMIT",
    "IK_KNEE_LIMIT",
    "IK_NOT_FINITE",
    "IK_REASON_NAMES",
    "UnreachableError",
    "LegIK",
    "StanceIK",
    "CollisionShape",
    "DogKinematics",
    "load_pinocchio_models",
    "default_kinematics",
    "leg_forward_kinematics",
    "foot_positions_in_body",
    "foot_positions_in_world",
    "knee_positions_in_body",
    "leg_jacobians_in_body",
    "leg_ik",
    "leg_reachable",
    "solve_leg_ik",
    "stance_ik",
    "feet_reachable",
    "joint_angles_for_feet",
    "standing_body_height_m",
]

IK_OK = 0
IK_TOO_FAR = 1  # hip-pitch-to-foot distance beyond the stretched leg
IK_TOO_CLOSE = 2  # hip-pitch-to-foot distance below the folded leg
IK_INSIDE_HIP = 3  # target closer to the hip roll axis than the pitch joint's lateral offset
IK_ROLL_LIMIT = 4
IK_PITCH_LIMIT = 5
IK_KNEE_LIMIT = 6
IK_NOT_FINITE = 7
IK_REASON_NAMES: tuple[str, ...] = (
    "ok", "too far", "too close", "inside the hip", "hip roll limit", "hip pitch limit", "knee limit", "not finite",
)

LIMIT_TOLERANCE_RAD = 1e-9  # solutions this close outside a limit are put on it (round-off only)
_REACH_TOLERANCE = 1e-12  # relative slack of the law-of-cosines argument (round-off only)
_TWO_PI = 2.0 * math.pi


class UnreachableError(NoSolutionError):
    """A foot target has no inverse-kinematics solution within the joint limits.

    Attributes:
        legs: names of the legs that failed.
        reasons: one reason per failed leg (entries of :data:`IK_REASON_NAMES`).
        targets: ``(len(legs), 3)`` the failed targets in the body frame [m].
    """

    def __init__(self, legs: tuple[str, ...], reasons: tuple[str, ...], targets: np.ndarray) -> None:
        self.legs = legs
        self.reasons = reasons
        self.targets = np.asarray(targets, dtype=np.float64)
        parts = [f"{leg}: {why} (target {np.array2string(t, precision=4)} m in the body frame)"
                 for leg, why, t in zip(legs, reasons, self.targets)]
        super().__init__("unreachable foot target: " + "; ".join(parts))


# =========================================================================== results
@dataclass(frozen=True, eq=False)
class LegIK:
    """IK of one leg over any number of targets.

    Attributes:
        joint_angles: ``(..., 3)`` hip roll, hip pitch, knee [rad]; NaN where unreachable.
        reason: ``(...,)`` int8 ``IK_*`` codes (``IK_OK`` where solved).
    """

    joint_angles: np.ndarray
    reason: np.ndarray

    @property
    def reachable(self) -> np.ndarray:
        """``(...,)`` bool."""
        return self.reason == IK_OK

    def reason_names(self) -> np.ndarray:
        """``(...,)`` reason strings."""
        return np.asarray(IK_REASON_NAMES, dtype=object)[self.reason]


@dataclass(frozen=True, eq=False)
class StanceIK:
    """IK of all four legs (appendix A.1) over any number of body poses.

    Attributes:
        joint_angles: ``(..., 12)`` [rad] in ``JOINT_NAMES`` order; NaN for unreachable legs.
        reason: ``(..., 4)`` int8 ``IK_*`` codes per leg (``LEG_NAMES`` order).
        positions_feet_in_body: ``(..., 4, 3)`` the targets expressed in the body frame [m].
    """

    joint_angles: np.ndarray
    reason: np.ndarray
    positions_feet_in_body: np.ndarray

    @property
    def reachable(self) -> np.ndarray:
        """``(..., 4)`` bool per leg."""
        return self.reason == IK_OK

    @property
    def all_reachable(self) -> np.ndarray:
        """``(...,)`` bool: every leg solved."""
        return np.all(self.reason == IK_OK, axis=-1)


# =========================================================================== closed-form FK / IK
def _params_cache(fn: Any) -> Any:
    """``functools.lru_cache(maxsize=8)`` for a function of one :class:`DogParameters`, with the
    last table's result returned on identity first: the control loop asks for the same table's
    constants several times a tick, and hashing the frozen table costs microseconds each time."""
    cached = functools.lru_cache(maxsize=8)(fn)
    last: tuple[Any, Any] = (None, None)  # (table, result), replaced as one (threads)

    @functools.wraps(fn)
    def wrapper(params: DogParameters) -> Any:
        nonlocal last
        table, result = last
        if params is table:
            return result
        result = cached(params)
        last = (params, result)
        return result

    wrapper.cache_clear = cached.cache_clear  # type: ignore[attr-defined]
    wrapper.cache_info = cached.cache_info  # type: ignore[attr-defined]
    return wrapper


@_params_cache
def _leg_constants(params: DogParameters) -> dict[str, np.ndarray]:
    """Per-leg constants as ``(4, ...)`` arrays (cached per parameter table)."""
    legs = params.legs()
    c = {
        "hip": np.stack([g.position_hip_roll_in_body for g in legs]),  # (4, 3)
        "e": np.array([g.position_hip_pitch_in_hip[1] for g in legs]),  # signed lateral offset
        "l1": np.full(4, params.upper_leg_length_m),
        "fx": np.array([g.position_foot_in_lower_leg[0] for g in legs]),
        "l2": np.full(4, params.foot_below_knee_m),
        "bend": np.array([g.knee_bend for g in legs]),
        "lo": np.stack([g.lower_limits for g in legs]),  # (4, 3)
        "hi": np.stack([g.upper_limits for g in legs]),
    }
    for a in c.values():
        a.setflags(write=False)
    return c


def _fk_core(q: np.ndarray, hip, e, l1, fx, l2) -> np.ndarray:
    """Foot positions ``(..., 3)`` in the body frame from leg angles ``q (..., 3)``."""
    q0, q1, q2 = q[..., 0], q[..., 1], q[..., 2]
    c2, s2 = np.cos(q2), np.sin(q2)
    ax = fx * c2 - l2 * s2
    az = -l1 - fx * s2 - l2 * c2
    c1, s1 = np.cos(q1), np.sin(q1)
    wx = ax * c1 + az * s1
    wz = -ax * s1 + az * c1
    c0, s0 = np.cos(q0), np.sin(q0)
    return np.stack([wx, c0 * e - s0 * wz, s0 * e + c0 * wz], axis=-1) + hip


def leg_forward_kinematics(leg: str | int, leg_joint_angles: Any, params: DogParameters = PARAMETERS) -> np.ndarray:
    """Closed-form FK of one leg: ``(..., 3)`` (roll, pitch, knee) [rad] -> foot-sphere centres
    ``(..., 3)`` in the body frame [m]."""
    i = leg_index(leg)
    q = np.asarray(leg_joint_angles, dtype=np.float64)
    if q.ndim < 1 or q.shape[-1] != 3:
        raise InvalidInputError("leg_joint_angles", "must have shape (..., 3)", q.shape)
    k = _leg_constants(params)
    return _fk_core(q, k["hip"][i], k["e"][i], k["l1"][i], k["fx"][i], k["l2"][i])


def foot_positions_in_body(joint_angles: Any, params: DogParameters = PARAMETERS) -> np.ndarray:
    """Closed-form FK of all feet: ``(..., 12)`` [rad] -> ``(..., 4, 3)`` foot-sphere centres in the
    body frame [m] (vectorised; equals Pinocchio's FK, see the tests). One configuration
    ``(12,)`` (the control loop's case) takes a compiled scalar path with the same arithmetic
    (bit-identical to the vectorised one, tests)."""
    q = as_joint_angles(joint_angles)
    if q.shape == (NUM_JOINTS,):
        out = np.empty((4, 3))
        _fk_feet_kernel(_fk_constant_array(params), np.ascontiguousarray(q), out)
        return out
    q = q.reshape(*q.shape[:-1], 4, 3)
    k = _leg_constants(params)
    return _fk_core(q, k["hip"], k["e"], k["l1"], k["fx"], k["l2"])


@_params_cache
def _fk_constant_array(params: DogParameters) -> np.ndarray:
    """``(4, 7)`` per-leg FK constants ``(hip x, y, z, e, l1, fx, l2)`` for :func:`_fk_feet_kernel`."""
    k = _leg_constants(params)
    out = np.ascontiguousarray(np.column_stack([k["hip"], k["e"], k["l1"], k["fx"], k["l2"]]), dtype=np.float64)
    out.setflags(write=False)
    return out


@nb.njit(cache=True)
def _fk_feet_kernel(C, q, out):  # pragma: no cover - compiled
    """:func:`_fk_core` for one configuration ``q (12,)`` in scalar arithmetic, the same operations
    in the same order: ``out (4, 3)`` foot-sphere centres in the body frame [m]."""
    for i in range(4):
        hx, hy, hz, e, l1, fx, l2 = C[i, 0], C[i, 1], C[i, 2], C[i, 3], C[i, 4], C[i, 5], C[i, 6]
        q0, q1, q2 = q[3 * i], q[3 * i + 1], q[3 * i + 2]
        c2, s2 = math.cos(q2), math.sin(q2)
        ax = fx * c2 - l2 * s2
        az = -l1 - fx * s2 - l2 * c2
        c1, s1 = math.cos(q1), math.sin(q1)
        wx = ax * c1 + az * s1
        wz = -ax * s1 + az * c1
        c0, s0 = math.cos(q0), math.sin(q0)
        out[i, 0] = wx + hx
        out[i, 1] = (c0 * e - s0 * wz) + hy
        out[i, 2] = (s0 * e + c0 * wz) + hz


def knee_positions_in_body(joint_angles: Any, params: DogParameters = PARAMETERS) -> np.ndarray:
    """Closed-form knee joints (origins of the ``<leg>_lower_leg`` frames): ``(..., 12)`` [rad] ->
    ``(..., 4, 3)`` in the body frame [m] (vectorised; equals Pinocchio's, see the tests)."""
    q = as_joint_angles(joint_angles)
    q = q.reshape(*q.shape[:-1], 4, 3)
    k = _leg_constants(params)
    zero = np.zeros(4)
    return _fk_core(q, k["hip"], k["e"], k["l1"], zero, zero)


def foot_positions_in_world(body: BodyPose, joint_angles: Any, params: DogParameters = PARAMETERS) -> np.ndarray:
    """``(4, 3)`` (or ``(..., 4, 3)`` for stacked joint angles) foot-sphere centres in the world [m]."""
    if not isinstance(body, BodyPose):
        raise InvalidInputError("body", "must be a BodyPose", type(body).__name__)
    return body.to_world(foot_positions_in_body(joint_angles, params))


def _wrap_pi(a: np.ndarray) -> np.ndarray:
    return a - _TWO_PI * np.floor((a + math.pi) / _TWO_PI)


def _ik_core(v: np.ndarray, e, l1, fx, l2, bend, lo, hi) -> tuple[np.ndarray, np.ndarray]:
    """Closed-form leg IK. ``v (..., 3)``: targets relative to the hip roll joint, body axes.
    Leg constants broadcast against ``v[..., 0]`` (scalars, or ``(4,)`` for ``(..., 4, 3)``);
    ``lo``/``hi`` against ``v``. Returns angles ``(..., 3)`` (NaN where unreachable) and reasons."""
    vx, vy, vz = v[..., 0], v[..., 1], v[..., 2]
    with np.errstate(invalid="ignore", divide="ignore"):
        finite = np.isfinite(v).all(axis=-1)
        L2 = np.hypot(fx, l2)
        beta = np.arctan2(fx, l2)  # knee angle of the straight leg
        r2 = vy * vy + vz * vz
        e2 = e * e
        inside = r2 < e2
        D = (vx * vx + r2 - e2 - l1 * l1 - L2 * L2) / (2.0 * l1 * L2)
        too_far = D > 1.0 + _REACH_TOLERANCE
        too_close = D < -1.0 - _REACH_TOLERANCE
        q2 = beta + bend * np.arccos(np.clip(D, -1.0, 1.0))
        c2, s2 = np.cos(q2), np.sin(q2)
        psi_k = np.arctan2(fx * c2 - l2 * s2, l1 + fx * s2 + l2 * c2)  # atan2(kx, -kz)
        alpha = np.arctan2(vz, vy)
        delta = np.arccos(np.clip(e / np.sqrt(np.maximum(r2, e2)), -1.0, 1.0))
        lo0, lo1, lo2 = lo[..., 0], lo[..., 1], lo[..., 2]
        hi0, hi1, hi2 = hi[..., 0], hi[..., 1], hi[..., 2]
        knee_bad = (q2 < lo2 - LIMIT_TOLERANCE_RAD) | (q2 > hi2 + LIMIT_TOLERANCE_RAD)
        branches = []
        for sign in (1.0, -1.0):
            q0 = _wrap_pi(alpha + sign * delta)
            wz = -np.sin(q0) * vy + np.cos(q0) * vz
            q1 = psi_k - np.arctan2(vx, -wz)
            q1 = lo1 + np.mod(q1 - lo1, _TWO_PI)  # the representative at or above the lower limit
            q1 = np.where(q1 > lo1 + _TWO_PI - LIMIT_TOLERANCE_RAD, q1 - _TWO_PI, q1)
            reason = np.where(knee_bad, IK_KNEE_LIMIT, IK_OK)
            reason = np.where(q1 > hi1 + LIMIT_TOLERANCE_RAD, IK_PITCH_LIMIT, reason)
            reason = np.where((q0 < lo0 - LIMIT_TOLERANCE_RAD) | (q0 > hi0 + LIMIT_TOLERANCE_RAD), IK_ROLL_LIMIT, reason)
            branches.append((np.stack([q0, q1, q2], axis=-1), reason, wz))
    (qa, ra, wza), (qb, rb, wzb) = branches
    a_first = wza <= wzb  # prefer the foot lower in the hip frame
    pref_q = np.where(a_first[..., None], qa, qb)
    pref_r = np.where(a_first, ra, rb)
    other_q = np.where(a_first[..., None], qb, qa)
    other_r = np.where(a_first, rb, ra)
    use_other = (pref_r != IK_OK) & (other_r == IK_OK)
    q = np.where(use_other[..., None], other_q, pref_q)
    reason = np.where(use_other, IK_OK, np.where(pref_r == IK_OK, IK_OK, np.maximum(pref_r, other_r)))
    reason = np.where(too_close, IK_TOO_CLOSE, reason)
    reason = np.where(too_far, IK_TOO_FAR, reason)
    reason = np.where(inside, IK_INSIDE_HIP, reason)
    reason = np.where(finite, reason, IK_NOT_FINITE).astype(np.int8)
    q = np.clip(q, lo, hi)  # moves solutions by at most LIMIT_TOLERANCE_RAD
    q = np.where((reason == IK_OK)[..., None], q, np.nan)
    return q, reason


@_params_cache
def _scalar_constants(params: DogParameters) -> tuple[tuple[float, ...], ...]:
    """Per-leg constants as Python floats for :func:`_ik_scalar`."""
    k = _leg_constants(params)
    return tuple(
        (*(float(x) for x in k["hip"][i]), float(k["e"][i]), float(k["l1"][i]), float(k["fx"][i]), float(k["l2"][i]),
         float(k["bend"][i]), *(float(x) for x in k["lo"][i]), *(float(x) for x in k["hi"][i]))
        for i in range(4)
    )


@_params_cache
def _scalar_constant_array(params: DogParameters) -> np.ndarray:
    """``(4, 14)`` the per-leg constants of :func:`_scalar_constants` as one array (numba kernels)."""
    return np.array(_scalar_constants(params), dtype=np.float64)


@nb.njit(cache=True)
def _ik_leg_kernel(c, px, py, pz):  # pragma: no cover - compiled
    """One target, one leg (constants ``c (14,)``): :func:`_ik_core`'s algorithm in scalar
    arithmetic, compiled. Returns ``(q0, q1, q2, reason)``."""
    hx, hy, hz, e, l1, fx, l2, bend = c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]
    lo0, lo1, lo2, hi0, hi1, hi2 = c[8], c[9], c[10], c[11], c[12], c[13]
    nan = math.nan
    if not (math.isfinite(px) and math.isfinite(py) and math.isfinite(pz)):
        return nan, nan, nan, IK_NOT_FINITE
    vx, vy, vz = px - hx, py - hy, pz - hz
    r2 = vy * vy + vz * vz
    e2 = e * e
    if r2 < e2:
        return nan, nan, nan, IK_INSIDE_HIP
    L2 = math.hypot(fx, l2)
    D = (vx * vx + r2 - e2 - l1 * l1 - L2 * L2) / (2.0 * l1 * L2)
    if D > 1.0 + _REACH_TOLERANCE:
        return nan, nan, nan, IK_TOO_FAR
    if D < -1.0 - _REACH_TOLERANCE:
        return nan, nan, nan, IK_TOO_CLOSE
    q2 = math.atan2(fx, l2) + bend * math.acos(min(1.0, max(-1.0, D)))
    c2, s2 = math.cos(q2), math.sin(q2)
    psi_k = math.atan2(fx * c2 - l2 * s2, l1 + fx * s2 + l2 * c2)
    alpha = math.atan2(vz, vy)
    delta = math.acos(min(1.0, max(-1.0, e / math.sqrt(max(r2, e2)))))
    tol = LIMIT_TOLERANCE_RAD
    knee_bad = q2 < lo2 - tol or q2 > hi2 + tol
    b_q0 = np.empty(2)
    b_q1 = np.empty(2)
    b_reason = np.empty(2, dtype=np.int64)
    b_wz = np.empty(2)
    for k in range(2):
        sign = 1.0 if k == 0 else -1.0
        a = alpha + sign * delta
        q0 = a - _TWO_PI * math.floor((a + math.pi) / _TWO_PI)
        wz = -math.sin(q0) * vy + math.cos(q0) * vz
        q1 = psi_k - math.atan2(vx, -wz)
        q1 = lo1 + (q1 - lo1) % _TWO_PI
        if q1 > lo1 + _TWO_PI - tol:
            q1 -= _TWO_PI
        if q0 < lo0 - tol or q0 > hi0 + tol:
            reason = IK_ROLL_LIMIT
        elif q1 > hi1 + tol:
            reason = IK_PITCH_LIMIT
        elif knee_bad:
            reason = IK_KNEE_LIMIT
        else:
            reason = IK_OK
        b_q0[k], b_q1[k], b_reason[k], b_wz[k] = q0, q1, reason, wz
    pref, other = (0, 1) if b_wz[0] <= b_wz[1] else (1, 0)
    if b_reason[pref] == IK_OK:
        chosen = pref
    elif b_reason[other] == IK_OK:
        chosen = other
    else:
        return nan, nan, nan, max(b_reason[pref], b_reason[other])
    q0 = min(hi0, max(lo0, b_q0[chosen]))
    q1 = min(hi1, max(lo1, b_q1[chosen]))
    return q0, q1, min(hi2, max(lo2, q2)), IK_OK


@nb.njit(cache=True)
def _ik_feet_kernel(C, P, q, reasons):  # pragma: no cover - compiled
    """Four legs at once: targets ``P (4, 3)`` in the body frame -> ``q (12,)``, ``reasons (4,)``."""
    for i in range(4):
        q0, q1, q2, r = _ik_leg_kernel(C[i], P[i, 0], P[i, 1], P[i, 2])
        q[3 * i] = q0
        q[3 * i + 1] = q1
        q[3 * i + 2] = q2
        reasons[i] = r


@nb.njit(cache=True)
def _ik_legs_near_kernel(C, targets, offset, q, max_change):  # pragma: no cover - compiled
    """For each leg with ``offset[i]``: the closed-form IK (:func:`solve_leg_ik`) of its target
    ``targets[i]`` (body frame [m]) replaces the leg's three angles in ``q (12,)``, unless it is
    unreachable or moves a joint by more than ``max_change`` [rad] (another IK branch). Returns
    how many legs were skipped (the backend's foot-placement noise)."""
    skipped = 0
    for i in range(4):
        if not offset[i]:
            continue
        a, b, c, reason = _ik_leg_kernel(C[i], targets[i, 0], targets[i, 1], targets[i, 2])
        if reason != 0:
            skipped += 1
            continue
        x, y, z = q[3 * i], q[3 * i + 1], q[3 * i + 2]
        if max(abs(a - x), abs(b - y), abs(c - z)) > max_change:
            skipped += 1
            continue
        q[3 * i], q[3 * i + 1], q[3 * i + 2] = a, b, c
    return skipped



def _ik_scalar(i: int, px: float, py: float, pz: float, params: DogParameters) -> tuple[float, float, float, int]:
    """One target, one leg: the same algorithm as :func:`_ik_core` in scalar arithmetic (compiled;
    ~10x faster than the vectorised path for a single target). Returns ``(q0, q1, q2, reason)``."""
    q0, q1, q2, reason = _ik_leg_kernel(_scalar_constant_array(params)[i], float(px), float(py), float(pz))
    return q0, q1, q2, int(reason)


def _as_points(x: Any, field_name: str) -> np.ndarray:
    p = np.asarray(x, dtype=np.float64)
    if p.ndim < 1 or p.shape[-1] != 3:
        raise InvalidInputError(field_name, "must have shape (..., 3) [m]", p.shape)
    return p


def leg_ik(leg: str | int, positions_foot_in_body: Any, params: DogParameters = PARAMETERS) -> LegIK:
    """Closed-form IK of one leg for targets ``(..., 3)`` (foot-sphere centres in the body frame [m]).

    Vectorised: one call answers any number of targets (non-finite targets are reported, not
    raised). Unreachable targets get NaN angles and a reason code; nothing is clipped.
    """
    i = leg_index(leg)
    p = _as_points(positions_foot_in_body, "positions_foot_in_body")
    k = _leg_constants(params)
    q, reason = _ik_core(p - k["hip"][i], k["e"][i], k["l1"][i], k["fx"][i], k["l2"][i], k["bend"][i],
                         k["lo"][i], k["hi"][i])
    return LegIK(joint_angles=q, reason=reason)


def leg_reachable(leg: str | int, positions_foot_in_body: Any, params: DogParameters = PARAMETERS) -> np.ndarray:
    """``(...,)`` bool: can the leg put its foot-sphere centre at each target (body frame [m])?"""
    return leg_ik(leg, positions_foot_in_body, params).reachable


def solve_leg_ik(leg: str | int, position_foot_in_body: Any, params: DogParameters = PARAMETERS) -> np.ndarray:
    """The three joint angles [rad] putting one foot at ``position_foot_in_body (3,)`` [m].

    Raises:
        UnreachableError: no solution within the joint limits.
    """
    i = leg_index(leg)
    p = _as_points(position_foot_in_body, "position_foot_in_body")
    if p.shape != (3,):
        raise InvalidInputError("position_foot_in_body", "must have shape (3,); use leg_ik for many targets", p.shape)
    q0, q1, q2, reason = _ik_scalar(i, float(p[0]), float(p[1]), float(p[2]), params)
    if reason != IK_OK:
        raise UnreachableError((LEG_NAMES[i],), (IK_REASON_NAMES[reason],), p[None])
    return np.array([q0, q1, q2])


def _as_rotations(x: Any) -> np.ndarray:
    R = np.asarray(x, dtype=np.float64)
    if R.ndim < 2 or R.shape[-2:] != (3, 3):
        raise InvalidInputError("body_rotations_to_world", "must have shape (..., 3, 3)", R.shape)
    return R


def stance_ik(
    body_positions_in_world: Any,
    body_rotations_to_world: Any,
    positions_feet_in_world: Any,
    params: DogParameters = PARAMETERS,
) -> StanceIK:
    """Appendix A.1, vectorised: joint angles for body poses with the feet at world positions.

    Args:
        body_positions_in_world: ``(..., 3)`` body origins [m].
        body_rotations_to_world: ``(..., 3, 3)`` body-to-world rotations.
        positions_feet_in_world: ``(..., 4, 3)`` foot-sphere centres [m], ``LEG_NAMES`` order
            (shapes broadcast: one set of footholds for a whole body trajectory works).
    """
    b = _as_points(body_positions_in_world, "body_positions_in_world")
    R = _as_rotations(body_rotations_to_world)
    f = _as_points(positions_feet_in_world, "positions_feet_in_world")
    if f.ndim < 2 or f.shape[-2] != 4:
        raise InvalidInputError("positions_feet_in_world", "must have shape (..., 4, 3) [m]", f.shape)
    # p_body = R^T (p_world - b), batched over the leading axes
    p = np.einsum("...ji,...kj->...ki", R, f - b[..., None, :])
    k = _leg_constants(params)
    q, reason = _ik_core(p - k["hip"], k["e"], k["l1"], k["fx"], k["l2"], k["bend"], k["lo"], k["hi"])
    return StanceIK(joint_angles=q.reshape(*q.shape[:-2], NUM_JOINTS), reason=reason, positions_feet_in_body=p)


def feet_reachable(body: BodyPose, positions_feet_in_world: Any, params: DogParameters = PARAMETERS) -> np.ndarray:
    """``(..., 4)`` bool: with the body at ``body``, can each leg reach its foothold ``(..., 4, 3)``?"""
    if not isinstance(body, BodyPose):
        raise InvalidInputError("body", "must be a BodyPose", type(body).__name__)
    return stance_ik(body.position_in_world, body.rotation, positions_feet_in_world, params).reachable


def joint_angles_for_feet(body: BodyPose, positions_feet_in_world: Any, params: DogParameters = PARAMETERS) -> np.ndarray:
    """Appendix A.1: the 12 joint angles [rad] that put the four foot-sphere centres at
    ``positions_feet_in_world (4, 3)`` [m] with the body at ``body``.

    Raises:
        UnreachableError: naming every leg without a solution.
    """
    if not isinstance(body, BodyPose):
        raise InvalidInputError("body", "must be a BodyPose", type(body).__name__)
    f = _as_points(positions_feet_in_world, "positions_feet_in_world")
    if f.shape != (4, 3):
        raise InvalidInputError("positions_feet_in_world", "must have shape (4, 3); use stance_ik for many poses", f.shape)
    p = np.ascontiguousarray(body.to_body(f), dtype=np.float64)
    q = np.empty(NUM_JOINTS)
    reasons = np.empty(4, dtype=np.int64)
    _ik_feet_kernel(_scalar_constant_array(params), p, q, reasons)
    bad = [(i, int(r)) for i, r in enumerate(reasons) if r != IK_OK]
    if bad:
        raise UnreachableError(tuple(LEG_NAMES[i] for i, _ in bad), tuple(IK_REASON_NAMES[r] for _, r in bad),
                               p[[i for i, _ in bad]])
    return q


# =========================================================================== Pinocchio
@dataclass(frozen=True, eq=False)
class CollisionShape:
    """One collision primitive as Pinocchio's geometry model holds it (plain data).

    Attributes:
        link: URDF link the shape belongs to.
        kind: ``"box"``, ``"sphere"`` or ``"capsule"``.
        size: box: full extents (3,); sphere: (radius,); capsule: (radius, length of the segment).
        position_in_link: ``(3,)`` shape centre in the link frame [m].
        rotation_in_link: ``(3, 3)`` shape axes in the link frame (capsule axis = local z).
    """

    link: str
    kind: str
    size: tuple[float, ...]
    position_in_link: np.ndarray
    rotation_in_link: np.ndarray


def _strip_for_kinematics(root: ET.Element) -> None:
    for link in root.iter("link"):
        for tag in ("visual", "collision"):
            for child in link.findall(tag):
                link.remove(child)


def load_pinocchio_models(urdf_path: Path | str = URDF_PATH) -> tuple[pin.Model, pin.GeometryModel, list[CollisionShape]]:
    """Pinocchio's floating-base model and collision model of the URDF, and the collision shapes.

    Pinocchio parses URDFs with urdfdom, which knows no ``<capsule>`` (PyBullet's extension) and
    prints an error for each. So the kinematic model is built from the file with its visual and
    collision elements removed (kinematics and inertias are untouched), and the collision model
    from the file with each capsule written as a cylinder of the same radius and length, whose
    geometry is then replaced by a ``coal.Capsule``.
    """
    path = Path(urdf_path)
    try:
        text = path.read_text()
        root = ET.fromstring(text)
    except (OSError, ET.ParseError) as exc:
        raise InvalidInputError("urdf_path", f"cannot read the URDF: {exc}", str(path)) from exc
    kin_root = ET.fromstring(text)
    _strip_for_kinematics(kin_root)
    model = pin.buildModelFromXML(ET.tostring(kin_root, encoding="unicode"), pin.JointModelFreeFlyer())

    capsules: dict[str, tuple[float, float]] = {}
    for link in root.iter("link"):
        for child in link.findall("visual"):
            link.remove(child)
        for k, col in enumerate(link.findall("collision")):
            geom = col.find("geometry")
            cap = geom.find("capsule") if geom is not None else None
            if cap is not None:
                radius, length = float(cap.get("radius")), float(cap.get("length"))
                geom.remove(cap)
                ET.SubElement(geom, "cylinder", radius=repr(radius), length=repr(length))
                capsules[f"{link.get('name')}_{k}"] = (radius, length)
    geometry = pin.buildGeomFromUrdfString(model, ET.tostring(root, encoding="unicode"), pin.GeometryType.COLLISION)
    import coal  # shipped with the pin wheel (Pinocchio's collision library)

    shapes: list[CollisionShape] = []
    for obj in geometry.geometryObjects:
        frame = model.frames[obj.parentFrame]
        link_in_joint = frame.placement
        in_link = link_in_joint.inverse() * obj.placement
        g = obj.geometry
        if obj.name in capsules:
            radius, length = capsules[obj.name]
            obj.geometry = coal.Capsule(radius, length / 2.0)
            kind, size = "capsule", (radius, length)
        elif isinstance(g, coal.Box):
            kind, size = "box", tuple(float(x) for x in 2.0 * np.asarray(g.halfSide))
        elif isinstance(g, coal.Sphere):
            kind, size = "sphere", (float(g.radius),)
        else:
            raise InvalidInputError("urdf_path", "unsupported collision geometry", type(g).__name__)
        shapes.append(CollisionShape(link=frame.name, kind=kind, size=size,
                                     position_in_link=np.array(in_link.translation),
                                     rotation_in_link=np.array(in_link.rotation)))
    return model, geometry, shapes


class DogKinematics:
    """The Pinocchio floating-base model of ``urdf/littledog.urdf``.

    Inputs and outputs are plain numpy arrays; ``pin_model`` / ``pin_data`` are exposed for
    callers that want Pinocchio itself. Not thread-safe (one ``pin.Data`` per instance).
    """

    def __init__(self, urdf_path: Path | str = URDF_PATH, params: DogParameters = PARAMETERS) -> None:
        self.urdf_path = Path(urdf_path)
        self.params = params
        self.pin_model, self.collision_model, self.collision_shapes = load_pinocchio_models(self.urdf_path)
        m = self.pin_model
        missing = [n for n in JOINT_NAMES if not m.existJointName(n)]
        if missing:
            raise InvalidInputError("urdf_path", "joints missing from the URDF", missing)
        joints = [m.joints[m.getJointId(n)] for n in JOINT_NAMES]
        self.q_index = np.array([j.idx_q for j in joints])  # JOINT_NAMES order -> Pinocchio q
        self._nq = int(m.nq)
        self.v_index = np.array([j.idx_v for j in joints])
        self.foot_frame_ids = [int(m.getFrameId(n, pin.FrameType.BODY)) for n in FOOT_FRAME_NAMES]
        self.link_frame_ids = {n: m.getFrameId(n, pin.FrameType.BODY) for n in LINK_NAMES}
        bad = [n for n, i in self.link_frame_ids.items() if i >= m.nframes]
        if bad:
            raise InvalidInputError("urdf_path", "links missing from the URDF", bad)
        self._foot_frame_ints = tuple(int(f) for f in self.foot_frame_ids)
        self._leg_v_cols = [self.v_index[3 * i:3 * i + 3] for i in range(4)]
        self._v_cols = np.concatenate([np.arange(6), self.v_index])  # free flyer, then JOINT_NAMES order
        # Pinocchio's joint order is JOINT_NAMES order (the URDF's) here: index with slices (views,
        # the same numbers) instead of the index arrays
        q0, v0 = int(self.q_index[0]), int(self.v_index[0])
        self._q_slice = slice(q0, q0 + NUM_JOINTS) if np.array_equal(self.q_index, np.arange(q0, q0 + NUM_JOINTS)) else None
        self._v_identity = bool(np.array_equal(self._v_cols, np.arange(m.nv)))
        armature = np.zeros(m.nv)
        armature[self.v_index] = params.reflected_inertia()
        m.armature = armature  # reflected motor inertia (the URDF has no field for it)
        self.pin_data = m.createData()
        self._statics: tuple[np.ndarray, float, np.ndarray] | None = self._closed_form_statics()

    def _closed_form_statics(self) -> tuple[np.ndarray, float, np.ndarray] | None:
        """The constants of the compiled statics (:func:`_statics_kernel`, used by
        :meth:`stance_forces_and_torques` and :meth:`center_of_mass_in_world` in the control
        loop) when they describe this model: checked against Pinocchio at a few configurations
        (a URDF that is not the parameter table's keeps the Pinocchio path)."""
        p = self.params
        statics = (_statics_constant_array(p), float(p.body_mass_kg), np.array(self.pin_model.gravity.linear, dtype=np.float64))
        rng = np.random.default_rng(0)
        lo = np.concatenate([g.lower_limits for g in p.legs()])
        hi = np.concatenate([g.upper_limits for g in p.legs()])
        for _ in range(3):
            body = BodyPose.from_rpy(rng.uniform(-0.5, 0.5, 3), *rng.uniform(-0.3, 0.3, 3))
            q = rng.uniform(lo, hi)
            shares = rng.uniform(0.3, 1.0, 4)
            f_ref, tau_ref = self._stance_statics_pinocchio(body, q, shares)
            forces, tau = np.empty((4, 3)), np.empty(NUM_JOINTS)
            ok = _statics_kernel(statics[0], statics[1], body.rotation, q, shares, statics[2], forces, tau)
            com = np.empty(3)
            total = _com_kernel(statics[0], statics[1], q, com)
            com_ref = np.array(pin.centerOfMass(self.pin_model, self.pin_data, self.configuration(body, q)))
            if (not ok or abs(total - float(pin.computeTotalMass(self.pin_model))) > 1e-9
                    or np.abs(forces - f_ref).max() > 1e-8 or np.abs(tau - tau_ref).max() > 1e-8
                    or np.abs(body.position_in_world + body.rotation @ com - com_ref).max() > 1e-10):
                return None
        return statics

    # ------------------------------------------------------------------ configuration
    def configuration(self, body: BodyPose, joint_angles: Any) -> np.ndarray:
        """Pinocchio configuration ``q (19,)``: ``[x y z qx qy qz qw]`` then the joints."""
        if not isinstance(body, BodyPose):
            raise InvalidInputError("body", "must be a BodyPose", type(body).__name__)
        qj = as_joint_angles(joint_angles)
        if qj.shape != (NUM_JOINTS,):
            raise InvalidInputError("joint_angles", f"must have shape ({NUM_JOINTS},)", qj.shape)
        q = np.empty(self._nq)
        q[:3] = body.position_in_world
        q[3:7] = body.quaternion_xyzw
        if self._q_slice is not None:
            q[self._q_slice] = qj
        else:
            q[self.q_index] = qj
        return q

    def _update(self, body: BodyPose, joint_angles: Any) -> None:
        pin.framesForwardKinematics(self.pin_model, self.pin_data, self.configuration(body, joint_angles))

    # ------------------------------------------------------------------ forward kinematics
    def foot_positions_in_world(self, body: BodyPose, joint_angles: Any) -> np.ndarray:
        """``(4, 3)`` foot-sphere centres in the world [m]."""
        self._update(body, joint_angles)
        return np.stack([self.pin_data.oMf[i].translation for i in self.foot_frame_ids])

    def foot_positions_in_body(self, joint_angles: Any) -> np.ndarray:
        """``(4, 3)`` foot-sphere centres in the body frame [m]."""
        return self.foot_positions_in_world(BodyPose.identity(), joint_angles)

    def link_placements_in_world(self, body: BodyPose, joint_angles: Any) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """``{link: (position (3,), rotation (3, 3))}`` of every URDF link frame in the world."""
        self._update(body, joint_angles)
        out = {}
        for name, i in self.link_frame_ids.items():
            M = self.pin_data.oMf[i]
            out[name] = (np.array(M.translation), np.array(M.rotation))
        return out

    def collision_placements_in_world(self, body: BodyPose, joint_angles: Any) -> list[tuple[np.ndarray, np.ndarray]]:
        """World ``(position, rotation)`` of every entry of :attr:`collision_shapes`."""
        self._update(body, joint_angles)
        out = []
        for shape in self.collision_shapes:
            M = self.pin_data.oMf[self.link_frame_ids[shape.link]]
            out.append((M.rotation @ shape.position_in_link + M.translation, M.rotation @ shape.rotation_in_link))
        return out

    # ------------------------------------------------------------------ Jacobians
    def leg_jacobians_in_body(self, joint_angles: Any) -> np.ndarray:
        """``(4, 3, 3)``: ``J[i] = d position_foot_i_in_body / d (roll, pitch, knee)_i``."""
        q = self.configuration(BodyPose.identity(), joint_angles)
        pin.computeJointJacobians(self.pin_model, self.pin_data, q)
        pin.updateFramePlacements(self.pin_model, self.pin_data)
        J = np.empty((4, 3, 3))
        for i, fid in enumerate(self.foot_frame_ids):
            Jf = pin.getFrameJacobian(self.pin_model, self.pin_data, int(fid), pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
            J[i] = Jf[:3, self._leg_v_cols[i]]
        return J

    def foot_jacobians_in_world(self, body: BodyPose, joint_angles: Any) -> np.ndarray:
        """``(4, 3, 18)``: foot-centre velocity in the world = ``J[i] @ v``, with
        ``v = [v_body (3), omega_body (3)]`` in body axes (Pinocchio's free flyer) followed by the
        12 joint rates in ``JOINT_NAMES`` order."""
        q = self.configuration(body, joint_angles)
        pin.computeJointJacobians(self.pin_model, self.pin_data, q)
        pin.updateFramePlacements(self.pin_model, self.pin_data)
        cols = self._v_cols
        J = np.empty((4, 3, 6 + NUM_JOINTS))
        for i, fid in enumerate(self.foot_frame_ids):
            Jf = pin.getFrameJacobian(self.pin_model, self.pin_data, int(fid), pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
            J[i] = Jf[:3, cols]
        return J

    # ------------------------------------------------------------------ mass properties
    @property
    def total_mass_kg(self) -> float:
        return float(pin.computeTotalMass(self.pin_model))

    def center_of_mass_in_world(self, body: BodyPose, joint_angles: Any) -> np.ndarray:
        """``(3,)`` whole-robot centre of mass [m] (compiled closed form when it matches the
        model, see :meth:`_closed_form_statics`; Pinocchio otherwise)."""
        if self._statics is not None and isinstance(body, BodyPose):
            q = np.asarray(joint_angles, dtype=np.float64)
            if q.shape == (NUM_JOINTS,):
                out = np.empty(3)
                if _com_in_world_kernel(self._statics[0], self._statics[1], np.ascontiguousarray(q), body.rotation,
                                        body.position_in_world, out):
                    return out
        return np.array(pin.centerOfMass(self.pin_model, self.pin_data, self.configuration(body, joint_angles)))

    def inertia_about_com_in_world(self, body: BodyPose, joint_angles: Any) -> np.ndarray:
        """``(3, 3)`` whole-robot rotational inertia about its centre of mass, world axes [kg m^2]."""
        q = self.configuration(body, joint_angles)
        pin.ccrba(self.pin_model, self.pin_data, q, np.zeros(self.pin_model.nv))
        return np.array(self.pin_data.Ig.inertia)

    def mass_matrix(self, body: BodyPose, joint_angles: Any) -> np.ndarray:
        """``(18, 18)`` joint-space inertia matrix (velocity layout of :meth:`foot_jacobians_in_world`),
        with the reflected motor inertia on the joint diagonal. Its joint block is the fixed-base
        mass matrix."""
        M = pin.crba(self.pin_model, self.pin_data, self.configuration(body, joint_angles))
        M = np.triu(M) + np.triu(M, 1).T
        cols = self._v_cols
        return M[np.ix_(cols, cols)]

    def gravity_torques(self, body: BodyPose, joint_angles: Any) -> np.ndarray:
        """``(18,)`` generalized gravity ``g(q)`` (base wrench in body axes, then the 12 joints)."""
        g = pin.computeGeneralizedGravity(self.pin_model, self.pin_data, self.configuration(body, joint_angles))
        return np.concatenate([g[:6], g[self.v_index]])

    def static_stance_torques(self, body: BodyPose, joint_angles: Any, stance: Any = (True, True, True, True)) -> np.ndarray:
        """``(12,)`` joint torques [N m] holding the robot still on point feet (the stance legs), with
        the least-squares foot forces that balance gravity (no friction limits checked).

        Solves ``g(q) = S^T tau + sum_i J_i^T f_i`` for the forces ``f`` from the six base rows
        (minimum norm), then ``tau`` from the joint rows. Swing legs carry no force.
        ``stance`` may also hold load shares in [0, 1] (see :meth:`stance_forces_and_torques`).
        """
        return self.stance_forces_and_torques(body, joint_angles, stance)[1]

    def stance_forces_and_torques(self, body: BodyPose, joint_angles: Any, load_shares: Any) -> tuple[np.ndarray, np.ndarray]:
        """Static foot forces ``(4, 3)`` [N, world axes, on the feet] and joint torques ``(12,)``
        [N m] that hold the robot still against gravity, with each foot's share of the load
        weighted: ``load_shares (4,)`` in [0, 1] (booleans allowed), 0 = the foot carries nothing
        (a swing leg), 1 = a full stance foot; in between the foot is being loaded or unloaded.

        Minimises ``sum_i |f_i|^2 / s_i^2`` subject to the six base rows of
        ``g(q) = S^T tau + sum_i J_i^T f_i`` (with ``f_i = s_i y_i``: the minimum-norm ``y``), then
        ``tau`` from the joint rows; no friction cone or unilateral limit is imposed.
        """
        s = np.asarray(load_shares, dtype=np.float64)
        shares = s.tolist() if s.shape == (4,) else None
        if shares is None or not all(0.0 <= v <= 1.0 for v in shares) or not any(v > 0.0 for v in shares):
            raise InvalidInputError("load_shares", "must be 4 numbers in [0, 1], at least one > 0", np.asarray(load_shares).tolist())
        if self._statics is not None and isinstance(body, BodyPose) and sum(v != 0.0 for v in shares) >= 3:
            qj = np.asarray(joint_angles, dtype=np.float64)
            if qj.shape == (NUM_JOINTS,):
                forces, tau = np.empty((4, 3)), np.empty(NUM_JOINTS)
                C, body_mass, gravity = self._statics
                # False: singular normal equations or non-finite input (the Pinocchio path raises)
                if _statics_kernel(C, body_mass, body.rotation, np.ascontiguousarray(qj), s, gravity, forces, tau):
                    return forces, tau
        return self._stance_statics_pinocchio(body, joint_angles, s)

    def _stance_statics_pinocchio(self, body: BodyPose, joint_angles: Any, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`stance_forces_and_torques` with Pinocchio (gravity, frame Jacobians) and numpy."""
        shares = s.tolist()
        q = self.configuration(body, joint_angles)
        model, data = self.pin_model, self.pin_data
        g_full = pin.computeGeneralizedGravity(model, data, q)
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        cols = self._v_cols
        identity = self._v_identity
        g = g_full if identity else g_full[cols]
        J = np.zeros((4, 3, 6 + NUM_JOINTS))
        lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        for i, fid in enumerate(self._foot_frame_ints):
            if shares[i] > 0.0:
                Jf = pin.getFrameJacobian(model, data, fid, lwa)
                J[i] = Jf[:3] if identity else Jf[:3, cols]
        A = (J[:, :, :6] * s[:, None, None]).transpose(2, 0, 1).reshape(6, 12)  # base rows, scaled columns
        y = None
        if sum(v != 0.0 for v in shares) >= 3:  # the base rows have full rank: minimum norm by the normal equations
            try:
                y = A.T @ np.linalg.solve(A @ A.T, g[:6])
            except np.linalg.LinAlgError:  # collinear feet
                y = None
        if y is None:
            y, *_ = np.linalg.lstsq(A, g[:6], rcond=None)
        forces = y.reshape(4, 3) * s[:, None]
        tau = g[6:] - np.einsum("kij,ki->j", J[:, :, 6:], forces)
        return forces, tau


# --------------------------------------------------------------------------- compiled statics
def _statics_constant_array(params: DogParameters) -> np.ndarray:
    """``(4, 24)`` per-leg constants of :func:`_statics_kernel`: the hip-roll joint in the body,
    the hip-pitch joint in the hip, the knee in the upper leg, the foot centre in the lower leg,
    the three links' centres of mass in their own frames [m], and their masses [kg]."""
    rows = []
    for g in params.legs():
        rows.append(np.concatenate([
            g.position_hip_roll_in_body, g.position_hip_pitch_in_hip, g.position_knee_in_upper_leg,
            g.position_foot_in_lower_leg, (0.0, g.side * params.hip_com_lateral_m, 0.0),
            (0.0, 0.0, params.upper_leg_com_z_m), (0.0, 0.0, params.lower_leg_com_z_m),
            (params.hip_mass_kg, params.upper_leg_mass_kg, params.lower_leg_mass_kg)]))
    out = np.ascontiguousarray(np.array(rows, dtype=np.float64))
    out.setflags(write=False)
    return out


@nb.njit(cache=True, inline="always")
def _rot_apply(r00, r01, r02, r10, r11, r12, r20, r21, r22, x, y, z):  # pragma: no cover - compiled
    return (r00 * x + r01 * y + r02 * z, r10 * x + r11 * y + r12 * z, r20 * x + r21 * y + r22 * z)


@nb.njit(cache=True)
def _statics_points_kernel(C, q, pts, axes):  # pragma: no cover - compiled
    """Body-frame points of each leg ``pts (4, 7, 3)``: hip-roll, hip-pitch and knee joint
    origins, the hip, upper-leg and lower-leg centres of mass, the foot centre; the joints'
    axes ``axes (4, 3, 3)`` (roll x, pitch y turned by the roll, knee = pitch axis). Scalar
    arithmetic (no temporaries)."""
    for i in range(4):
        c0, s0 = math.cos(q[3 * i]), math.sin(q[3 * i])
        c1, s1 = math.cos(q[3 * i + 1]), math.sin(q[3 * i + 1])
        c2, s2 = math.cos(q[3 * i + 2]), math.sin(q[3 * i + 2])
        # R0 = Rx(q0) = [[1, 0, 0], [0, c0, -s0], [0, s0, c0]]; R01 = R0 Ry(q1); R012 = R01 Ry(q2)
        a00, a01, a02 = c1, 0.0, s1
        a10, a11, a12 = s0 * s1, c0, -s0 * c1
        a20, a21, a22 = -c0 * s1, s0, c0 * c1
        b00, b01, b02 = a00 * c2 - a02 * s2, a01, a00 * s2 + a02 * c2
        b10, b11, b12 = a10 * c2 - a12 * s2, a11, a10 * s2 + a12 * c2
        b20, b21, b22 = a20 * c2 - a22 * s2, a21, a20 * s2 + a22 * c2
        hx, hy, hz = C[i, 0], C[i, 1], C[i, 2]
        x, y, z = _rot_apply(1.0, 0.0, 0.0, 0.0, c0, -s0, 0.0, s0, c0, C[i, 3], C[i, 4], C[i, 5])
        o1x, o1y, o1z = hx + x, hy + y, hz + z
        x, y, z = _rot_apply(a00, a01, a02, a10, a11, a12, a20, a21, a22, C[i, 6], C[i, 7], C[i, 8])
        o2x, o2y, o2z = o1x + x, o1y + y, o1z + z
        pts[i, 0, 0], pts[i, 0, 1], pts[i, 0, 2] = hx, hy, hz
        pts[i, 1, 0], pts[i, 1, 1], pts[i, 1, 2] = o1x, o1y, o1z
        pts[i, 2, 0], pts[i, 2, 1], pts[i, 2, 2] = o2x, o2y, o2z
        x, y, z = _rot_apply(1.0, 0.0, 0.0, 0.0, c0, -s0, 0.0, s0, c0, C[i, 12], C[i, 13], C[i, 14])
        pts[i, 3, 0], pts[i, 3, 1], pts[i, 3, 2] = hx + x, hy + y, hz + z
        x, y, z = _rot_apply(a00, a01, a02, a10, a11, a12, a20, a21, a22, C[i, 15], C[i, 16], C[i, 17])
        pts[i, 4, 0], pts[i, 4, 1], pts[i, 4, 2] = o1x + x, o1y + y, o1z + z
        x, y, z = _rot_apply(b00, b01, b02, b10, b11, b12, b20, b21, b22, C[i, 18], C[i, 19], C[i, 20])
        pts[i, 5, 0], pts[i, 5, 1], pts[i, 5, 2] = o2x + x, o2y + y, o2z + z
        x, y, z = _rot_apply(b00, b01, b02, b10, b11, b12, b20, b21, b22, C[i, 9], C[i, 10], C[i, 11])
        pts[i, 6, 0], pts[i, 6, 1], pts[i, 6, 2] = o2x + x, o2y + y, o2z + z
        axes[i, 0, 0], axes[i, 0, 1], axes[i, 0, 2] = 1.0, 0.0, 0.0
        axes[i, 1, 0], axes[i, 1, 1], axes[i, 1, 2] = 0.0, c0, s0
        axes[i, 2, 0], axes[i, 2, 1], axes[i, 2, 2] = a01, a11, a21


@nb.njit(cache=True)
def _com_kernel(C, body_mass, q, com):  # pragma: no cover - compiled
    """Whole-body centre of mass in the body frame ``com (3,)`` [m] (the body's own at its origin);
    returns the total mass [kg]."""
    pts = np.empty((4, 7, 3))
    axes = np.empty((4, 3, 3))
    _statics_points_kernel(C, q, pts, axes)
    return _com_from_points(C, body_mass, pts, com)


@nb.njit(cache=True)
def _com_from_points(C, body_mass, pts, com):  # pragma: no cover - compiled
    """:func:`_com_kernel` from the leg points of :func:`_statics_points_kernel`."""
    total = body_mass
    for k in range(3):
        com[k] = 0.0
    for i in range(4):
        for l in range(3):
            m = C[i, 21 + l]
            total += m
            for k in range(3):
                com[k] += m * pts[i, 3 + l, k]
    for k in range(3):
        com[k] /= total
    return total


@nb.njit(cache=True)
def _com_in_world_kernel(C, body_mass, q, R, position, out):  # pragma: no cover - compiled
    """Whole-body centre of mass in the world ``out (3,)`` [m]; False if not finite."""
    com = np.empty(3)
    _com_kernel(C, body_mass, q, com)
    for k in range(3):
        out[k] = position[k] + (R[k, 0] * com[0] + R[k, 1] * com[1] + R[k, 2] * com[2])
    return math.isfinite(out[0]) and math.isfinite(out[1]) and math.isfinite(out[2])


@nb.njit(cache=True)
def _statics_kernel(C, body_mass, R, q, shares, gravity_in_world, forces, tau):  # pragma: no cover - compiled
    """The static stance of :meth:`DogKinematics.stance_forces_and_torques` in closed form: foot
    forces ``forces (4, 3)`` (world axes) minimising ``sum |f_i|^2 / s_i^2`` under the six
    rigid-body balance equations, then the joint torques ``tau (12,)`` that hold the legs against
    gravity and those forces. Works in the body frame (``R`` body-to-world). Returns False when the
    6 x 6 normal equations are singular (the caller falls back to least squares)."""
    pts = np.empty((4, 7, 3))
    axes = np.empty((4, 3, 3))
    _statics_points_kernel(C, q, pts, axes)
    gb = np.empty(3)  # gravity [m/s^2] in the body frame: R^T g
    for k in range(3):
        gb[k] = R[0, k] * gravity_in_world[0] + R[1, k] * gravity_in_world[1] + R[2, k] * gravity_in_world[2]
    com = np.empty(3)
    total = _com_from_points(C, body_mass, pts, com)
    weight = np.empty(3)  # the whole robot's weight [N], body axes
    for k in range(3):
        weight[k] = total * gb[k]
    # A (6 x 12): top [I I I I], bottom [p_i]x; W = diag(s_i^2); b = -(weight, com x weight)
    A = np.zeros((6, 12))
    for i in range(4):
        px, py, pz = pts[i, 6, 0], pts[i, 6, 1], pts[i, 6, 2]
        c = 3 * i
        A[0, c] = 1.0
        A[1, c + 1] = 1.0
        A[2, c + 2] = 1.0
        A[3, c + 1] = -pz
        A[3, c + 2] = py
        A[4, c] = pz
        A[4, c + 2] = -px
        A[5, c] = -py
        A[5, c + 1] = px
    b = np.empty(6)
    b[0], b[1], b[2] = -weight[0], -weight[1], -weight[2]
    b[3] = -(com[1] * weight[2] - com[2] * weight[1])
    b[4] = -(com[2] * weight[0] - com[0] * weight[2])
    b[5] = -(com[0] * weight[1] - com[1] * weight[0])
    w = np.empty(12)
    for i in range(4):
        for k in range(3):
            w[3 * i + k] = shares[i] * shares[i]
    M = np.zeros((6, 6))
    for r in range(6):
        for s in range(6):
            acc = 0.0
            for c in range(12):
                acc += A[r, c] * w[c] * A[s, c]
            M[r, s] = acc
    # Gaussian elimination with partial pivoting
    lam = b.copy()
    for col in range(6):
        piv = col
        best = abs(M[col, col])
        for r in range(col + 1, 6):
            if abs(M[r, col]) > best:
                best = abs(M[r, col])
                piv = r
        if best <= 1e-12 * (1.0 + abs(M[0, 0])):
            return False
        if piv != col:
            for s in range(6):
                M[col, s], M[piv, s] = M[piv, s], M[col, s]
            lam[col], lam[piv] = lam[piv], lam[col]
        for r in range(col + 1, 6):
            f = M[r, col] / M[col, col]
            if f != 0.0:
                for s in range(col, 6):
                    M[r, s] -= f * M[col, s]
                lam[r] -= f * lam[col]
    for col in range(5, -1, -1):
        acc = lam[col]
        for s in range(col + 1, 6):
            acc -= M[col, s] * lam[s]
        lam[col] = acc / M[col, col]
    F = np.empty((4, 3))  # body axes
    for i in range(4):
        for k in range(3):
            acc = 0.0
            for r in range(6):
                acc += A[r, 3 * i + k] * lam[r]
            F[i, k] = w[3 * i + k] * acc
    for i in range(4):
        for k in range(3):
            forces[i, k] = R[k, 0] * F[i, 0] + R[k, 1] * F[i, 1] + R[k, 2] * F[i, 2]
        # joint j of leg i: tau = -a_j . (sum over its distal links (c_l - o_j) x m_l gb + (p - o_j) x F_i)
        for j in range(3):
            ox, oy, oz = pts[i, j, 0], pts[i, j, 1], pts[i, j, 2]
            mx, my, mz = 0.0, 0.0, 0.0
            for l in range(j, 3):
                m = C[i, 21 + l]
                dx, dy, dz = pts[i, 3 + l, 0] - ox, pts[i, 3 + l, 1] - oy, pts[i, 3 + l, 2] - oz
                gx, gy, gz = m * gb[0], m * gb[1], m * gb[2]
                mx += dy * gz - dz * gy
                my += dz * gx - dx * gz
                mz += dx * gy - dy * gx
            dx, dy, dz = pts[i, 6, 0] - ox, pts[i, 6, 1] - oy, pts[i, 6, 2] - oz
            fx, fy, fz = F[i, 0], F[i, 1], F[i, 2]
            mx += dy * fz - dz * fy
            my += dz * fx - dx * fz
            mz += dx * fy - dy * fx
            tau[3 * i + j] = -(axes[i, j, 0] * mx + axes[i, j, 1] * my + axes[i, j, 2] * mz)
    for j in range(12):
        if not math.isfinite(tau[j]):
            return False
    for i in range(4):
        for k in range(3):
            if not math.isfinite(forces[i, k]):
                return False
    return True


@functools.lru_cache(maxsize=1)
def default_kinematics() -> DogKinematics:
    """The shared :class:`DogKinematics` of ``urdf/littledog.urdf`` (built on first use)."""
    return DogKinematics()


def leg_jacobians_in_body(joint_angles: Any) -> np.ndarray:
    """``(4, 3, 3)`` leg Jacobians (foot centre in the body frame w.r.t. the leg's joints), from
    the shared Pinocchio model."""
    return default_kinematics().leg_jacobians_in_body(joint_angles)


def standing_body_height_m(params: DogParameters = PARAMETERS) -> float:
    """Height [m] of the body origin above flat ground in the standing pose with a level body:
    mean depth of the foot-sphere centres below the body plus the foot radius."""
    feet = foot_positions_in_body(params.standing_joint_angles(), params)
    return float(-feet[:, 2].mean() + params.foot_radius_m)
