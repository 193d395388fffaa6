"""The measured-pose body guard: virtual bumpers on the body box queried at the *measured* pose
(our addition to appendix E; ``docs/walk_controllers.md``).

Appendix E's bumpers move the desired body away from the terrain when the *commanded*
configuration penetrates it. On the modular rocks most falls are grazes of a balanced robot
whose measured body is 1-2 cm below and up to 0.1 rad off its command late in a flight phase
(``docs/walking.md``): the commanded box is clear, so those bumpers never act. The guard puts the
body's six bumper spheres, grown by :attr:`BodyGuardConfig.margin_m`, at the measured pose after
every tick. Their summed force lifts the body target (z only, as in appendix E) and their torque
turns it about its origin; the correction is a leaky integrator with the bumpers' gains that
relaxes back to the plan once the box is clear. The body controller's integrators then take the
measured body after the raised target.

Plain arrays only: the sphere-vs-terrain query is the bumpers' grid query
(``stack.terrain.queries``), with the wrench summed in one compiled call.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np

from stack.dog.model import PARAMETERS, BodyPose, DogParameters
from stack.errors import InvalidInputError
from stack.dog.rotations_compiled import pose_rotation_kernel, quaternion_from_rotation_kernel, rotation_from_vector_kernel
from stack.terrain.heightmap import Heightmap
from stack.terrain.queries import _closest_points_kernel
from stack.walk.bumpers import default_bumper_spheres

__all__ = ["BodyGuardConfig", "MeasuredBodyGuard"]


@dataclass(frozen=True, kw_only=True)
class BodyGuardConfig:
    """Settings of :class:`MeasuredBodyGuard` (per 10 ms tick where a gain is per tick).

    Attributes:
        margin_m: how far the body's bumper spheres (2 cm spheres in the box's lower corners and
            lower side edges) are grown [m]; 0.03: the guard acts once the measured box is within
            3 cm of the terrain. Modular rocks, 10 starts x seeds 10-19: without the guard 37,
            1 cm 34, 2 cm 49, 3 cm 60, 4 cm 54 of 100 reached; seeds 0-9: without 33, 2 cm 45,
            3 cm 56 (a first numpy version); this implementation at 3 cm: 50 and 51 of 100 on
            seeds 0-9 and 10-19 (``docs/walking.md``).
        position_gain_m_per_n: body-target lift per tick per N of the spheres' summed z force;
            2e-4 (the bumpers' gain: 1 mm of penetration lifts the target 0.2 mm per tick).
        rotation_gain_rad_per_n_m: body-target rotation per tick per N m of their torque
            (world axes); 0.01 (the bumpers' gain).
        stiffness_n_per_m: virtual force per metre of penetration; 1000 (the bumpers').
        release_time_s: time constant of the relaxation back to the plan [s]; 0.5.
        max_lift_m: largest lift [m]; 0.02.
        max_rotation_rad: largest rotation [rad]; 0.1.
        rotation: turn the target as well as lift it; True.
    """

    margin_m: float = 0.03
    position_gain_m_per_n: float = 2e-4
    rotation_gain_rad_per_n_m: float = 0.01
    stiffness_n_per_m: float = 1000.0
    release_time_s: float = 0.5
    max_lift_m: float = 0.02
    max_rotation_rad: float = 0.1
    rotation: bool = True

    def __post_init__(self) -> None:
        for name in ("margin_m", "position_gain_m_per_n", "rotation_gain_rad_per_n_m", "stiffness_n_per_m",
                     "release_time_s", "max_lift_m", "max_rotation_rad"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0.0:
                raise InvalidInputError(name, "must be a finite number >= 0", v)
        if self.release_time_s <= 0.0:
            raise InvalidInputError("release_time_s", "must be > 0 [s]", self.release_time_s)
        if not isinstance(self.rotation, bool):
            raise InvalidInputError("rotation", "must be True or False", self.rotation)


class MeasuredBodyGuard:
    """Lifts and turns the body target while the measured body box comes near the terrain.

    ``heightmap``: the terrain (the bumpers' grid query, ``stack.terrain.queries``). Call
    :meth:`update` after every backend tick with the measured body pose, :meth:`apply` to the next
    tick's body target. ~10 µs per tick.
    """

    def __init__(self, heightmap: Heightmap, config: BodyGuardConfig = BodyGuardConfig(), *,
                 params: DogParameters = PARAMETERS) -> None:
        if not isinstance(heightmap, Heightmap):
            raise InvalidInputError("heightmap", "must be a Heightmap", type(heightmap).__name__)
        if not isinstance(config, BodyGuardConfig):
            raise InvalidInputError("config", "must be a BodyGuardConfig", type(config).__name__)
        self.config = config
        self.heightmap = heightmap
        spheres = [s for s in default_bumper_spheres(params, margin_m=config.margin_m) if s.link == "body"]
        self.offsets_in_body_m = np.stack([s.offset_in_link for s in spheres])  # (6, 3) sphere centres
        self.radii_m = np.array([s.radius_m for s in spheres])
        self._reach_m = float(self.radii_m.max())
        self._heights = np.ascontiguousarray(heightmap.heights_m)
        self._res = float(heightmap.resolution_m)
        self._origin = np.asarray(heightmap.origin_in_world, dtype=np.float64)[:2]
        self.lift_m = 0.0  # [m] current lift of the target
        self.rotation_in_world_rad = np.zeros(3)  # current rotation vector of the target (world axes)

    def reset(self) -> None:
        """Forget the correction."""
        self.lift_m = 0.0
        self.rotation_in_world_rad = np.zeros(3)

    @property
    def active(self) -> bool:
        return self.lift_m != 0.0 or bool(self.rotation_in_world_rad.any())

    def wrench(self, measured_body: BodyPose) -> tuple[np.ndarray, np.ndarray]:
        """Summed virtual force [N] and torque about the body origin [N m] (world axes) of the
        grown body spheres at ``measured_body`` (zeros when the box is clear)."""
        p = measured_body.position_in_world
        centers = self.offsets_in_body_m @ measured_body.rotation.T + p
        force, torque = np.zeros(3), np.zeros(3)
        _wrench_kernel(self._heights, self._res, float(self._origin[0]), float(self._origin[1]), centers, self.radii_m,
                       float(self.config.stiffness_n_per_m), p, force, torque)
        return force, torque

    def update(self, measured_body: BodyPose, dt_s: float) -> None:
        """One tick: query the grown body spheres at the measured pose, integrate (leaky)."""
        cfg = self.config
        if not self.active:
            force, torque = self.wrench(measured_body)
            if not force.any() and not torque.any():
                return
        else:
            force, torque = self.wrench(measured_body)
        scale = dt_s / 0.01
        decay = math.exp(-dt_s / cfg.release_time_s)
        lift = decay * self.lift_m + cfg.position_gain_m_per_n * scale * float(force[2])
        self.lift_m = min(cfg.max_lift_m, max(0.0, lift))
        if self.lift_m < _NEGLIGIBLE:
            self.lift_m = 0.0
        if cfg.rotation:
            r = decay * self.rotation_in_world_rad + cfg.rotation_gain_rad_per_n_m * scale * torque
            n = math.sqrt(float(r @ r))
            if n > cfg.max_rotation_rad:
                r = r * (cfg.max_rotation_rad / n)
            self.rotation_in_world_rad = r if n >= _NEGLIGIBLE else np.zeros(3)

    def apply(self, body_target: BodyPose) -> BodyPose:
        """``body_target`` lifted by :attr:`lift_m` and turned about its origin."""
        if not self.active:
            return body_target
        p = np.asarray(body_target.position_in_world, dtype=np.float64) + np.array([0.0, 0.0, self.lift_m])
        if not self.rotation_in_world_rad.any():
            return BodyPose._trusted(p, np.array(body_target.quaternion_xyzw), np.array(body_target.rotation))
        G = np.empty((3, 3))
        v = self.rotation_in_world_rad
        rotation_from_vector_kernel(float(v[0]), float(v[1]), float(v[2]), G)
        R = G @ body_target.rotation
        quaternion = np.empty(4)
        quaternion_from_rotation_kernel(R, quaternion)
        pose_rotation_kernel(quaternion, R)  # the rotation BodyPose stores for that quaternion
        return BodyPose._trusted(p, quaternion, R)


@nb.njit(cache=True)
def _wrench_kernel(H, res, ox, oy, centers, radii, stiffness, p, force, torque):  # pragma: no cover - compiled
    """``force``, ``torque`` (3,) of the spheres' penetrations of the heightmap's triangles: the
    bumpers' grid query (``stack.terrain.queries``), skipped when the lowest sphere bottom is
    above the highest cell under the spheres."""
    ny, nx = H.shape
    n = centers.shape[0]
    reach = 0.0
    for i in range(n):
        reach = max(reach, radii[i])
    x0, x1, y0, y1, low = np.inf, -np.inf, np.inf, -np.inf, np.inf
    for i in range(n):
        x0, x1 = min(x0, centers[i, 0]), max(x1, centers[i, 0])
        y0, y1 = min(y0, centers[i, 1]), max(y1, centers[i, 1])
        low = min(low, centers[i, 2] - radii[i])
    i0 = max(int(math.floor((x0 - reach - ox) / res)), 0)
    i1 = min(int(math.ceil((x1 + reach - ox) / res)) + 1, nx)
    j0 = max(int(math.floor((y0 - reach - oy) / res)), 0)
    j1 = min(int(math.ceil((y1 + reach - oy) / res)) + 1, ny)
    top = -np.inf
    for j in range(j0, j1):
        for i in range(i0, i1):
            top = max(top, H[j, i])
    if i1 > i0 and j1 > j0 and low > top:
        return
    points, inside = _closest_points_kernel(H, res, ox, oy, centers, radii, 0.0)
    for i in range(n):
        dx, dy, dz = centers[i, 0] - points[i, 0], centers[i, 1] - points[i, 1], centers[i, 2] - points[i, 2]
        gap = math.sqrt(dx * dx + dy * dy + dz * dz)
        if not math.isfinite(gap):
            continue  # beyond the bound: clear
        depth = radii[i] + gap if inside[i] else radii[i] - gap
        if depth <= 0.0:
            continue
        if gap > 1e-12:
            sgn = -1.0 if inside[i] else 1.0
            nxv, nyv, nzv = sgn * dx / gap, sgn * dy / gap, sgn * dz / gap
        else:  # centre on the surface
            nxv, nyv, nzv = 0.0, 0.0, 1.0
        fx, fy, fz = stiffness * depth * nxv, stiffness * depth * nyv, stiffness * depth * nzv
        force[0] += fx
        force[1] += fy
        force[2] += fz
        rx, ry, rz = centers[i, 0] - p[0], centers[i, 1] - p[1], centers[i, 2] - p[2]
        torque[0] += ry * fz - rz * fy
        torque[1] += rz * fx - rx * fz
        torque[2] += rx * fy - ry * fx


#: Corrections below this (m, rad) are dropped, so that the guard goes idle once the box is clear.
_NEGLIGIBLE = 1e-6
