"""The LittleDog-like quadruped (thesis §1.2.2, appendix A.1).

* :mod:`stack.dog.model` — names and joint order, the parameter table with sources
  (:class:`~stack.dog.model.DogParameters`), standing pose, limits, gains, :class:`BodyPose`,
  :class:`Posture`, and the URDF writer (``urdf/littledog.urdf``). No simulator, no Pinocchio.
* :mod:`stack.dog.kinematics` — Pinocchio floating-base model, foot FK in body and world
  frames, leg Jacobians, closed-form leg IK with explicit unreachable results, and the appendix
  A.1 solve (body pose + world footholds -> 12 joint angles). Imports Pinocchio, so it is not
  imported here: ``from stack.dog import kinematics``.
* :mod:`stack.dog.disturbances` — the named disturbance sets of the walking experiments
  (plain data; the PyBullet backend builds them into its config).

See ``docs/littledog.md``.
"""

from stack.dog.model import (
    FOOT_FRAME_NAMES,
    JOINT_KINDS,
    JOINT_NAMES,
    LEG_NAMES,
    NUM_JOINTS,
    PARAMETERS,
    URDF_PATH,
    BodyPose,
    DogParameters,
    Posture,
    leg_index,
    leg_joint_slice,
)

__all__ = [
    "FOOT_FRAME_NAMES",
    "JOINT_KINDS",
    "JOINT_NAMES",
    "LEG_NAMES",
    "NUM_JOINTS",
    "PARAMETERS",
    "URDF_PATH",
    "BodyPose",
    "DogParameters",
    "Posture",
    "leg_index",
    "leg_joint_slice",
]

# The backend interface (issue 5 §4; docs/dog_backend.md): plain numpy and dataclasses, no simulator.
# The implementations are imported explicitly: ``stack.dog.pybullet_backend`` (PyBullet) and
# ``stack.dog.fake_backend`` (kinematic fake for controller tests).
from stack.dog.backend import (
    COMMAND_PERIOD_S,
    PD_PERIOD_S,
    JointCommand,
    QuadrupedBackend,
    QuadrupedState,
    pd_torques,
)

__all__ += [
    "COMMAND_PERIOD_S",
    "PD_PERIOD_S",
    "JointCommand",
    "QuadrupedBackend",
    "QuadrupedState",
    "pd_torques",
]
