"""Stances, support triangles and the safety monitor's rules (thesis §3.4.1; stack.walk.stance)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from stack.errors import InvalidInputError
from stack.walk.stance import (
    FL, FR, GAIT_ORDER, HL, HR, SafetyConfig, check_step, check_steps, diagonal_distances, incircle_radius,
    next_leg, stance_after, support_legs, support_roles, triangle_margin,
)

STAND = np.array([[0.0667, 0.08, 0.0], [0.0667, -0.08, 0.0], [-0.0667, 0.08, 0.0], [-0.0667, -0.08, 0.0]])


def test_gait_sequence_and_roles():
    assert GAIT_ORDER == (FL, HR, FR, HL)
    assert [next_leg(leg) for leg in GAIT_ORDER] == [HR, FR, HL, FL]
    assert support_legs(FL) == (FR, HL, HR)
    # single: same side; action: same end, other side; nonaction: diagonal (appendix A.2)
    assert support_roles(FL) == (HL, FR, HR)
    assert support_roles(HR) == (FR, HL, FL)
    assert support_roles("FR") == (HR, FL, HL)
    with pytest.raises(InvalidInputError):
        next_leg(4)
    with pytest.raises(InvalidInputError):
        support_roles("XX")


def test_incircle_radius_closed_forms():
    # right triangle with legs a, b: r = (a + b - c) / 2
    a, b = 0.12, 0.16
    tri = np.array([[0.0, 0.0, 0.3], [a, 0.0, 0.0], [0.0, b, 0.1]])  # z ignored (x-y projection)
    assert incircle_radius(tri) == pytest.approx((a + b - math.hypot(a, b)) / 2, rel=1e-12)
    # equilateral side s: r = s / (2 sqrt 3)
    s = 0.2
    eq = np.array([[0, 0], [s, 0], [s / 2, s * math.sqrt(3) / 2]])
    assert incircle_radius(eq) == pytest.approx(s / (2 * math.sqrt(3)), rel=1e-12)
    assert incircle_radius(np.array([[0, 0], [1, 1], [2, 2]])) == pytest.approx(0.0, abs=1e-15)
    batch = incircle_radius(np.stack([tri[:, :2], eq]))
    assert batch.shape == (2,)


def test_triangle_margin_signs_and_values():
    tri = np.array([[0.0, 0.0], [0.3, 0.0], [0.0, 0.3]])
    assert triangle_margin([0.05, 0.1], tri) == pytest.approx(0.05)   # nearest edge x = 0
    assert triangle_margin([0.1, 0.02], tri) == pytest.approx(0.02)
    assert triangle_margin([-0.04, 0.1], tri) == pytest.approx(-0.04)
    # orientation does not matter
    assert triangle_margin([0.05, 0.1], tri[::-1]) == pytest.approx(0.05)
    rng = np.random.default_rng(0)
    pts = rng.uniform(-0.1, 0.4, (200, 2))
    m = triangle_margin(pts, np.broadcast_to(tri, (200, 3, 2)))
    inside = (pts[:, 0] > 0) & (pts[:, 1] > 0) & (pts.sum(axis=1) < 0.3)
    assert np.array_equal(m > 0, inside)


def test_safety_rules_thesis_numbers():
    # the standing footprint widened to +-0.08: every support triangle has r = 2A / P = 4.25 cm
    v = check_step(STAND, FL, STAND[FL])
    assert v.safe and v.incircle_m == pytest.approx(0.1334 * 0.16 / (0.1334 + 0.16 + math.hypot(0.1334, 0.16)), rel=1e-9)
    # narrow stance: in-circle below 4 cm -> unsafe
    narrow = STAND * np.array([1.0, 0.5, 1.0])
    assert check_step(narrow, FL, narrow[FL]).reason == "incircle"
    # a front foot stepping far forward makes the diagonal FL-HR longer than 36 cm
    far = STAND[FL] + np.array([0.25, 0.0, 0.0])
    v = check_step(STAND, FL, far)
    assert v.reason == "diagonal" and v.diagonal_m == pytest.approx(np.linalg.norm(far - STAND[HR]))
    # the probable next step (HR lifts after FL) loses its triangle if FL steps onto the HR-FR line
    onto = np.array([0.0667, -0.0, 0.0])
    v = check_step(STAND, FL, onto)
    after = stance_after(STAND, FL, onto)
    assert v.next_incircle_m == pytest.approx(float(incircle_radius(after[[FL, FR, HL]])))
    cfg = SafetyConfig(min_incircle_radius_m=0.03, max_diagonal_distance_m=0.5)
    assert check_step(STAND, FL, far, cfg).safe
    batch = check_steps(STAND, FL, np.stack([STAND[FL], far, onto]))
    assert batch["safe"].tolist() == [True, False, check_step(STAND, FL, onto).safe]


def test_diagonals_and_validation():
    d = diagonal_distances(STAND)
    assert d == pytest.approx([math.hypot(0.1334, 0.16)] * 2)
    with pytest.raises(InvalidInputError, match="stance"):
        check_step(np.zeros((3, 3)), FL, [0, 0, 0])
    with pytest.raises(InvalidInputError, match="target_in_world"):
        check_step(STAND, FL, [0, np.nan, 0])
    with pytest.raises(InvalidInputError, match="min_incircle_radius_m"):
        SafetyConfig(min_incircle_radius_m=0)
    with pytest.raises(InvalidInputError, match="gait_order"):
        SafetyConfig(gait_order=(0, 1, 2, 2))


def test_triangle_margin_of_one_point_is_the_vectorised_answer_bit_for_bit():
    from stack.walk.stance import triangle_margin

    rng = np.random.default_rng(4)
    pts, tris = rng.normal(size=(2000, 2)), rng.normal(size=(2000, 3, 2))
    tris[::50, 1] = tris[::50, 0]  # degenerate edges
    tris[::70] = 0.0  # a point triangle
    want = triangle_margin(pts, tris)
    got = np.array([triangle_margin(p, t) for p, t in zip(pts, tris)])
    np.testing.assert_array_equal(got, want)
