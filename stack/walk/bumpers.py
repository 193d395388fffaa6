"""Collision avoidance with virtual bumpers, and reachability forces (thesis §3.4.1, appendix E).

Spheres ("virtual bumpers", fig. E.1) sit on the body and the legs (:func:`default_bumper_spheres`:
the body's lower corners and lower side edges, the knees and the shins). Every control tick:

1. the spheres are placed with the closed-form kinematics (:func:`link_frames_in_body`, equal to
   Pinocchio's ``DogKinematics.link_placements_in_world``) at the body target and its joint angles;
2. a bounded penetration query against the terrain says which spheres intersect it, how deep,
   and which terrain point is closest to each centre (:class:`~stack.terrain.queries.SphereQuery`);
3. each penetrating sphere gets a virtual force ``F = stiffness * depth * n`` along ``n``, the
   direction from the closest terrain point to the centre (out of the terrain), and a torque
   ``(c - p) x F`` about the body origin ``p`` (``F`` is parallel to centre - terrain point, so
   the centre and the terrain point give the same torque);
4. feet whose targets are out of reach (or within ``reach_margin_m`` of its edge) add a force
   ``reach_stiffness * (target - reach point)`` at the reach point, the closest reachable position
   pulled back by the margin (appendix E's last paragraph; :meth:`VirtualBumpers.solve_legs`);
5. the summed force moves the body target **along z only** (the x-y position carries the static
   stability) and the summed torque rotates it about its origin, each with a gain and a maximum
   per tick. The correction is a leaky integrator (:class:`VirtualBumpers` is stateful): it is
   carried over to the next tick's target, grows while spheres penetrate and relaxes towards zero
   with ``release_time_s`` so the body returns to its planned trajectory once clear.

**The flight foot** (appendix E): its joint angles still come from the *unmodified* body target
and its desired world trajectory, so when the corrected body moves or turns the flight leg moves
and turns with it (otherwise the bumpers could not push a knee of the flight leg out of the
terrain). To land on its target anyway, during the end of the flight phase its body-relative
coordinates are taken from a pose interpolated from the unmodified towards the corrected target
(:func:`flight_body_for_foot`: smoothstep weight from ``flight_blend_start`` to touch-down, where
the corrected pose is used and the foot lands on ``X_d``).

Query backends (``BumperConfig.query``): ``"fcl"`` -- a boolean FCL collide per sphere against the
terrain BVH (~3 us when clear), then ``TerrainMesh.sphere_queries`` (FCL contacts, exact closest
points; ~0.2 ms per sphere) for the intersecting ones; ``"grid"`` (default, for the control
budget) -- ``grid_sphere_queries`` (numba on the same triangles, equal to the FCL answers to
1e-16 m, ``docs/terrain.md``), bounded at zero clearance. Costs: ``docs/walk_controllers.md``.

With the grid backend, a tick whose foot targets are all comfortably in reach (the common case)
runs as one compiled kernel (:func:`_correction_kernel`, ~25 us instead of ~190 us), rounded in
numpy's order (:mod:`stack._blas_order`) so that its answers equal the numpy path's bit for bit;
the numpy path handles every other tick and is the reference of the tests.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any, Sequence

import numba as nb
import numpy as np

from stack._blas_order import dot3, einsum3, gemv3
from stack.dog.kinematics import (
    UnreachableError,
    _ik_leg_kernel,
    _scalar_constant_array,
    foot_positions_in_body,
    joint_angles_for_feet,
    stance_ik,
)
from stack.dog.model import LINK_NAMES, NUM_JOINTS, PARAMETERS, BodyPose, DogParameters, as_joint_angles
from stack.dog.rotations_compiled import pose_rotation_kernel, quaternion_from_rotation_kernel, rotation_from_vector_kernel
from stack.errors import InvalidInputError
from stack.terrain.queries import _closest_points_kernel
from stack.walk.body_controller import NOMINAL_TICK_S, check_dt, check_points, check_pose, check_stance_mask, interpolate_poses

__all__ = [
    "BumperSphere",
    "default_bumper_spheres",
    "link_frames_in_body",
    "BumperConfig",
    "BumperContact",
    "BumperResult",
    "VirtualBumpers",
    "flight_blend_weight",
    "flight_body_for_foot",
    "rotation_from_vector",
]

QUERY_BACKENDS: tuple[str, ...] = ("grid", "fcl")


# --------------------------------------------------------------------------- spheres
@dataclass(frozen=True, kw_only=True, eq=False)
class BumperSphere:
    """One virtual bumper (appendix E, fig. E.1).

    Attributes:
        link: the URDF link it rides on (:data:`stack.dog.model.LINK_NAMES`).
        offset_in_link: ``(3,)`` centre in the link frame [m].
        radius_m: radius [m], positive.
        name: a label (``"FL_knee"``, ``"body_front_left"``...).
    """

    link: str
    offset_in_link: np.ndarray
    radius_m: float
    name: str = ""

    def __post_init__(self) -> None:
        if self.link not in LINK_NAMES:
            raise InvalidInputError("link", "must be a URDF link name (stack.dog.model.LINK_NAMES)", self.link)
        offset = np.array(self.offset_in_link, dtype=np.float64)
        if offset.shape != (3,) or not np.all(np.isfinite(offset)):
            raise InvalidInputError("offset_in_link", "must be 3 finite numbers [m]", offset.shape)
        offset.setflags(write=False)
        object.__setattr__(self, "offset_in_link", offset)
        r = self.radius_m
        if isinstance(r, bool) or not isinstance(r, (int, float)) or not math.isfinite(r) or r <= 0:
            raise InvalidInputError("radius_m", "must be a positive number [m]", r)
        object.__setattr__(self, "radius_m", float(r))


def default_bumper_spheres(params: DogParameters = PARAMETERS, *, margin_m: float = 0.005) -> tuple[BumperSphere, ...]:
    """The default bumpers, after fig. E.1 (14 spheres):

    * body (6): 2 cm spheres inscribed in the four lower corners of the body box and at the middle
      of its two lower side edges, grown by ``margin_m``;
    * knees (4): at the knee joint (origin of ``<leg>_lower_leg``), radius of the upper-leg
      capsule plus ``margin_m``;
    * shins (4): half-way from the knee to the foot centre, radius of the lower-leg capsule plus
      ``margin_m``.

    The feet carry none (they are meant to touch the ground). ``margin_m`` (5 mm) makes the
    bumpers act before the real geometry touches. Standing on flat ground, every sphere is clear
    (the lowest, the shins, by ~3.5 cm).
    """
    if isinstance(margin_m, bool) or not isinstance(margin_m, (int, float)) or not math.isfinite(margin_m) or margin_m < 0:
        raise InvalidInputError("margin_m", "must be a number >= 0 [m]", margin_m)
    hx, hy, hz = (0.5 * s for s in params.body_size_m)
    inner = min(0.02, hx, hy, hz)
    r_body = inner + margin_m
    spheres = []
    for x, xname in ((hx - inner, "front"), (0.0, "middle"), (-(hx - inner), "rear")):
        for y, yname in ((hy - inner, "left"), (-(hy - inner), "right")):
            spheres.append(BumperSphere(link="body", offset_in_link=np.array([x, y, -(hz - inner)]), radius_m=r_body,
                                        name=f"body_{xname}_{yname}"))
    for g in params.legs():
        spheres.append(BumperSphere(link=f"{g.name}_lower_leg", offset_in_link=np.zeros(3),
                                    radius_m=params.upper_leg_capsule_radius_m + margin_m, name=f"{g.name}_knee"))
        spheres.append(BumperSphere(link=f"{g.name}_lower_leg", offset_in_link=0.5 * g.position_foot_in_lower_leg,
                                    radius_m=params.lower_leg_capsule_radius_m + margin_m, name=f"{g.name}_shin"))
    return tuple(spheres)


# --------------------------------------------------------------------------- kinematics
@functools.lru_cache(maxsize=8)
def _leg_offsets(params: DogParameters) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    legs = params.legs()
    out = tuple(np.stack([getattr(g, name) for g in legs]) for name in
                ("position_hip_roll_in_body", "position_hip_pitch_in_hip", "position_knee_in_upper_leg", "position_foot_in_lower_leg"))
    for a in out:
        a.setflags(write=False)
    return out  # type: ignore[return-value]


def link_frames_in_body(joint_angles_rad: Any, params: DogParameters = PARAMETERS) -> tuple[np.ndarray, np.ndarray]:
    """Closed-form placements of every URDF link frame in the body frame, in
    :data:`~stack.dog.model.LINK_NAMES` order: positions ``(17, 3)`` [m] and rotations
    ``(17, 3, 3)`` (link-to-body). Same frames as Pinocchio's (tests: 1e-12 m)."""
    q = as_joint_angles(joint_angles_rad, "joint_angles_rad")
    if q.shape != (NUM_JOINTS,):
        raise InvalidInputError("joint_angles_rad", f"must have shape ({NUM_JOINTS},)", q.shape)
    return _link_frames(q.reshape(4, 3), params)


def _axis_rotations(c: np.ndarray, s: np.ndarray, axis: int) -> np.ndarray:
    """``(4, 3, 3)`` rotations about x (``axis=0``) or y (``axis=1``) from cosines and sines."""
    R = np.zeros((4, 3, 3))
    if axis == 0:
        R[:, 0, 0] = 1.0
        R[:, 1, 1] = c
        R[:, 1, 2] = -s
        R[:, 2, 1] = s
        R[:, 2, 2] = c
    else:
        R[:, 1, 1] = 1.0
        R[:, 0, 0] = c
        R[:, 0, 2] = s
        R[:, 2, 0] = -s
        R[:, 2, 2] = c
    return R


def _link_frames(q: np.ndarray, params: DogParameters) -> tuple[np.ndarray, np.ndarray]:
    hip, pitch, knee, foot = _leg_offsets(params)
    c, s = np.cos(q), np.sin(q)
    rx = _axis_rotations(c[:, 0], s[:, 0], 0)
    r_upper = rx @ _axis_rotations(c[:, 1], s[:, 1], 1)
    r_lower = r_upper @ _axis_rotations(c[:, 2], s[:, 2], 1)
    positions = np.zeros((17, 3))
    rotations = np.empty((17, 3, 3))
    rotations[0] = np.eye(3)
    positions[1::4] = hip
    positions[2::4] = hip + (rx @ pitch[:, :, None])[:, :, 0]
    positions[3::4] = positions[2::4] + (r_upper @ knee[:, :, None])[:, :, 0]
    positions[4::4] = positions[3::4] + (r_lower @ foot[:, :, None])[:, :, 0]
    rotations[1::4] = rx
    rotations[2::4] = r_upper
    rotations[3::4] = r_lower
    rotations[4::4] = r_lower
    return positions, rotations


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross products of ``(N, 3)`` arrays (``np.cross`` costs ~15 us per call)."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out


def rotation_from_vector(rotation_vector: Any) -> np.ndarray:
    """``(3, 3)`` rotation of a rotation vector (axis * angle [rad]; Rodrigues)."""
    v = np.asarray(rotation_vector, dtype=np.float64)
    angle = math.sqrt(float(v @ v))
    if angle < 1e-12:
        return np.eye(3)
    k = v / angle
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * (K @ K)


# --------------------------------------------------------------------------- touch-down blend
def flight_blend_weight(phase_fraction: float, blend_start: float = 0.75) -> float:
    """Weight of the corrected body target in the flight foot's body coordinates (appendix E):
    0 before ``blend_start`` (fraction of the flight phase), rising as a smoothstep to 1 at
    touch-down (``phase_fraction >= 1``)."""
    p = phase_fraction
    if isinstance(p, bool) or not isinstance(p, (int, float, np.floating)) or not math.isfinite(p):
        raise InvalidInputError("phase_fraction", "must be a finite number (0 = lift-off, 1 = touch-down)", p)
    b = blend_start
    if isinstance(b, bool) or not isinstance(b, (int, float)) or not 0.0 <= b < 1.0:
        raise InvalidInputError("blend_start", "must be a number in [0, 1)", b)
    s = min(1.0, max(0.0, (float(p) - b) / (1.0 - b)))
    return s * s * (3.0 - 2.0 * s)


def flight_body_for_foot(unmodified: BodyPose, modified: BodyPose, phase_fraction: float, blend_start: float = 0.75) -> BodyPose:
    """The body pose from which the flight foot's body-relative target is computed
    (``x = pose^-1(X_d)``; appendix E).

    Before ``blend_start`` it is the *unmodified* body target, so the flight leg moves and turns
    with the collision-avoidance-corrected body (the bumpers can push the flight leg out of the
    terrain). From ``blend_start`` to touch-down it slerps towards the *modified* (corrected)
    target with :func:`flight_blend_weight`; at touch-down it is the modified target, so with the
    body there the foot lands on its world target.
    """
    a = check_pose(unmodified, "unmodified")
    b = check_pose(modified, "modified")
    return interpolate_poses(a, b, flight_blend_weight(phase_fraction, blend_start))


# --------------------------------------------------------------------------- config, results
@dataclass(frozen=True, kw_only=True)
class BumperConfig:
    """Settings of :class:`VirtualBumpers` (appendix E). Gains and limits are per 100 Hz tick
    (scaled by ``dt_s / 0.01``); forces are virtual, in "N" by convention.

    Attributes:
        query: ``"grid"`` (numba on the heightmap's triangles) or ``"fcl"`` (FCL through
            ``TerrainMesh``); the same answers (``docs/terrain.md``: 1e-16 m). ``"grid"``: the FCL
            path costs ~0.2 ms per *penetrating* sphere (its contact query returns every touched
            triangle, ~70 for a knee on 5 mm cells), so a few touching spheres exceed the 1 ms
            control budget; the grid path stays ~30 us for all 14 (``docs/walk_controllers.md``).
        stiffness_n_per_m: virtual force per metre of penetration; 1000.
        reach_stiffness_n_per_m: reachability force per metre between a foot's target and its
            closest reachable position; 1000 (a 1 mm reach error pushes like 1 mm of penetration).
        position_gain_m_per_n: body-target z change per tick per N of summed z force; 2e-4
            (1 mm of penetration moves the body 0.2 mm per tick: a sphere pushed straight up
            clears at ~20 % per tick, no overshoot).
        rotation_gain_rad_per_n_m: body-target rotation per tick per N m of torque (world axes);
            0.01 (a sphere 0.15 m from the origin clears ~22 % per tick by rotation).
        max_step_z_m: largest z change per tick [m]; 0.002 (0.2 m/s).
        max_step_rotation_rad: largest rotation per tick [rad]; 0.01 (~57 deg/s).
        max_offset_z_m: largest total z correction [m]; 0.05.
        max_rotation_rad: largest total rotation [rad]; 0.35 (20 deg, well inside the 45 deg fall rule).
        release_time_s: time constant of the correction's relaxation back to the planned target [s];
            1.0 (steady penetration while held ~ correction * 1 % / (gain * stiffness): ~1.5 mm
            for a 3 cm lift, inside the 5 mm bumper margin).
        flight_blend_start: fraction of the flight phase where the touch-down blend starts; 0.75
            (the last quarter: the foot's descent onto its target, appendix A's trajectory).
        reach_margin_m: a foot target closer than this to the edge of its leg's reach already
            gets a reach force [m]; 0.003 (keeps the leg off its stretched singularity, and lets the
            leaky correction settle with every target reachable instead of ~0.3 mm short).
        reach_samples: samples per pass (two passes) of the search for a foot's closest
            reachable position when a joint limit, not the stretched leg (closed form), ends the
            reach; 16 (resolution 1/256 of the searched segment, < 1 mm).
    """

    query: str = "grid"
    stiffness_n_per_m: float = 1000.0
    reach_stiffness_n_per_m: float = 1000.0
    position_gain_m_per_n: float = 2e-4
    rotation_gain_rad_per_n_m: float = 0.01
    max_step_z_m: float = 0.002
    max_step_rotation_rad: float = 0.01
    max_offset_z_m: float = 0.05
    max_rotation_rad: float = 0.35
    release_time_s: float = 1.0
    flight_blend_start: float = 0.75
    reach_margin_m: float = 0.003
    reach_samples: int = 16

    def __post_init__(self) -> None:
        if self.query not in QUERY_BACKENDS:
            raise InvalidInputError("config.query", "must be 'grid' or 'fcl'", self.query)
        for name in ("stiffness_n_per_m", "reach_stiffness_n_per_m", "position_gain_m_per_n", "rotation_gain_rad_per_n_m",
                     "max_step_z_m", "max_step_rotation_rad", "max_offset_z_m", "max_rotation_rad", "release_time_s",
                     "reach_margin_m"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise InvalidInputError(f"config.{name}", "must be a finite number >= 0", v)
        if self.release_time_s <= 0:
            raise InvalidInputError("config.release_time_s", "must be positive [s]", self.release_time_s)
        b = self.flight_blend_start
        if isinstance(b, bool) or not isinstance(b, (int, float)) or not 0.0 <= b < 1.0:
            raise InvalidInputError("config.flight_blend_start", "must be a number in [0, 1)", b)
        n = self.reach_samples
        if isinstance(n, bool) or not isinstance(n, int) or n < 2:
            raise InvalidInputError("config.reach_samples", "must be an integer >= 2", n)


@dataclass(frozen=True, eq=False)
class BumperContact:
    """The bumpers at one body pose and joint configuration (world frame).

    Attributes:
        centers_in_world: ``(S, 3)`` sphere centres [m].
        penetration_m: ``(S,)`` penetration depth of the terrain into each sphere (0 when clear).
        normal_in_world: ``(S, 3)`` unit direction out of the terrain (closest terrain point ->
            centre); zeros for clear spheres.
        sphere_forces_in_world_n: ``(S, 3)`` ``stiffness * penetration * normal``.
        force_in_world_n: ``(3,)`` their sum.
        torque_in_world_nm: ``(3,)`` summed torque about the body origin.
    """

    centers_in_world: np.ndarray
    penetration_m: np.ndarray
    normal_in_world: np.ndarray
    sphere_forces_in_world_n: np.ndarray
    force_in_world_n: np.ndarray
    torque_in_world_nm: np.ndarray

    @property
    def in_collision(self) -> np.ndarray:
        """``(S,)`` whether each sphere penetrates."""
        return self.penetration_m > 0.0


@dataclass(frozen=True, eq=False)
class BumperResult:
    """One tick of :meth:`VirtualBumpers.body_correction`.

    Attributes:
        body_target: the corrected body target (z moved, rotated about its origin).
        feet_in_body: ``(4, 3)`` body-relative foot targets at the corrected target [m]: stance
            feet on their footholds, the flight foot per appendix E (moving with the body, blended
            back near touch-down). Add the body / flight controllers' integrators to these, then
            :meth:`VirtualBumpers.solve_legs` (or the kinematics' IK) gives the joint angles.
        reachable: ``(4,)`` whether each foot target was reachable at the pose the forces were
            measured at (the reach forces act on the others).
        contact: the bumpers at the pose the forces were measured at: this tick's target with the
            correction carried over from the last tick.
        reach_forces_in_world_n: ``(4, 3)`` reachability forces (zero for feet comfortably in reach).
        force_in_world_n: ``(3,)`` total force (bumpers + reach); only its z moves the body.
        torque_in_world_nm: ``(3,)`` total torque about the body origin.
        correction_z_m: the total z correction now [m].
        correction_rotation_in_world_rad: ``(3,)`` the total rotation (rotation vector, world axes).
    """

    body_target: BodyPose
    feet_in_body: np.ndarray
    reachable: np.ndarray
    contact: BumperContact
    reach_forces_in_world_n: np.ndarray
    force_in_world_n: np.ndarray
    torque_in_world_nm: np.ndarray
    correction_z_m: float
    correction_rotation_in_world_rad: np.ndarray


# --------------------------------------------------------------------------- the controller
class VirtualBumpers:
    """Appendix E's collision-avoidance and reachability controller (module docstring).

    Args:
        terrain: a :class:`~stack.terrain.heightmap.Heightmap` or a
            :class:`~stack.terrain.mesh.TerrainMesh` (the FCL backend builds the mesh from a
            heightmap, ~0.2-0.3 s for a board).
        config: gains, limits and the query backend.
        spheres: the bumpers (default :func:`default_bumper_spheres`).
        params: the robot's parameter table.
    """

    def __init__(self, terrain: Any, config: BumperConfig | None = None, *, spheres: Sequence[BumperSphere] | None = None,
                 params: DogParameters = PARAMETERS) -> None:
        from stack.terrain.heightmap import Heightmap

        self.config = config if config is not None else BumperConfig()
        if not isinstance(self.config, BumperConfig):
            raise InvalidInputError("config", "must be a BumperConfig", type(self.config).__name__)
        self.params = params
        mesh = None
        if isinstance(terrain, Heightmap):
            self.heightmap = terrain
        elif isinstance(getattr(terrain, "heightmap", None), Heightmap) and hasattr(terrain, "fcl_object"):
            mesh, self.heightmap = terrain, terrain.heightmap
        else:
            raise InvalidInputError("terrain", "must be a Heightmap or a TerrainMesh", type(terrain).__name__)
        self.spheres = tuple(default_bumper_spheres(params) if spheres is None else spheres)
        if not self.spheres or not all(isinstance(s, BumperSphere) for s in self.spheres):
            raise InvalidInputError("spheres", "must be a non-empty sequence of BumperSphere", None)
        self._link_index = np.array([LINK_NAMES.index(s.link) for s in self.spheres])
        self._offsets = np.stack([s.offset_in_link for s in self.spheres])
        self.radii_m = np.array([s.radius_m for s in self.spheres])
        self.radii_m.setflags(write=False)
        self._anchor_in_body = foot_positions_in_body(params.standing_joint_angles(), params)
        self._identity = BodyPose.identity()
        self._hip_in_body = np.stack([g.position_hip_roll_in_body for g in params.legs()])
        lateral = np.array([g.position_hip_pitch_in_hip[1] for g in params.legs()])
        self._stretch_sq = lateral ** 2 + (params.upper_leg_length_m + params.lower_leg_length_m) ** 2
        self._ik_constants = _scalar_constant_array(params)
        self._gains: dict[float, np.ndarray] = {}  # the compiled tick's gains per tick length
        self._leg_frames = _leg_offsets(params)
        if self.config.query == "grid":
            from stack.terrain.queries import grid_sphere_queries

            self._grid = grid_sphere_queries
            self.mesh = mesh
            hm = self.heightmap
            self._grid_args = (np.ascontiguousarray(hm.heights_m, dtype=np.float64), float(hm.resolution_m),
                               float(hm.origin_in_world[0]), float(hm.origin_in_world[1]))
        else:
            import fcl

            from stack.terrain.mesh import TerrainMesh

            self._fcl = fcl
            self.mesh = mesh if mesh is not None else TerrainMesh(self.heightmap)
            self._fcl_spheres = [fcl.CollisionObject(fcl.Sphere(float(r)), fcl.Transform()) for r in self.radii_m]
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Forget the correction (start of a walk)."""
        self._z_m = 0.0
        self._rotvec = np.zeros(3)

    @property
    def correction_z_m(self) -> float:
        return self._z_m

    @property
    def correction_rotation_in_world_rad(self) -> np.ndarray:
        return self._rotvec.copy()

    # ------------------------------------------------------------------ queries
    def sphere_centers_in_world(self, body: BodyPose, joint_angles_rad: Any) -> np.ndarray:
        """``(S, 3)`` bumper centres [m] with the body at ``body`` and the given joint angles."""
        body = check_pose(body, "body")
        q = as_joint_angles(joint_angles_rad, "joint_angles_rad")
        if q.shape != (NUM_JOINTS,):
            raise InvalidInputError("joint_angles_rad", f"must have shape ({NUM_JOINTS},)", q.shape)
        return self._centers(body.position_in_world, body.rotation, q)

    def contact(self, body: BodyPose, joint_angles_rad: Any) -> BumperContact:
        """The bumper forces and torque at one configuration (stateless; no reachability)."""
        body = check_pose(body, "body")
        q = as_joint_angles(joint_angles_rad, "joint_angles_rad")
        if q.shape != (NUM_JOINTS,):
            raise InvalidInputError("joint_angles_rad", f"must have shape ({NUM_JOINTS},)", q.shape)
        return self._contact(body.position_in_world, body.rotation, q)

    def _centers(self, p: np.ndarray, R: np.ndarray, q: np.ndarray) -> np.ndarray:
        positions, rotations = _link_frames(q.reshape(4, 3), self.params)
        idx = self._link_index
        in_body = positions[idx] + (rotations[idx] @ self._offsets[:, :, None])[:, :, 0]
        return in_body @ R.T + p

    def _penetrations(self, centers: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(S,)`` penetration depths and ``(S, 3)`` outward directions (zeros where clear)."""
        n = centers.shape[0]
        depth = np.zeros(n)
        normal = np.zeros((n, 3))
        if self.config.query == "grid":
            q = self._grid(self.heightmap, centers, self.radii_m, max_distance_m=0.0)
            hit = q.penetration_m > 0.0
            depth[hit] = q.penetration_m[hit]
            normal[hit] = q.normal_in_world[hit]
            return depth, normal
        fcl = self._fcl
        inside = self.heightmap.clearance_at(centers, outside=math.inf) < 0.0
        candidates = []
        for i in range(n):
            if inside[i]:
                candidates.append(i)
                continue
            obj = self._fcl_spheres[i]
            obj.setTranslation(centers[i])
            if fcl.collide(self.mesh.fcl_object, obj, fcl.CollisionRequest(), fcl.CollisionResult()) > 0:
                candidates.append(i)
        if candidates:
            idx = np.asarray(candidates)
            q = self.mesh.sphere_queries(centers[idx], self.radii_m[idx])
            hit = q.penetration_m > 0.0
            depth[idx[hit]] = q.penetration_m[hit]
            normal[idx[hit]] = q.normal_in_world[hit]
        return depth, normal

    def _contact(self, p: np.ndarray, R: np.ndarray, q: np.ndarray) -> BumperContact:
        centers = self._centers(p, R, q)
        depth, normal = self._penetrations(centers)
        forces = (self.config.stiffness_n_per_m * depth)[:, None] * normal
        torque = _cross(centers - p, forces).sum(axis=0)
        return BumperContact(centers_in_world=centers, penetration_m=depth, normal_in_world=normal,
                             sphere_forces_in_world_n=forces, force_in_world_n=forces.sum(axis=0), torque_in_world_nm=torque)

    # ------------------------------------------------------------------ reach
    def solve_legs(self, feet_in_body: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """IK that never fails, with appendix E's reach test.

        Returns joint angles ``(12,)`` [rad], the reach points ``(4, 3)`` [m] and the reachable mask
        ``(4,)`` for body-relative foot targets ``(4, 3)``. Each foot is followed along the straight
        line from the leg's standing position (the anchor, always reachable) through its target to
        ``b``, the first point where the leg leaves its reach: where the hip-pitch-to-foot distance
        reaches the stretched leg (closed form), or, when a joint limit ends the reach first, the
        last reachable sample (two passes of ``config.reach_samples``). A reachable target gets its
        own IK solution, an unreachable one ``b``'s (its *closest reachable position* on that line).
        The reach point -- where a reach force starts -- is ``b`` pulled back by
        ``config.reach_margin_m`` (never behind the anchor), and equals the target when the target
        is at least that margin inside the reach.
        """
        return self._solve_legs(check_points(feet_in_body, "feet_in_body", (4, 3)))

    def _solve_legs(self, feet_in_body: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        margin = self.config.reach_margin_m
        anchor = self._anchor_in_body
        q = np.empty(NUM_JOINTS)
        if _comfortable_ik_kernel(np.ascontiguousarray(feet_in_body), anchor, self._hip_in_body, self._stretch_sq,
                                  float(margin), self._ik_constants, q):
            return q, feet_in_body.copy(), np.ones(4, dtype=bool)  # the common case, compiled
        return self._solve_legs_numpy(feet_in_body)

    def _solve_legs_numpy(self, feet_in_body: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`solve_legs` in numpy, every case (the reference of the compiled common case)."""
        margin = self.config.reach_margin_m
        anchor = self._anchor_in_body
        ray = feet_in_body - anchor
        length = np.sqrt(np.einsum("ij,ij->i", ray, ray))
        unit = np.divide(ray, length[:, None], out=np.zeros_like(ray), where=length[:, None] > 1e-12)
        # Stretch limit along the ray: |anchor + s u - hip|^2 - e^2 = (l1 + l2)^2, the positive root.
        v0 = anchor - self._hip_in_body
        vu = np.einsum("ij,ij->i", v0, unit)
        c = np.einsum("ij,ij->i", v0, v0) - self._stretch_sq
        edge = -vu + np.sqrt(np.maximum(vu * vu - c, 0.0))  # [m] from the anchor (c < 0: the anchor is inside)
        comfortable = edge >= length + margin
        if comfortable.all():
            try:  # the common case, on the scalar IK path (~4x cheaper than the vectorised one for one pose)
                return joint_angles_for_feet(self._identity, feet_in_body, self.params), feet_in_body.copy(), np.ones(4, dtype=bool)
            except UnreachableError:
                pass  # a joint limit: search below
        inside = edge >= length
        boundary = anchor + (edge * (1.0 - 1e-9))[:, None] * unit
        source = np.where(inside[:, None], feet_in_body, boundary)  # where the joint angles come from
        check = np.where(comfortable[:, None], feet_in_body, boundary)  # the stretch edge must be reachable
        zero, eye = np.zeros(3), np.eye(3)
        sol = stance_ik(zero, eye, np.stack([source, check]), self.params)
        q = sol.joint_angles[0].reshape(4, 3).copy()
        ok = inside & sol.reachable[0]
        b = np.minimum(edge, length + margin)  # distance of the reach edge from the anchor
        legs = np.flatnonzero(~(sol.reachable[0] & sol.reachable[1]))  # a joint limit ends the reach first
        if legs.size:
            found, q_found = self._search_reach(feet_in_body, anchor, unit, length[legs] + margin, legs)
            for j, i in enumerate(legs):
                b[i] = min(b[i], found[j])
                if not sol.reachable[0, i]:
                    q[i] = q_found[j]
        reach = anchor + np.minimum(length, np.maximum(0.0, b - margin))[:, None] * unit
        reach[ok & (b >= length + margin)] = feet_in_body[ok & (b >= length + margin)]
        return q.reshape(NUM_JOINTS), reach, ok

    def _search_reach(self, feet_in_body, anchor, unit, span, legs):
        """Last reachable distance ``(k,)`` from the anchor along each searched leg's ray (up to
        ``span``) and its joint angles ``(k, 3)``: two sampling passes, one vectorised IK each."""
        zero, eye = np.zeros(3), np.eye(3)
        lo, hi = np.zeros(legs.size), np.ones(legs.size)
        q_lo = self.params.standing_joint_angles().reshape(4, 3)[legs].copy()
        n = self.config.reach_samples
        frac = np.arange(1, n + 1) / n
        for _ in range(2):
            t = lo[None, :] + frac[:, None] * (hi - lo)[None, :]  # (n, k) fractions of the span
            points = np.broadcast_to(feet_in_body, (n, 4, 3)).copy()
            points[:, legs] = anchor[legs] + (t * span)[:, :, None] * unit[legs]
            sol = stance_ik(zero, eye, points, self.params)
            good = sol.reachable[:, legs]
            angles = sol.joint_angles.reshape(n, 4, 3)[:, legs]
            for j in range(legs.size):
                bad = np.flatnonzero(~good[:, j])
                first = int(bad[0]) if bad.size else n
                new_lo = float(t[first - 1, j]) if first > 0 else float(lo[j])
                if first > 0:
                    q_lo[j] = angles[first - 1, j]
                if first < n:
                    hi[j] = float(t[first, j])
                lo[j] = new_lo
        return lo * span, q_lo

    # ------------------------------------------------------------------ the tick
    def _pose(self, p_t: np.ndarray, R_t: np.ndarray, weight: float) -> tuple[np.ndarray, np.ndarray]:
        """The target with ``weight`` times the current correction applied."""
        p = p_t.copy()
        p[2] += weight * self._z_m
        return p, rotation_from_vector(weight * self._rotvec) @ R_t

    def _feet_in_body(self, p_t, R_t, p, R, feet_in_world, stance, blend):
        out = (feet_in_world - p) @ R
        if not stance.all():
            pb, Rb = self._pose(p_t, R_t, blend)
            out[~stance] = (feet_in_world[~stance] - pb) @ Rb
        return out

    def flight_body_for_foot(self, unmodified: BodyPose, modified: BodyPose, phase_fraction: float) -> BodyPose:
        """:func:`flight_body_for_foot` with this controller's ``config.flight_blend_start``."""
        return flight_body_for_foot(unmodified, modified, phase_fraction, self.config.flight_blend_start)

    def body_correction(self, body_target: BodyPose, feet_in_world: Any = None, *, joint_angles_rad: Any = None,
                        stance_mask: Any = None, flight_phase_fraction: float = 0.0,
                        dt_s: float = NOMINAL_TICK_S) -> BumperResult:
        """One tick of collision avoidance and reachability (appendix E).

        Args:
            body_target: this tick's (unmodified) desired body pose.
            feet_in_world: ``(4, 3)`` desired foot-centre positions [m]: footholds of the stance
                feet, the flight foot's point on its desired world trajectory. Or:
            joint_angles_rad: ``(12,)`` desired joint angles at ``body_target`` (the feet follow
                from them by forward kinematics). Exactly one of the two.
            stance_mask: ``(4,)`` True for stance feet (default all four). Stance feet stay on
                their footholds when the body target moves; a flight foot moves with the body
                (appendix E) until the touch-down blend.
            flight_phase_fraction: progress of the flight phase, 0 at lift-off, 1 at touch-down
                (drives :func:`flight_blend_weight` with ``config.flight_blend_start``).
            dt_s: tick length [s].
        """
        target = check_pose(body_target, "body_target")
        if (feet_in_world is None) == (joint_angles_rad is None):
            raise InvalidInputError("feet_in_world", "give exactly one of feet_in_world and joint_angles_rad", None)
        if feet_in_world is None:
            q0 = as_joint_angles(joint_angles_rad, "joint_angles_rad")
            if q0.shape != (NUM_JOINTS,):
                raise InvalidInputError("joint_angles_rad", f"must have shape ({NUM_JOINTS},)", q0.shape)
            X = target.to_world(foot_positions_in_body(q0, self.params))
        else:
            X = check_points(feet_in_world, "feet_in_world", (4, 3))
        stance = np.ones(4, dtype=bool) if stance_mask is None else check_stance_mask(stance_mask)
        cfg = self.config
        blend = flight_blend_weight(flight_phase_fraction, cfg.flight_blend_start)
        dt = check_dt(dt_s)
        if cfg.query == "grid":
            fast = self._body_correction_compiled(target, X, stance, blend, dt)
            if fast is not None:
                return fast
        return self._body_correction_numpy(target, X, stance, blend, dt)

    def _body_correction_compiled(self, target: BodyPose, X: np.ndarray, stance: np.ndarray, blend: float,
                                  dt: float) -> BumperResult | None:
        """The tick's common case in one compiled call (:func:`_correction_kernel`); None when it
        needs the numpy path (a foot near or beyond its reach, a centre on the surface)."""
        cfg = self.config
        gains = self._gains.get(dt)
        if gains is None:
            scale = dt / NOMINAL_TICK_S
            gains = np.array((cfg.stiffness_n_per_m, cfg.position_gain_m_per_n * scale, cfg.rotation_gain_rad_per_n_m * scale,
                              cfg.max_step_z_m * scale, cfg.max_step_rotation_rad * scale, cfg.max_offset_z_m,
                              cfg.max_rotation_rad, math.exp(-dt / cfg.release_time_s)))
            self._gains[dt] = gains
        n = self.radii_m.shape[0]
        feet_b, q = np.empty((4, 3)), np.empty(NUM_JOINTS)
        centers, depth, normal, forces = np.empty((n, 3)), np.empty(n), np.empty((n, 3)), np.empty((n, 3))
        force, torque, state = np.empty(3), np.empty(3), np.empty(4)
        p_o, R_o, feet_out, quat_o, R_pose = np.empty(3), np.empty((3, 3)), np.empty((4, 3)), np.empty(4), np.empty((3, 3))
        hip, pitch, knee, foot = self._leg_frames
        H, res, ox, oy = self._grid_args
        status = _correction_kernel(
            target.position_in_world, target.rotation, np.ascontiguousarray(X), stance, float(blend), float(self._z_m),
            self._rotvec, self._anchor_in_body, self._hip_in_body, self._stretch_sq, float(cfg.reach_margin_m),
            self._ik_constants, hip, pitch, knee, foot, self._link_index, self._offsets, self.radii_m,
            H, res, ox, oy, gains, feet_b, q, centers, depth, normal, forces, force, torque, state, p_o, R_o, feet_out,
            quat_o, R_pose)
        if status != FAST_OK:
            return None
        self._z_m = float(state[0])
        self._rotvec = state[1:].copy()
        # BodyPose.from_rotation(p_o, R_o), its quaternion and rotation computed in the kernel
        corrected = target if self._z_m == 0.0 and not self._rotvec.any() else BodyPose._trusted(p_o, quat_o, R_pose)
        contact = BumperContact(centers_in_world=centers, penetration_m=depth, normal_in_world=normal,
                                sphere_forces_in_world_n=forces, force_in_world_n=force.copy(), torque_in_world_nm=torque.copy())
        return BumperResult(body_target=corrected, feet_in_body=feet_out, reachable=np.ones(4, dtype=bool), contact=contact,
                            reach_forces_in_world_n=np.zeros((4, 3)), force_in_world_n=force, torque_in_world_nm=torque,
                            correction_z_m=self._z_m, correction_rotation_in_world_rad=self._rotvec.copy())

    def _body_correction_numpy(self, target: BodyPose, X: np.ndarray, stance: np.ndarray, blend: float,
                               dt: float) -> BumperResult:
        """The tick in numpy, every case (the reference of the compiled path)."""
        cfg = self.config
        scale = dt / NOMINAL_TICK_S

        p_t, R_t = target.position_in_world, target.rotation
        # 1. forces at the target with the correction carried over from the last tick
        p, R = self._pose(p_t, R_t, 1.0)
        feet_b = self._feet_in_body(p_t, R_t, p, R, X, stance, blend)
        q, reach_b, ok = self._solve_legs(feet_b)
        contact = self._contact(p, R, q)
        weights = np.where(stance, 1.0, blend)  # a flight foot's coordinates follow the corrected body only by the blend
        reach_w = reach_b @ R.T + p
        reach_forces = (cfg.reach_stiffness_n_per_m * weights)[:, None] * ((feet_b - reach_b) @ R.T)
        force = contact.force_in_world_n + reach_forces.sum(axis=0)
        torque = contact.torque_in_world_nm + _cross(reach_w - p, reach_forces).sum(axis=0)
        # 2. integrate (z only; rotation about the origin), rate-limited, leaky
        step_z = cfg.max_step_z_m * scale
        dz = min(step_z, max(-step_z, cfg.position_gain_m_per_n * scale * float(force[2])))
        dtheta = cfg.rotation_gain_rad_per_n_m * scale * torque
        _clip_norm(dtheta, cfg.max_step_rotation_rad * scale)
        decay = math.exp(-dt / cfg.release_time_s)
        self._z_m = min(cfg.max_offset_z_m, max(-cfg.max_offset_z_m, decay * self._z_m + dz))
        self._rotvec = decay * self._rotvec + dtheta
        _clip_norm(self._rotvec, cfg.max_rotation_rad)
        # 3. the corrected target and the body-relative foot targets there
        p_o, R_o = self._pose(p_t, R_t, 1.0)
        corrected = target if self._z_m == 0.0 and not self._rotvec.any() else BodyPose.from_rotation(p_o, R_o)
        return BumperResult(
            body_target=corrected,
            feet_in_body=self._feet_in_body(p_t, R_t, p_o, R_o, X, stance, blend),
            reachable=ok,
            contact=contact,
            reach_forces_in_world_n=reach_forces,
            force_in_world_n=force,
            torque_in_world_nm=torque,
            correction_z_m=self._z_m,
            correction_rotation_in_world_rad=self._rotvec.copy(),
        )


def _clip_norm(v: np.ndarray, limit: float) -> None:
    n = math.sqrt(float(v @ v))
    if n > limit:
        v *= limit / n


# --------------------------------------------------------------------------- compiled tick
# The common case of a control tick in scalar arithmetic, compiled (numba): every foot target
# comfortably inside its leg's reach and solved by the closed-form IK, no sphere centre exactly
# on the surface. The same operations as the numpy path (``VirtualBumpers._body_correction_numpy``,
# the reference), rounded in numpy's order (:mod:`stack._blas_order`): bit-identical here (tests);
# any other case falls back to the numpy path.
FAST_OK = 0  # the compiled tick's answer is complete
FAST_FALLBACK = 1  # a foot near or beyond its reach, a joint limit, or a degenerate normal: use numpy


@nb.njit(cache=True)
def _pose_kernel(p_t, R_t, z_m, rotvec, weight, p, R):  # pragma: no cover - compiled
    """``VirtualBumpers._pose``: ``p = p_t + (0, 0, weight z)``, ``R = rot(weight rotvec) R_t``."""
    Rw = np.empty((3, 3))
    rotation_from_vector_kernel(weight * rotvec[0], weight * rotvec[1], weight * rotvec[2], Rw)
    p[0], p[1], p[2] = p_t[0], p_t[1], p_t[2] + weight * z_m
    for i in range(3):
        for j in range(3):
            R[i, j] = dot3(Rw[i, 0], Rw[i, 1], Rw[i, 2], R_t[0, j], R_t[1, j], R_t[2, j])


@nb.njit(cache=True)
def _feet_in_body_kernel(p_t, R_t, z_m, rotvec, p, R, X, stance, blend, out):  # pragma: no cover - compiled
    """``VirtualBumpers._feet_in_body``: stance feet ``(X - p) @ R``, the others at the blended pose."""
    pb = np.empty(3)
    Rb = np.empty((3, 3))
    blended = False
    for i in range(4):
        if stance[i]:
            P, M = p, R
        else:
            if not blended:
                _pose_kernel(p_t, R_t, z_m, rotvec, blend, pb, Rb)
                blended = True
            P, M = pb, Rb
        dx, dy, dz = X[i, 0] - P[0], X[i, 1] - P[1], X[i, 2] - P[2]
        for j in range(3):
            out[i, j] = dot3(dx, dy, dz, M[0, j], M[1, j], M[2, j])


@nb.njit(cache=True)
def _comfortable_ik_kernel(feet, anchor, hip, stretch_sq, margin, C, q):  # pragma: no cover - compiled
    """:meth:`VirtualBumpers.solve_legs`'s common case: every target at least ``margin`` inside the
    stretched leg along the ray from its anchor, and solved by the closed-form IK. Fills
    ``q (12,)``; False (q unusable) otherwise."""
    for i in range(4):
        rx, ry, rz = feet[i, 0] - anchor[i, 0], feet[i, 1] - anchor[i, 1], feet[i, 2] - anchor[i, 2]
        length = math.sqrt(einsum3(rx, ry, rz, rx, ry, rz))
        if length > 1e-12:
            ux, uy, uz = rx / length, ry / length, rz / length
        else:
            ux, uy, uz = 0.0, 0.0, 0.0
        vx, vy, vz = anchor[i, 0] - hip[i, 0], anchor[i, 1] - hip[i, 1], anchor[i, 2] - hip[i, 2]
        vu = einsum3(vx, vy, vz, ux, uy, uz)
        c = einsum3(vx, vy, vz, vx, vy, vz) - stretch_sq[i]
        edge = -vu + math.sqrt(max(vu * vu - c, 0.0))
        if not edge >= length + margin:
            return False
    for i in range(4):
        q0, q1, q2, reason = _ik_leg_kernel(C[i], feet[i, 0], feet[i, 1], feet[i, 2])
        if reason != 0:
            return False
        q[3 * i], q[3 * i + 1], q[3 * i + 2] = q0, q1, q2
    return True


@nb.njit(cache=True)
def _sphere_centers_kernel(q, hip, pitch, knee, foot, link_index, offsets, p, R, centers):  # pragma: no cover - compiled
    """``VirtualBumpers._centers``: bumper centres in the world from the closed-form link frames
    (:func:`link_frames_in_body`) at joint angles ``q (12,)`` and the body at ``(p, R)``."""
    pos = np.zeros((17, 3))
    rot = np.zeros((17, 3, 3))
    for k in range(3):
        rot[0, k, k] = 1.0
    rx = np.empty((3, 3))
    ry1 = np.empty((3, 3))
    ry2 = np.empty((3, 3))
    ru = np.empty((3, 3))
    rl = np.empty((3, 3))
    for i in range(4):
        c0, s0 = math.cos(q[3 * i]), math.sin(q[3 * i])
        c1, s1 = math.cos(q[3 * i + 1]), math.sin(q[3 * i + 1])
        c2, s2 = math.cos(q[3 * i + 2]), math.sin(q[3 * i + 2])
        rx[0, 0], rx[0, 1], rx[0, 2] = 1.0, 0.0, 0.0
        rx[1, 0], rx[1, 1], rx[1, 2] = 0.0, c0, -s0
        rx[2, 0], rx[2, 1], rx[2, 2] = 0.0, s0, c0
        for m, c, s in ((ry1, c1, s1), (ry2, c2, s2)):
            m[0, 0], m[0, 1], m[0, 2] = c, 0.0, s
            m[1, 0], m[1, 1], m[1, 2] = 0.0, 1.0, 0.0
            m[2, 0], m[2, 1], m[2, 2] = -s, 0.0, c
        for a in range(3):
            for b in range(3):
                ru[a, b] = dot3(rx[a, 0], rx[a, 1], rx[a, 2], ry1[0, b], ry1[1, b], ry1[2, b])
        for a in range(3):
            for b in range(3):
                rl[a, b] = dot3(ru[a, 0], ru[a, 1], ru[a, 2], ry2[0, b], ry2[1, b], ry2[2, b])
        h, u, lo, f = 1 + 4 * i, 2 + 4 * i, 3 + 4 * i, 4 + 4 * i
        for a in range(3):
            pos[h, a] = hip[i, a]
            pos[u, a] = hip[i, a] + gemv3(rx[a, 0], rx[a, 1], rx[a, 2], pitch[i, 0], pitch[i, 1], pitch[i, 2])
        for a in range(3):
            pos[lo, a] = pos[u, a] + gemv3(ru[a, 0], ru[a, 1], ru[a, 2], knee[i, 0], knee[i, 1], knee[i, 2])
        for a in range(3):
            pos[f, a] = pos[lo, a] + gemv3(rl[a, 0], rl[a, 1], rl[a, 2], foot[i, 0], foot[i, 1], foot[i, 2])
        for a in range(3):
            for b in range(3):
                rot[h, a, b] = rx[a, b]
                rot[u, a, b] = ru[a, b]
                rot[lo, a, b] = rl[a, b]
                rot[f, a, b] = rl[a, b]
    for s in range(link_index.shape[0]):
        L = link_index[s]
        o0, o1, o2 = offsets[s, 0], offsets[s, 1], offsets[s, 2]
        b0 = pos[L, 0] + gemv3(rot[L, 0, 0], rot[L, 0, 1], rot[L, 0, 2], o0, o1, o2)
        b1 = pos[L, 1] + gemv3(rot[L, 1, 0], rot[L, 1, 1], rot[L, 1, 2], o0, o1, o2)
        b2 = pos[L, 2] + gemv3(rot[L, 2, 0], rot[L, 2, 1], rot[L, 2, 2], o0, o1, o2)
        for a in range(3):
            centers[s, a] = dot3(b0, b1, b2, R[a, 0], R[a, 1], R[a, 2]) + p[a]


@nb.njit(cache=True)
def _correction_kernel(p_t, R_t, X, stance, blend, z_m, rotvec,
                       anchor, hip_in_body, stretch_sq, margin, C,
                       hip, pitch, knee, foot, link_index, offsets, radii,
                       H, res, ox, oy, gains,
                       feet_b, q, centers, depth, normal, forces, force, torque,
                       new_state, p_o, R_o, feet_out, quat_o, R_pose):  # pragma: no cover - compiled
    """One tick of :meth:`VirtualBumpers.body_correction` in its common case (no reach force).

    ``gains``: ``(stiffness, position gain * scale, rotation gain * scale, max step z, max step
    rotation, max offset z, max rotation, decay)``. Fills the output arrays (``new_state`` =
    ``(z, rotvec)`` after the tick; ``quat_o``, ``R_pose``: the corrected pose's quaternion and
    rotation as ``BodyPose.from_rotation(p_o, R_o)`` stores them) and returns :data:`FAST_OK`, or
    :data:`FAST_FALLBACK` with nothing of the controller's state touched."""
    p = np.empty(3)
    R = np.empty((3, 3))
    _pose_kernel(p_t, R_t, z_m, rotvec, 1.0, p, R)
    _feet_in_body_kernel(p_t, R_t, z_m, rotvec, p, R, X, stance, blend, feet_b)
    if not _comfortable_ik_kernel(feet_b, anchor, hip_in_body, stretch_sq, margin, C, q):
        return FAST_FALLBACK
    _sphere_centers_kernel(q, hip, pitch, knee, foot, link_index, offsets, p, R, centers)
    points, inside = _closest_points_kernel(H, res, ox, oy, centers, radii, 0.0)
    stiffness = gains[0]
    for s in range(centers.shape[0]):
        dx, dy, dz = centers[s, 0] - points[s, 0], centers[s, 1] - points[s, 1], centers[s, 2] - points[s, 2]
        gap = math.sqrt(einsum3(dx, dy, dz, dx, dy, dz))
        d, nx_, ny_, nz_ = 0.0, 0.0, 0.0, 0.0
        if math.isfinite(gap):
            if not gap > 1e-12:
                return FAST_FALLBACK  # centre on the surface: the numpy path takes the surface normal
            distance = (-gap if inside[s] else gap) - radii[s]
            pen = max(0.0, -distance)
            if pen > 0.0:
                d = pen
                if inside[s]:
                    dx, dy, dz = -dx, -dy, -dz
                nx_, ny_, nz_ = dx / gap, dy / gap, dz / gap
        depth[s] = d
        normal[s, 0], normal[s, 1], normal[s, 2] = nx_, ny_, nz_
        k = stiffness * d
        forces[s, 0], forces[s, 1], forces[s, 2] = k * nx_, k * ny_, k * nz_
    # sums over the spheres in row order (numpy's sum(axis=0)), torque about the origin
    for s in range(centers.shape[0]):
        ax, ay, az = centers[s, 0] - p[0], centers[s, 1] - p[1], centers[s, 2] - p[2]
        gx, gy, gz = forces[s, 0], forces[s, 1], forces[s, 2]
        tx, ty, tz = ay * gz - az * gy, az * gx - ax * gz, ax * gy - ay * gx
        if s == 0:
            force[0], force[1], force[2] = gx, gy, gz
            torque[0], torque[1], torque[2] = tx, ty, tz
        else:
            force[0], force[1], force[2] = force[0] + gx, force[1] + gy, force[2] + gz
            torque[0], torque[1], torque[2] = torque[0] + tx, torque[1] + ty, torque[2] + tz
    pos_gain, rot_gain, step_z, step_rot, max_z, max_rot, decay = gains[1], gains[2], gains[3], gains[4], gains[5], gains[6], gains[7]
    dz = min(step_z, max(-step_z, pos_gain * force[2]))
    ax, ay, az = rot_gain * torque[0], rot_gain * torque[1], rot_gain * torque[2]
    n = math.sqrt(dot3(ax, ay, az, ax, ay, az))
    if n > step_rot:
        f = step_rot / n
        ax, ay, az = ax * f, ay * f, az * f
    z_new = min(max_z, max(-max_z, decay * z_m + dz))
    wx, wy, wz = decay * rotvec[0] + ax, decay * rotvec[1] + ay, decay * rotvec[2] + az
    n = math.sqrt(dot3(wx, wy, wz, wx, wy, wz))
    if n > max_rot:
        f = max_rot / n
        wx, wy, wz = wx * f, wy * f, wz * f
    new_state[0], new_state[1], new_state[2], new_state[3] = z_new, wx, wy, wz
    w = new_state[1:]
    _pose_kernel(p_t, R_t, z_new, w, 1.0, p_o, R_o)
    _feet_in_body_kernel(p_t, R_t, z_new, w, p_o, R_o, X, stance, blend, feet_out)
    quaternion_from_rotation_kernel(R_o, quat_o)
    pose_rotation_kernel(quat_o, R_pose)
    return FAST_OK
