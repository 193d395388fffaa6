"""The PyBullet maze plant: a rolling marble on a tilting board, stand-in for the physical maze.

Thesis §1.2.1: the physical maze tilts its board with hobby servos, converting force actions
``(fx, fy)`` into tilt angles from the known weight of the ball, and senses the ball with an
overhead 30 fps camera (velocity from the difference of the last two positions, no filtering).
The analytic model the planners use is a *sliding block* with Coulomb friction and force actions.
This plant reproduces the kind of gap that made the real maze differ from that model:

* a rolling solid sphere (inertia ``2/5 m r^2``): on a tilt it accelerates at ``5/7 g sin(tilt)``,
  not ``F/m``; after a wall bounce it slides until it rolls again;
* servo latency (one control period), a tilt rate limit (1 rad/s) and range (+-10 deg);
* camera noise (0.5 mm std per axis) and finite-difference velocity;
* real holes the ball falls into (box rims and walls), walls with rounded ends.

The board is static in the world and the tilt is simulated by rotating gravity in the board frame,
so the world frame *is* the board frame (x right, y up, z out of the board; top surface at
``z = 0``). The fictitious forces of a rotating board (centripetal, Euler, Coriolis; the thesis
mentions them for "an even higher fidelity simulator") are ignored.

Geometry (``docs/pybullet_plant.md`` has the measurements behind every choice): the board top is
one static ``GEOM_PLANE``; while the ball centre is over a hole the ball-plane collision is off,
and the ball meets the hole's rim and wall, a ring of box primitives
(:func:`stack.maze.board_rims.hole_ring_boxes`). Walls are vertical stadium prisms (a box and two
vertical cylinders), the board edges four boxes. Every static body is a separate sleeping
``btRigidBody`` with zero collision margin.
"""

from __future__ import annotations

import collections
import math
import weakref
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from stack._pybullet import pybullet as p
from stack.errors import InvalidInputError, PlantError
from stack.maze.board_rims import hole_ring_boxes
from stack.maze.geometry import MazeGeometry
from stack.maze.layout import Maze
from stack.maze.plant import MazeObservation, MazePlant, Outcome

__all__ = ["PyBulletPlantConfig", "PyBulletMazePlant"]

# Engine settings that are not physics parameters (measured with PyBullet 3.2.7; see the docs):
_RIGID: dict[str, Any] = {"useMaximalCoordinates": True}  # btRigidBody: split impulse, no speed cap
_CONTACT_ERP = 0.8  # share of a penetration removed per step (split impulse: position only)
_CONTACT_SLOP_M = 0.0  # Bullet's 10 um default leaves the resting ball sunk in the board
_RIM_DROP_M = 1e-5  # [m] rim boxes' tops sit this far below the plane: never touched beside a hole
_MAX_BALL_SPIN_RAD_PER_S = 1.0e4  # [rad/s] no 100 rad/s (0.64 m/s) cap on the ball
_MAX_COMPOUND_CHILDREN = 16  # PyBullet keeps only the first 16 shapes of createCollisionShapeArray


@dataclass(frozen=True)
class _Part:
    """One static primitive: a box (half extents) or a vertical cylinder, yawed about z [m]."""

    shape_type: int
    position_m: tuple[float, float, float]
    half_extents_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    radius_m: float = 0.0
    height_m: float = 0.0
    yaw_rad: float = 0.0

    @staticmethod
    def box(
        position_m: tuple[float, float, float], half_extents_m: tuple[float, float, float], *, yaw_rad: float = 0.0
    ) -> "_Part":
        return _Part(p.GEOM_BOX, tuple(map(float, position_m)), tuple(map(float, half_extents_m)), yaw_rad=float(yaw_rad))

    @staticmethod
    def cylinder(position_m: tuple[float, float, float], radius_m: float, height_m: float) -> "_Part":
        return _Part(p.GEOM_CYLINDER, tuple(map(float, position_m)), radius_m=float(radius_m), height_m=float(height_m))


@dataclass(frozen=True, kw_only=True)
class PyBulletPlantConfig:
    """Settings of :class:`PyBulletMazePlant`. Defaults are fixed on purpose (the plant is the
    "real" maze; do not tune them to shrink the model gap). Units are in the field names.

    Timing and actuation (thesis §1.2.1 hardware):
        control_period_s: one :meth:`PyBulletMazePlant.apply`; 1/30 s, the camera frame rate.
        physics_time_step_s: PyBullet step; 1/240 s (1/60 s let the marble sink 4 mm into the
            board). ``control_period_s`` must be an integer multiple of it.
        servo_latency_periods: the tilt commanded at apply ``k`` becomes the servo target at
            period ``k + servo_latency_periods``; 1 (hobby servo + camera pipeline delay).
        tilt_rate_limit_rad_per_s: maximum tilt speed per axis; 1 rad/s (servo slew).
        tilt_limit_rad: tilt range per axis, +-10 deg; larger forces are clipped.
        gravity_m_per_s2: 9.81 m/s^2, for the force -> tilt conversion and the physics.

    Sensing and noise:
        position_noise_std_m: Gaussian noise on the observed position, per axis; 0.5 mm.
        force_noise_scale: the analytic model's optional action noise (thesis §1.2.1: Gaussian,
            scaled by the marble's speed, added to the force): std ``force_noise_scale * |v|``
            [N] per axis, ``|v|`` the true speed at the start of the period; 0 (off).
        seed: seeds both noise streams (camera, force) via ``np.random.SeedSequence(seed)``;
            ``None`` = OS entropy.

    Geometry:
        wall_height_m: 15 mm, well above the ball centre (6.4 mm); a 0.8 m/s hit lifts the
            centre by ~2 mm (wall friction), far below the top.
        board_thickness_m: 10 mm, the depth of the holes.
        edge_wall_thickness_m: 10 mm, the four implicit board-edge walls (outside the board).
        hole_circle_segments: rim boxes per hole (a regular polygon inscribed in the hole
            circle); 48: the flat of a 7.5 mm hole is 16 um inside the circle.
        hole_rim_width_m: radial width of the rim boxes; 2 mm.
        hole_fall_depth_m: ``hole`` once the ball centre is this far below the board top;
            ``None`` = one ball radius.

    Contact (Bullet multiplies the two bodies' coefficients; the ball carries friction 1 and
    restitution 1, so these are the pair values):
        board_friction: ball-board Coulomb coefficient; 0.4 (glass/steel marble on wood or MDF).
            Rolling without slip needs only ``2/7 tan(10 deg) = 0.05``.
        wall_friction: ball-wall Coulomb coefficient; 0.2.
        rolling_friction_m: rolling resistance arm ``b`` [m]; 1e-5 m, i.e. a rolling-resistance
            coefficient ``b/r = 0.0016``: a coasting ball decelerates at ``5/7 g b/r``
            = 0.011 m/s^2; tilts below ``atan(b/r)`` = 0.09 deg barely move it. Applied by the
            plant as an isotropic torque (Bullet's own rolling friction is anisotropic).
        spinning_friction_m: torsional friction arm [m] about the contact normal; 1e-5 m.
        wall_restitution: 0.7, the analytic model's coefficient (thesis §1.2.1).
        board_restitution: 0, the marble does not bounce on the board.
        restitution_velocity_threshold_m_per_s: normal speeds below this do not bounce; 0.02 m/s
            (Bullet's default 0.2 m/s would kill most marble bounces; 0.02 m/s stays above the
            7 mm/s a ball pressed into a wall at 10 deg gains per physics step).
        solver_iterations: Bullet sequential-impulse iterations; 50 (PyBullet's default).
        gui: open the PyBullet GUI instead of ``DIRECT``.
    """

    seed: int | None = 0
    gui: bool = False
    control_period_s: float = 1.0 / 30.0
    physics_time_step_s: float = 1.0 / 240.0
    servo_latency_periods: int = 1
    tilt_rate_limit_rad_per_s: float = 1.0
    tilt_limit_rad: float = math.radians(10.0)
    gravity_m_per_s2: float = 9.81
    position_noise_std_m: float = 0.0005
    force_noise_scale: float = 0.0
    wall_height_m: float = 0.015
    board_thickness_m: float = 0.010
    edge_wall_thickness_m: float = 0.010
    hole_circle_segments: int = 48
    hole_rim_width_m: float = 0.002
    hole_fall_depth_m: float | None = None
    board_friction: float = 0.4
    wall_friction: float = 0.2
    rolling_friction_m: float = 1e-5
    spinning_friction_m: float = 1e-5
    wall_restitution: float = 0.7
    board_restitution: float = 0.0
    restitution_velocity_threshold_m_per_s: float = 0.02
    solver_iterations: int = 50

    def __post_init__(self) -> None:
        def bad(name: str, reason: str) -> InvalidInputError:
            return InvalidInputError(f"config.{name}", reason, getattr(self, name))

        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in ("seed", "gui", "hole_fall_depth_m"):
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise bad(f.name, "must be a finite number")
        if self.seed is not None and (isinstance(self.seed, bool) or not isinstance(self.seed, int)):
            raise bad("seed", "must be an integer or None")
        if not isinstance(self.gui, bool):
            raise bad("gui", "must be True or False")
        for name in (
            "control_period_s",
            "physics_time_step_s",
            "tilt_rate_limit_rad_per_s",
            "gravity_m_per_s2",
            "wall_height_m",
            "board_thickness_m",
            "edge_wall_thickness_m",
            "hole_rim_width_m",
        ):
            if not getattr(self, name) > 0.0:
                raise bad(name, "must be positive")
        for name in (
            "position_noise_std_m",
            "force_noise_scale",
            "board_friction",
            "wall_friction",
            "rolling_friction_m",
            "spinning_friction_m",
            "wall_restitution",
            "board_restitution",
            "restitution_velocity_threshold_m_per_s",
        ):
            if not getattr(self, name) >= 0.0:
                raise bad(name, "must be >= 0")
        if not 0.0 < self.tilt_limit_rad <= math.pi / 4:
            raise bad("tilt_limit_rad", "must be in (0, pi/4]")
        for name in ("servo_latency_periods", "hole_circle_segments", "solver_iterations"):
            if not isinstance(getattr(self, name), int):
                raise bad(name, "must be an integer")
        if self.servo_latency_periods < 0:
            raise bad("servo_latency_periods", "must be >= 0")
        if self.hole_circle_segments < 8:
            raise bad("hole_circle_segments", "must be >= 8")
        if self.solver_iterations < 1:
            raise bad("solver_iterations", "must be >= 1")
        ratio = self.control_period_s / self.physics_time_step_s
        if round(ratio) < 1 or abs(ratio - round(ratio)) > 1e-6 * ratio:
            raise bad("control_period_s", "must be an integer multiple of physics_time_step_s")
        if self.hole_fall_depth_m is not None:
            v = self.hole_fall_depth_m
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise bad("hole_fall_depth_m", "must be a positive number or None")

    @property
    def substeps_per_period(self) -> int:
        """Physics steps per control period (8 at the defaults)."""
        return int(round(self.control_period_s / self.physics_time_step_s))


def _disconnect(client_id: int) -> None:
    try:
        if p.isConnected(physicsClientId=client_id):
            p.disconnect(physicsClientId=client_id)
    except p.error:  # pragma: no cover - already gone
        pass


class PyBulletMazePlant(MazePlant):
    """A marble maze simulated in PyBullet (thesis §1.2.1's physical maze, stand-in).

    Args:
        maze: the layout (ball radius and mass from ``maze.ball``).
        config: :class:`PyBulletPlantConfig`; defaults when ``None``.

    The constructor places the ball at the maze start (an implicit :meth:`reset`, drawing the
    first camera frames from the ``config.seed`` stream); call ``reset(seed=...)`` to start a
    reproducible episode. Each plant owns a private PyBullet client (``physicsClientId`` is
    passed to every call), so several plants can live in one process.
    """

    def __init__(self, maze: Maze, config: PyBulletPlantConfig | None = None) -> None:
        self.maze = maze
        self.config = config if config is not None else PyBulletPlantConfig()
        cfg = self.config
        self.control_period_s = float(cfg.control_period_s)
        self._dt_s = float(cfg.physics_time_step_s)
        self._substeps = cfg.substeps_per_period
        self._geometry = MazeGeometry(maze)
        self._radius_m = float(maze.ball.radius_m)
        self._mass_kg = float(maze.ball.mass_kg)
        self._g = float(cfg.gravity_m_per_s2)
        self._fall_depth_m = float(cfg.hole_fall_depth_m) if cfg.hole_fall_depth_m is not None else self._radius_m
        self._goal = maze.goal_array
        self._holes = maze.holes_array
        self._hole_cells = self._hole_grid()
        self._small_holes = self._small_hole_table()
        self._normal_weight_n = self._mass_kg * self._g
        self._seed_noise(cfg.seed)

        self._client = p.connect(p.GUI if cfg.gui else p.DIRECT)
        if self._client < 0:
            raise PlantError("PyBullet could not connect" + (" (the GUI needs a display)" if cfg.gui else ""))
        self._finalizer = weakref.finalize(self, _disconnect, self._client)
        self._closed = False
        try:
            self._setup_engine()
            self._plane_id = self._build_plane()
            self._rim_ids = self._build_rims()
            self._board_id_set = frozenset([self._plane_id, *self._rim_ids])
            self._wall_ids = self._build_walls()
            self._wall_id_set = frozenset(self._wall_ids)
            self._ball_shape = p.createCollisionShape(p.GEOM_SPHERE, radius=self._radius_m, physicsClientId=self._client)
        except Exception:
            self.close()
            raise
        self._ball_id = -1
        self._plane_enabled = True
        self._tilt_rad = np.zeros(2)
        self._target_tilt_rad = np.zeros(2)
        self._servo_queue: collections.deque[np.ndarray] = collections.deque()
        self._step_count = 0
        self._touching_wall = False
        self._on_board = True
        self._status = Outcome.RUNNING
        self._observation: MazeObservation | None = None
        self._observed_position_m = np.zeros(2)
        self._observed_t_s = 0.0
        try:
            self.reset()  # the ball starts at the maze start, like ModelPlant
        except Exception:
            self.close()
            raise

    # ------------------------------------------------------------------ world
    def _setup_engine(self) -> None:
        cfg, c = self.config, self._client
        p.resetSimulation(physicsClientId=c)
        p.setPhysicsEngineParameter(
            fixedTimeStep=self._dt_s,
            numSubSteps=0,
            numSolverIterations=cfg.solver_iterations,
            deterministicOverlappingPairs=1,
            restitutionVelocityThreshold=cfg.restitution_velocity_threshold_m_per_s,
            contactERP=_CONTACT_ERP,
            contactSlop=_CONTACT_SLOP_M,
            # Split impulse for every penetration (threshold above any depth): penetrations are
            # pushed out without adding velocity, so bounces keep their restitution and a landing
            # ball does not pop up. Needs btRigidBody objects (_RIGID).
            useSplitImpulse=1,
            splitImpulsePenetrationThreshold=1.0,
            physicsClientId=c,
        )
        p.setGravity(0.0, 0.0, -self._g, physicsClientId=c)

    def _static(self, parts: list[_Part], **dynamics: Any) -> list[int]:
        """One sleeping static body per primitive, with zero collision margin.

        Separate bodies: ``createCollisionShapeArray`` keeps only 16 children, and a ball
        crossing a seam between compound children got ~1 mm kicks where separate bodies gave
        none. Zero margin: PyBullet's 1 mm default rounds box edges. Sleeping: static bodies are
        then skipped by Bullet's per-step bookkeeping (700 boxes: 42 -> 9 us per step)."""
        c = self._client
        ids: list[int] = []
        for q in parts:
            if q.shape_type == p.GEOM_BOX:
                shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=list(q.half_extents_m), physicsClientId=c)
            else:
                shape = p.createCollisionShape(p.GEOM_CYLINDER, radius=q.radius_m, height=q.height_m, physicsClientId=c)
            body = p.createMultiBody(
                0.0,
                shape,
                basePosition=list(q.position_m),
                baseOrientation=list(p.getQuaternionFromEuler([0.0, 0.0, q.yaw_rad])),
                **_RIGID,
                physicsClientId=c,
            )
            p.changeDynamics(
                body,
                -1,
                collisionMargin=0.0,
                activationState=p.ACTIVATION_STATE_SLEEP,
                physicsClientId=c,
                **dynamics,
            )
            ids.append(body)
        return ids

    def _build_plane(self) -> int:
        """The board top: one static plane at ``z = 0`` (a single exact contact everywhere)."""
        cfg, c = self.config, self._client
        shape = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=c)
        body = p.createMultiBody(0.0, shape, **_RIGID, physicsClientId=c)
        p.changeDynamics(
            body,
            -1,
            lateralFriction=cfg.board_friction,
            rollingFriction=0.0,  # applied by _apply_rolling_resistance (isotropic)
            spinningFriction=cfg.spinning_friction_m,
            restitution=cfg.board_restitution,
            activationState=p.ACTIVATION_STATE_SLEEP,
            physicsClientId=c,
        )
        return body

    def _build_rims(self) -> list[int]:
        """Hole rims and walls: the ring boxes of every hole, from the board bottom to
        ``_RIM_DROP_M`` below the top, packed per hole into static compounds of at most 16
        consecutive boxes (PyBullet keeps only 16 children; few bodies keep the step fast).
        Only penetrating contacts are solved with them (``contactProcessingThreshold = 0``), so a
        ball rolling past a hole on the plane never feels their edges."""
        cfg, c = self.config, self._client
        t = cfg.board_thickness_m
        top = -_RIM_DROP_M
        by_hole: dict[int, list] = collections.defaultdict(list)
        for b in hole_ring_boxes(self.maze, segments=cfg.hole_circle_segments, rim_width_m=cfg.hole_rim_width_m):
            by_hole[b.hole_index].append(b)
        ids: list[int] = []
        for boxes in by_hole.values():
            for start in range(0, len(boxes), _MAX_COMPOUND_CHILDREN):
                chunk = boxes[start : start + _MAX_COMPOUND_CHILDREN]
                shape = p.createCollisionShapeArray(
                    shapeTypes=[p.GEOM_BOX] * len(chunk),
                    halfExtents=[[*b.half_extents_m, 0.5 * (top + t)] for b in chunk],
                    collisionFramePositions=[[*b.center_m, 0.5 * (top - t)] for b in chunk],
                    collisionFrameOrientations=[list(p.getQuaternionFromEuler([0.0, 0.0, b.yaw_rad])) for b in chunk],
                    physicsClientId=c,
                )
                body = p.createMultiBody(0.0, shape, **_RIGID, physicsClientId=c)
                p.changeDynamics(
                    body,
                    -1,
                    lateralFriction=cfg.board_friction,
                    rollingFriction=0.0,
                    spinningFriction=cfg.spinning_friction_m,
                    restitution=cfg.board_restitution,
                    contactProcessingThreshold=0.0,
                    collisionMargin=0.0,
                    activationState=p.ACTIVATION_STATE_SLEEP,
                    physicsClientId=c,
                )
                ids.append(body)
        return ids

    def _build_walls(self) -> list[int]:
        """Walls on the board top: each listed wall a vertical stadium prism (a box plus a
        vertical cylinder at each end), and the four edge walls (boxes just outside
        ``[0, W] x [0, H]``, spanning the board thickness too). Only penetrating contacts are
        solved: Bullet's speculative contacts took up to ``gap / dt`` off a rebound (measured
        bounce ratios 0.3-0.77 for a restitution of 0.7; with them off: 0.700).

        Not a horizontal ``GEOM_CAPSULE``: its rounded profile would lie in the vertical plane,
        a log as tall as the wall is thick, which the ball (centre 6.4 mm up) rolls over.
        """
        cfg = self.config
        h, e, t = cfg.wall_height_m, cfg.edge_wall_thickness_m, cfg.board_thickness_m
        W, H = float(self.maze.width_m), float(self.maze.height_m)
        zc, hz = 0.5 * (h - t), 0.5 * (h + t)
        parts = [
            _Part.box((-0.5 * e, 0.5 * H, zc), (0.5 * e, 0.5 * H + e, hz)),
            _Part.box((W + 0.5 * e, 0.5 * H, zc), (0.5 * e, 0.5 * H + e, hz)),
            _Part.box((0.5 * W, -0.5 * e, zc), (0.5 * W + e, 0.5 * e, hz)),
            _Part.box((0.5 * W, H + 0.5 * e, zc), (0.5 * W + e, 0.5 * e, hz)),
        ]
        for wall in self.maze.walls:
            (ax, ay), (bx, by), half_t = wall.start_m, wall.end_m, wall.half_thickness_m
            length = math.hypot(bx - ax, by - ay)
            parts.append(_Part.cylinder((ax, ay, 0.5 * h), half_t, h))
            if length > 1e-9:
                parts.append(_Part.cylinder((bx, by, 0.5 * h), half_t, h))
                parts.append(
                    _Part.box(
                        (0.5 * (ax + bx), 0.5 * (ay + by), 0.5 * h),
                        (0.5 * length, half_t, 0.5 * h),
                        yaw_rad=math.atan2(by - ay, bx - ax),
                    )
                )
        return self._static(
            parts,
            lateralFriction=cfg.wall_friction,
            rollingFriction=0.0,
            spinningFriction=0.0,
            restitution=cfg.wall_restitution,
            contactProcessingThreshold=0.0,
        )

    def _new_ball(self, position_ball_in_board_m: np.ndarray) -> int:
        """A fresh ball body (fresh contact caches, so every episode is reproducible)."""
        c = self._client
        if self._ball_id >= 0:
            p.removeBody(self._ball_id, physicsClientId=c)
        ball = p.createMultiBody(
            self._mass_kg,
            self._ball_shape,
            basePosition=[float(position_ball_in_board_m[0]), float(position_ball_in_board_m[1]), self._radius_m],
            **_RIGID,
            physicsClientId=c,
        )
        p.changeDynamics(
            ball,
            -1,
            lateralFriction=1.0,
            rollingFriction=0.0,
            spinningFriction=0.0,
            restitution=1.0,
            linearDamping=0.0,
            angularDamping=0.0,
            maxJointVelocity=_MAX_BALL_SPIN_RAD_PER_S,
            physicsClientId=c,
        )
        self._plane_enabled = True
        return ball

    def _small_hole_table(self) -> np.ndarray:
        """Holes narrower than the ball, which it cannot fall through: ``(k, 4)`` rows
        ``cx, cy, radius, drop_threshold`` (half the sag of a ball resting in the hole) [m]."""
        r = self._radius_m
        rows = []
        for h in self.maze.holes:
            if h.radius_m < r:
                sag = r - math.sqrt(r * r - h.radius_m**2)
                rows.append((h.center_m[0], h.center_m[1], h.radius_m, 0.5 * sag))
        return np.asarray(rows, dtype=np.float64).reshape(-1, 4)

    # ---------------------------------------------------------- conversions
    def force_to_tilt_rad(self, action_n: np.ndarray) -> np.ndarray:
        """Commanded tilt ``(tilt_x, tilt_y)`` [rad] for force ``(fx, fy)`` [N]: per axis
        ``m g sin(tilt) = f`` (thesis §1.2.1: "converted into board tilt angles, using the known
        weight of the ball"), clipped to ``+-tilt_limit_rad``. Positive tilt_x accelerates +x."""
        action = np.asarray(action_n, dtype=np.float64).reshape(2)
        sine = np.clip(action / (self._mass_kg * self._g), -1.0, 1.0)
        lim = self.config.tilt_limit_rad
        return np.clip(np.arcsin(sine), -lim, lim)

    def tilt_to_force_n(self, tilt_rad: np.ndarray) -> np.ndarray:
        """The force ``m g sin(tilt)`` [N] per axis a tilt corresponds to."""
        return self._mass_kg * self._g * np.sin(np.asarray(tilt_rad, dtype=np.float64).reshape(2))

    def _set_gravity_for_tilt(self, tilt_x_rad: float, tilt_y_rad: float, set_gravity: Any = p.setGravity) -> None:
        """Set PyBullet's gravity for the tilt; remember the board-normal weight [N]."""
        sx, sy = math.sin(tilt_x_rad), math.sin(tilt_y_rad)
        gz = self._g * math.sqrt(max(0.0, 1.0 - sx * sx - sy * sy))
        set_gravity(self._g * sx, self._g * sy, -gz, physicsClientId=self._client)
        self._normal_weight_n = self._mass_kg * gz

    def gravity_in_board(self, tilt_rad: np.ndarray) -> np.ndarray:
        """Gravity [m/s^2] in the board frame at tilt ``(tilt_x, tilt_y)``: in-plane components
        ``g sin(tilt)`` per axis (direction-cosine convention), the rest along ``-z``."""
        s = np.sin(np.asarray(tilt_rad, dtype=np.float64).reshape(2))
        return self._g * np.array([s[0], s[1], -math.sqrt(max(0.0, 1.0 - s[0] ** 2 - s[1] ** 2))])

    # ------------------------------------------------------------ properties
    @property
    def client_id(self) -> int:
        """The private PyBullet physics client of this plant."""
        return self._client

    @property
    def ball_id(self) -> int:
        """PyBullet body id of the ball (a new body after every :meth:`reset`)."""
        return self._ball_id

    @property
    def tilt_rad(self) -> np.ndarray:
        """The board tilt ``(tilt_x, tilt_y)`` [rad] acting now (after latency and rate limit)."""
        return self._tilt_rad.copy()

    @property
    def target_tilt_rad(self) -> np.ndarray:
        """The servo target [rad] during the last period (the command of ``latency`` periods ago)."""
        return self._target_tilt_rad.copy()

    @property
    def t_s(self) -> float:
        """Plant time since reset [s] (physics steps times the step)."""
        return self._step_count * self._dt_s

    # ---------------------------------------------------------------- state
    def _true_state(self) -> np.ndarray:
        c = self._client
        pos, _ = p.getBasePositionAndOrientation(self._ball_id, physicsClientId=c)
        vel, _ = p.getBaseVelocity(self._ball_id, physicsClientId=c)
        return np.array([pos[0], pos[1], vel[0], vel[1]], dtype=np.float64)

    def true_position_m(self) -> np.ndarray:
        """Ball centre ``(x, y, z)`` [m] in the board frame (``z = 0`` is the board top)."""
        pos, _ = p.getBasePositionAndOrientation(self._ball_id, physicsClientId=self._client)
        return np.asarray(pos, dtype=np.float64)

    def _hole_grid(self) -> tuple[float, dict[tuple[int, int], list[tuple[float, float, float]]]]:
        """Holes bucketed on a grid of cells as large as the largest hole diameter: each cell
        lists the holes ``(cx, cy, r^2)`` whose disc reaches into it [m, m^2]."""
        h = self._holes
        if h.shape[0] == 0:
            return 1.0, {}
        cell = float(2.0 * h[:, 2].max())
        grid: dict[tuple[int, int], list[tuple[float, float, float]]] = collections.defaultdict(list)
        for cx, cy, r in h:
            for i in range(math.floor((cx - r) / cell), math.floor((cx + r) / cell) + 1):
                for j in range(math.floor((cy - r) / cell), math.floor((cy + r) / cell) + 1):
                    grid[(i, j)].append((float(cx), float(cy), float(r * r)))
        return cell, dict(grid)

    def _over_hole(self, x: float, y: float) -> bool:
        """Whether the ball centre ``(x, y)`` [m] is over a hole (inside a hole circle)."""
        cell, grid = self._hole_cells
        for cx, cy, r2 in grid.get((math.floor(x / cell), math.floor(y / cell)), ()):
            if (x - cx) ** 2 + (y - cy) ** 2 <= r2:
                return True
        return False

    def _support_plane(self, x: float, y: float) -> None:
        """The plane carries the ball unless its centre is over a hole (then the rim boxes do)."""
        want = not self._over_hole(x, y)
        if want != self._plane_enabled:
            p.setCollisionFilterPair(self._ball_id, self._plane_id, -1, -1, int(want), physicsClientId=self._client)
            self._plane_enabled = want

    def _event(self, x: float, y: float, z: float) -> Outcome:
        """Status of the ball centre at ``(x, y, z)`` [m]: hole, goal or running."""
        if z < -self._fall_depth_m:
            return Outcome.HOLE
        drop = self._radius_m - z
        if self._small_holes.shape[0] and drop > 0.0:
            sh = self._small_holes
            inside = (sh[:, 0] - x) ** 2 + (sh[:, 1] - y) ** 2 <= sh[:, 2] ** 2
            if np.any(inside & (drop > sh[:, 3])):
                return Outcome.HOLE
        g = self._goal
        if (x - g[0]) ** 2 + (y - g[1]) ** 2 <= g[2] ** 2:
            return Outcome.GOAL
        return Outcome.RUNNING

    def _seed_noise(self, seed: int | None) -> None:
        """Independent camera and force-noise generators from one seed."""
        camera, force = np.random.SeedSequence(seed).spawn(2)
        self._camera_rng = np.random.default_rng(camera)
        self._force_rng = np.random.default_rng(force)

    def _camera(self, true_state: np.ndarray) -> np.ndarray:
        """One camera frame: the noisy observed position [m]."""
        return true_state[0:2] + self._camera_rng.normal(0.0, self.config.position_noise_std_m, size=2)

    def _make_observation(self, true_state: np.ndarray, bounces: int = 0) -> MazeObservation:
        position = self._camera(true_state)
        t_s = self.t_s
        velocity = (position - self._observed_position_m) / (t_s - self._observed_t_s)
        self._observed_position_m = position
        self._observed_t_s = t_s
        obs = MazeObservation(
            t_s=t_s,
            state=np.concatenate([position, velocity]),
            status=self._status,
            true_state=true_state,
            bounces=bounces,
        )
        self._observation = obs
        return obs

    def _check_open(self) -> None:
        if self._closed:
            raise PlantError("the PyBullet maze plant is closed")

    # -------------------------------------------------------------- MazePlant
    def reset(self, *, state: np.ndarray | None = None, seed: int | None = None) -> MazeObservation:
        """Place the ball at ``state = (x, y, dx, dy)`` [m, m/s] on the board (default: the maze
        start at rest), rolling without slip; clear the servo pipeline; tilt zero.

        The camera's previous frame is synthesised at ``(x, y) - (dx, dy) * control_period_s``
        so the first observed velocity is the usual finite difference.

        Raises:
            InvalidInputError: ``state`` is not a finite 4-vector or not a legal ball position,
                or ``seed`` is not an integer.
            PlantError: the plant is closed.
        """
        self._check_open()
        if seed is not None:
            if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
                raise InvalidInputError("seed", "must be an integer or None", seed)
        start = self._validate_state(state)
        if seed is not None:
            self._seed_noise(int(seed))
        self._ball_id = self._new_ball(start[0:2])
        r = self._radius_m
        p.resetBaseVelocity(
            self._ball_id,
            linearVelocity=[float(start[2]), float(start[3]), 0.0],
            angularVelocity=[float(-start[3] / r), float(start[2] / r), 0.0],
            physicsClientId=self._client,
        )
        self._tilt_rad = np.zeros(2)
        self._target_tilt_rad = np.zeros(2)
        self._servo_queue = collections.deque(np.zeros(2) for _ in range(self.config.servo_latency_periods))
        self._set_gravity_for_tilt(0.0, 0.0)
        self._step_count = 0
        self._touching_wall = False
        self._on_board = True
        true_state = self._true_state()
        self._status = self._event(float(true_state[0]), float(true_state[1]), r)
        previous_true = true_state.copy()
        previous_true[0:2] -= start[2:4] * self.control_period_s
        self._observed_position_m = self._camera(previous_true)
        self._observed_t_s = -self.control_period_s
        return self._make_observation(true_state)

    def _validate_state(self, state: Any) -> np.ndarray:
        if state is None:
            return self.maze.start_state
        try:
            arr = np.array(state, dtype=np.float64)
        except (TypeError, ValueError):
            raise InvalidInputError("state", "must be a 4-vector (x, y, dx, dy) of numbers", state) from None
        if arr.shape != (4,):
            raise InvalidInputError("state", f"must be a 4-vector (x, y, dx, dy), got shape {arr.shape}", state)
        if not np.all(np.isfinite(arr)):
            raise InvalidInputError("state", "must be finite", state)
        point = arr[None, 0:2]
        clearance = float(self._geometry.wall_clearance(point)[0])
        if clearance < -1e-9:  # the tolerance ModelPlant uses
            raise InvalidInputError(
                "state",
                f"is not a legal ball position: centre {(-clearance) * 1000:.2f} mm closer than one "
                "ball radius to a wall or board edge",
                state,
            )
        hole = int(self._geometry.hole_containing(point)[0])
        if hole >= 0:
            raise InvalidInputError("state", f"is not a legal ball position: inside holes[{hole}]", state)
        return arr

    def observe(self) -> MazeObservation:
        """The latest observation (no time passes).

        Raises:
            PlantError: after :meth:`close`.
        """
        self._check_open()
        assert self._observation is not None  # set by the constructor's reset()
        return self._observation

    def apply(self, action_n: np.ndarray) -> MazeObservation:
        """Command force ``(fx, fy)`` [N] and simulate one control period (or up to the physics
        step in which the ball reaches the goal or falls into a hole).

        Raises:
            InvalidInputError: ``action_n`` is not a finite 2-vector.
            PlantError: after a terminal status, or after :meth:`close`.
        """
        self._check_open()
        if self._status.terminal:
            raise PlantError(f"the episode has ended ({self._status.value}); call reset()")
        try:
            action = np.array(action_n, dtype=np.float64)
        except (TypeError, ValueError):
            raise InvalidInputError("action_n", "must be a force (fx, fy) [N] of numbers", action_n) from None
        if action.shape != (2,) or not np.all(np.isfinite(action)):
            raise InvalidInputError("action_n", "must be a finite force 2-vector (fx, fy) [N]", action_n)
        if self.config.force_noise_scale > 0.0:
            speed = float(np.hypot(*p.getBaseVelocity(self._ball_id, physicsClientId=self._client)[0][0:2]))
            action = action + self.config.force_noise_scale * speed * self._force_rng.standard_normal(2)

        command = self.force_to_tilt_rad(action)
        if self._servo_queue:
            self._servo_queue.append(command)
            self._target_tilt_rad = self._servo_queue.popleft()
        else:
            self._target_tilt_rad = command
        max_step = self.config.tilt_rate_limit_rad_per_s * self._dt_s
        c, ball = self._client, self._ball_id
        step, get_pose, set_gravity = p.stepSimulation, p.getBasePositionAndOrientation, p.setGravity
        contacts, walls, board = p.getContactPoints, self._wall_id_set, self._board_id_set
        tx, ty = float(self._tilt_rad[0]), float(self._tilt_rad[1])
        gx, gy = float(self._target_tilt_rad[0]), float(self._target_tilt_rad[1])
        pos = get_pose(ball, physicsClientId=c)[0]
        bounces = 0
        for _ in range(self._substeps):
            if tx != gx or ty != gy:  # the servo moves toward its target at the rate limit
                tx += min(max(gx - tx, -max_step), max_step)
                ty += min(max(gy - ty, -max_step), max_step)
                self._set_gravity_for_tilt(tx, ty, set_gravity)
            self._support_plane(pos[0], pos[1])
            if self._on_board:
                self._apply_rolling_resistance()
            step(physicsClientId=c)
            self._step_count += 1
            touching_wall = on_board = False
            for cp in contacts(bodyA=ball, physicsClientId=c):
                if cp[2] in walls:
                    touching_wall = True
                elif cp[2] in board:
                    on_board = True
            if touching_wall and not self._touching_wall:
                bounces += 1
            self._touching_wall, self._on_board = touching_wall, on_board
            pos = get_pose(ball, physicsClientId=c)[0]
            status = self._event(pos[0], pos[1], pos[2])
            if status is not Outcome.RUNNING:
                self._status = status
                break
        self._tilt_rad = np.array([tx, ty])
        return self._make_observation(self._true_state(), bounces)

    def _apply_rolling_resistance(self) -> None:
        """Isotropic rolling resistance for the next physics step: a torque of at most ``b N``
        (``b = rolling_friction_m``, ``N`` the board-normal weight) about the rolling axis
        ``z x v``, opposing the ball's horizontal velocity ``v`` and capped at what would stop a
        rolling ball within the step. A coasting ball decelerates at ``5/7 g b / r``.

        Bullet's own rolling friction clamps two fixed axes separately: a ball rolling at 10 deg
        to the x axis turned by 1.6 mm over 0.18 m. Below the threshold tilt ``tan = b / r`` the
        ball creeps at ``5/7 g sin(tilt) dt`` (< 0.05 mm/s) instead of holding still."""
        b = self.config.rolling_friction_m
        if b <= 0.0:
            return
        c = self._client
        velocity = p.getBaseVelocity(self._ball_id, physicsClientId=c)[0]
        speed = math.hypot(velocity[0], velocity[1])
        if speed <= 0.0:
            return
        stop_nm = 1.4 * self._mass_kg * self._radius_m * speed / self._dt_s  # (7/5) m r dv / dt
        torque = min(b * self._normal_weight_n, stop_nm) / speed
        # the rolling axis is z x v = (-vy, vx); the resistance torque points the other way
        p.applyExternalTorque(
            self._ball_id,
            -1,
            [torque * velocity[1], -torque * velocity[0], 0.0],
            p.WORLD_FRAME,
            physicsClientId=c,
        )

    def close(self) -> None:
        """Disconnect the private PyBullet client (idempotent)."""
        if not getattr(self, "_closed", True):
            self._closed = True
            self._finalizer()
