"""The simulated LittleDog: ``urdf/littledog.urdf`` on a terrain in PyBullet (thesis §1.2.2).

:class:`PyBulletQuadrupedBackend` implements :class:`~stack.dog.backend.QuadrupedBackend`:

* **Robot**: the URDF loaded with ``URDF_USE_INERTIA_FROM_FILE``; the reflected motor inertia of
  the parameter table (``DogParameters.reflected_inertia``, not expressible in URDF) is added to
  each joint's child link about the joint axis with ``changeDynamics(localInertiaDiagonal=...)``,
  and the knee's share is taken off the upper leg so that every joint's diagonal of the joint-space
  inertia equals Pinocchio's with armature (``docs/dog_backend.md`` quantifies what this
  approximation couples that a true armature would not). PyBullet's default velocity motors are
  switched off (``VELOCITY_CONTROL`` with zero force), as are its artificial link dampings.
* **Joint PD at 500 Hz**: explicit, in Python, :func:`stack.dog.backend.pd_torques` from the
  joint state at the start of each 2 ms tick, clipped at the torque limits, applied with
  ``TORQUE_CONTROL`` (re-sent every physics step: such a torque lasts one ``stepSimulation``).
  PyBullet's C++ ``PD_CONTROL`` computes the same law (identical trajectories, measured) but was
  2-3x slower here; ``POSITION_CONTROL`` is a velocity constraint whose stiffness depends on the
  effective mass, not the published N m/rad gains.
* **Terrain**: a :class:`~stack.terrain.heightmap.Heightmap` becomes a static heightfield through
  :func:`stack.terrain.pybullet_body.create_terrain_body` (optionally resampled to
  ``terrain_resolution_m``); ``terrain=None`` is an infinite plane at z = 0.
* **Motion capture**: body pose with optional Gaussian noise, body twist from the difference of
  the last two measured poses (as a Vicon pipeline gives it), joint angles and rates with optional
  noise; the noise-free state is in ``state().truth``.
* **Perturbations** (all off by default; :func:`walking_disturbances` is the fixed set every walking
  experiment uses): random foot slips (a foot's friction drops for a while, at random times),
  low-friction patches (discs on the terrain, drawn from the seed, where a foot's friction is
  lower) and foot-placement noise (each swing lands off the commanded foothold by a random
  horizontal offset, kept through the following stance).
* **Falls**: latched when the body box touches the terrain (a contact point at most
  ``fall_contact_distance_m`` = 0 away) or when roll or pitch leave ``+-fall_tilt_rad`` (45 deg),
  both checked after every physics step (and the tilt at reset).

All randomness comes from ``numpy`` Generators seeded from ``config.seed`` (or
``reset(seed=...)``): one stream for the slips and the measurement noise, one for the placement
offsets, one for the patches (independent, so switching one on does not change the others'
draws); every reset rebuilds the robot body, so the same seed and commands give the same states.
Each backend owns a private PyBullet client. PyBullet is imported only through
:mod:`stack._pybullet`.
"""

from __future__ import annotations

import math
import os
import sys
import tempfile
import time
import weakref
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numba as nb
import numpy as np

from stack._blas_order import dot3
from stack._pybullet import pybullet as p
from stack.dog.backend import (
    COMMAND_PERIOD_S,
    FALL_BODY_CONTACT,
    FALL_TILT,
    FALL_TILT_RAD,
    PD_PERIOD_S,
    JointCommand,
    QuadrupedBackend,
    QuadrupedState,
    tilt_exceeded,
)
from stack.dog.disturbances import DISTURBANCE_PRESETS, EXPERIMENT_DISTURBANCES, HEAVY_DISTURBANCES
from stack.dog.model import (
    BODY_LINK,
    FOOT_FRAME_NAMES,
    JOINT_NAMES,
    NUM_JOINTS,
    PARAMETERS,
    URDF_PATH,
    BodyPose,
    DogParameters,
    as_joint_angles,
    rotation_from_quaternion_xyzw,
    rotation_from_rpy,
    urdf_xml,
)
from stack.dog.rotations_compiled import quaternion_from_rotation_kernel, rotation_from_vector_kernel
from stack.errors import InvalidInputError, NoSolutionError, PlantError
from stack.terrain.heightmap import Heightmap

__all__ = [
    "PyBulletBackendConfig",
    "PyBulletQuadrupedBackend",
    "EXPERIMENT_DISTURBANCES",
    "HEAVY_DISTURBANCES",
    "DISTURBANCE_PRESETS",
    "walking_disturbances",
    "standing_start",
    "resting_foot_heights",
]


@dataclass(frozen=True, kw_only=True)
class PyBulletBackendConfig:
    """Settings of :class:`PyBulletQuadrupedBackend` (units in the names; measurements behind the
    defaults in ``docs/dog_backend.md``).

    Run:
        seed: seeds the noise / perturbation Generator (``np.random.SeedSequence(seed)``); 0.
            ``None`` = OS entropy.
        gui: PyBullet GUI instead of ``DIRECT`` (needs a display); False.
        gui_realtime: in the GUI, sleep so the simulation runs no faster than real time; True.
        stop_on_fall: after a fall, :meth:`~PyBulletQuadrupedBackend.step` raises ``PlantError``
            (the step that fell ends at the fall); False keeps simulating. True.

    Timing (thesis §1.2.2: commands at 100 Hz, PD at 500 Hz):
        command_period_s: one ``step``; 0.01 s.
        pd_period_s: one PD tick; 0.002 s. ``command_period_s`` must be a multiple of it.
        physics_steps_per_pd_tick: PyBullet steps per PD tick (torque held); 1.
        gravity_m_s2: 9.81.

    Contact (Bullet multiplies the two bodies' coefficients; the terrain is built with friction 1,
    so these are the pair values):
        foot_friction: foot-sphere / terrain Coulomb coefficient; 0.8 (not published: LittleDog's
            rubber-covered feet on painted plywood and resin rocks; 0.6-1 is typical of rubber).
        leg_friction: leg capsules / terrain; 0.5.
        body_friction: body box / terrain; 0.5.
        solver_iterations: Bullet sequential-impulse iterations per step; 10 (PyBullet's default
            is 50; 10 changed the standing height by < 0.3 mm and was 1.2-2x faster on rocks).
        contact_breaking_threshold_m: Bullet's contact distance; shapes whose grown bounding box
            reaches the terrain are tested against every triangle under it; 0.005 m (default 0.02).
        contact_processing_threshold_m: only contact points closer than this [m] enter the solver
            (set on the robot's links); 0: penetrating points only, no speculative contacts (cut
            the rows and ~20 % of the step on the rocks board; the standing height moved < 0.3 mm).
            ``None``: Bullet's default (every point of the manifold).
        terrain_kind: ``"heightfield"`` or ``"mesh"`` (:class:`~stack.terrain.pybullet_body.TerrainBodyConfig`).
        terrain_resolution_m: the physics body's cell size [m]: a heightmap finer than this is
            resampled to it (``Heightmap.resampled``: the same surface sampled at the coarser
            grid); 0.01 m (a 5 mm board cost 1.5-2x the step time; the rocks, 5-8 cm across, keep
            their shape). ``None``: the heightmap as is. The surface the physics uses is
            :attr:`PyBulletQuadrupedBackend.terrain_heightmap`: give controllers that one.
        add_reflected_inertia: add the motor inertia (see the module docstring); True. Without it
            the published gains are unstable on a leg in the air.
        fixed_base: bolt the body to the world at its reset pose (legs in the air: tests, leg
            experiments); False.
        leg_terrain_collision: the leg capsules (upper and lower legs) collide with the terrain;
            True. False keeps only feet and body colliding (shins then pass through rocks; ~15 %
            faster stepping on the rocks board, for rollouts that keep the legs clear).

    Falls:
        fall_tilt_rad: roll or pitch beyond this is a fall; 45 deg.
        fall_contact_distance_m: a body-box contact point with the terrain at this distance or
            less is a fall; 0 (touching or penetrating). Checked after every physics step, cheaply
            skipped while the box's lowest corner is above the terrain's highest point.

    Perturbations and noise (all off by default; typical values in brackets):
        slip_rate_per_s: foot-slip events per foot per second [0.2]; a slip starts at a command tick
            with probability ``rate * command_period_s``.
        slip_duration_s: how long the foot's friction stays reduced; 0.1 s.
        slip_friction: the foot's friction coefficient during a slip (at most: inside a patch the
            lower of the two); 0.1.
        low_friction_patch_fraction: expected fraction of the patch region covered by low-friction
            discs [0.1]; 0 = no random patches. Must be < 1. The discs (all of radius
            ``low_friction_patch_radius_m``) are drawn from the seed (their own stream) when the
            backend is built and at every ``reset(seed=...)``: ``round(lam * A)`` centres uniform
            over the region grown by one radius (area ``A``), ``lam = -ln(1 - fraction) / (pi r^2)``,
            so every point of the region is covered with probability ``fraction`` (a Boolean model;
            discs may overlap). ``reset()`` without a seed keeps them.
        low_friction_patch_radius_m: radius of the random discs; 0.03 m (a rock flank, a smooth spot
            of paint: about three foot diameters).
        low_friction_patch_friction: a foot's friction coefficient while its centre's x-y lies in a
            disc; 0.25.
        low_friction_patch_bounds_m: ``(x_min, y_min, x_max, y_max)`` region of the random discs;
            ``None`` = the terrain's bounds (the plane: +-1 m around the origin).
        low_friction_patches_xyr: extra discs ``((x, y, radius), ...)`` [m] placed by hand (tests,
            hand-made experiments), added to the random ones; ().
        foot_placement_noise_std_m: per-axis std of a horizontal world offset drawn at each lift-off
            [0.005]; 0 = off. The offset moves the leg's commanded foot position (closed-form FK of
            the commanded leg angles, plus the offset turned into the body frame with the true body
            rotation, closed-form IK back) from the lift-off through the touch-down and the
            following stance, until the next lift-off draws a new one. See ``docs/dog_backend.md``.
        foot_placement_release_s: after the first contact following a lift-off, the offset fades
            linearly to zero over this time [s] (0: dropped at touch-down); ``None``: held until
            the next lift-off (default, and the walking experiments'). A held offset acts like a
            leg's calibration error: after the step execution re-reads the stance foot's position
            the servo still pushes it ~7 mm sideways, up to four steps long; releasing it at
            touch-down (0) was measured on the rocks with the other disturbances on and changed
            nothing beyond the run-to-run scatter (truncated rocks 1 of 8 reached either way).
        foot_placement_liftoff_ticks: a lift-off is a foot out of contact for this many consecutive
            command ticks after having touched; 3 (30 ms: one- and two-tick contact gaps of a
            stance foot rocking on a rock flank are not lift-offs; a swing lasts > 0.1 s).
        position_noise_std_m: Gaussian noise on each body position coordinate [0.001: Vicon's
            "millimeter accuracy", thesis §1.2.2].
        orientation_noise_std_rad: Gaussian rotation-vector noise on the body orientation [0.005].
        joint_angle_noise_std_rad: on each joint angle [0.001].
        joint_rate_noise_std_rad_s: on each joint rate [0.01].
        twist_from_pose_differences: body twist = difference of the last two measured poses over
            the time between them (a motion-capture estimate, lagging by half a period); False =
            the simulator's twist (exact). True.
    """

    seed: int | None = 0
    gui: bool = False
    gui_realtime: bool = True
    stop_on_fall: bool = True
    command_period_s: float = COMMAND_PERIOD_S
    pd_period_s: float = PD_PERIOD_S
    physics_steps_per_pd_tick: int = 1
    gravity_m_s2: float = 9.81
    foot_friction: float = 0.8
    leg_friction: float = 0.5
    body_friction: float = 0.5
    solver_iterations: int = 10
    contact_breaking_threshold_m: float = 0.005
    contact_processing_threshold_m: float | None = 0.0
    terrain_kind: str = "heightfield"
    terrain_resolution_m: float | None = 0.01
    add_reflected_inertia: bool = True
    fixed_base: bool = False
    leg_terrain_collision: bool = True
    fall_tilt_rad: float = FALL_TILT_RAD
    fall_contact_distance_m: float = 0.0
    slip_rate_per_s: float = 0.0
    slip_duration_s: float = 0.1
    slip_friction: float = 0.1
    low_friction_patch_fraction: float = 0.0
    low_friction_patch_radius_m: float = 0.03
    low_friction_patch_friction: float = 0.25
    low_friction_patch_bounds_m: tuple[float, float, float, float] | None = None
    low_friction_patches_xyr: tuple[tuple[float, float, float], ...] = ()
    foot_placement_noise_std_m: float = 0.0
    foot_placement_liftoff_ticks: int = 3
    foot_placement_release_s: float | None = None
    position_noise_std_m: float = 0.0
    orientation_noise_std_rad: float = 0.0
    joint_angle_noise_std_rad: float = 0.0
    joint_rate_noise_std_rad_s: float = 0.0
    twist_from_pose_differences: bool = True

    def __post_init__(self) -> None:
        def bad(name: str, reason: str) -> InvalidInputError:
            return InvalidInputError(f"config.{name}", reason, getattr(self, name))

        flags = ("gui", "gui_realtime", "stop_on_fall", "add_reflected_inertia", "fixed_base",
                 "leg_terrain_collision", "twist_from_pose_differences")
        self._check_patch_fields(bad)
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in ("low_friction_patch_bounds_m", "low_friction_patches_xyr"):
                continue  # checked above
            if f.name in flags:
                if not isinstance(value, bool):
                    raise bad(f.name, "must be True or False")
            elif f.name == "seed":
                if value is not None and (isinstance(value, bool) or not isinstance(value, int)):
                    raise bad(f.name, "must be an integer or None")
            elif f.name == "terrain_kind":
                if value not in ("heightfield", "mesh"):
                    raise bad(f.name, "must be 'heightfield' or 'mesh'")
            elif f.name in ("physics_steps_per_pd_tick", "solver_iterations", "foot_placement_liftoff_ticks"):
                if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                    raise bad(f.name, "must be an integer >= 1")
            elif f.name in ("terrain_resolution_m", "contact_processing_threshold_m", "foot_placement_release_s"):
                if value is None:
                    continue
                if f.name in ("contact_processing_threshold_m", "foot_placement_release_s"):
                    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
                        raise bad(f.name, "must be a number >= 0 or None")
                elif value is not None and (isinstance(value, bool) or not isinstance(value, (int, float))
                                          or not math.isfinite(value) or value <= 0):
                    raise bad(f.name, "must be a positive number or None")
            elif isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise bad(f.name, "must be a finite number")
            elif f.name in ("command_period_s", "pd_period_s", "slip_duration_s",
                            "contact_breaking_threshold_m", "low_friction_patch_radius_m"):
                if value <= 0:
                    raise bad(f.name, "must be positive")
            elif value < 0:
                raise bad(f.name, "must be >= 0")
        if not 0.0 < self.fall_tilt_rad <= math.pi:
            raise bad("fall_tilt_rad", "must be in (0, pi]")
        if self.low_friction_patch_fraction >= 1.0:
            raise bad("low_friction_patch_fraction", "must be in [0, 1)")
        ratio = self.command_period_s / self.pd_period_s
        if round(ratio) < 1 or abs(ratio - round(ratio)) > 1e-9 * ratio:
            raise bad("command_period_s", "must be an integer multiple of pd_period_s")

    def _check_patch_fields(self, bad: Any) -> None:
        """Validate and normalise (to tuples of floats) the two tuple-valued patch fields."""
        def finite(v: Any) -> bool:
            return not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v)

        bounds = self.low_friction_patch_bounds_m
        if bounds is not None:
            if (not isinstance(bounds, (tuple, list)) or len(bounds) != 4 or not all(finite(v) for v in bounds)
                    or not (bounds[0] < bounds[2] and bounds[1] < bounds[3])):
                raise bad("low_friction_patch_bounds_m", "must be None or (x_min, y_min, x_max, y_max) [m] with min < max")
            object.__setattr__(self, "low_friction_patch_bounds_m", tuple(float(v) for v in bounds))
        discs = self.low_friction_patches_xyr
        if not isinstance(discs, (tuple, list)):
            raise bad("low_friction_patches_xyr", "must be a sequence of (x, y, radius) [m]")
        out = []
        for k, disc in enumerate(discs):
            if (not isinstance(disc, (tuple, list)) or len(disc) != 3 or not all(finite(v) for v in disc)
                    or disc[2] <= 0):
                raise InvalidInputError(f"config.low_friction_patches_xyr[{k}]",
                                        "must be (x, y, radius) [m], finite, radius > 0", disc)
            out.append(tuple(float(v) for v in disc))
        object.__setattr__(self, "low_friction_patches_xyr", tuple(out))

    @property
    def pd_ticks_per_command(self) -> int:
        """PD ticks per ``step`` (5 at the defaults)."""
        return int(round(self.command_period_s / self.pd_period_s))

    @property
    def physics_time_step_s(self) -> float:
        return self.pd_period_s / self.physics_steps_per_pd_tick


# --------------------------------------------------------------------------- experiment preset
# The named disturbance sets live in :mod:`stack.dog.disturbances` (plain data, no PyBullet) and
# are re-exported here.


def walking_disturbances(seed: int | None = 0, *, preset: str = "standard", **overrides: Any) -> PyBulletBackendConfig:
    """The backend settings of the walking experiments: the disturbance set ``preset``
    (:data:`DISTURBANCE_PRESETS`: ``"standard"`` = :data:`EXPERIMENT_DISTURBANCES`, every
    experiment's; ``"heavy"`` = :data:`HEAVY_DISTURBANCES`) drawn from ``seed``; ``overrides``
    replace any :class:`PyBulletBackendConfig` field (tuning, tests).

    Raises:
        InvalidInputError: an unknown preset, an override that names no config field, or an
            invalid value.
    """
    if preset not in DISTURBANCE_PRESETS:
        raise InvalidInputError("preset", f"must be one of {', '.join(DISTURBANCE_PRESETS)}", preset)
    names = {f.name for f in fields(PyBulletBackendConfig)}
    for name in overrides:
        if name not in names:
            raise InvalidInputError(f"overrides.{name}", "is not a PyBulletBackendConfig field")
    return PyBulletBackendConfig(**{**DISTURBANCE_PRESETS[preset], **overrides, "seed": seed})


def _point_in_body(point_in_world: Any, base: Any) -> np.ndarray:
    """A world point in the body frame of PyBullet's base pose ``((x, y, z), (qx, qy, qz, qw))``."""
    position, quaternion = base
    return rotation_from_quaternion_xyzw(quaternion).T @ (np.asarray(point_in_world, dtype=np.float64) - np.asarray(position))


# --------------------------------------------------------------------------- standing start
def resting_foot_heights(terrain: Heightmap | None, feet_xy_in_world: Any, radius_m: float,
                         sample_spacing_m: float = 0.001) -> np.ndarray:
    """World z [m] of foot-sphere centres resting on the terrain at ``(K, 2)`` xy positions: the
    highest ``h(s) + sqrt(r^2 - |s - xy|^2)`` over surface samples ``s`` within the radius
    (a grid of ``sample_spacing_m``). ``terrain=None``: flat ground at z = 0.

    Raises:
        InvalidInputError: (``feet_xy_in_world``) when a foot lies outside the terrain.
    """
    xy = np.asarray(feet_xy_in_world, dtype=np.float64).reshape(-1, 2)
    if terrain is None:
        return np.full(xy.shape[0], float(radius_m))
    n = int(math.ceil(radius_m / sample_spacing_m))
    g = np.arange(-n, n + 1) * sample_spacing_m
    du, dv = np.meshgrid(g, g)
    inside = du * du + dv * dv <= radius_m * radius_m
    du, dv = du[inside], dv[inside]
    lift = np.sqrt(np.maximum(radius_m * radius_m - du * du - dv * dv, 0.0))
    pts = np.stack([xy[:, 0, None] + du, xy[:, 1, None] + dv], axis=-1)
    h = terrain.height_at(pts)
    if np.any(np.isnan(h)):
        raise InvalidInputError("feet_xy_in_world", "the feet must lie on the terrain", xy.round(4).tolist())
    return (h + lift).max(axis=1)


def standing_start(
    terrain: Heightmap | None = None,
    *,
    xy_in_world: Any = None,
    yaw_rad: float = 0.0,
    clearance_m: float = 0.002,
    half_width_m: float | None = None,
    params: DogParameters = PARAMETERS,
) -> tuple[BodyPose, np.ndarray]:
    """Where the robot starts a stand: ``(body pose to spawn at, joint angles to hold)``.

    The feet go to their standing-pose positions (``params.standing_joint_angles()``) under a
    level body at ``xy_in_world`` (default: the terrain's centre, or the origin on flat ground)
    with heading ``yaw_rad``, each foot sphere resting on the terrain there
    (:func:`resting_foot_heights`); the body height is the standing pose's above the mean foot
    height and the joint angles come from appendix A.1 (:func:`stack.dog.kinematics.joint_angles_for_feet`),
    so on uneven ground all four feet touch. On flat ground this is exactly the standing pose
    (body origin 0.14565 m up). The returned pose is raised by ``clearance_m`` so the robot drops
    onto its feet. ``half_width_m`` moves the feet sideways to ``±half_width_m`` in the body frame
    (the walking start uses the footstep planner's wider nominal footprint).

    Raises:
        InvalidInputError: the feet fall outside the terrain.
        stack.dog.kinematics.UnreachableError: the terrain under the feet is too uneven.
    """
    from stack.dog.kinematics import foot_positions_in_body, joint_angles_for_feet

    q_stand = params.standing_joint_angles()
    feet_in_body = foot_positions_in_body(q_stand, params)
    if half_width_m is not None:
        if not (math.isfinite(half_width_m) and 0.03 < half_width_m < 0.2):
            raise InvalidInputError("half_width_m", "must be in (0.03, 0.2) [m]", half_width_m)
        feet_in_body = feet_in_body.copy()
        feet_in_body[:, 1] = np.sign(feet_in_body[:, 1]) * half_width_m
    if xy_in_world is None:
        if terrain is None:
            xy = np.zeros(2)
        else:
            x0, y0, x1, y1 = terrain.bounds_in_world
            xy = np.array([0.5 * (x0 + x1), 0.5 * (y0 + y1)])
    else:
        xy = np.asarray(xy_in_world, dtype=np.float64).reshape(-1)
        if xy.shape != (2,) or not np.all(np.isfinite(xy)):
            raise InvalidInputError("xy_in_world", "must be 2 finite numbers [m]", xy.tolist())
    if not math.isfinite(yaw_rad):
        raise InvalidInputError("yaw_rad", "must be finite", yaw_rad)
    R = rotation_from_rpy(0.0, 0.0, yaw_rad)
    feet_xy = xy + (feet_in_body @ R.T)[:, :2]
    foot_z = resting_foot_heights(terrain, feet_xy, params.foot_radius_m)
    body_z = float(foot_z.mean() - feet_in_body[:, 2].mean())
    body = BodyPose.from_rotation([xy[0], xy[1], body_z], R)
    if np.ptp(foot_z) < 1e-12 and half_width_m is None:
        q = q_stand.copy()
    else:
        q = joint_angles_for_feet(body, np.column_stack([feet_xy, foot_z]), params)
    spawn = BodyPose(position_in_world=body.position_in_world + [0.0, 0.0, clearance_m], quaternion_xyzw=body.quaternion_xyzw)
    return spawn, q


# --------------------------------------------------------------------------- helpers
#: A placement-offset IK solution moving any joint of the commanded leg more than this is on
#: another IK branch than the command (a 1 cm offset moves the joints by < 0.15 rad): not applied.
_PLACEMENT_MAX_JOINT_CHANGE_RAD = 0.5


def _centre(heightmap: Heightmap) -> tuple[float, float]:
    x0, y0, x1, y1 = heightmap.bounds_in_world
    return 0.5 * (x0 + x1), 0.5 * (y0 + y1)


def _disconnect(client_id: int, tmp_dir: Any) -> None:
    try:
        if p.isConnected(physicsClientId=client_id):
            p.disconnect(physicsClientId=client_id)
    except p.error:  # pragma: no cover - already gone
        pass
    if tmp_dir is not None:
        tmp_dir.cleanup()


def _rotation_vector(R: np.ndarray) -> np.ndarray:
    """Axis * angle [rad] of a rotation matrix (the matrix logarithm)."""
    c = max(-1.0, min(1.0, 0.5 * (float(np.trace(R)) - 1.0)))
    angle = math.acos(c)
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if angle < 1e-6:
        return 0.5 * w
    if angle > math.pi - 1e-6:  # near pi: the axis from the symmetric part
        axis = np.sqrt(np.maximum((np.diag(R) + 1.0) / 2.0, 0.0))
        i = int(np.argmax(axis))
        axis = (R[:, i] + np.eye(3)[:, i]) / math.sqrt(max(2.0 * (1.0 + R[i, i]), 1e-300))
        return axis / np.linalg.norm(axis) * angle
    return w * (angle / (2.0 * math.sin(angle)))


def _rotation_from_vector(v: np.ndarray) -> np.ndarray:
    """Rodrigues: the rotation matrix of a rotation vector [rad]."""
    angle = float(np.linalg.norm(v))
    if angle < 1e-12:
        return np.eye(3)
    k = v / angle
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * (K @ K)


@nb.njit(cache=True)
def _noisy_rotation_kernel(v, rotation, out, quaternion):  # pragma: no cover - compiled
    """``out = _rotation_from_vector(v) @ rotation`` (motion-capture orientation noise) and its
    unit quaternion ``(x, y, z, w)``, ``w >= 0`` (:func:`~stack.dog.model.quaternion_xyzw_from_rotation`),
    in scalar arithmetic rounded in numpy's order (:mod:`stack._blas_order`)."""
    N = np.empty((3, 3))
    rotation_from_vector_kernel(v[0], v[1], v[2], N)
    for i in range(3):
        for j in range(3):
            out[i, j] = dot3(N[i, 0], N[i, 1], N[i, 2], rotation[0, j], rotation[1, j], rotation[2, j])
    quaternion_from_rotation_kernel(out, quaternion)


@nb.njit(cache=True)
def _relative_rotation_vector_kernel(rotation, prev_rotation, elapsed, w):  # pragma: no cover - compiled
    """``w = _rotation_vector(rotation @ prev_rotation.T) / elapsed`` [rad/s]: the measured angular
    velocity from two poses ``elapsed`` [s] apart, in scalar arithmetic rounded in numpy's order."""
    R = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            R[i, j] = dot3(rotation[i, 0], rotation[i, 1], rotation[i, 2], prev_rotation[j, 0], prev_rotation[j, 1], prev_rotation[j, 2])
    c = max(-1.0, min(1.0, 0.5 * (((R[0, 0] + R[1, 1]) + R[2, 2]) - 1.0)))
    angle = math.acos(c)
    wx, wy, wz = R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]
    if angle < 1e-6:
        w[0], w[1], w[2] = 0.5 * wx / elapsed, 0.5 * wy / elapsed, 0.5 * wz / elapsed
    elif angle > math.pi - 1e-6:  # near pi: the axis from the symmetric part
        d = np.empty(3)
        for a in range(3):
            d[a] = math.sqrt(max((R[a, a] + 1.0) / 2.0, 0.0))
        i = 0
        if d[1] > d[i]:
            i = 1
        if d[2] > d[i]:
            i = 2
        den = math.sqrt(max(2.0 * (1.0 + R[i, i]), 1e-300))
        ax = np.empty(3)
        for a in range(3):
            ax[a] = (R[a, i] + (1.0 if a == i else 0.0)) / den
        n = math.sqrt(dot3(ax[0], ax[1], ax[2], ax[0], ax[1], ax[2]))
        for a in range(3):
            w[a] = ax[a] / n * angle / elapsed
    else:
        f = angle / (2.0 * math.sin(angle))
        w[0], w[1], w[2] = wx * f / elapsed, wy * f / elapsed, wz * f / elapsed


# --------------------------------------------------------------------------- backend
class PyBulletQuadrupedBackend(QuadrupedBackend):
    """The LittleDog-like robot simulated in PyBullet on a terrain (thesis §1.2.2).

    Args:
        terrain: the ground as a heightmap; ``None`` = flat plane at z = 0.
        config: :class:`PyBulletBackendConfig`; defaults when ``None``.
        params: the robot (gains, torque limits, reflected inertia, geometry). Anything but the
            default table is written to a temporary URDF with :func:`stack.dog.model.urdf_xml`.

    Attributes:
        terrain: the heightmap given (``None``: the plane).
        terrain_heightmap: the surface the physics body was built from (``terrain`` resampled to
            ``config.terrain_resolution_m`` if it was finer; ``None`` for the plane). Controllers
            and planners should query this one.

    The constructor performs :meth:`reset` to the standing start (:func:`standing_start`) at the
    terrain's centre.
    """

    def __init__(self, terrain: Heightmap | None = None, config: PyBulletBackendConfig | None = None,
                 params: DogParameters = PARAMETERS) -> None:
        if terrain is not None and not isinstance(terrain, Heightmap):
            raise InvalidInputError("terrain", "must be a stack.terrain Heightmap or None (flat ground)",
                                    type(terrain).__name__)
        if not isinstance(params, DogParameters):
            raise InvalidInputError("params", "must be a DogParameters", type(params).__name__)
        self.config = config if config is not None else PyBulletBackendConfig()
        if not isinstance(self.config, PyBulletBackendConfig):
            raise InvalidInputError("config", "must be a PyBulletBackendConfig", type(self.config).__name__)
        cfg = self.config
        self.params = params
        self.command_period_s = float(cfg.command_period_s)
        self.pd_period_s = float(cfg.pd_period_s)
        self.terrain = terrain
        self._ticks = cfg.pd_ticks_per_command
        self._substeps = cfg.physics_steps_per_pd_tick
        self._kp_default = params.kp()
        self._kd_default = params.kd()
        self._zeros = np.zeros(NUM_JOINTS)
        self._zeros.setflags(write=False)
        limit = cfg.fall_tilt_rad
        self._tan_limit = math.tan(limit) if limit < 0.5 * math.pi - 1e-12 else math.inf
        self._sin_limit = math.sin(min(limit, 0.5 * math.pi))
        self._limits = params.torque_limits()
        self._limits_list = self._limits.tolist()
        noises = ((cfg.position_noise_std_m, 3), (cfg.orientation_noise_std_rad, 3), (cfg.joint_angle_noise_std_rad, NUM_JOINTS),
                  (cfg.joint_rate_noise_std_rad_s, NUM_JOINTS))
        scales = [np.full(n, float(std)) for std, n in noises if std > 0.0]
        self._noise_scales = np.concatenate(scales) if scales else None  # per-draw std of the measurement noise
        self._seed_streams(cfg.seed)
        self._tmp_dir = None
        self._urdf_path = URDF_PATH
        if params != PARAMETERS and urdf_xml(params) != urdf_xml(PARAMETERS):
            self._tmp_dir = tempfile.TemporaryDirectory(prefix="stack-dog-")
            self._urdf_path = Path(self._tmp_dir.name) / "littledog.urdf"
            self._urdf_path.write_text(urdf_xml(params))
        if cfg.gui and sys.platform.startswith("linux") and not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
            raise PlantError("the PyBullet GUI needs a display (DISPLAY is not set); run without --gui")
        self._client = p.connect(p.GUI if cfg.gui else p.DIRECT)
        if self._client < 0:
            raise PlantError("PyBullet could not connect" + (" (the GUI needs a display)" if cfg.gui else ""))
        self._finalizer = weakref.finalize(self, _disconnect, self._client, self._tmp_dir)
        self._closed = False
        self._robot = -1
        self._external_force: list[float] | None = None
        self._placement_kernels: tuple[Any, ...] | None = None  # the placement noise's compiled FK / IK and constants
        try:
            self._setup_engine()
            self._terrain_id, self.terrain_heightmap = self._build_terrain()
            self._terrain_top_m = 0.0 if self.terrain_heightmap is None else self.terrain_heightmap.max_height_m
            self._body_half_extents = tuple(0.5 * float(v) for v in params.body_size_m)
            self._draw_patches()
            self.reset()
        except BaseException:
            self.close()
            raise

    # ------------------------------------------------------------------ world
    def _setup_engine(self) -> None:
        cfg, c = self.config, self._client
        p.resetSimulation(physicsClientId=c)
        p.setPhysicsEngineParameter(
            fixedTimeStep=cfg.physics_time_step_s,
            numSubSteps=0,
            numSolverIterations=cfg.solver_iterations,
            deterministicOverlappingPairs=1,
            contactBreakingThreshold=cfg.contact_breaking_threshold_m,
            physicsClientId=c,
        )
        p.setGravity(0.0, 0.0, -cfg.gravity_m_s2, physicsClientId=c)
        if cfg.gui:
            p.configureDebugVisualizer(p.COV_ENABLE_GUI, 0, physicsClientId=c)

    def _build_terrain(self) -> tuple[int, Heightmap | None]:
        c = self._client
        if self.terrain is None:
            shape = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=c)
            body = p.createMultiBody(0.0, shape, physicsClientId=c)
            p.changeDynamics(body, -1, lateralFriction=1.0, restitution=0.0, physicsClientId=c)
            return body, None
        from stack.terrain.pybullet_body import TerrainBodyConfig, create_terrain_body

        res = self.config.terrain_resolution_m
        if res is not None and self.terrain.resolution_m >= res * (1.0 - 1e-9):
            res = None  # already as coarse as asked: use as is
        tb = create_terrain_body(self.terrain, client_id=c, config=TerrainBodyConfig(
            kind=self.config.terrain_kind, lateral_friction=1.0, restitution=0.0, resolution_m=res))
        return tb.body_id, tb.heightmap

    def _load_robot(self, body: BodyPose, q: np.ndarray) -> None:
        cfg, c, params = self.config, self._client, self.params
        if self._robot >= 0:
            p.removeBody(self._robot, physicsClientId=c)
            self._robot = -1
        robot = p.loadURDF(str(self._urdf_path), body.position_in_world.tolist(), body.quaternion_xyzw.tolist(),
                           useFixedBase=cfg.fixed_base, flags=p.URDF_USE_INERTIA_FROM_FILE, physicsClientId=c)
        self._robot = robot
        joint_index: dict[str, int] = {}
        link_index: dict[str, int] = {BODY_LINK: -1}
        for j in range(p.getNumJoints(robot, physicsClientId=c)):
            info = p.getJointInfo(robot, j, physicsClientId=c)
            joint_index[info[1].decode()] = j
            link_index[info[12].decode()] = j
        self._joints = [joint_index[name] for name in JOINT_NAMES]
        self._feet = [link_index[name] for name in FOOT_FRAME_NAMES]
        self._foot_slot = {link: i for i, link in enumerate(self._feet)}
        reflected = params.reflected_inertia()
        for k, j in enumerate(self._joints):
            if cfg.add_reflected_inertia:
                diag = list(p.getDynamicsInfo(robot, j, physicsClientId=c)[2])
                kind = k % 3
                diag[0 if kind == 0 else 1] += reflected[k]
                if kind == 1 and diag[1] > reflected[k + 1]:
                    # the hip pitch also turns the knee's share (put on the lower leg): take it off
                    # the upper leg so the hip pitch's joint-space diagonal stays exact
                    diag[1] -= reflected[k + 1]
                p.changeDynamics(robot, j, localInertiaDiagonal=diag, physicsClientId=c)
            p.resetJointState(robot, j, float(q[k]), 0.0, physicsClientId=c)
        for link in link_index.values():
            friction = cfg.foot_friction if link in self._foot_slot else (cfg.body_friction if link == -1 else cfg.leg_friction)
            extra = {} if cfg.contact_processing_threshold_m is None else {"contactProcessingThreshold": cfg.contact_processing_threshold_m}
            p.changeDynamics(robot, link, lateralFriction=friction, restitution=0.0, rollingFriction=0.0,
                             spinningFriction=0.0, linearDamping=0.0, angularDamping=0.0, physicsClientId=c, **extra)
        p.setJointMotorControlArray(robot, self._joints, p.VELOCITY_CONTROL, forces=[0.0] * NUM_JOINTS, physicsClientId=c)
        if not cfg.leg_terrain_collision:
            for name, link in link_index.items():
                if name.endswith("_upper_leg") or name.endswith("_lower_leg"):
                    p.setCollisionFilterPair(robot, self._terrain_id, link, -1, 0, physicsClientId=c)

    # ------------------------------------------------------------------ interface
    def reset(self, *, body: BodyPose | None = None, joint_angles_rad: Any = None, seed: int | None = None) -> QuadrupedState:
        """Place the robot at rest at ``body`` with ``joint_angles_rad`` (defaults:
        :func:`standing_start` at the centre of :attr:`terrain_heightmap`, the surface the physics
        uses) and return the first state. ``seed`` re-seeds the noise and slips. The robot body is
        rebuilt (fresh contact caches). A pose beyond the tilt limit is a fall at once."""
        self._check_open()
        if body is not None and not isinstance(body, BodyPose):
            raise InvalidInputError("body", "must be a BodyPose", type(body).__name__)
        if seed is not None:
            if isinstance(seed, bool) or not isinstance(seed, int):
                raise InvalidInputError("seed", "must be an integer or None", seed)
            self._seed_streams(seed)
            self._draw_patches()
        if body is None or joint_angles_rad is None:
            try:
                start_body, start_q = standing_start(self.terrain_heightmap, params=self.params)
            except NoSolutionError:
                # the terrain's centre is too uneven to stand on (e.g. a wall): at rest above its
                # highest point in the standing pose; callers that walk place the robot themselves
                start_q = self.params.standing_joint_angles()
                start_body = BodyPose.from_rpy([0.0, 0.0, 0.0], 0.0, 0.0, 0.0) if self.terrain_heightmap is None else \
                    BodyPose.from_rpy([*_centre(self.terrain_heightmap), self._terrain_top_m + 0.16], 0.0, 0.0, 0.0)
            body = start_body if body is None else body
            joint_angles_rad = start_q if joint_angles_rad is None else joint_angles_rad
        q = as_joint_angles(joint_angles_rad, "joint_angles_rad")
        if q.shape != (NUM_JOINTS,):
            raise InvalidInputError("joint_angles_rad", f"must have shape ({NUM_JOINTS},)", q.shape)
        self._load_robot(body, q)
        self._time_s = 0.0
        self._physics_steps = 0
        self._steps = 0
        self._fallen = False
        self._fall_reason = ""
        self._fall_contact_in_body: np.ndarray | None = None
        self._last_torques = np.zeros(NUM_JOINTS)
        self._slip_until_s = np.full(4, -math.inf)
        self._slipping = np.zeros(4, dtype=bool)
        self._foot_mu = [self.config.foot_friction] * 4  # what _load_robot set
        self._in_patch = [False] * 4
        self._touched = [False] * 4
        self._air_ticks = [0] * 4
        self._landed_ticks = [-1] * 4  # command ticks since the first contact after a lift-off (-1: in swing / none)
        self._placement_offsets = np.zeros((4, 2))
        self._liftoffs = [0] * 4
        self._placement_skipped = 0
        self._applied_q = as_joint_angles(q, "joint_angles_rad").copy()
        self._joint_states_read: tuple[int, Any] = (-1, None)  # (physics steps, getJointStates) of _measure
        if self._patch_grid is not None:
            self._update_patch_friction(forward_kinematics=True)
        self._prev_measured: tuple[float, np.ndarray, np.ndarray] | None = None
        self._wall_start = time.perf_counter()
        if tilt_exceeded(body.rotation, self.config.fall_tilt_rad):  # e.g. placed upside down
            self._fall(FALL_TILT)
        if self.config.gui:
            p.resetDebugVisualizerCamera(cameraDistance=0.7, cameraYaw=30.0, cameraPitch=-25.0,
                                         cameraTargetPosition=body.position_in_world.tolist(), physicsClientId=self._client)
        self._state = self._measure()
        return self._state

    def state(self) -> QuadrupedState:
        self._check_open()
        return self._state

    def step(self, command: JointCommand) -> QuadrupedState:
        """Hold ``command`` for one command period (5 PD ticks); return the state at its end (at
        the fall, when the robot falls within the period and ``stop_on_fall`` is set)."""
        self._check_open()
        if not isinstance(command, JointCommand):
            raise InvalidInputError("command", "must be a JointCommand", type(command).__name__)
        cfg = self.config
        if self._fallen and cfg.stop_on_fall:
            raise PlantError(f"the robot has fallen ({self._fall_reason} at t = {self._time_s:.3f} s); reset() first")
        zero = self._zeros
        q_des = command.joint_angles_rad
        qd_des = zero if command.joint_rates_rad_s is None else command.joint_rates_rad_s
        kp = self._kp_default if command.kp_nm_per_rad is None else command.kp_nm_per_rad
        kd = self._kd_default if command.kd_nm_s_per_rad is None else command.kd_nm_s_per_rad
        tau_ff = zero if command.feedforward_torques_nm is None else command.feedforward_torques_nm
        self._update_slips()
        if cfg.foot_placement_noise_std_m > 0.0:
            q_des = self._placed_command(q_des)
        self._applied_q = q_des
        patches = self._patch_grid is not None
        c, robot, joints, terrain = self._client, self._robot, self._joints, self._terrain_id
        # one row per joint: (q_des, qd_des, kp, kd, tau_ff, tau_max); plain floats are faster
        # than numpy for 12 joints in this loop
        rows = list(zip(q_des.tolist(), qd_des.tolist(), kp.tolist(), kd.tolist(), tau_ff.tolist(), self._limits_list))
        contact_distance = cfg.fall_contact_distance_m
        tilted = self._tilted
        sin_limit, tan_limit = self._sin_limit, self._tan_limit
        tan_finite = tan_limit < math.inf  # else the tilt rule needs atan2: always through _tilted
        hx, hy, hz = self._body_half_extents
        # the body box cannot touch the terrain while its lowest corner is above this height [m]
        clear_z = self._terrain_top_m + contact_distance + 1e-3
        forces = self._last_torques.tolist()
        get_joint_states, set_motors, step_simulation = p.getJointStates, p.setJointMotorControlArray, p.stepSimulation
        get_base, torque_control = p.getBasePositionAndOrientation, p.TORQUE_CONTROL
        # the first PD tick's joint states: the ones _measure read after the last physics step
        # (nothing has moved the robot since: the same numbers, one query fewer)
        cached_steps, joint_states = self._joint_states_read
        if cached_steps != self._physics_steps:
            joint_states = None
        base = None  # the base pose after the last physics step (for _measure)
        for _ in range(self._ticks):
            if patches:
                self._update_patch_friction()
            if joint_states is None:
                joint_states = get_joint_states(robot, joints, physicsClientId=c)
            forces = []
            for (qj, dqj, _, _), (qdes, vdes, kpj, kdj, ffj, lim) in zip(joint_states, rows):
                t = kpj * (qdes - qj) + kdj * (vdes - dqj) + ffj
                forces.append(lim if t > lim else (-lim if t < -lim else t))
            joint_states = None
            for _ in range(self._substeps):
                set_motors(robot, joints, torque_control, forces=forces, physicsClientId=c)
                if self._external_force is not None:  # like a torque, lasts one stepSimulation
                    at = get_base(robot, physicsClientId=c)[0]
                    p.applyExternalForce(robot, -1, self._external_force, at, p.WORLD_FRAME, physicsClientId=c)
                step_simulation(physicsClientId=c)
                self._physics_steps += 1
                base = None
                if self._fallen:
                    continue
                base = get_base(robot, physicsClientId=c)
                (_, _, z), (x, y, zq, w) = base
                r20, r21, r22 = 2.0 * (x * zq - y * w), 2.0 * (y * zq + x * w), 1.0 - 2.0 * (x * x + y * y)
                # _tilted's rule, its common "level enough" case inline
                if not (tan_finite and abs(r20) <= sin_limit and r22 > 0.0 and abs(r21) <= tan_limit * r22) \
                        and tilted(r20, r21, r22):
                    self._fall(FALL_TILT)
                elif z - (hx * abs(r20) + hy * abs(r21) + hz * abs(r22)) < clear_z:
                    for point in p.getContactPoints(robot, terrain, -1, -1, physicsClientId=c):
                        if point[8] <= contact_distance:
                            self._fall(FALL_BODY_CONTACT)
                            self._fall_contact_in_body = _point_in_body(point[5], base)
                            break
            if self._fallen and cfg.stop_on_fall:
                break
        self._time_s = self._physics_steps * cfg.physics_time_step_s
        self._last_torques = np.array(forces)
        self._steps += 1
        self._state = self._measure(base)
        if cfg.gui and cfg.gui_realtime:
            lag = self._time_s - (time.perf_counter() - self._wall_start)
            if lag > 0:
                time.sleep(lag)
        return self._state

    def close(self) -> None:
        if not getattr(self, "_closed", True):
            self._closed = True
            self._finalizer()

    # ------------------------------------------------------------------ extras (simulation only)
    @property
    def client_id(self) -> int:
        """The PyBullet client (for rendering and debugging; controllers must not use it)."""
        return self._client

    @property
    def robot_id(self) -> int:
        return self._robot

    @property
    def terrain_id(self) -> int:
        return self._terrain_id

    @property
    def fall_contact_in_body_m(self) -> np.ndarray | None:
        """``(3,)`` where the body box first touched the terrain, in the body frame [m] (the box,
        ``params.body_size_m``, is centred on the origin: x = +-half its length is its front /
        rear end, z = -half its height its underside); ``None`` unless the robot fell by body
        contact since the last reset."""
        return None if self._fall_contact_in_body is None else self._fall_contact_in_body.copy()

    @property
    def slipping(self) -> np.ndarray:
        """``(4,)`` bool: which feet currently have the reduced slip friction."""
        return self._slipping.copy()

    @property
    def low_friction_patches(self) -> np.ndarray:
        """``(P, 3)`` the low-friction discs ``[x, y, radius]`` [m] (random ones first, then
        ``config.low_friction_patches_xyr``); ``(0, 3)`` when there are none."""
        return self._patches.copy()

    @property
    def in_low_friction_patch(self) -> np.ndarray:
        """``(4,)`` bool: which foot centres lie in a patch (as of the last PD tick)."""
        return np.array(self._in_patch)

    @property
    def foot_frictions(self) -> np.ndarray:
        """``(4,)`` each foot's friction coefficient now (what ``changeDynamics`` last set)."""
        return np.array(self._foot_mu)

    @property
    def foot_placement_offsets_m(self) -> np.ndarray:
        """``(4, 2)`` the world x-y placement offset each leg's command carries now [m] (zero
        before its first lift-off)."""
        return self._placement_offsets.copy()

    @property
    def foot_liftoffs(self) -> np.ndarray:
        """``(4,)`` int: lift-offs detected per leg since the reset (one offset drawn at each;
        detected only while ``foot_placement_noise_std_m > 0``)."""
        return np.array(self._liftoffs)

    @property
    def foot_placements_skipped(self) -> int:
        """Leg commands left without their offset since the reset (the offset target was
        unreachable, or its IK solution is on another branch than the command)."""
        return self._placement_skipped

    @property
    def applied_joint_angles_rad(self) -> np.ndarray:
        """``(12,)`` the desired angles the PD tracked in the last step: the command plus the
        placement offsets (the command itself when placement noise is off)."""
        return np.array(self._applied_q, dtype=np.float64)

    def push(self, force_in_world_n: Any, *, duration_s: float = 0.1, command: JointCommand | None = None) -> QuadrupedState:
        """Push the body at its origin with a constant world force [N] for ``duration_s`` (whole
        command periods) while holding ``command`` (default: the current joint angles); for
        perturbation tests. Returns the state after the push."""
        f = np.asarray(force_in_world_n, dtype=np.float64).reshape(-1)
        if f.shape != (3,) or not np.all(np.isfinite(f)):
            raise InvalidInputError("force_in_world_n", "must be 3 finite numbers [N]", f.tolist())
        if not (math.isfinite(duration_s) and duration_s > 0):
            raise InvalidInputError("duration_s", "must be positive", duration_s)
        command = command if command is not None else JointCommand.hold(self._state.truth.joint_angles_rad)
        state = self._state
        self._external_force = f.tolist()
        try:
            for _ in range(max(1, int(round(duration_s / self.command_period_s)))):
                state = self.step(command)
                if self._fallen and self.config.stop_on_fall:
                    break
        finally:
            self._external_force = None
        return state

    # ------------------------------------------------------------------ internals
    def _check_open(self) -> None:
        if self._closed:
            raise PlantError("the backend is closed")

    def _tilted(self, r20: float, r21: float, r22: float) -> bool:
        """The tilt rule (:func:`~stack.dog.backend.tilt_exceeded`) from the bottom row of the body
        rotation, without trigonometry: ``|pitch| > limit <=> |r20| > sin(limit)``; for limits
        below 90 deg ``|roll| <= limit <=> r22 > 0 and |r21| <= tan(limit) r22``."""
        if abs(r20) > self._sin_limit:
            return True
        if self._tan_limit < math.inf:
            return not (r22 > 0.0 and abs(r21) <= self._tan_limit * r22)
        return abs(math.atan2(r21, r22)) > self.config.fall_tilt_rad

    def _fall(self, reason: str) -> None:
        self._fallen = True
        self._fall_reason = reason

    def _update_slips(self) -> None:
        cfg = self.config
        if cfg.slip_rate_per_s <= 0.0:
            return
        start = (self._rng.random(4) < cfg.slip_rate_per_s * self.command_period_s).tolist()
        t = self._time_s
        until, was = self._slip_until_s.tolist(), self._slipping.tolist()
        for i in range(4):
            if start[i] and not was[i]:
                until[i] = t + cfg.slip_duration_s
                self._slip_until_s[i] = until[i]
            slipping = t < until[i] - 1e-12
            if slipping != was[i]:
                self._slipping[i] = slipping
                self._apply_friction(i)

    def _apply_friction(self, i: int) -> None:
        """Give foot ``i`` its coefficient now: the patch's inside a patch, else ``foot_friction``;
        during a slip at most ``slip_friction``. ``changeDynamics`` only when it changes."""
        cfg = self.config
        mu = cfg.low_friction_patch_friction if self._in_patch[i] else cfg.foot_friction
        if self._slipping[i]:
            mu = min(mu, cfg.slip_friction)
        if mu != self._foot_mu[i]:
            p.changeDynamics(self._robot, self._feet[i], lateralFriction=mu, physicsClientId=self._client)
            self._foot_mu[i] = mu

    # ------------------------------------------------------------------ disturbances
    def _seed_streams(self, seed: int | None) -> None:
        """The three independent streams of ``seed``: slips + measurement noise (the original
        ``default_rng(SeedSequence(seed))``), placement offsets, patches (re-created per draw)."""
        ss = np.random.SeedSequence(seed)
        self._rng = np.random.default_rng(ss)
        self._placement_rng = np.random.default_rng(np.random.SeedSequence(ss.entropy, spawn_key=(2,)))
        self._patch_seed = np.random.SeedSequence(ss.entropy, spawn_key=(1,))

    def _draw_patches(self) -> None:
        """Place the low-friction discs (see :class:`PyBulletBackendConfig`) and index them in a
        uniform grid (cell = the median radius, within 1-50 cm; each cell lists the discs whose
        bounding box meets it), so a foot tests only a few discs."""
        cfg = self.config
        discs = [np.array(cfg.low_friction_patches_xyr, dtype=np.float64).reshape(-1, 3)]
        if cfg.low_friction_patch_fraction > 0.0:
            if cfg.low_friction_patch_bounds_m is not None:
                x0, y0, x1, y1 = cfg.low_friction_patch_bounds_m
            elif self.terrain_heightmap is not None:
                x0, y0, x1, y1 = self.terrain_heightmap.bounds_in_world
            else:
                x0, y0, x1, y1 = -1.0, -1.0, 1.0, 1.0
            r = cfg.low_friction_patch_radius_m
            density = -math.log1p(-cfg.low_friction_patch_fraction) / (math.pi * r * r)
            n = int(round(density * (x1 - x0 + 2.0 * r) * (y1 - y0 + 2.0 * r)))
            rng = np.random.default_rng(self._patch_seed)
            xy = rng.uniform((x0 - r, y0 - r), (x1 + r, y1 + r), size=(n, 2))
            discs.insert(0, np.column_stack([xy, np.full(n, r)]))
        patches = np.concatenate(discs, axis=0)
        patches.setflags(write=False)
        self._patches = patches
        self._patch_grid: dict[tuple[int, int], tuple[tuple[float, float, float], ...]] | None = None
        if patches.shape[0] == 0:
            return
        cell = min(max(float(np.median(patches[:, 2])), 0.01), 0.5)
        grid: dict[tuple[int, int], list[tuple[float, float, float]]] = {}
        for x, y, r in patches.tolist():
            for ix in range(math.floor((x - r) / cell), math.floor((x + r) / cell) + 1):
                for iy in range(math.floor((y - r) / cell), math.floor((y + r) / cell) + 1):
                    grid.setdefault((ix, iy), []).append((x, y, r * r))
        self._patch_cell = cell
        self._patch_grid = {k: tuple(v) for k, v in grid.items()}

    def _inside_patch(self, x: float, y: float) -> bool:
        cell = self._patch_cell
        for cx, cy, r2 in self._patch_grid.get((math.floor(x / cell), math.floor(y / cell)), ()):
            dx, dy = x - cx, y - cy
            if dx * dx + dy * dy <= r2:
                return True
        return False

    def _update_patch_friction(self, forward_kinematics: bool = False) -> None:
        """Which foot centres (x-y) lie in a patch now (:meth:`_inside_patch`, inlined: every PD
        tick); change the frictions that changed."""
        links = p.getLinkStates(self._robot, self._feet, computeForwardKinematics=int(forward_kinematics),
                                physicsClientId=self._client)
        grid, cell, in_patch = self._patch_grid, self._patch_cell, self._in_patch
        for i, link in enumerate(links):
            x, y, _ = link[4]
            inside = False
            for cx, cy, r2 in grid.get((math.floor(x / cell), math.floor(y / cell)), ()):
                dx, dy = x - cx, y - cy
                if dx * dx + dy * dy <= r2:
                    inside = True
                    break
            if inside != in_patch[i]:
                in_patch[i] = inside
                self._apply_friction(i)

    def _placed_command(self, q_des: np.ndarray) -> np.ndarray:
        """Foot-placement noise: detect lift-offs from the contacts at the start of the step
        (draw a new offset there), then move each leg's commanded foot position by its offset."""
        cfg = self.config
        truth = self._state.truth if self._state.truth is not None else self._state
        contacts = truth.foot_contacts.tolist()
        release = cfg.foot_placement_release_s
        for i in range(4):
            if contacts[i]:
                self._touched[i] = True
                self._air_ticks[i] = 0
            else:
                self._air_ticks[i] += 1
                if self._touched[i] and self._air_ticks[i] >= cfg.foot_placement_liftoff_ticks:
                    self._touched[i] = False
                    self._placement_offsets[i] = self._placement_rng.normal(0.0, cfg.foot_placement_noise_std_m, 2)
                    self._liftoffs[i] += 1
                    self._landed_ticks[i] = -1
            if release is not None and self._placement_offsets[i].any():
                if self._landed_ticks[i] >= 0:
                    self._landed_ticks[i] += 1
                elif contacts[i] and self._liftoffs[i] > 0:
                    self._landed_ticks[i] = 0
                if self._landed_ticks[i] >= 0:
                    left = 0.0 if release <= 0.0 else 1.0 - self._landed_ticks[i] * self.command_period_s / release
                    if left <= 0.0:
                        self._placement_offsets[i] = 0.0
                    else:
                        self._placement_offsets[i] *= left / max(left + self.command_period_s / release, 1e-12)
        if not self._placement_offsets.any():
            return q_des
        if self._placement_kernels is None:
            from stack.dog.kinematics import _fk_constant_array, _fk_feet_kernel, _ik_legs_near_kernel, _scalar_constant_array

            self._placement_kernels = (_fk_feet_kernel, _fk_constant_array(self.params), _ik_legs_near_kernel,
                                       _scalar_constant_array(self.params))
        fk, fk_constants, ik, ik_constants = self._placement_kernels
        q = np.array(q_des, dtype=np.float64)
        feet = np.empty((4, 3))
        fk(fk_constants, q, feet)  # foot_positions_in_body(q)
        # the world offsets (dx, dy, 0) in the body frame: R^T d, one row per leg
        targets = feet + self._placement_offsets @ truth.body_rotation[:2, :]
        offset = (self._placement_offsets != 0.0).any(axis=1)
        self._placement_skipped += int(ik(ik_constants, targets, offset, q, _PLACEMENT_MAX_JOINT_CHANGE_RAD))
        return q

    def _measure(self, base: Any = None) -> QuadrupedState:
        """The state now: ground truth from PyBullet, then the measured copy (noise, twist from
        pose differences). Built with :meth:`QuadrupedState.trusted` (arrays are fresh).
        ``base``: ``getBasePositionAndOrientation`` as already read after the last physics step.
        The joint states read here are kept for the next step's first PD tick."""
        cfg, c, robot, rng = self.config, self._client, self._robot, self._rng
        pos, orn = p.getBasePositionAndOrientation(robot, physicsClientId=c) if base is None else base
        lin, ang = p.getBaseVelocity(robot, physicsClientId=c)
        states = p.getJointStates(robot, self._joints, physicsClientId=c)
        self._joint_states_read = (self._physics_steps, states)
        q = np.array([s[0] for s in states])
        dq = np.array([s[1] for s in states])
        forces = [0.0] * 4
        touching = [False] * 4
        for point in p.getContactPoints(robot, self._terrain_id, physicsClientId=c):
            slot = self._foot_slot.get(point[3])
            if slot is not None:
                forces[slot] += point[9]
                if point[9] > 0.0 or point[8] <= 1e-4:
                    touching[slot] = True
        position = np.array(pos)
        quaternion = np.array(orn)
        quaternion /= math.sqrt(float(quaternion @ quaternion))
        rotation = np.array(p.getMatrixFromQuaternion(orn)).reshape(3, 3)

        # shared by the truth and the measured state (read-only arrays, as trusted() leaves them)
        common = dict(time_s=self._time_s, joint_torques_nm=self._last_torques.copy(),
                      foot_contacts=np.array(touching), foot_normal_forces_n=np.array(forces),
                      fallen=self._fallen, fall_reason=self._fall_reason)
        truth = QuadrupedState.trusted(body_position_in_world_m=position.copy(), body_quaternion_xyzw=quaternion.copy(),
                                       body_velocity_in_world_m_s=np.array(lin),
                                       body_angular_velocity_in_world_rad_s=np.array(ang),
                                       joint_angles_rad=q.copy(), joint_rates_rad_s=dq.copy(), **common)
        # one draw for every noise that is on, in the order position, orientation, joint angles,
        # joint rates (the same numbers as one draw per noise: the stream is consumed in order);
        # rng.normal(0, s) is 0 + s * standard_normal() per element (numpy's random_normal), in
        # the same order: written so, 4x cheaper for these arrays
        scales = self._noise_scales
        noise = 0.0 + scales * rng.standard_normal(scales.shape[0]) if scales is not None else None
        k = 0
        if cfg.position_noise_std_m > 0.0:
            position = position + noise[k:k + 3]
            k += 3
        if cfg.orientation_noise_std_rad > 0.0:
            noisy, quaternion = np.empty((3, 3)), np.empty(4)
            _noisy_rotation_kernel(noise[k:k + 3], rotation, noisy, quaternion)
            rotation = noisy
            k += 3
        if cfg.joint_angle_noise_std_rad > 0.0:
            q = q + noise[k:k + NUM_JOINTS]
            k += NUM_JOINTS
        if cfg.joint_rate_noise_std_rad_s > 0.0:
            dq = dq + noise[k:k + NUM_JOINTS]
        v, w = np.array(lin), np.array(ang)
        if cfg.twist_from_pose_differences and self._prev_measured is not None:
            t_prev, prev_position, prev_rotation = self._prev_measured
            elapsed = self._time_s - t_prev
            if elapsed > 1e-12:
                v = (position - prev_position) / elapsed
                w = np.empty(3)
                _relative_rotation_vector_kernel(rotation, prev_rotation, elapsed, w)
        self._prev_measured = (self._time_s, position, rotation)
        return QuadrupedState.trusted(body_position_in_world_m=position, body_quaternion_xyzw=quaternion,
                                      body_velocity_in_world_m_s=v, body_angular_velocity_in_world_rad_s=w,
                                      joint_angles_rad=q, joint_rates_rad_s=dq, truth=truth, **common)
