"""The description of a fall (stack.walk.falls): kinds, the support margin, the body errors."""

import math

import numpy as np
import pytest

from stack.dog.backend import FALL_BODY_CONTACT, FALL_TILT
from stack.dog.model import rotation_from_rpy
from stack.walk.falls import FallDetail, fall_kind
from stack.walk.stance import support_margin, triangle_margin


def test_fall_kinds():
    assert fall_kind(FALL_TILT, 0.05) == "tilt"
    assert fall_kind(FALL_TILT, -0.05) == "tilt"
    assert fall_kind(FALL_BODY_CONTACT, 0.0) == "graze"
    assert fall_kind(FALL_BODY_CONTACT, 0.01) == "graze"
    assert fall_kind(FALL_BODY_CONTACT, -1e-4) == "tip"
    assert fall_kind(FALL_BODY_CONTACT, math.nan) == "tip"


def test_support_margin_of_a_triangle_is_the_triangle_margin():
    rng = np.random.default_rng(4)
    for _ in range(200):
        tri = rng.uniform(-0.2, 0.2, (3, 2))
        u, v = tri[1] - tri[0], tri[2] - tri[0]
        if abs(u[0] * v[1] - u[1] * v[0]) < 1e-4:  # nearly degenerate
            continue
        p = rng.uniform(-0.25, 0.25, 2)
        assert support_margin(p, tri) == pytest.approx(float(triangle_margin(p, tri)), abs=1e-12)


def test_support_margin_of_a_square_against_closed_form():
    square = np.array([[0.1, 0.1], [-0.1, 0.1], [-0.1, -0.1], [0.1, -0.1]])
    assert support_margin([0.0, 0.0], square) == pytest.approx(0.1)
    assert support_margin([0.07, -0.02], square) == pytest.approx(0.03)
    assert support_margin([0.13, 0.0], square) == pytest.approx(-0.03)  # outside: minus the distance to the edge line
    # the order of the vertices and an interior extra point do not matter
    assert support_margin([0.07, -0.02], np.vstack([square[::-1], [[0.0, 0.0]]])) == pytest.approx(0.03)
    assert support_margin([0.0, 0.0], [[0, 0], [0.1, 0.1], [0.2, 0.2]]) == -math.inf  # a line is no support


def test_fall_detail_at_fall():
    feet = np.array([[0.1, 0.08, 0.01], [0.1, -0.08, 0.01], [-0.1, 0.08, 0.01], [-0.1, -0.08, 0.01]])
    commanded = rotation_from_rpy(0.0, 0.05, 0.3)
    measured = commanded @ rotation_from_rpy(0.02, 0.1, 0.0)  # off about the body's own x and y axes
    common = dict(reason=FALL_BODY_CONTACT, feet_in_world=feet, measured_position_in_world=[0.0, 0.0, 0.13], measured_rotation_to_world=measured,
                  commanded_position_in_world=[0.0, 0.0, 0.145], commanded_rotation_to_world=commanded,
                  contact_in_body_m=[0.17, 0.03, -0.07])
    # FL (0) in flight: support FR, HL, HR; the centre of mass at the origin lies on the FR-HL diagonal
    d = FallDetail.at_fall(flight_leg=0, in_flight=True, flight_fraction=0.4, com_in_world=[-0.02, -0.01, 0.13], **common)
    assert d.kind == "graze" and d.phase == "flight" and d.flight_leg == "FL"
    tri = feet[[1, 2, 3], :2]
    assert d.com_margin_m == pytest.approx(float(triangle_margin([-0.02, -0.01], tri)))
    assert d.body_height_error_m == pytest.approx(-0.015)
    assert d.body_roll_error_rad == pytest.approx(0.02, abs=2e-3) and d.body_pitch_error_rad == pytest.approx(0.1, abs=2e-3)
    assert d.as_dict()["contact_in_body_m"] == [0.17, 0.03, -0.07]
    # the centre of mass past the FR-HL diagonal towards FL: a tip
    d = FallDetail.at_fall(flight_leg=0, in_flight=True, flight_fraction=0.4, com_in_world=[0.03, 0.02, 0.13], **common)
    assert d.kind == "tip" and d.com_margin_m < 0
    # before lift-off the support is all four feet (the same point is well inside)
    d = FallDetail.at_fall(flight_leg=0, in_flight=False, flight_fraction=0.0, com_in_world=[0.03, 0.02, 0.13], **common)
    assert d.kind == "graze" and d.phase == "four_foot" and d.com_margin_m == pytest.approx(0.06)
