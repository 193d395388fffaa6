"""Executing one step on a backend (thesis §3.4.1, appendices A–E): the step trajectory of
appendix A tracked at 100 Hz, the body controller (B/C), the global flight-foot controller (D),
the virtual bumpers and reachability forces (E), and the flight phase's slow-down.

The executor talks only to :class:`~stack.dog.backend.QuadrupedBackend` (plain arrays): it works
on PyBullet, the fake backend and a real robot alike.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from stack.dog.backend import JointCommand, QuadrupedBackend, QuadrupedState
from stack.dog.kinematics import foot_positions_in_world, stance_ik
from stack.dog.model import PARAMETERS, BodyPose, DogParameters
from stack.errors import InvalidInputError
from stack.terrain.heightmap import Heightmap
from stack.walk.body_controller import make_body_controller
from stack.walk.body_guard import BodyGuardConfig, MeasuredBodyGuard
from stack.walk.body_targets import BodyTargetConfig
from stack.walk.bumpers import BumperConfig
from stack.walk.flight_controller import FlightFootController
from stack.walk.footholds import FootholdConfig, resting_heights
from stack.walk.stance import support_legs, triangle_margin
from stack.walk.falls import FallDetail
from stack.walk.step_trajectory import DEFAULT_LIFT_HEIGHT_M, StepTimingConfig, StepTrajectory, plan_step

__all__ = [
    "ExecutorConfig",
    "StepOutcome",
    "StepExecutor",
    "measured_stance",
    "OUTCOME_DONE",
    "OUTCOME_UNREACHABLE",
    "OUTCOME_FALL",
    "OUTCOME_TIMEOUT",
    "OUTCOME_NO_TOUCHDOWN",
    "OUTCOME_TIPPING",
]

#: Body origin above the terrain while walking [m]: the footstep planner's nominal body height
#: above the foot-sphere centres (reachability is planned there) plus the foot radius.
WALKING_BODY_HEIGHT_M = FootholdConfig().nominal_body_height_m + PARAMETERS.foot_radius_m

OUTCOME_DONE = "done"
OUTCOME_UNREACHABLE = "unreachable"
OUTCOME_FALL = "fall"
OUTCOME_TIMEOUT = "timeout"
OUTCOME_NO_TOUCHDOWN = "no_touchdown"
OUTCOME_TIPPING = "tipping"


def measured_stance(state: QuadrupedState, params: DogParameters = PARAMETERS) -> np.ndarray:
    """``(4, 3)`` foot-sphere centres in the world [m] from a measured state (body pose from motion
    capture, joint angles from the encoders): what the robot believes its stance is."""
    return foot_positions_in_world(state.body, state.joint_angles_rad, params)


@dataclass(frozen=True, kw_only=True)
class ExecutorConfig:
    """How a step is executed (``docs/walking.md``).

    Attributes:
        body_controller: ``"II"`` (appendix C, default), ``"I"`` (appendix B) or ``"none"``.
        body_controller_gain: the body controller's gain per 10 ms tick; 0.02 (~0.5 s time constant).
        flight_controller: use the global flight-foot controller (appendix D); True.
        flight_controller_gain: its integral gain per tick; 0.05.
        bumpers: use the virtual bumpers and reachability forces (appendix E); True.
        bumper_config: their settings (``docs/walk_controllers.md``); walking caps the body
            target's rotation at 0.05 rad (3 deg) instead of the bumpers' 0.35: reach forces of a
            hind foot near the end of its reach turned the body 7-10 deg nose-down, which lowered
            the flight foot onto the next rock and the box onto the rocks (truncated rocks without
            disturbances: 7 -> 10 of 20 crossings reached).
        touchdown_extra_s: after the planned flight, keep pressing the flight foot down (1 mm per
            tick, at most this long) until it reports contact [s]; 0.3. A foot that still has no
            contact ends the step as ``"no_touchdown"`` (the crossing replans: the next step
            would lift a foot with only two others on the ground).
        touchdown_push_m: how far below its target the flight foot may be commanded then [m]; 0.03.
        max_step_time_s: a step that takes longer (the slow-down) is ended [s]; 6.
        liftoff_com_margin_m: appendix A.3: "after reaching [B1'] we switch to the flight phase":
            the flight foot is lifted only once the *measured* whole-body centre of mass (body
            pose from motion capture, joint angles, the legs' masses: a third of the robot) is
            inside the measured support triangle by this x-y margin [m]; 0.01. ``None``: the
            phases follow the clock alone. While the robot waits the body target leans from B1'
            towards B1 (deeper inside the triangle) at the body speed; the lean fades out over
            the flight phase so the body still ends at B2'.
        liftoff_wait_s: the longest wait for that margin [s]; 0.5. After it the flight phase
            starts anyway (``StepOutcome.liftoff_timeout``).
        rebase_integrators: each step re-anchors the foot targets at the measured stance; the body
            controller's integrators, which absorbed the last step's slips, are shifted by the
            change of the body-relative targets so that the command stays continuous; True.
            Without it a support foot that had slid 3 cm off a rock was commanded 3 cm further
            at the next step (0.7 rad knee jump) and pushed the robot over.
        body_targets: appendix A's body targets (``docs/step_execution.md``), with the body
            ``WALKING_BODY_HEIGHT_M`` = 0.1457 m above the terrain: the footstep planner's nominal
            0.1354 m above the foot centres (reachability is planned at that height).
        lift_height_m: the flight foot's clearance over the convex hull of the terrain between
            lift-off and touch-down (appendix A.2's "fixed height") [m]; 0.03.
        stance_feedforward: *our addition*: send the static joint torques that hold the robot
            against gravity on its support feet (``DogKinematics.stance_forces_and_torques`` at the
            measured state) as the PD servos' feedforward, the flight leg unloaded over the
            four-foot phase and a landed foot reloaded over ``load_transfer_s``
            (``docs/walk_controllers.md``); True. At the published gains a leg is ~330 N/m at the
            foot (2-3 cm sag under its load) and the weight's distribution over four feet was left
            to position errors. Without disturbances, 20 starts per rocks terrain: truncated rocks
            9 -> 13 of 20 reached, modular rocks 2 -> 6 (-> 17 and 9 with the planner's contact
            slope limit, ``FootholdConfig.contact_slope_limit_rad``).
        load_transfer_s: how long a foot that has just landed takes to get its full share of the
            load back [s]; 0.2.
        body_guard: *our addition* to appendix E: the body's bumper spheres, grown by 3 cm, queried
            at the *measured* pose every tick lift and turn the body target while the measured box
            comes near a rock (:class:`~stack.walk.body_guard.MeasuredBodyGuard`); ``None``: off.
            Modular rocks, 10 starts x seeds 0-19: 70 -> 101 of 200 reached (``docs/walking.md``).
        desired_joint_rates: *our addition*: send the servos the commanded joint rates with the
            angles (``JointCommand.joint_rates_rad_s``: the commanded angles' difference over the
            last tick, within the velocity limit), so that their damping acts on the rate error;
            True. With 0 (False) the published 0.32 N m s/rad brakes every joint motion, the
            support legs' too while the body moves over them (tangential forces at the feet,
            flight-foot lag). Modular rocks with the body guard, 10 starts x seeds 10-19: 51 -> 67
            of 100 reached (``docs/walking.md``).
        tipping_margin_m: *our addition*: in the flight phase, once the measured whole-body
            centre of mass is this far *outside* the support triangle [m] the robot is tipping:
            the flight foot is put straight down where it is (at the foot speed, the body target
            stops), the step ends as ``"tipping"`` and the crossing replans from the four feet;
            0.005. ``None``: off. Rocks crossings, 20 starts without disturbances: truncated 17 ->
            18, modular 9 -> 14 of 20 reached; 15 with the disturbances: 5 -> 9 and 3 -> 9 of 15
            (margins 0 and 1 cm: 9 / 10 and 5 / 5 of 15).
        timing: appendix A's timing; walking defaults 0.15 m/s body, 0.5 m/s foot (the faster
            0.3 / 1.0 fell on flat ground: feet land 1-3 cm off, ``docs/walking.md``).
    """

    body_controller: str = "II"
    body_controller_gain: float = 0.02
    flight_controller: bool = True
    flight_controller_gain: float = 0.05
    bumpers: bool = True
    bumper_config: BumperConfig = field(default_factory=lambda: BumperConfig(max_rotation_rad=0.05))
    touchdown_extra_s: float = 0.3
    touchdown_push_m: float = 0.03
    max_step_time_s: float = 6.0
    liftoff_com_margin_m: float | None = 0.01
    liftoff_wait_s: float = 0.5
    rebase_integrators: bool = True
    body_targets: BodyTargetConfig = field(default_factory=lambda: BodyTargetConfig(nominal_body_height_m=WALKING_BODY_HEIGHT_M))
    timing: StepTimingConfig = field(default_factory=lambda: StepTimingConfig(max_body_speed_m_s=0.15, max_foot_speed_m_s=0.5))
    lift_height_m: float = DEFAULT_LIFT_HEIGHT_M
    stance_feedforward: bool = True
    load_transfer_s: float = 0.2
    body_guard: BodyGuardConfig | None = field(default_factory=BodyGuardConfig)
    tipping_margin_m: float | None = 0.005
    desired_joint_rates: bool = True

    def __post_init__(self) -> None:
        for name in ("flight_controller", "bumpers", "rebase_integrators", "stance_feedforward", "desired_joint_rates"):
            if not isinstance(getattr(self, name), bool):
                raise InvalidInputError(name, "must be True or False", getattr(self, name))
        if self.body_guard is not None and not isinstance(self.body_guard, BodyGuardConfig):
            raise InvalidInputError("body_guard", "must be a BodyGuardConfig or None", type(self.body_guard).__name__)
        if self.body_controller not in ("none", "I", "II"):
            raise InvalidInputError("body_controller", "must be 'none', 'I' or 'II'", self.body_controller)
        for name in ("body_controller_gain", "flight_controller_gain"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0.0 <= v <= 1.0:
                raise InvalidInputError(name, "must be a number in [0, 1]", v)
        m = self.liftoff_com_margin_m
        if m is not None and (isinstance(m, bool) or not isinstance(m, (int, float)) or not math.isfinite(m)):
            raise InvalidInputError("liftoff_com_margin_m", "must be a finite number [m] or None", m)
        t = self.tipping_margin_m
        if t is not None and (isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t) or t < 0):
            raise InvalidInputError("tipping_margin_m", "must be a finite number >= 0 [m] or None", t)
        for name in ("touchdown_extra_s", "touchdown_push_m", "max_step_time_s", "liftoff_wait_s", "lift_height_m", "load_transfer_s"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise InvalidInputError(name, "must be a finite number >= 0", v)


@dataclass
class StepOutcome:
    """What happened to one step.

    Attributes:
        outcome: ``"done"``, ``"unreachable"`` (a foothold could not be reached from the body
            target: the step was ended, the foot put down), ``"fall"``, ``"timeout"``.
        start_time_s / end_time_s: backend time at the step's start and end [s].
        trajectory: the step trajectory that was executed (appendix A).
        landed_in_world: where the flight foot ended [m] (measured).
        slowdown_ticks: ticks at which the flight phase ran slower than planned.
        liftoff_wait_ticks: ticks the flight phase waited for the centre of mass to enter the
            support triangle (``ExecutorConfig.liftoff_com_margin_m``).
        liftoff_timeout: the wait ran out and the foot was lifted anyway.
        liftoff_com_margin_m: the measured centre of mass's margin in the support triangle when
            the flight phase started [m] (nan: the step never reached its flight phase).
        final_body: the last desired body pose (the next step starts its spline there).
        fall_detail: the robot at the tick it fell (:class:`stack.walk.falls.FallDetail`; ``None``
            unless the outcome is ``"fall"``).
    """

    outcome: str
    start_time_s: float
    end_time_s: float
    trajectory: StepTrajectory
    landed_in_world: np.ndarray
    slowdown_ticks: int
    final_body: BodyPose
    state: QuadrupedState
    liftoff_wait_ticks: int = 0
    liftoff_timeout: bool = False
    liftoff_com_margin_m: float = math.nan
    fall_detail: FallDetail | None = None


class StepExecutor:
    """Runs steps on a backend. One executor per crossing (the controllers' integrators persist
    across steps, the flight-foot integrator is reset per step)."""

    def __init__(self, backend: QuadrupedBackend, heightmap: Heightmap | None, *,
                 config: ExecutorConfig = ExecutorConfig(), recorder: Any = None) -> None:
        self.backend = backend
        self.heightmap = heightmap
        self.config = config
        self.params = backend.params
        self.recorder = recorder
        self.body_controller = make_body_controller(config.body_controller, gain=config.body_controller_gain)
        self.flight_controller = FlightFootController(gain=config.flight_controller_gain) if config.flight_controller else None
        self.bumpers = None
        if config.bumpers and heightmap is not None:
            from stack.walk.bumpers import VirtualBumpers

            self.bumpers = VirtualBumpers(heightmap, config.bumper_config)
        self._last_q = None
        self.desired_body: BodyPose | None = None
        self._end_velocity: np.ndarray | None = None
        self.control_time_s = 0.0  # wall-clock time spent in the controllers (not the backend)
        self._kinematics: Any = None  # Pinocchio model for the whole-body centre of mass (lazy)
        self._last_feet_in_body: np.ndarray | None = None  # last tick's body-relative foot targets
        self._rebase = False
        self._load_shares = np.ones(4)  # each foot's share of the load in the feedforward [0, 1]
        self._q_prev: np.ndarray | None = None  # last tick's commanded joint angles (desired rates)
        self.body_guard = None
        if config.body_guard is not None and heightmap is not None:
            self.body_guard = MeasuredBodyGuard(heightmap, config.body_guard, params=self.params)

    def _kin(self) -> Any:
        if self._kinematics is None:
            from stack.dog.kinematics import DogKinematics

            self._kinematics = DogKinematics(params=self.params)
        return self._kinematics

    def _feedforward(self, state: QuadrupedState, leg: int, in_flight: bool, unload_fraction: float) -> np.ndarray:
        """Static joint torques [N m] for the measured configuration: gravity held by the support
        feet, the flight foot unloaded over the shift phase (``unload_fraction`` 0 -> 1), a landed
        foot reloaded over ``load_transfer_s``."""
        dt = self.backend.command_period_s
        target = np.ones(4)
        target[leg] = 0.0 if in_flight else max(0.0, 1.0 - unload_fraction)
        rise = 1.0 if self.config.load_transfer_s <= 0.0 else dt / self.config.load_transfer_s
        self._load_shares = np.minimum(target, self._load_shares + rise)
        _, tau = self._kin().stance_forces_and_torques(state.body, state.joint_angles_rad, self._load_shares)
        return tau

    def _resting_height(self, xy: np.ndarray) -> float:
        """Foot-centre height [m] of a foot resting on the terrain at ``xy`` (flat ground at 0
        without a heightmap)."""
        if self.heightmap is None:
            return float(self.params.foot_radius_m)
        z = float(resting_heights(self.heightmap, np.asarray(xy, dtype=np.float64)[None, :2], self.params.foot_radius_m)[0])
        return z if math.isfinite(z) else float(self.params.foot_radius_m)

    def com_margin_m(self, state: QuadrupedState, leg: int, feet_in_world: np.ndarray | None = None) -> float:
        """x-y margin [m] of the measured whole-body centre of mass inside the triangle of the
        measured support feet (all but ``leg``; ``feet_in_world``: the measured stance if already
        at hand); negative outside."""
        com = self._kin().center_of_mass_in_world(state.body, state.joint_angles_rad)
        feet = measured_stance(state, self.params) if feet_in_world is None else feet_in_world
        return float(triangle_margin(com[:2], feet[list(support_legs(leg)), :2]))

    def _fall_detail(self, state: QuadrupedState, leg: int, in_flight: bool, fraction: float,
                     body_cmd: BodyPose) -> FallDetail:
        """The measured state at the fall against the tick's command (``docs/walking.md``)."""
        contact = getattr(self.backend, "fall_contact_in_body_m", None)
        return FallDetail.at_fall(
            reason=state.fall_reason, flight_leg=leg, in_flight=in_flight, flight_fraction=fraction,
            com_in_world=self._kin().center_of_mass_in_world(state.body, state.joint_angles_rad),
            feet_in_world=measured_stance(state, self.params), measured_position_in_world=state.body.position_in_world,
            measured_rotation_to_world=state.body.rotation, commanded_position_in_world=body_cmd.position_in_world,
            commanded_rotation_to_world=body_cmd.rotation, contact_in_body_m=contact)

    # ------------------------------------------------------------------ one step
    def plan(self, stance: np.ndarray, leg: int, target: np.ndarray, *,
             next_target: np.ndarray | None = None) -> StepTrajectory:
        """The appendix A trajectory the next :meth:`execute` would run from ``stance``: its
        spline starts at the last desired body pose (with its velocity), or at the measured pose
        after :meth:`hold`."""
        body_start = self.desired_body if self.desired_body is not None else self.backend.state().body
        v0 = self._end_velocity if self.desired_body is not None else None
        return plan_step(self.heightmap, stance, leg, target, body_start=body_start, next_target=next_target,
                         body_config=self.config.body_targets, timing=self.config.timing,
                         body_start_velocity_m_s=v0, lift_height_m=self.config.lift_height_m, params=self.params)

    def reachable(self, trajectory: StepTrajectory, samples: int = 24) -> bool:
        """The safety monitor's "still reachable" test on ``trajectory`` (the IK of appendix A.1
        at ``samples`` times): the three support legs reach their footholds throughout, the
        flight leg reaches its path over the last 30 % of the flight and its foothold. (While it
        lifts off, a flight leg that trails out of reach just follows its closest reachable point.)"""
        times = np.linspace(0.0, trajectory.duration_s, samples)
        _, ok = trajectory.joint_angles_at(times)
        leg = int(trajectory.leg)
        support = np.ones(4, dtype=bool)
        support[leg] = False
        late = np.asarray(trajectory.flight_fraction(times)) >= 0.7
        return bool(np.all(ok[:, support]) and np.all(ok[late, leg]))

    def execute(self, stance: np.ndarray, leg: int, target: np.ndarray, *,
                next_target: np.ndarray | None = None, slow_factor: float = 1.0,
                trajectory: StepTrajectory | None = None) -> StepOutcome:
        """Execute a step of ``leg`` to ``target`` from the measured ``stance``.

        ``slow_factor`` ≥ 1 stretches the step's clock (the step library's slow-down of a
        repeated step, thesis §3.4.2).
        """
        import time

        backend = self.backend
        state = backend.state()
        traj = trajectory if trajectory is not None else self.plan(stance, leg, target, next_target=next_target)
        self._rebase = self.config.rebase_integrators
        dt = backend.command_period_s
        rate_scale = 1.0 / max(1.0, float(slow_factor))
        t0 = state.time_s
        tau = 0.0
        slow_ticks = 0
        outcome = OUTCOME_DONE
        if self.flight_controller is not None:
            self.flight_controller.reset()
        extra_ticks = 0
        wait_ticks = 0
        press = np.zeros(4)  # [m] how far each support foot is pressed below its foothold
        pressing = False  # press.any()
        max_extra = int(round(self.config.touchdown_extra_s / dt))
        gate_margin = self.config.liftoff_com_margin_m
        max_gate = int(round(self.config.liftoff_wait_s / dt))
        gate_ticks = 0
        gate_timeout = False
        liftoff_margin = math.nan
        lean = np.zeros(3)  # [m] body-target shift from B1' towards B1 while waiting to lift off
        leaning = False  # lean.any()
        targets = traj.body_targets
        lean_full = np.asarray(targets.b1.position_in_world, dtype=np.float64) - np.asarray(targets.b1_prime.position_in_world, dtype=np.float64)
        lean_full[2] = 0.0
        lean_step = self.config.timing.max_body_speed_m_s * dt
        limit_s = self.config.max_step_time_s + traj.duration_s / rate_scale + self.config.liftoff_wait_s
        tipping = self.config.tipping_margin_m
        drop: np.ndarray | None = None  # [m] where the flight foot is put down once the robot tips
        drop_ticks = 0
        fall_detail: FallDetail | None = None
        while True:
            c0 = time.perf_counter()
            tt = min(tau, traj.duration_s)
            cmd = traj.command_at(tt, solve_ik=False)
            in_flight = bool(cmd.in_flight) or drop is not None
            feet_des = cmd.feet_in_world
            if drop is not None:
                # tipping: the flight foot goes straight down at the foot speed, the body waits
                feet_des = feet_des.copy()
                feet_des[leg] = drop
            if tau >= traj.duration_s and extra_ticks > 0:
                feet_des = feet_des.copy()
                feet_des[leg, 2] -= min(self.config.touchdown_push_m, 0.001 * extra_ticks)
            if pressing:
                feet_des = feet_des.copy()
                feet_des[:, 2] -= press
            body_position = cmd.body_position_in_world
            if leaning:
                # the lean fades out over the flight and stays out once the planned flight is over
                # (while the foot is pressed down for its contact): it is not in the trajectory the
                # next step starts from
                if tau >= traj.duration_s:
                    fade = 0.0
                else:
                    fade = 1.0 - float(traj.flight_fraction(tt)) if in_flight else 1.0
                body_position = body_position + fade * lean
            body_des = BodyPose._exact(body_position, cmd.body_quaternion_xyzw)
            fraction = 1.0 if drop is not None else (traj.flight_fraction(tt) if in_flight else 0.0)
            q, body_cmd, flight_world, flight_body_cmd = self._command(body_des, feet_des, leg, in_flight, fraction)
            feedforward = rates = None
            if self.config.stance_feedforward:
                unload = min(1.0, tt / traj.stance_duration_s) if traj.stance_duration_s > 0 else 1.0
                feedforward = self._feedforward(state, leg, in_flight, unload)
            if self.config.desired_joint_rates:
                # the servos' damping on the rate error: the commanded angles' rate over the tick
                if self._q_prev is not None:
                    limit = self.params.velocity_limit_rad_s
                    rates = np.clip((q - self._q_prev) / dt, -limit, limit)
                self._q_prev = q.copy()
            command = JointCommand(joint_angles_rad=q, joint_rates_rad_s=rates, feedforward_torques_nm=feedforward)
            self.control_time_s += time.perf_counter() - c0
            state = backend.step(command)
            c0 = time.perf_counter()
            self._update_controllers(body_cmd, state, leg, in_flight, flight_world, flight_body_cmd)
            if self.recorder is not None:
                self.recorder.record_tick(state=state, commanded_joint_angles_rad=q)
            if state.fallen:
                outcome = OUTCOME_FALL
                fall_detail = self._fall_detail(state, leg, in_flight, fraction, body_cmd)
                self.control_time_s += time.perf_counter() - c0
                break
            rate = 1.0
            contacts = state.foot_contacts
            if contacts is not None:
                # a support foot without contact is pressed down (1 mm per tick, at most
                # touchdown_push_m); the flight foot is not lifted until all three support feet
                # are down (at most touchdown_extra_s of waiting)
                touching = contacts.tolist()
                missing = [i != leg and not touching[i] for i in range(4)]
                any_missing = any(missing)
                if any_missing:
                    press = np.where(missing, np.minimum(press + 0.001, self.config.touchdown_push_m), press)
                    pressing = bool(press.any())
                if (not in_flight and any_missing and tau + dt * rate_scale >= traj.stance_duration_s
                        and wait_ticks < max_extra):
                    rate = 0.0
                    wait_ticks += 1
            if not in_flight and rate > 0.0 and tau + dt * rate_scale >= traj.stance_duration_s:
                # appendix A.3: lift the flight foot only once the body has entered the support
                # triangle by the margin (measured centre of mass); meanwhile lean towards B1
                if gate_margin is not None and not gate_timeout:
                    liftoff_margin = self.com_margin_m(state, leg)
                    if liftoff_margin < gate_margin:
                        if gate_ticks < max_gate:
                            rate = 0.0
                            gate_ticks += 1
                            d = lean_full - lean
                            n = float(np.linalg.norm(d))
                            lean = lean_full.copy() if n <= lean_step else lean + d * (lean_step / n)
                            leaning = bool(lean.any())
                        else:
                            gate_timeout = True
            if drop is not None:
                drop_ticks += 1
                drop[2] = max(drop[2] - self.config.timing.max_foot_speed_m_s * dt, drop_floor)
                contacts = state.foot_contacts
                touched = contacts is None or bool(contacts[leg])
                if touched or drop_ticks >= max_extra + int(round(0.1 / dt)):
                    outcome = OUTCOME_TIPPING
                    self.control_time_s += time.perf_counter() - c0
                    break
                self.control_time_s += time.perf_counter() - c0
                continue
            if in_flight:
                feet = measured_stance(state, self.params)
                foot = feet[leg]
                if tipping is not None and self.com_margin_m(state, leg, feet) < -tipping:
                    # the robot tips over the support triangle's edge: put the flight foot down
                    drop = foot.copy()
                    drop_floor = self._resting_height(foot[:2]) - self.config.touchdown_push_m
                    self.control_time_s += time.perf_counter() - c0
                    continue
                rate = float(traj.flight_slowdown_rate(foot, tt))
                if rate < 1.0:
                    slow_ticks += 1
            tau += dt * rate * rate_scale
            self.control_time_s += time.perf_counter() - c0
            if tau >= traj.duration_s:
                contacts = state.foot_contacts
                if contacts is None or bool(contacts[leg]):
                    break
                if extra_ticks >= max_extra:
                    outcome = OUTCOME_NO_TOUCHDOWN
                    break
                extra_ticks += 1
            if state.time_s - t0 > limit_s:
                outcome = OUTCOME_TIMEOUT
                break
        self.desired_body = traj.body_pose_at(min(tau, traj.duration_s))
        self._end_velocity = np.asarray(traj.body_end_velocity_m_s)
        landed = measured_stance(state, self.params)[leg]
        return StepOutcome(outcome=outcome, start_time_s=t0, end_time_s=state.time_s, trajectory=traj,
                           landed_in_world=landed, slowdown_ticks=slow_ticks, final_body=self.desired_body, state=state,
                           liftoff_wait_ticks=gate_ticks, liftoff_timeout=gate_timeout,
                           liftoff_com_margin_m=liftoff_margin, fall_detail=fall_detail)

    def hold(self) -> None:
        """Forget the desired body (after a replan or an ended step the next step's spline starts
        at the measured pose, at rest)."""
        self.desired_body = None
        self._end_velocity = None
        self._q_prev = None

    # ------------------------------------------------------------------ internals
    def _command(self, body_des: BodyPose, feet_des: np.ndarray, leg: int, in_flight: bool,
                 flight_fraction: float) -> tuple[np.ndarray, BodyPose, np.ndarray, np.ndarray | None]:
        """One tick's joint angles (``docs/walking.md``, per-tick order):

        0. the measured-pose body guard lifts and turns the body target (``stack.walk.body_guard``);
        1. appendix E: the bumpers and reach forces correct the body target; stance feet stay on
           their footholds, the flight foot moves with the body (blended back near touch-down);
        2. appendix B/C: the body controller's integrators are added to every foot;
        3. appendix D: the flight foot's integrator on top (it tracks the moved-with-body target);
        4. IK (the bumpers' never-failing leg IK: an unreachable target gets its leg's closest
           reachable point, never a clipped joint).
        """
        mask = np.ones(4, dtype=bool)
        if in_flight:
            mask[leg] = False
        if self.body_guard is not None:
            body_des = self.body_guard.apply(body_des)
        if self.bumpers is not None:
            res = self.bumpers.body_correction(body_des, feet_des, stance_mask=mask, flight_phase_fraction=float(flight_fraction),
                                               dt_s=self.backend.command_period_s)
            body_cmd = res.body_target
            x = res.feet_in_body
        else:
            body_cmd = body_des
            x = body_des.to_body(feet_des)
        if self._rebase and self._last_feet_in_body is not None:
            # a new step anchors the feet at the *measured* stance: the integrators that held the
            # body through the last step's slips would otherwise count those slips twice
            self.body_controller.shift(self._last_feet_in_body - x)
        self._rebase = False
        self._last_feet_in_body = x.copy()
        x = self.body_controller.apply(x)
        flight_world = body_cmd.to_world(x[leg] - self.body_controller.offsets_in_body[leg])
        flight_cmd = None
        if in_flight and self.flight_controller is not None:
            x[leg] = x[leg] + self.flight_controller.offset_in_body
            flight_cmd = x[leg].copy()
        if self.bumpers is not None:
            q, _, _ = self.bumpers.solve_legs(x)
        else:
            ik = stance_ik(np.zeros(3), np.eye(3), x, self.params)
            q = np.where(np.repeat(ik.reachable, 3), ik.joint_angles, self._last_q if self._last_q is not None else 0.0)
        self._last_q = q
        return q, body_cmd, flight_world, flight_cmd

    def _update_controllers(self, body_cmd: BodyPose, state: QuadrupedState, leg: int, in_flight: bool,
                            flight_world: np.ndarray, flight_cmd: np.ndarray | None) -> None:
        dt = self.backend.command_period_s
        mask = np.ones(4, dtype=bool)
        if in_flight:
            mask[leg] = False
        if self.body_guard is not None:
            self.body_guard.update(state.body, dt)
        self.body_controller.update(desired_body=body_cmd, measured_body=state.body,
                                    measured_joint_angles_rad=state.joint_angles_rad, stance_mask=mask, dt_s=dt)
        if in_flight and self.flight_controller is not None:
            self.flight_controller.update(desired_body=body_cmd, measured_body=state.body,
                                          desired_foot_in_world=flight_world, dt_s=dt,
                                          commanded_foot_in_body=flight_cmd)
