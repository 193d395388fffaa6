"""Body targets of one step (thesis appendix A.2, fig. A.1): B0, B1, B1', B2, B2'.

For a step of flight leg ``leg`` from stance ``stance`` (``(4, 3)`` foot-sphere centres [m],
``LEG_NAMES`` order) to foothold ``target``:

* **B0** the body pose at the start of the step (given).
* **B1** the target inside the support triangle: the weighted average of the *single*, *action*
  and *nonaction* support feet (:func:`stack.walk.stance.support_roles`) in x-y. The weights
  (:class:`BodyTargetConfig`) put more of the load on the single and action feet -- the diagonal
  pair that stays on the ground -- so B1 lies nearer that diagonal than the centroid: less sway
  (thesis: "the weighting is adjusted to reduce sway").
* **B1'** the first point of the segment B0 -> B1 that is inside the support triangle by the entry
  margin (:func:`entry_point`): the body only has to *enter* the triangle before lift-off.
* **B2** B1 of the likely next step: the next leg of the gait order stepping from the stance
  after this step (its foot at ``next_target`` if known, else where it stands).
* **B2'** the last point of the segment B1' -> B2 still inside the *current* support triangle by
  the exit margin (:func:`exit_point`): the body keeps moving during the flight phase.

Orientation at B1 and B2 from the feet (:func:`body_rotation_from_feet`, exactly appendix A.2);
at B1' and B2' by slerp (B0 -> B1 and B1' -> B2) with the fraction of the way along the segment.
Height at B1 and B2: the mean terrain height under sample points of the body frame plus a nominal
body height (:func:`body_height_m`); B1' and B2' lie on the (3-D) segments. Which stance the
orientation of B1 is computed from: the feet the step leaves behind, i.e. the stance *after* the
step (flight foot at its target); likewise B2 uses the next leg at ``next_target``.

Support geometry is horizontal (x-y), as in :mod:`stack.walk.stance`. Plain numpy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from stack.dog.model import PARAMETERS, BodyPose, leg_index, slerp_quaternion_xyzw
from stack.errors import InvalidInputError
from stack.terrain.heightmap import Heightmap
from stack.walk.stance import (
    GAIT_ORDER,
    as_stance,
    next_leg,
    stance_after,
    support_legs,
    support_roles,
    triangle_margin,
)

__all__ = [
    "NOMINAL_BODY_HEIGHT_M",
    "BodyTargetConfig",
    "StepBodyTargets",
    "body_rotation_from_feet",
    "b1_point",
    "margin_interval",
    "entry_point",
    "exit_point",
    "body_height_m",
    "body_heights_m",
    "box_underside_in_world",
    "slerp_xyzw",
    "rotation_angle_rad",
    "step_body_targets",
]

#: Height [m] of the body origin above flat ground in the standing pose with a level body
#: (``stack.dog.kinematics.standing_body_height_m()``: 0.1354 m above the foot centres plus the
#: 0.0103 m foot radius). Written out to keep this module free of Pinocchio; a test keeps it equal.
NOMINAL_BODY_HEIGHT_M = 0.1457

#: Body-frame x-y points [m] whose terrain heights are averaged for the body height: the body
#: centre and the four standing-foot positions (+-0.0667, +-0.0735), i.e. the ground the legs
#: stand on in the nominal posture.
_DEFAULT_HEIGHT_SAMPLES = ((0.0, 0.0), (0.0667, 0.0735), (0.0667, -0.0735), (-0.0667, 0.0735), (-0.0667, -0.0735))

_EPS = 1e-12


def _number(name: str, v: Any, *, positive: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) or not math.isfinite(v):
        raise InvalidInputError(name, "must be a finite number", v)
    if (v <= 0) if positive else (v < 0):
        raise InvalidInputError(name, "must be positive" if positive else "must be non-negative", v)
    return float(v)


@dataclass(frozen=True, kw_only=True)
class BodyTargetConfig:
    """Parameters of the body targets (appendix A.2). All tunable; defaults for a fast crawl.

    Attributes:
        single_weight: weight of the *single* leg (stance leg on the flight leg's side) in B1.
        action_weight: weight of the *action* leg (same end, other side) in B1.
        nonaction_weight: weight of the *nonaction* leg (diagonally across) in B1. Default
            0.375 / 0.375 / 0.25: B1 sits on the nonaction side of the single-action diagonal (the
            feet that stay down) at a quarter of the nonaction foot's distance from it, where the
            centroid (1/3 each) sits at a third. The body swings less from one triangle to the
            next: 23 % less side-to-side sway than the centroid on a flat-ground crawl, for a
            little more fore-aft back-and-forth (``docs/step_execution.md`` has the numbers).
            Keep it above ``entry_margin_m`` / (nonaction foot's distance to the diagonal, ~0.1 m)
            or B1 is not inside by the margin. Normalised to sum 1 by :func:`b1_point`.
        entry_margin_m: B1' is inside the support triangle by this x-y margin [m]: 1.5 cm, room
            for the stretched flight leg's mass (~5 mm of CoM shift) and servo error; the body's
            acceleration is covered by :class:`stack.walk.step_trajectory.StepTimingConfig`'s
            ZMP rule. Must be below the triangle's in-circle radius (the safety monitor's 4 cm).
        exit_margin_m: B2' (the body at touch-down) is inside the current triangle by this [m].
        nominal_body_height_m: body origin above the averaged terrain height [m]; default the
            standing height on flat ground (:data:`NOMINAL_BODY_HEIGHT_M`).
        height_samples_in_body_m: ``((x, y), ...)`` body-frame points [m] whose terrain heights
            are averaged for the body height: the centre and the four standing-foot positions.
        gait_order: gait sequence naming the likely next step (for B2).
        height_reference: ``"terrain"`` (appendix A.2: the mean terrain under
            ``height_samples_in_body_m``) or ``"feet"`` (*option*: the mean ground under the
            step's four feet, the footstep planner's rule, so that the executed body stands where
            reachability was planned; measured on the rocks without disturbances: modular 4 of 20
            reached against 2, truncated 8 against 9 -- within the scatter, so off).
        min_body_clearance_m: *our addition*: the underside of the body box must clear the
            highest terrain under its footprint (sampled on a 5 x 9 grid) by this much [m]; the
            height is raised where the average rule would not (the box is 0.14 m tall around the
            body origin, so its underside is only ~7 cm above the ground; rocks are up to 6.5 cm).
            ``None`` switches the rule off (pure thesis). Default 0.01.
    """

    single_weight: float = 0.375
    action_weight: float = 0.375
    nonaction_weight: float = 0.25
    entry_margin_m: float = 0.015
    exit_margin_m: float = 0.015
    nominal_body_height_m: float = NOMINAL_BODY_HEIGHT_M
    height_samples_in_body_m: tuple[tuple[float, float], ...] = _DEFAULT_HEIGHT_SAMPLES
    gait_order: tuple[int, ...] = GAIT_ORDER
    min_body_clearance_m: float | None = 0.01
    height_reference: str = "terrain"

    def __post_init__(self) -> None:
        for name in ("single_weight", "action_weight", "nonaction_weight"):
            _number(name, getattr(self, name), positive=True)
        _number("entry_margin_m", self.entry_margin_m)
        _number("exit_margin_m", self.exit_margin_m)
        _number("nominal_body_height_m", self.nominal_body_height_m, positive=True)
        pts = np.asarray(self.height_samples_in_body_m, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 1 or not np.all(np.isfinite(pts)):
            raise InvalidInputError("height_samples_in_body_m", "must be one or more finite (x, y) points [m]",
                                    self.height_samples_in_body_m)
        object.__setattr__(self, "height_samples_in_body_m", tuple((float(x), float(y)) for x, y in pts))
        if self.height_reference not in ("terrain", "feet"):
            raise InvalidInputError("height_reference", "must be 'terrain' or 'feet'", self.height_reference)
        if sorted(self.gait_order) != [0, 1, 2, 3]:
            raise InvalidInputError("gait_order", "must be a permutation of the four legs 0-3", self.gait_order)

    @property
    def weights(self) -> np.ndarray:
        """``(3,)`` normalised (single, action, nonaction) weights."""
        w = np.array([self.single_weight, self.action_weight, self.nonaction_weight])
        return w / w.sum()


@dataclass(frozen=True, kw_only=True, eq=False)
class StepBodyTargets:
    """The body targets of one step (appendix A.2, fig. A.1).

    Attributes:
        b0, b1, b1_prime, b2, b2_prime: the five poses.
        leg: the flight leg (index).
        support_triangle: ``(3, 3)`` the three stance feet during the flight phase [m].
        entry_fraction: B1' = B0 + entry_fraction (B1 - B0).
        exit_fraction: B2' = B1' + exit_fraction (B2 - B1').
        entry_reached: False when no point of B0 -> B1 is inside the triangle by the entry margin
            (then B1' = B1, which is inside the triangle, but by less than the margin).
        b1_prime_margin_m, b2_prime_margin_m: x-y margins of B1' and B2' in the support triangle.
    """

    b0: BodyPose
    b1: BodyPose
    b1_prime: BodyPose
    b2: BodyPose
    b2_prime: BodyPose
    leg: int
    support_triangle: np.ndarray
    entry_fraction: float
    exit_fraction: float
    entry_reached: bool
    b1_prime_margin_m: float
    b2_prime_margin_m: float


# --------------------------------------------------------------------------- orientation
def body_rotation_from_feet(stance: Any, leg: Any) -> np.ndarray:
    """Appendix A.2: the ``(3, 3)`` body-to-world rotation the feet ask for in a step of ``leg``.

    x along the line from the centroid of the hind feet to the centroid of the front feet; y from
    the *single* foot to its closest point on that line, with its z-component halved (less roll)
    and negated if needed so that z = x cross y points up; orthonormalised (Gram-Schmidt on x).

    Raises:
        InvalidInputError: front and hind centroids coincide, or the single foot lies on the line.
    """
    s = as_stance(stance)
    i = leg_index(leg)
    single = support_roles(i)[0]
    hind = 0.5 * (s[2] + s[3])
    front = 0.5 * (s[0] + s[1])
    axis = front - hind
    n = math.sqrt(float(axis @ axis))
    if n < 1e-9:
        raise InvalidInputError("stance", "front and hind foot centroids coincide", s.tolist())
    x = axis / n
    d = s[single] - hind
    closest = hind + (d @ x) * x
    y = closest - s[single]
    y[2] *= 0.5
    y -= (y @ x) * x
    ny = math.sqrt(float(y @ y))
    if ny < 1e-9:
        raise InvalidInputError("stance", "the single foot lies on the hind-front centroid line", s.tolist())
    y /= ny
    z = np.cross(x, y)
    if z[2] < 0.0:
        y, z = -y, -z
    return np.column_stack([x, y, z])


slerp_xyzw = slerp_quaternion_xyzw  # spherical interpolation (x, y, z, w), stack.dog.model


def rotation_angle_rad(q0: Any, q1: Any) -> float:
    """Angle [rad] of the rotation between two unit quaternions (x, y, z, w), in [0, pi]."""
    a = np.asarray(q0, dtype=np.float64)
    b = np.asarray(q1, dtype=np.float64)
    dot = abs(float(a @ b) / (np.linalg.norm(a) * np.linalg.norm(b)))
    return 2.0 * math.acos(min(1.0, dot))


# --------------------------------------------------------------------------- positions
def b1_point(stance: Any, leg: Any, config: BodyTargetConfig = BodyTargetConfig()) -> np.ndarray:
    """``(3,)`` weighted average [m] of the single, action and nonaction feet of a step of ``leg``
    (appendix A.2, B1 in x-y; its z is the feet's weighted height, not a body height)."""
    s = as_stance(stance)
    roles = support_roles(leg_index(leg))
    return config.weights @ s[list(roles)]


def margin_interval(p0: Any, p1: Any, triangle: Any, margin_m: float) -> tuple[float, float] | None:
    """The fractions ``(s_lo, s_hi)`` of the segment ``p0 + s (p1 - p0)``, ``s`` in [0, 1], whose
    points are inside ``triangle (3, >=2)`` by at least ``margin_m`` [m] in x-y; None if none is.

    Exact: each edge's signed distance is linear in ``s``, so the set is an interval.
    """
    a = np.asarray(p0, dtype=np.float64)[:2]
    b = np.asarray(p1, dtype=np.float64)[:2]
    t = np.asarray(triangle, dtype=np.float64)[:, :2]
    d0 = float(triangle_margin(a, t))
    d1 = float(triangle_margin(b, t))
    if not (math.isfinite(d0) and math.isfinite(d1)):
        return None
    # signed distances to each edge at both ends (triangle_margin is their minimum)
    cross = (t[1, 0] - t[0, 0]) * (t[2, 1] - t[0, 1]) - (t[1, 1] - t[0, 1]) * (t[2, 0] - t[0, 0])
    orient = 1.0 if cross >= 0.0 else -1.0
    lo, hi = 0.0, 1.0
    for u, v in ((t[0], t[1]), (t[1], t[2]), (t[2], t[0])):
        e = v - u
        length = math.hypot(e[0], e[1])
        if length < _EPS:
            return None
        da = orient * (e[0] * (a[1] - u[1]) - e[1] * (a[0] - u[0])) / length
        db = orient * (e[0] * (b[1] - u[1]) - e[1] * (b[0] - u[0])) / length
        slope = db - da
        if abs(slope) < _EPS:
            if da < margin_m - 1e-12:
                return None
            continue
        s = (margin_m - da) / slope
        if slope > 0.0:
            lo = max(lo, s)
        else:
            hi = min(hi, s)
    if lo > hi:
        return None
    return lo, hi


def entry_point(b0: Any, b1: Any, triangle: Any, margin_m: float) -> tuple[np.ndarray, float, bool]:
    """B1' (appendix A.2): the first point of the segment B0 -> B1 inside ``triangle`` by
    ``margin_m`` [m] (x-y). B0 itself if it already is. If no point of the segment is, B1.

    Returns ``(point (3,), fraction along B0 -> B1, reached)``; ``reached`` is False in the last case.
    """
    p0 = np.asarray(b0, dtype=np.float64)
    p1 = np.asarray(b1, dtype=np.float64)
    iv = margin_interval(p0, p1, triangle, margin_m)
    if iv is None:
        return p1.copy(), 1.0, False
    s = iv[0]
    return p0 + s * (p1 - p0), s, True


def exit_point(b1_prime: Any, b2: Any, triangle: Any, margin_m: float) -> tuple[np.ndarray, float]:
    """B2' (appendix A.2): the last point of the segment B1' -> B2 still inside ``triangle`` by
    ``margin_m`` [m] (x-y): B2 if the whole segment is. If B1' itself is not inside by the margin
    (B1' fell back to B1), the last point of the segment that is, or B1' if none is.

    Returns ``(point (3,), fraction along B1' -> B2)``.
    """
    p0 = np.asarray(b1_prime, dtype=np.float64)
    p1 = np.asarray(b2, dtype=np.float64)
    iv = margin_interval(p0, p1, triangle, margin_m)
    if iv is None:
        return p0.copy(), 0.0
    s = iv[1]
    return p0 + s * (p1 - p0), s


def body_height_m(heightmap: Heightmap, position_xy: Any, rotation: Any, config: BodyTargetConfig = BodyTargetConfig(),
                  *, fallback_ground_m: float | None = None) -> float:
    """Appendix A.2: desired height [m] of the body origin: the mean terrain height under the
    config's sample points of the body frame (placed at ``position_xy`` with ``rotation``) plus
    the nominal body height. Samples off the map are skipped; if all are, ``fallback_ground_m``
    (required then) is the ground height."""
    xy = np.asarray(position_xy, dtype=np.float64)[:2]
    R = np.asarray(rotation, dtype=np.float64)
    z = body_heights_m(heightmap, xy[None], R[None], config, fallback_ground_m=fallback_ground_m)[0]
    if not math.isfinite(z):
        raise InvalidInputError("position_xy", "no height sample of the body lies on the heightmap", xy.tolist())
    return float(z)


def body_heights_m(heightmap: Heightmap, positions_xy: Any, rotations: Any, config: BodyTargetConfig = BodyTargetConfig(),
                   *, fallback_ground_m: float | None = None) -> np.ndarray:
    """:func:`body_height_m` for ``(N, >=2)`` positions and ``(N, 3, 3)`` rotations at once
    (the footstep planner checks reachability at the heights the step execution will use);
    ``(N,)`` [m], NaN where no sample lies on the map and there is no fallback."""
    xy = np.asarray(positions_xy, dtype=np.float64)[:, :2]
    R = np.asarray(rotations, dtype=np.float64)
    pts = np.asarray(config.height_samples_in_body_m, dtype=np.float64)
    world = xy[:, None, :] + np.einsum("nij,kj->nki", R[:, :2, :2], pts)
    h = heightmap.height_at(world)
    ok = np.isfinite(h)
    count = ok.sum(axis=1)
    ground = np.where(count > 0, np.where(ok, h, 0.0).sum(axis=1) / np.maximum(count, 1), np.nan)
    if fallback_ground_m is not None:
        ground = np.where(count > 0, ground, float(fallback_ground_m))
    z = ground + config.nominal_body_height_m
    if config.min_body_clearance_m is not None:
        z = np.maximum(z, _box_clearance_heights(heightmap, xy, R, config.min_body_clearance_m))
    return z


def box_underside_in_world(positions_xy: Any, rotations: Any, params: Any = PARAMETERS) -> tuple[np.ndarray, np.ndarray]:
    """Sample points of the body box's underside (a 9 x 5 grid over its footprint) for body
    origins at ``positions_xy (N, >=2)`` with ``rotations (N, 3, 3)``: ``(xy (N, 45, 2), dz (N, 45))``,
    their world x-y [m] and their height relative to the body origin [m]. Roll and pitch count: a
    body pitched 0.2 rad nose-down lowers its front underside corners by ~3.4 cm. The one box
    geometry of the footstep planner's clearance check and the executor's height rule."""
    xy = np.asarray(positions_xy, dtype=np.float64)[:, :2]
    R = np.asarray(rotations, dtype=np.float64)
    offsets = np.einsum("nij,kj->nki", R, box_underside_in_body(params))
    return xy[:, None, :] + offsets[:, :, :2], offsets[:, :, 2]


def box_underside_in_body(params: Any = PARAMETERS) -> np.ndarray:
    """``(45, 3)`` the sample points of the body box's underside in the body frame [m]: a 9 x 5
    grid over its footprint, at half the box's height below the body origin."""
    length, width, height = params.body_size_m
    return np.column_stack([_UNDERSIDE_GRID * np.array([0.5 * length, 0.5 * width]),
                            np.full(len(_UNDERSIDE_GRID), -0.5 * height)])


def _box_clearance_heights(heightmap: Heightmap, xy: np.ndarray, R: np.ndarray, clearance_m: float) -> np.ndarray:
    """``(N,)`` the lowest body-origin heights [m] at which the body box's underside (with the
    body's roll and pitch) clears the terrain under it by ``clearance_m``; -inf off the map."""
    under, dz = box_underside_in_world(xy, R)
    return (heightmap.height_at(under, outside=-np.inf) - dz).max(axis=1) + float(clearance_m)


_UNDERSIDE_GRID = np.array([(u, v) for u in np.linspace(-1.0, 1.0, 9) for v in np.linspace(-1.0, 1.0, 5)])


def _target_pose(heightmap: Heightmap, stance_now: np.ndarray, stance_feet: np.ndarray, leg: int,
                 config: BodyTargetConfig) -> BodyPose:
    """B1-type pose: x-y from the weighted support feet of ``stance_now``, rotation from the feet
    ``stance_feet`` (the stance the step leaves), height from the terrain."""
    xy = b1_point(stance_now, leg, config)[:2]
    R = body_rotation_from_feet(stance_feet, leg)
    support = stance_now[list(support_legs(leg))]
    fallback = float(support[:, 2].mean()) - PARAMETERS.foot_radius_m
    if config.height_reference == "feet":
        # the footstep planner's rule: the feet's mean ground (foot centres less the radius) plus
        # the nominal height, raised like the terrain rule until the box clears the terrain
        z = float(stance_now[:, 2].mean()) - PARAMETERS.foot_radius_m + config.nominal_body_height_m
        if config.min_body_clearance_m is not None:
            z = max(z, float(_box_clearance_heights(heightmap, xy[None], R[None], config.min_body_clearance_m)[0]))
    else:
        z = body_height_m(heightmap, xy, R, config, fallback_ground_m=fallback)
    return BodyPose.from_rotation(np.array([xy[0], xy[1], z]), R)


def step_body_targets(
    heightmap: Heightmap,
    stance: Any,
    leg: Any,
    target: Any,
    *,
    body_start: BodyPose,
    next_target: Any = None,
    config: BodyTargetConfig = BodyTargetConfig(),
) -> StepBodyTargets:
    """The five body targets of a step of ``leg`` from ``stance (4, 3)`` to ``target (3,)``
    (appendix A.2, fig. A.1). ``next_target (3,)``: the likely next step's foothold if the plan
    knows it (else that leg is assumed to stay where it stands, for B2's orientation)."""
    if not isinstance(heightmap, Heightmap):
        raise InvalidInputError("heightmap", "must be a Heightmap", type(heightmap).__name__)
    if not isinstance(body_start, BodyPose):
        raise InvalidInputError("body_start", "must be a BodyPose", type(body_start).__name__)
    if not isinstance(config, BodyTargetConfig):
        raise InvalidInputError("config", "must be a BodyTargetConfig", type(config).__name__)
    s = as_stance(stance)
    i = leg_index(leg)
    after = stance_after(s, i, target)
    nxt = next_leg(i, config.gait_order)
    if next_target is None:
        after_next = after
    else:
        after_next = stance_after(after, nxt, next_target)

    b0 = body_start
    b1 = _target_pose(heightmap, s, after, i, config)
    b2 = _target_pose(heightmap, after, after_next, nxt, config)
    tri = s[list(support_legs(i))]

    p1p, f1, reached = entry_point(b0.position_in_world, b1.position_in_world, tri, config.entry_margin_m)
    q1p = slerp_xyzw(b0.quaternion_xyzw, b1.quaternion_xyzw, f1)
    b1p = BodyPose(position_in_world=p1p, quaternion_xyzw=q1p)
    p2p, f2 = exit_point(p1p, b2.position_in_world, tri, config.exit_margin_m)
    q2p = slerp_xyzw(q1p, b2.quaternion_xyzw, f2)
    b2p = BodyPose(position_in_world=p2p, quaternion_xyzw=q2p)
    tri_ro = tri.copy()
    tri_ro.setflags(write=False)
    return StepBodyTargets(
        b0=b0, b1=b1, b1_prime=b1p, b2=b2, b2_prime=b2p, leg=i, support_triangle=tri_ro,
        entry_fraction=float(f1), exit_fraction=float(f2), entry_reached=bool(reached),
        b1_prime_margin_m=float(triangle_margin(p1p, tri)), b2_prime_margin_m=float(triangle_margin(p2p, tri)),
    )
