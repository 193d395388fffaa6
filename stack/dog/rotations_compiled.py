"""Compiled (numba) rotation helpers for the control loop's kernels, bit-identical to their numpy
counterparts where numpy rounds in :mod:`stack._blas_order`'s orders (tests):

* :func:`rotation_from_vector_kernel` -- ``stack.walk.bumpers.rotation_from_vector`` (Rodrigues);
* :func:`quaternion_from_rotation_kernel` -- :func:`stack.dog.model.quaternion_xyzw_from_rotation`;
* :func:`pose_rotation_kernel` -- what :class:`~stack.dog.model.BodyPose` stores for a quaternion
  (the normalised quaternion and its rotation matrix, ``BodyPose.__post_init__``);
* :func:`pose_kernel` -- all of ``BodyPose.__post_init__`` (its checks, copies, quaternion and
  rotation), for ``BodyPose._exact``.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from stack._blas_order import dot3, dot4

__all__ = ["rotation_from_vector_kernel", "quaternion_from_rotation_kernel", "pose_rotation_kernel", "pose_kernel"]


@nb.njit(cache=True)
def rotation_from_vector_kernel(vx, vy, vz, R):  # pragma: no cover - compiled
    """``R (3, 3)``: the rotation of the rotation vector ``(vx, vy, vz)`` [rad] (Rodrigues:
    ``I + sin(a) K + (1 - cos(a)) K K``; the identity below 1e-12 rad)."""
    angle = math.sqrt(dot3(vx, vy, vz, vx, vy, vz))
    if angle < 1e-12:
        for i in range(3):
            for j in range(3):
                R[i, j] = 1.0 if i == j else 0.0
        return
    kx, ky, kz = vx / angle, vy / angle, vz / angle
    K = np.array(((0.0, -kz, ky), (kz, 0.0, -kx), (-ky, kx, 0.0)))
    s, c1 = math.sin(angle), 1.0 - math.cos(angle)
    for i in range(3):
        for j in range(3):
            kk = dot3(K[i, 0], K[i, 1], K[i, 2], K[0, j], K[1, j], K[2, j])
            R[i, j] = ((1.0 if i == j else 0.0) + s * K[i, j]) + c1 * kk


@nb.njit(cache=True)
def quaternion_from_rotation_kernel(R, quaternion):  # pragma: no cover - compiled
    """``quaternion (4,)``: the unit quaternion ``(x, y, z, w)``, ``w >= 0``, of ``R (3, 3)``."""
    t = (R[0, 0] + R[1, 1]) + R[2, 2]
    if t > 0.0:
        s = 2.0 * math.sqrt(t + 1.0)
        quaternion[0] = (R[2, 1] - R[1, 2]) / s
        quaternion[1] = (R[0, 2] - R[2, 0]) / s
        quaternion[2] = (R[1, 0] - R[0, 1]) / s
        quaternion[3] = 0.25 * s
    else:
        i = 0
        if R[1, 1] > R[i, i]:
            i = 1
        if R[2, 2] > R[i, i]:
            i = 2
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(max(1.0 + R[i, i] - R[j, j] - R[k, k], 1e-300))
        quaternion[i] = 0.25 * s
        quaternion[j] = (R[j, i] + R[i, j]) / s
        quaternion[k] = (R[k, i] + R[i, k]) / s
        quaternion[3] = (R[k, j] - R[j, k]) / s
    x, y, z, w = quaternion[0], quaternion[1], quaternion[2], quaternion[3]
    n = math.sqrt(dot4(x, y, z, w, x, y, z, w))
    x, y, z, w = x / n, y / n, z / n, w / n
    if w < 0.0:
        x, y, z, w = -x, -y, -z, -w
    quaternion[0], quaternion[1], quaternion[2], quaternion[3] = x, y, z, w


@nb.njit(cache=True)
def pose_rotation_kernel(quaternion, R):  # pragma: no cover - compiled
    """What ``BodyPose(quaternion_xyzw=quaternion)`` stores: ``quaternion`` normalised in place
    and its rotation ``R (3, 3)`` (:func:`~stack.dog.model.rotation_from_quaternion_xyzw`)."""
    x, y, z, w = quaternion[0], quaternion[1], quaternion[2], quaternion[3]
    n = math.sqrt(dot4(x, y, z, w, x, y, z, w))
    x, y, z, w = x / n, y / n, z / n, w / n
    quaternion[0], quaternion[1], quaternion[2], quaternion[3] = x, y, z, w
    n = math.sqrt(((x * x + y * y) + z * z) + w * w)
    x, y, z, w = x / n, y / n, z / n, w / n
    R[0, 0], R[0, 1], R[0, 2] = 1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)
    R[1, 0], R[1, 1], R[1, 2] = 2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)
    R[2, 0], R[2, 1], R[2, 2] = 2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)


@nb.njit(cache=True)
def pose_kernel(position, quaternion, p_out, q_out, R):  # pragma: no cover - compiled
    """What ``BodyPose(position_in_world=position, quaternion_xyzw=quaternion)`` stores, into
    ``p_out (3,)``, ``q_out (4,)`` and ``R (3, 3)``: the position copied, the quaternion normalised
    by ``sqrt(q @ q)`` (numpy's ``dot`` order), its rotation (:func:`pose_rotation_kernel`).
    Returns False (outputs undefined) where ``__post_init__`` raises: a non-finite position, or a
    quaternion whose norm is not finite or below 1e-9."""
    for i in range(3):
        if not math.isfinite(position[i]):
            return False
        p_out[i] = position[i]
    x, y, z, w = quaternion[0], quaternion[1], quaternion[2], quaternion[3]
    n = math.sqrt(dot4(x, y, z, w, x, y, z, w))
    if not math.isfinite(n) or n < 1e-9:
        return False
    q_out[0], q_out[1], q_out[2], q_out[3] = x, y, z, w
    pose_rotation_kernel(q_out, R)
    return True
