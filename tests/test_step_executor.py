"""The step executor on the fake backend (thesis appendix A.3, §3.4.1): the lift-off gate (the flight
phase starts once the measured centre of mass is inside the support triangle by a margin) and the
integrators' rebase when a new step re-anchors the feet at the measured stance."""

from __future__ import annotations

import numpy as np
import pytest

from stack.dog.fake_backend import FakeBackendConfig, FakeQuadrupedBackend
from stack.dog.kinematics import DogKinematics
from stack.errors import InvalidInputError
from stack.terrain import heightmap_from_arrays
from stack.walk.executor import OUTCOME_DONE, ExecutorConfig, StepExecutor, measured_stance
from stack.walk.stance import FL, FR, HL, HR, support_legs, triangle_margin


def flat():
    return heightmap_from_arrays(np.zeros((161, 161)), 0.005, (-0.4, -0.4))


class Commands:
    """A recorder that keeps the commanded joint angles of every tick."""

    def __init__(self) -> None:
        self.q: list[np.ndarray] = []

    def record_tick(self, *, state, commanded_joint_angles_rad) -> None:
        self.q.append(np.array(commanded_joint_angles_rad))


def executor(config: ExecutorConfig, *, body_mode: str = "feet"):
    backend = FakeQuadrupedBackend(FakeBackendConfig(body_mode=body_mode))
    rec = Commands()
    return backend, StepExecutor(backend, flat(), config=config, recorder=rec), rec


def test_flight_waits_for_the_centre_of_mass_leans_towards_b1_then_times_out():
    # the standing body is over the centre of the four feet: on the FR-HL diagonal, no margin
    backend, ex, _ = executor(ExecutorConfig(liftoff_com_margin_m=0.2, liftoff_wait_s=0.3))
    state = backend.state()
    stance = measured_stance(state)
    com = DogKinematics().center_of_mass_in_world(state.body, state.joint_angles_rad)
    assert abs(triangle_margin(com[:2], stance[list(support_legs(FL)), :2])) < 0.005
    out = ex.execute(stance, FL, stance[FL] + [0.04, 0.0, 0.0])
    assert out.liftoff_wait_ticks == 30  # 0.3 s at 100 Hz: a 20 cm margin is never met
    assert out.liftoff_timeout
    assert out.outcome == OUTCOME_DONE
    b1 = out.trajectory.body_targets.b1.position_in_world
    b1p = out.trajectory.body_targets.b1_prime.position_in_world
    # while waiting the body leaned from B1' towards B1 (the fake body follows its feet)
    com_lift = out.liftoff_com_margin_m
    assert com_lift > triangle_margin(b1p[:2], stance[list(support_legs(FL)), :2]) - 0.005
    assert np.linalg.norm(b1[:2] - b1p[:2]) > 0.005


def test_no_wait_when_the_margin_is_met_or_the_gate_is_off():
    for cfg in (ExecutorConfig(liftoff_com_margin_m=-0.05), ExecutorConfig(liftoff_com_margin_m=None)):
        backend, ex, _ = executor(cfg, body_mode="fixed")
        stance = measured_stance(backend.state())
        out = ex.execute(stance, FL, stance[FL] + [0.04, 0.0, 0.0])
        assert out.liftoff_wait_ticks == 0 and not out.liftoff_timeout


def test_the_body_following_its_feet_enters_the_triangle_before_lift_off():
    backend, ex, _ = executor(ExecutorConfig(liftoff_com_margin_m=0.01))
    stance = measured_stance(backend.state())
    out = ex.execute(stance, FL, stance[FL] + [0.04, 0.0, 0.0])
    assert out.outcome == OUTCOME_DONE
    assert not out.liftoff_timeout
    assert out.liftoff_com_margin_m >= 0.01


def _jump_after_resanchoring(rebase: bool) -> float:
    backend, ex, rec = executor(ExecutorConfig(rebase_integrators=rebase, liftoff_com_margin_m=None))
    stance = measured_stance(backend.state())
    out = ex.execute(stance, FL, stance[FL] + [0.04, 0.0, 0.0])
    assert out.outcome == OUTCOME_DONE
    # the next step measures HR 2 cm from where the last step anchored it (a slip the integrators
    # absorbed, or a measurement error): the same physical foot, a new anchor
    last = rec.q[-1].copy()
    stance = measured_stance(backend.state())
    stance[HR, 0] -= 0.02
    n = len(rec.q)
    ex.execute(stance, FR, stance[FR] + [0.04, 0.0, 0.0])
    return float(np.max(np.abs(rec.q[n] - last)))


def test_rebasing_keeps_the_joint_command_continuous_across_steps():
    with_rebase = _jump_after_resanchoring(True)
    without = _jump_after_resanchoring(False)
    assert with_rebase < 0.01  # one tick of body motion
    assert without > 0.05  # 2 cm at the hind foot: ~0.1 rad at its joints


def test_shift_adds_to_the_integrators_and_is_clipped():
    from stack.walk.body_controller import make_body_controller

    c = make_body_controller("II", max_offset_m=0.03)
    c.shift(np.full((4, 3), 0.01))
    assert np.allclose(c.offsets_in_body, 0.01)
    c.shift(np.array([[0.1, 0, 0]] * 4))
    assert np.allclose(np.linalg.norm(c.offsets_in_body, axis=1), 0.03)
    none = make_body_controller("none")
    none.shift(np.ones((4, 3)))
    assert not none.offsets_in_body.any()
    with pytest.raises(InvalidInputError, match="delta_in_body"):
        c.shift(np.ones(3))


@pytest.mark.parametrize("field, value", [("liftoff_com_margin_m", float("nan")), ("liftoff_com_margin_m", True),
                                          ("liftoff_wait_s", -1.0), ("load_transfer_s", -0.1),
                                          ("stance_feedforward", "yes"), ("tipping_margin_m", float("nan")),
                                          ("desired_joint_rates", 1), ("body_guard", 0.03)])
def test_executor_config_checks_the_new_fields(field, value):
    with pytest.raises(InvalidInputError, match=field):
        ExecutorConfig(**{field: value})


def test_hl_and_fr_are_support_of_a_fl_step():  # the gate uses the measured support feet
    assert set(support_legs(FL)) == {FR, HL, HR}


class FeedforwardRecorder(FakeQuadrupedBackend):
    """The fake backend keeping every command's feedforward torques."""

    def __init__(self, config: FakeBackendConfig) -> None:
        super().__init__(config)
        self.feedforward: list[np.ndarray | None] = []

    def step(self, command):
        self.feedforward.append(command.feedforward_torques_nm)
        return super().step(command)


def test_stance_feedforward_unloads_the_flight_leg_and_reloads_it_after_touch_down():
    backend = FeedforwardRecorder(FakeBackendConfig(body_mode="feet"))
    ex = StepExecutor(backend, flat(), config=ExecutorConfig(stance_feedforward=True, load_transfer_s=0.2,
                                                             liftoff_com_margin_m=None))
    shares: list[np.ndarray] = []
    original = ex._kin().stance_forces_and_torques

    def spy(body, q, load_shares):
        shares.append(np.array(load_shares))
        return original(body, q, load_shares)

    ex._kin().stance_forces_and_torques = spy
    stance = measured_stance(backend.state())
    out = ex.execute(stance, FL, stance[FL] + [0.04, 0.0, 0.0])
    n_first = len(shares)
    s = np.array(shares)
    assert out.outcome == OUTCOME_DONE and len(backend.feedforward) == n_first
    assert all(tau is not None and tau.shape == (12,) for tau in backend.feedforward)
    fl = s[:, FL]
    assert fl[0] > 0.9 and np.all(np.diff(fl) <= 1e-12) and fl[-1] == 0.0  # unloaded, then flight
    assert np.all(s[:, [FR, HL, HR]] == 1.0)
    stance_ticks = int(round(out.trajectory.stance_duration_s / backend.command_period_s))
    assert np.all(fl[stance_ticks + 1:] == 0.0)
    # during the flight the lifted leg's feedforward is its own gravity alone (no foot force)
    kin = DogKinematics()
    state = backend.state()
    g = kin.gravity_torques(state.body, state.joint_angles_rad)[6:]
    _, tau = original(state.body, state.joint_angles_rad, [0.0, 1.0, 1.0, 1.0])
    assert np.allclose(tau[0:3], g[0:3])
    # the next step reloads FL over load_transfer_s (20 ticks) while FR is unloaded
    stance = measured_stance(backend.state())
    ex.execute(stance, FR, stance[FR] + [0.04, 0.0, 0.0])
    fl_next = np.array(shares[n_first:])[:, FL]
    assert fl_next[0] == pytest.approx(0.05) and fl_next[19] == pytest.approx(1.0) and np.all(fl_next[19:] == 1.0)
    assert np.all(np.diff(fl_next[:20]) > 0)


def test_no_feedforward_when_switched_off():
    backend = FeedforwardRecorder(FakeBackendConfig(body_mode="feet"))
    ex = StepExecutor(backend, flat(), config=ExecutorConfig(stance_feedforward=False, liftoff_com_margin_m=None))
    stance = measured_stance(backend.state())
    ex.execute(stance, FL, stance[FL] + [0.04, 0.0, 0.0])
    assert backend.feedforward and all(tau is None for tau in backend.feedforward)


def test_a_tipping_robot_puts_its_flight_foot_down_where_it_is():
    """``tipping_margin_m``: once the centre of mass leaves the support triangle by the margin in
    flight, the flight foot goes straight down from where it is (not on to its target), the step
    ends as ``"tipping"`` with the foot on the ground. The trigger is forced here (the fake body
    cannot tip); ``com_margin_m`` itself is checked above."""
    from stack.walk.executor import OUTCOME_TIPPING

    backend, ex, rec = executor(ExecutorConfig(tipping_margin_m=0.005, liftoff_com_margin_m=None))
    stance = measured_stance(backend.state())
    target = stance[FL] + [0.08, 0.0, 0.0]
    traj = ex.plan(stance, FL, target)
    flight_start = traj.stance_duration_s
    real = ex.com_margin_m
    t0 = backend.state().time_s

    def margin(state, leg, feet_in_world=None):
        return -0.02 if state.time_s - t0 >= flight_start + 0.15 else real(state, leg, feet_in_world)

    ex.com_margin_m = margin
    out = ex.execute(stance, FL, target, trajectory=traj)
    assert out.outcome == OUTCOME_TIPPING
    landed = out.landed_in_world
    assert landed[2] == pytest.approx(stance[FL, 2], abs=0.004)  # on the ground again
    # put down short of its target: where it was when the robot tipped, 0.15 s into the flight
    assert 0.005 < landed[0] - stance[FL, 0] < 0.07
    assert out.end_time_s - out.start_time_s < traj.duration_s
    with pytest.raises(InvalidInputError, match="tipping_margin_m"):
        ExecutorConfig(tipping_margin_m=-0.01)


class CommandRecorder(FakeQuadrupedBackend):
    """The fake backend keeping every command."""

    def __init__(self, config: FakeBackendConfig) -> None:
        super().__init__(config)
        self.commands: list = []

    def step(self, command):
        self.commands.append(command)
        return super().step(command)


def test_the_servos_get_the_commanded_angles_rate():
    backend = CommandRecorder(FakeBackendConfig(body_mode="feet"))
    ex = StepExecutor(backend, flat(), config=ExecutorConfig(liftoff_com_margin_m=None))
    assert ex.config.desired_joint_rates
    stance = measured_stance(backend.state())
    ex.execute(stance, FL, stance[FL] + [0.04, 0.0, 0.0])
    cmds = backend.commands
    dt = backend.command_period_s
    assert cmds[0].joint_rates_rad_s is None  # no previous command yet
    moving = 0
    for prev, cmd in zip(cmds, cmds[1:]):
        expected = (cmd.joint_angles_rad - prev.joint_angles_rad) / dt
        np.testing.assert_allclose(cmd.joint_rates_rad_s, expected, rtol=1e-12, atol=1e-12)
        moving += bool(np.abs(expected).max() > 0.1)
    assert moving > 10  # the flight leg swings: the rates are not all zero
    # the next step goes on from the last command; after hold() the first command has none again
    stance = measured_stance(backend.state())
    n = len(cmds)
    ex.execute(stance, FR, stance[FR] + [0.04, 0.0, 0.0])
    np.testing.assert_allclose(cmds[n].joint_rates_rad_s, (cmds[n].joint_angles_rad - cmds[n - 1].joint_angles_rad) / dt)
    ex.hold()
    n = len(cmds)
    stance = measured_stance(backend.state())
    ex.execute(stance, HL, stance[HL] + [0.04, 0.0, 0.0])
    assert cmds[n].joint_rates_rad_s is None


def test_no_desired_rates_when_switched_off():
    backend = CommandRecorder(FakeBackendConfig(body_mode="feet"))
    ex = StepExecutor(backend, flat(), config=ExecutorConfig(liftoff_com_margin_m=None, desired_joint_rates=False))
    stance = measured_stance(backend.state())
    ex.execute(stance, FL, stance[FL] + [0.04, 0.0, 0.0])
    assert backend.commands and all(c.joint_rates_rad_s is None for c in backend.commands)


class BodyTargetRecorder(StepExecutor):
    """The executor keeping each tick's body target (after the lean, before the guard and bumpers)."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.body_targets: list[np.ndarray] = []

    def _command(self, body_des, feet_des, leg, in_flight, flight_fraction):
        self.body_targets.append(np.array(body_des.position_in_world))
        return super()._command(body_des, feet_des, leg, in_flight, flight_fraction)


def test_the_lean_stays_faded_while_the_foot_is_pressed_down_after_the_flight():
    # the gate never opens (a 20 cm margin): the body target leans from B1' towards B1 for 0.3 s;
    # the foothold is planned 5 mm above the ground, so after the planned flight the foot is
    # pressed down for several ticks before it reports contact. The lean faded out over the
    # flight and must not come back in those ticks (it did: a jump of |B1 - B1'| there, and one
    # back at the next step's start)
    backend = FakeQuadrupedBackend(FakeBackendConfig(body_mode="fixed"))
    ex = BodyTargetRecorder(backend, flat(), config=ExecutorConfig(liftoff_com_margin_m=0.2, liftoff_wait_s=0.3))
    stance = measured_stance(backend.state())
    out = ex.execute(stance, FL, stance[FL] + [0.04, 0.0, 0.005])
    assert out.outcome == OUTCOME_DONE and out.liftoff_timeout
    traj = out.trajectory
    ticks = round((out.end_time_s - out.start_time_s) / backend.command_period_s)
    pressed = ticks - round(traj.duration_s / backend.command_period_s) - out.liftoff_wait_ticks
    assert pressed >= 3  # ticks after the planned flight
    lean = np.linalg.norm(traj.body_targets.b1.position_in_world[:2] - traj.body_targets.b1_prime.position_in_world[:2])
    assert lean > 0.005
    targets = np.array(ex.body_targets)
    jumps = np.linalg.norm(np.diff(targets, axis=0), axis=1)
    assert jumps.max() < 0.004  # the spline's and the lean's speeds, never a jump
    # the last target is the trajectory's end, where the next step's spline starts
    np.testing.assert_allclose(targets[-1], out.final_body.position_in_world, atol=1e-9)
