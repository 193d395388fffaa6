"""What a fall looked like: the kind of fall and the robot's state at the tick it fell.

The fall rule itself is the backend's (``docs/dog_backend.md``: the body box touches the terrain,
or roll / pitch beyond 45 deg). This module only describes a fall, so that experiments can count
*why* crossings end (``docs/walking.md``, "What is known about the failures"):

* ``"tilt"``: the backend's tilt rule fired;
* ``"tip"``: the body touched the terrain while the measured whole-body centre of mass was
  outside the support polygon (the three support feet in the flight phase, the four feet's
  convex hull before it): the robot was falling over an edge of its support;
* ``"graze"``: the body touched the terrain while the centre of mass was still over the
  support (margin >= 0): the box hit a rock while the robot stood balanced on its feet.

Plain numpy; no simulator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from stack.dog.backend import FALL_TILT
from stack.dog.model import LEG_NAMES
from stack.walk.stance import support_margin

__all__ = [
    "FALL_KIND_TILT",
    "FALL_KIND_TIP",
    "FALL_KIND_GRAZE",
    "FALL_KINDS",
    "FallDetail",
    "fall_kind",
]

FALL_KIND_TILT = "tilt"
FALL_KIND_TIP = "tip"
FALL_KIND_GRAZE = "graze"
FALL_KINDS: tuple[str, ...] = (FALL_KIND_TILT, FALL_KIND_TIP, FALL_KIND_GRAZE)


def fall_kind(reason: str, com_margin_m: float) -> str:
    """``"tilt"`` for the tilt rule; for body contact ``"tip"`` when the centre of mass was
    outside its support (``com_margin_m`` < 0) and ``"graze"`` otherwise (NaN margin: ``"tip"``)."""
    if reason == FALL_TILT:
        return FALL_KIND_TILT
    return FALL_KIND_GRAZE if com_margin_m >= 0.0 else FALL_KIND_TIP


@dataclass(frozen=True)
class FallDetail:
    """The robot at the tick it fell (``StepOutcome.fall_detail``, the crossing's ``fall_detail``).

    Attributes:
        reason: the backend's ``fall_reason`` (``"body_contact"`` or ``"tilt"``).
        kind: :func:`fall_kind` of it: ``"tilt"``, ``"tip"`` or ``"graze"``.
        flight_leg: the step's flight leg (``"FL"`` ...).
        phase: ``"flight"`` (the flight foot lifted, or being put down after a tip) or
            ``"four_foot"`` (the shift before lift-off, or the touch-down's press).
        flight_fraction: how far the flight phase had come (0 before lift-off).
        com_margin_m: the measured whole-body centre of mass's x-y margin [m] in its support
            (the three support feet in flight, all four feet before), negative outside.
        body_height_error_m: measured minus commanded body height [m] (the command after the
            bumpers: what the controllers track); negative: the body was low.
        body_roll_error_rad, body_pitch_error_rad: the measured body's rotation away from the
            commanded one about its own x and y axes [rad] (small-angle components).
        contact_in_body_m: where the box first touched the terrain, in the body frame [m]
            (``None``: tilt, or a backend that does not report it).
    """

    reason: str
    kind: str
    flight_leg: str
    phase: str
    flight_fraction: float
    com_margin_m: float
    body_height_error_m: float
    body_roll_error_rad: float
    body_pitch_error_rad: float
    contact_in_body_m: tuple[float, float, float] | None = None

    @classmethod
    def at_fall(cls, *, reason: str, flight_leg: int, in_flight: bool, flight_fraction: float,
                com_in_world: Any, feet_in_world: Any, measured_position_in_world: Any,
                measured_rotation_to_world: Any, commanded_position_in_world: Any,
                commanded_rotation_to_world: Any, contact_in_body_m: Any = None) -> "FallDetail":
        """Build the description from the measured and commanded state at the fall."""
        com = np.asarray(com_in_world, dtype=np.float64)
        feet = np.asarray(feet_in_world, dtype=np.float64).reshape(4, 3)
        support = [i for i in range(4) if i != flight_leg] if in_flight else [0, 1, 2, 3]
        margin = support_margin(com[:2], feet[support, :2])
        r_err = np.asarray(commanded_rotation_to_world, dtype=np.float64).T @ np.asarray(measured_rotation_to_world, dtype=np.float64)
        roll_err = 0.5 * float(r_err[2, 1] - r_err[1, 2])
        pitch_err = 0.5 * float(r_err[0, 2] - r_err[2, 0])
        dz = float(np.asarray(measured_position_in_world, dtype=np.float64)[2] - np.asarray(commanded_position_in_world, dtype=np.float64)[2])
        contact = None if contact_in_body_m is None else tuple(float(v) for v in np.asarray(contact_in_body_m, dtype=np.float64).reshape(3))
        return cls(reason=str(reason), kind=fall_kind(str(reason), margin), flight_leg=LEG_NAMES[int(flight_leg)],
                   phase="flight" if in_flight else "four_foot", flight_fraction=float(flight_fraction),
                   com_margin_m=float(margin), body_height_error_m=dz, body_roll_error_rad=roll_err,
                   body_pitch_error_rad=pitch_err, contact_in_body_m=contact)

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready, rounded to 0.1 mm / 1 mrad."""
        return {
            "reason": self.reason, "kind": self.kind, "flight_leg": self.flight_leg, "phase": self.phase,
            "flight_fraction": round(self.flight_fraction, 3), "com_margin_m": _r(self.com_margin_m, 4),
            "body_height_error_m": _r(self.body_height_error_m, 4), "body_roll_error_rad": _r(self.body_roll_error_rad, 3),
            "body_pitch_error_rad": _r(self.body_pitch_error_rad, 3),
            "contact_in_body_m": None if self.contact_in_body_m is None else [round(v, 4) for v in self.contact_in_body_m],
        }


def _r(value: float, digits: int) -> float | None:
    return round(value, digits) if math.isfinite(value) else None
