"""The LittleDog footstep model for :mod:`planners.footstep` (thesis §3.4.1, after Chestnutt [10]).

State: the four foot-sphere centres during stance (``(4, 3)``, :mod:`stack.walk.stance`). From a
stance, the next leg of the gait sequence (:data:`~stack.walk.stance.GAIT_ORDER`) may step to a
discrete set of displacements around its nominal position in the *stance frame* (origin: the
centroid of the four feet in x-y; x axis: from the hind feet's centroid to the front feet's), or
step in place. Each displaced point is moved to the best foothold within ``snap_radius_m``
(Chestnutt's local foothold adjustment) on a foothold cost map precomputed over the heightmap
grid, and the foot centre's z is where the foot sphere rests on the terrain there.

A candidate is valid when

* its foothold is valid: on the map and within the slope, roughness and edge limits;
* it keeps ``min_foot_separation_m`` from the other three feet (no foot collisions);
* the safety monitor's rules hold (:func:`~stack.walk.stance.check_steps`: the support triangle's
  in-circle and the probable next step's >= 4 cm, diagonal feet <= 36 cm);
* the legs reach through the IK (:func:`~stack.dog.kinematics.stance_ik`, one call for all
  candidates) at four nominal body poses (appendix A.2, :func:`nominal_body_poses`): *lift-off*
  (the stance before the step, the body just inside the support triangle on its way to the
  body target B1, a weighted average of the support feet: B1'), *touchdown* (the stance after
  the step, the body at the last point towards the next step's B1 still inside the current
  support triangle, B2'),
  *rest* (the stance after the step, the body over its centroid) and the *next lift-off* (the
  next step's B1' from the stance after this one: a look-ahead that keeps the search out of
  stances the next leg cannot leave). The body stands ``nominal_body_height_m`` above the mean
  foot-centre height, its x axis from the hind feet's centroid to the front feet's and its y
  axis from the right feet to the left.

Cost of a step (beyond the planner's unit step cost): the foothold's cost, the snap-distance cost
and a heading cost (the stance frame's yaw away from the bearing to the goal); a step in place
pays no foothold cost. Heuristic: the centroid's distance to the goal circle over the body's
advance per step, ``max_stride_m / 4``.

Foothold features, on the *resting surface* ``R(x, y)`` (the foot-sphere centre's height when it
rests on the terrain at x-y: smoother than the terrain, and a crevice that wedges the foot is a
flat minimum of it): slope = tilt of a plane fitted to ``R`` over the foot window (the contact
normal's tilt), roughness = RMS residual of that fit, edge = the largest change of ``R`` within
``edge_radius_m`` (how far the foot drops or climbs if it lands that far off). All three are
box / disc filters over the grid (``scipy.ndimage``); the resting heights come from a numba kernel
(the same surface samples as :func:`stack.dog.pybullet_backend.resting_foot_heights`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numba as nb
import numpy as np
from scipy import ndimage as ndi

from planners.footstep import FootstepPlan, FootstepPlannerConfig, plan_footsteps
from stack.dog.kinematics import _ik_leg_kernel, _scalar_constant_array
from stack.dog.model import PARAMETERS, DogParameters
from stack.errors import InvalidInputError
from stack.terrain.heightmap import Heightmap
from stack.terrain.queries import surface_height_kernel
from stack.walk.body_targets import BodyTargetConfig, body_heights_m, box_underside_in_body
from stack.walk.stance import FL, FR, GAIT_ORDER, HL, HR, SafetyConfig, support_legs, support_roles

__all__ = [
    "FootholdConfig",
    "FootholdMap",
    "LittleDogFootstepModel",
    "foothold_map",
    "resting_heights",
    "standing_stance",
    "stance_frames",
    "nominal_body_poses",
    "POSE_NAMES",
    "plan_crossing",
]

_FRONT = np.array([FL, FR])
_HIND = np.array([HL, HR])
_LEFT = np.array([FL, HL])
_RIGHT = np.array([FR, HR])
_SUPPORT = np.array([support_legs(i) for i in range(4)])  # (4, 3)
_ROLES = np.array([support_roles(i) for i in range(4)])  # (4, 3): single, action, nonaction
#: The heading cost fades out linearly within this distance of the goal (where the bearing to
#: the goal is no longer meaningful) [m].
_HEADING_FADE_M = 0.1
#: leg -> (front/hind sign, left/right sign) of its nominal position in the stance frame
_LEG_SIGNS = np.array([[1.0, 1.0], [1.0, -1.0], [-1.0, 1.0], [-1.0, -1.0]])
_LATERAL_SCALE_M = 0.03
_CONTACT_SLOPE_REF_RAD = 0.6  # the contact slope at which contact_slope_cost is paid in full  # the lateral offset at which lateral_cost is paid in full


def _positive(name: str, value: Any, *, allow_zero: bool = False) -> None:
    ok = not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value)
    ok = ok and (value >= 0 if allow_zero else value > 0)
    if not ok:
        raise InvalidInputError(name, "must be a finite number " + (">= 0" if allow_zero else "> 0"), value)


@dataclass(frozen=True, kw_only=True)
class FootholdConfig:
    """The footstep model's parameters (reasons and measurements: ``docs/footstep_planner.md``).

    Foothold features and limits (on the resting surface, see the module docstring):
        slope_limit_rad: steepest contact-normal tilt; 0.5 rad (28.6 deg), inside the friction
            cone of the foot (0.8 -> 38.7 deg) with a margin for slips.
        roughness_limit_m: RMS residual of the plane fit over the foot window; 0.004 m.
        edge_limit_m: largest change of the resting height within ``edge_radius_m``; 0.02 m (a
            foot landing ``edge_radius_m`` off climbs or drops at most 2 cm).
        foot_window_m: half width of the plane-fit window; 0.01 m (the foot radius).
        edge_radius_m: radius of the edge window; 0.015 m (the foot radius plus ~5 mm of
            placement error).
        slope_cost, roughness_cost, edge_cost: extra cost [steps] of a feature at its limit (the
            cost grows with the square of feature / limit); 0.3 each (a foothold at all three
            limits costs about one extra step).
        snap_radius_m: a displaced point moves to the cheapest valid foothold within this
            radius (Chestnutt's foothold adjustment); 0.02 m (covers the displacement set's 3 cm
            lattice but for its cells' corners; without it modular-rocks crossings took 4.5x the
            expansions and 5 more steps).
        snap_distance_cost: extra cost [steps] of moving a full ``snap_radius_m``; 0.1 (prefers
            the displaced point among near-equal footholds).
        heading_cost: extra cost [steps per rad] of the stance frame's yaw after the step away
            from the bearing to the goal; 2.0 (keeps the robot facing the goal: without it the
            lateral offsets let the stance turn and shear into dead ends and most crossings ran
            out of time; 0.5 took 8-30x the expansions).

    Displacement set (stance frame, relative to the leg's nominal position) [m]:
        forward_m: forward strides; (0.03, 0.06, 0.09, 0.12, 0.15).
        backward_m: backward steps; (-0.03,).
        lateral_m: sideways offsets combined with every fore-aft value (0 included);
            (-0.03, 0.0, 0.03).
        max_stride_m: the stride the heuristic credits each foot with per gait cycle [m] (the
            body advances ``max_stride_m / 4`` per step: each foot moves once in four steps);
            0.18. Plans stride 15-16.5 cm on average and 21-27 cm at most: 0.18 keeps the
            estimate of the steps to go a little optimistic but close, which keeps the weighted
            search fast (0.22: up to 5.6x the expansions in the worst cases; 0.27, the
            displacement set's steady-state reach: modular-rocks searches ~30x longer, some
            failing; docs/footstep_planner.md).
        Every (fore-aft, lateral) pair with fore-aft in ``backward_m + (0,) + forward_m`` is a
        candidate, plus the step in place (the current foothold): 7 x 3 + 1 = 22.

    Nominal stance and body:
        nominal_half_length_m: fore-aft half distance of the nominal footprint; 0.0667 (the
            standing pose's feet, ``stack.dog.model``).
        nominal_half_width_m: lateral half distance; 0.08 (the standing pose's 0.0735 widened:
            the standing footprint's support triangles have a 4.09 cm in-circle, just above the
            safety rule's 4 cm; 0.08 gives 4.25 cm; plans are as fast and as long).
        nominal_body_height_m: body origin above the mean foot-centre height; 0.1354 (the
            standing pose: the step execution's 0.1457 above the terrain on flat ground).
        body_target_weights: weights of the *single*, *action* and *nonaction* support feet in
            the body target B1 (appendix A.2); (0.375, 0.375, 0.25), the step execution's
            (:class:`stack.walk.body_targets.BodyTargetConfig`): less sway than the centroid.
        body_support_margin_m: how far inside the support triangle the nominal body is at
            lift-off and touchdown (appendix A.2's "by some margin"); 0.015, the step
            execution's entry and exit margins.
        reach_slack_cost: *off by default*: extra cost [steps] of a step whose feet are reachable
            with ``reach_margin_m`` but not with ``reach_margin_m + reach_slack_m`` at one of its
            nominal poses (a soft preference for steps away from the legs' reach limit); 0.
        reach_slack_m: the extra push of that test [m]; 0.01.
        reach_margin_m: every foot must also be reachable when pushed this much farther from its
            hip (slack for slips and tracking errors); 0 (1 cm shortened the strides by ~2 cm and
            cost 3-4x the expansions on the rocks without fewer failed replans after 1 cm slips;
            docs/footstep_planner.md).
        min_foot_separation_m: smallest x-y distance between a foothold and the other feet;
            0.05 (two foot spheres plus the lower legs' capsules).
        check_ik: test reachability (switch off only to measure its effect).
        placement_tolerance_m: *our addition, off by default*: the slope feature of a foothold is
            the largest within this radius [m] (feet land ~1 cm off their footholds); 0.
        contact_slope_limit_rad: *our addition*: the steepest contact normal of the resting foot
            (the gradient of the resting surface, not its plane fit) within ``edge_radius_m`` may
            be at most this [rad]; 0.75 (43 deg; ``None``: off). Feet landed on rock rims with
            36-47 deg contact normals at the foot's centre (the friction cone of 0.8 is 38.7 deg)
            and slid off by 2-4 cm while carrying load. With the stance legs' static feedforward
            (``ExecutorConfig.stance_feedforward``), 20 starts per terrain without disturbances:
            modular rocks 7 -> 9 of 20 reached, truncated rocks 13 -> 17 of 20; 0.7 rad: 1 and 19
            of 20 (7 modular-rocks starts hit the planner's time limit), 0.8 rad: 7 of 20 modular.
            Before the feedforward, limits of 0.5-0.6 rad left no plan on the modular rocks.
        contact_slope_cost: *off by default*: extra cost [steps] of a 0.6 rad (34 deg) steepest
            contact normal, growing with the square; 0. Limit 0.9 with cost 0.5 planned in
            1.3-4.7 s unloaded but hit the 5 s limit from every start of the experiment (before
            the feedforward; ``docs/walking.md``).
        lateral_cost: *our addition*: extra cost [steps] of a foothold 3 cm sideways off the leg's
            nominal line in the stance frame (grows with the square); 0.3. Without it the stance
            sheared step by step (lateral offsets + snapping) until, after a slip, no step from it
            was safe and reachable.
        max_step_over_m: *our addition*: the terrain between lift-off and touch-down may rise at
            most this above the higher foothold's ground [m]: the flight foot swings over it; 0.05
            (the leg's reach above the feet at walking height; ``None``: off). Without it the
            planner stepped over a 40 cm wall.
        min_body_clearance_m: *our addition*: at the step's touch-down and rest poses the body
            box's underside clears the highest terrain under it by this [m]; 0.005 (the box is
            0.14 m tall around the body origin, its underside ~7.6 cm above the feet's ground;
            rocks reach 7 cm; ``None``: off). Body contact is a fall (``docs/dog_backend.md``).
        drop_limit_m: *our addition*: a stricter limit [m] on the downward side of the edge
            feature alone: how far the resting surface falls within ``edge_radius_m`` (a foot that
            lands that far off a dome's top slides down its flank; the upward side, a crevice
            that may wedge the foot and its shin, keeps ``edge_limit_m``); 0.012 (modular rocks
            without disturbances: 0 -> 2 of 20 crossings reached, mean progress 0.81 -> 0.90 m;
            truncated rocks 10 -> 9 of 20; ``None``: off).
        interior_cost: *our addition, off by default*: extra cost [steps] of a valid foothold
            within ``interior_radius_m`` of an invalid one (a soft preference for the inside of
            valid regions: feet land 4.7 mm off their footholds at the median, 8.4 mm at p90, and
            41 % of the landings on the modular rocks were on invalid cells; eroding the valid
            regions by 5 mm instead keeps a quarter of them and starves the planner); 0. At 0.3
            with a radius of 0.015 m, 800 paired modular-rocks crossings reached 84.6 % against
            83.0 % (p = 0.42) with 7 % fewer replans (``docs/walking.md``); at 1.0 the planner
            runs into its time limit.
        interior_radius_m: that distance [m] (cell centre to the nearest invalid cell's centre);
            0.01: the 4-neighbours on the 1 cm map the crossings plan on (the backend's terrain
            surface, ``PyBulletBackendConfig.terrain_resolution_m``; 0.015 adds the diagonal
            neighbours; on the registered 5 mm maps 0.0075 is the 8-neighbours).
        body_heights: *option, off*: the body-height rule of the nominal poses as the step
            execution's (appendix A.2: the mean terrain under body-frame points plus 0.1457 m,
            raised until the body box clears the terrain by 1 cm; e.g.
            ``BodyTargetConfig(nominal_body_height_m=NOMINAL_BODY_HEIGHT_M)``, equal to
            ``ExecutorConfig.body_targets``), so that reachability and clearance are checked at
            the heights the robot will stand at. ``None`` (default): ``nominal_body_height_m``
            above the mean foot-centre height. On the modular rocks the executed body stood 2.5 cm
            lower to 1.8 cm higher than that, but the executor's rule in the planner made replans
            after slips fail and did not reduce the falls (0 / 10 and 4 / 10 reached on the two
            rocks terrains against 0 / 10 and 6 / 10, no disturbances; ``docs/walking.md``).
        safety: the safety monitor's rules.
    """

    slope_limit_rad: float = 0.5
    roughness_limit_m: float = 0.004
    edge_limit_m: float = 0.02
    foot_window_m: float = 0.01
    edge_radius_m: float = 0.015
    slope_cost: float = 0.3
    roughness_cost: float = 0.3
    edge_cost: float = 0.3
    snap_radius_m: float = 0.02
    snap_distance_cost: float = 0.1
    heading_cost: float = 2.0
    forward_m: tuple[float, ...] = (0.03, 0.06, 0.09, 0.12, 0.15)
    backward_m: tuple[float, ...] = (-0.03,)
    lateral_m: tuple[float, ...] = (-0.03, 0.0, 0.03)
    max_stride_m: float = 0.18
    nominal_half_length_m: float = 0.0667
    nominal_half_width_m: float = 0.08
    nominal_body_height_m: float = 0.1354
    body_target_weights: tuple[float, float, float] = (0.375, 0.375, 0.25)
    body_support_margin_m: float = 0.015
    reach_margin_m: float = 0.0
    reach_slack_m: float = 0.01
    reach_slack_cost: float = 0.0
    min_foot_separation_m: float = 0.05
    check_ik: bool = True
    placement_tolerance_m: float = 0.0
    contact_slope_limit_rad: float | None = 0.75
    contact_slope_cost: float = 0.0
    lateral_cost: float = 0.3
    max_step_over_m: float | None = 0.05
    min_body_clearance_m: float | None = 0.005
    drop_limit_m: float | None = 0.012
    interior_cost: float = 0.0
    interior_radius_m: float = 0.01
    body_heights: BodyTargetConfig | None = None
    safety: SafetyConfig = SafetyConfig()

    def __post_init__(self) -> None:
        if self.drop_limit_m is not None:
            _positive("drop_limit_m", self.drop_limit_m)
        if self.contact_slope_limit_rad is not None:
            _positive("contact_slope_limit_rad", self.contact_slope_limit_rad)
        for name in ("slope_limit_rad", "roughness_limit_m", "edge_limit_m", "foot_window_m", "edge_radius_m",
                     "nominal_half_length_m", "nominal_half_width_m", "nominal_body_height_m", "max_stride_m"):
            _positive(name, getattr(self, name))
        for name in ("slope_cost", "roughness_cost", "edge_cost", "snap_radius_m", "snap_distance_cost",
                     "heading_cost", "body_support_margin_m", "reach_margin_m", "min_foot_separation_m",
                     "reach_slack_m", "reach_slack_cost", "interior_cost", "interior_radius_m"):
            _positive(name, getattr(self, name), allow_zero=True)
        if self.slope_limit_rad >= math.pi / 2:
            raise InvalidInputError("slope_limit_rad", "must be below pi/2", self.slope_limit_rad)
        for name, sign in (("forward_m", 1), ("backward_m", -1), ("lateral_m", 0)):
            values = getattr(self, name)
            if not isinstance(values, tuple) or not all(
                    isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in values):
                raise InvalidInputError(name, "must be a tuple of finite numbers [m]", values)
            if sign and not all(sign * v > 0 for v in values):
                raise InvalidInputError(name, "forward values must be > 0, backward values < 0", values)
        if not self.forward_m:
            raise InvalidInputError("forward_m", "needs at least one forward stride", self.forward_m)
        if 0.0 not in self.lateral_m:
            raise InvalidInputError("lateral_m", "must include 0 (straight ahead)", self.lateral_m)
        w = self.body_target_weights
        if not isinstance(w, tuple) or len(w) != 3 or not all(
                isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0 for v in w):
            raise InvalidInputError("body_target_weights", "must be three positive numbers", w)
        if not isinstance(self.check_ik, bool):
            raise InvalidInputError("check_ik", "must be a bool", self.check_ik)
        if not isinstance(self.safety, SafetyConfig):
            raise InvalidInputError("safety", "must be a SafetyConfig", type(self.safety).__name__)
        if tuple(self.safety.gait_order) != GAIT_ORDER:
            raise InvalidInputError("safety.gait_order", "must be the planner's gait GAIT_ORDER", self.safety.gait_order)

    def displacements(self) -> np.ndarray:
        """``(M, 2)`` the (fore-aft, lateral) displacements in the stance frame [m] (no step in place)."""
        fore = (*self.backward_m, 0.0, *self.forward_m)
        return np.array([(dx, dy) for dx in fore for dy in self.lateral_m], dtype=np.float64)




# =========================================================================== resting surface
@nb.njit(cache=True)
def _resting_kernel(H, res, ox, oy, px, py, radius, spacing):  # pragma: no cover - compiled
    ny, nx = H.shape
    n = int(math.ceil(radius / spacing))
    r2 = radius * radius
    out = np.empty(px.shape[0])
    for k in range(px.shape[0]):
        best = -np.inf
        for a in range(-n, n + 1):
            du = a * spacing
            for b in range(-n, n + 1):
                dv = b * spacing
                d2 = du * du + dv * dv
                if d2 > r2:
                    continue
                fx = (px[k] + du - ox) / res
                fy = (py[k] + dv - oy) / res
                if not (fx >= 0.0 and fy >= 0.0 and fx <= nx - 1 and fy <= ny - 1):
                    best = np.nan
                    break
                ix = min(int(math.floor(fx)), nx - 2)
                iy = min(int(math.floor(fy)), ny - 2)
                tx = fx - ix
                ty = fy - iy
                if tx + ty <= 1.0:
                    h = H[iy, ix] + tx * (H[iy, ix + 1] - H[iy, ix]) + ty * (H[iy + 1, ix] - H[iy, ix])
                else:
                    h = (H[iy + 1, ix + 1] + (1.0 - tx) * (H[iy + 1, ix] - H[iy + 1, ix + 1])
                         + (1.0 - ty) * (H[iy, ix + 1] - H[iy + 1, ix + 1]))
                z = h + math.sqrt(r2 - d2)
                if z > best:
                    best = z
            if best != best:  # NaN: off the map
                break
        out[k] = best
    return out


def resting_heights(heightmap: Heightmap, xy_in_world: Any, radius_m: float, sample_spacing_m: float = 0.001) -> np.ndarray:
    """World z [m] of foot-sphere centres resting on the terrain at ``(K, 2)`` x-y points: the
    highest ``h(s) + sqrt(r^2 - |s - xy|^2)`` over surface samples ``s`` within the radius on a
    ``sample_spacing_m`` grid (the samples of :func:`stack.dog.pybullet_backend.resting_foot_heights`,
    without PyBullet). NaN where the disc leaves the map."""
    xy = np.ascontiguousarray(np.asarray(xy_in_world, dtype=np.float64).reshape(-1, 2))
    return _resting_kernel(heightmap.heights_m, float(heightmap.resolution_m), float(heightmap.origin_in_world[0]),
                           float(heightmap.origin_in_world[1]), np.ascontiguousarray(xy[:, 0]),
                           np.ascontiguousarray(xy[:, 1]), float(radius_m), float(sample_spacing_m))


# =========================================================================== foothold map
@dataclass(frozen=True, eq=False)
class FootholdMap:
    """The foothold features, costs and adjustment over the heightmap's grid points ``[iy, ix]``.

    Attributes:
        resting_m: foot-centre height resting at each grid point [m] (NaN near the border).
        slope_rad, roughness_m, edge_m: the features (see the module docstring).
        valid: usable footholds (within every limit and far enough from the border).
        cost: extra cost [steps] of each foothold (``inf`` where invalid).
        snap: flat index of the best valid foothold within the snap radius of each grid point
            (``-1``: none); ``snap_cost``: that foothold's cost plus the snap-distance cost.
    """

    resting_m: np.ndarray
    slope_rad: np.ndarray
    roughness_m: np.ndarray
    edge_m: np.ndarray
    valid: np.ndarray
    cost: np.ndarray
    snap: np.ndarray
    snap_cost: np.ndarray


def _disc(radius_cells: float) -> tuple[np.ndarray, np.ndarray]:
    n = int(math.floor(radius_cells + 1e-9))
    o = np.arange(-n, n + 1)
    dx, dy = np.meshgrid(o, o)
    keep = dx * dx + dy * dy <= radius_cells * radius_cells + 1e-9
    return dx[keep], dy[keep]


def foothold_map(heightmap: Heightmap, config: FootholdConfig = FootholdConfig(), params: DogParameters = PARAMETERS) -> FootholdMap:
    """Compute :class:`FootholdMap` over ``heightmap``'s grid (vectorised; ~0.1 s for 2.4 x 0.6 m
    at 5 mm; the crossings plan on the backend's 1 cm surface)."""
    H = heightmap.heights_m
    res = float(heightmap.resolution_m)
    ny, nx = H.shape
    X, Y = np.meshgrid(heightmap.x_m, heightmap.y_m)
    # Resting surface (2 mm disc samples: the features need no finer; targets use 1 mm).
    R = resting_heights(heightmap, np.stack([X.ravel(), Y.ravel()], axis=1), params.foot_radius_m,
                        sample_spacing_m=0.002).reshape(ny, nx)
    nan = np.isnan(R)
    Rf = np.where(nan, np.nanmin(R) if not nan.all() else 0.0, R)
    # Plane fit of R over a (2n+1)^2 window: slope and RMS residual.
    n = max(1, int(round(config.foot_window_m / res)))
    o = np.arange(-n, n + 1) * res
    U, V = np.meshgrid(o, o)  # [j, i]: U along x (columns), V along y (rows)
    count = float(U.size)
    euu = float((U * U).mean())
    mean = ndi.uniform_filter(Rf, 2 * n + 1, mode="nearest")
    mean2 = ndi.uniform_filter(Rf * Rf, 2 * n + 1, mode="nearest")
    gx = ndi.correlate(Rf, U / count, mode="nearest") / euu
    gy = ndi.correlate(Rf, V / count, mode="nearest") / euu
    slope = np.arctan(np.hypot(gx, gy))
    rough = np.sqrt(np.maximum(mean2 - mean * mean - (gx * gx + gy * gy) * euu, 0.0))
    # Edges: largest change of R within the edge radius.
    ddx, ddy = _disc(config.edge_radius_m / res)
    ne = int(np.abs(ddx).max()) if ddx.size else 0
    foot = np.zeros((2 * ne + 1, 2 * ne + 1), dtype=bool)
    foot[ddy + ne, ddx + ne] = True
    drop = Rf - ndi.minimum_filter(Rf, footprint=foot, mode="nearest")
    edge = np.maximum(ndi.maximum_filter(Rf, footprint=foot, mode="nearest") - Rf, drop)
    # Border: every window must lie on the map (and the resting disc).
    border = max(n, ne) + int(math.ceil(params.foot_radius_m / res))
    inside = np.zeros((ny, nx), dtype=bool)
    if ny > 2 * border and nx > 2 * border:
        inside[border:ny - border, border:nx - border] = True
    inside &= ~ndi.binary_dilation(nan, structure=foot) if nan.any() else True
    # Contact slope: the sphere's contact normal is the normal of the resting surface R, whose
    # kinks at rock rims the plane fit smooths away; the steepest contact within the edge radius
    # (placement error) must stay inside the friction cone with a margin.
    if config.contact_slope_limit_rad is not None:
        gyc, gxc = np.gradient(Rf, res)
        contact = ndi.maximum_filter(np.arctan(np.hypot(gxc, gyc)), footprint=foot, mode="nearest")
    else:
        contact = np.zeros_like(Rf)
    if config.placement_tolerance_m > 0.0:
        # a foot landing up to the tolerance off its foothold must still find an acceptable slope
        px, py = _disc(config.placement_tolerance_m / res)
        npx = int(np.abs(px).max()) if px.size else 0
        tol = np.zeros((2 * npx + 1, 2 * npx + 1), dtype=bool)
        tol[py + npx, px + npx] = True
        slope = ndi.maximum_filter(slope, footprint=tol, mode="nearest")
    valid = inside & (slope <= config.slope_limit_rad) & (rough <= config.roughness_limit_m) & (edge <= config.edge_limit_m)
    if config.drop_limit_m is not None:
        valid &= drop <= config.drop_limit_m
    if config.contact_slope_limit_rad is not None:
        valid &= contact <= config.contact_slope_limit_rad
    cost = (config.slope_cost * (slope / config.slope_limit_rad) ** 2
            + config.roughness_cost * (rough / config.roughness_limit_m) ** 2
            + config.edge_cost * (edge / config.edge_limit_m) ** 2
            + config.contact_slope_cost * (contact / _CONTACT_SLOPE_REF_RAD) ** 2)
    if config.interior_cost > 0.0 and config.interior_radius_m > 0.0 and valid.any():
        # distance [m] of each valid cell's centre to the nearest invalid cell's centre
        to_invalid = ndi.distance_transform_edt(valid) * res
        cost = cost + config.interior_cost * (to_invalid <= config.interior_radius_m + 1e-9)
    cost = np.where(valid, cost, np.inf)
    # Foothold adjustment: the cheapest valid foothold within the snap radius (first in disc
    # order on ties: deterministic).
    sx, sy = _disc(config.snap_radius_m / res)
    dist = np.hypot(sx, sy) * res
    order = np.lexsort((np.arctan2(sy, sx), dist))  # nearest first
    sx, sy, dist = sx[order], sy[order], dist[order]
    pad = int(max(np.abs(sx).max(), np.abs(sy).max())) if sx.size else 0
    padded = np.pad(cost, pad, constant_values=np.inf)
    best = np.full((ny, nx), np.inf)
    snap = np.full((ny, nx), -1, dtype=np.int64)
    flat = np.arange(ny * nx).reshape(ny, nx)
    padded_idx = np.pad(flat, pad, constant_values=-1)
    scale = config.snap_distance_cost / config.snap_radius_m if config.snap_radius_m > 0 else 0.0
    for ox_, oy_, d in zip(sx.tolist(), sy.tolist(), dist.tolist()):
        c = padded[pad + oy_:pad + oy_ + ny, pad + ox_:pad + ox_ + nx] + scale * d
        better = c < best
        best = np.where(better, c, best)
        snap = np.where(better, padded_idx[pad + oy_:pad + oy_ + ny, pad + ox_:pad + ox_ + nx], snap)
    for a in (R, slope, rough, edge, valid, cost, snap, best):
        a.setflags(write=False)
    return FootholdMap(resting_m=R, slope_rad=slope, roughness_m=rough, edge_m=edge, valid=valid, cost=cost,
                       snap=snap, snap_cost=best)


# =========================================================================== stance geometry
def stance_frames(stances: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Stance frames of ``(..., 4, 3)`` stances: origin ``(..., 2)`` (the feet's x-y centroid)
    and yaw ``(...)`` [rad] (hind feet's centroid -> front feet's)."""
    s = np.asarray(stances, dtype=np.float64)
    if s.shape[-2:] != (4, 3) and s.shape[-2:] != (4, 2):
        raise InvalidInputError("stances", "must have shape (..., 4, 3) or (..., 4, 2) [m]", s.shape)
    flat = np.ascontiguousarray(s.reshape(-1, 4, s.shape[-1]))
    origin = np.empty((flat.shape[0], 2))
    yaw = np.empty(flat.shape[0])
    _stance_frames_kernel(flat, origin, yaw)
    return origin.reshape(*s.shape[:-2], 2), yaw.reshape(s.shape[:-2])


@nb.njit(cache=True)
def _stance_frames_kernel(s, origin, yaw):  # pragma: no cover - compiled
    """:func:`stance_frames` of ``(N, 4, >=2)`` stances, numpy's means in numpy's order."""
    for n in range(s.shape[0]):
        origin[n, 0] = (s[n, 0, 0] + s[n, 1, 0] + s[n, 2, 0] + s[n, 3, 0]) / 4.0
        origin[n, 1] = (s[n, 0, 1] + s[n, 1, 1] + s[n, 2, 1] + s[n, 3, 1]) / 4.0
        dx = (s[n, 0, 0] + s[n, 1, 0]) / 2.0 - (s[n, 2, 0] + s[n, 3, 0]) / 2.0  # FL, FR - HL, HR
        dy = (s[n, 0, 1] + s[n, 1, 1]) / 2.0 - (s[n, 2, 1] + s[n, 3, 1]) / 2.0
        yaw[n] = math.atan2(dy, dx)


def _body_rotations(stances: np.ndarray) -> np.ndarray:
    """``(..., 3, 3)`` nominal body orientations (appendix A.2): x from the hind feet's centroid to
    the front feet's, y from the right feet's to the left feet's (its z halved to reduce roll),
    orthonormalised."""
    s = np.asarray(stances, dtype=np.float64)
    x = s[..., _FRONT, :].mean(axis=-2) - s[..., _HIND, :].mean(axis=-2)
    x = x / np.linalg.norm(x, axis=-1, keepdims=True)
    y = s[..., _LEFT, :].mean(axis=-2) - s[..., _RIGHT, :].mean(axis=-2)
    y = y * np.array([1.0, 1.0, 0.5])
    y = y - np.sum(y * x, axis=-1, keepdims=True) * x
    y = y / np.linalg.norm(y, axis=-1, keepdims=True)
    z = np.cross(x, y)
    return np.stack([x, y, z], axis=-1)


@nb.njit(cache=True)
def _rotation_into(s, out):  # pragma: no cover - compiled
    """:func:`_body_rotations` of one stance ``s (4, 3)`` into ``out (3, 3)``."""
    x0 = 0.5 * (s[0, 0] + s[1, 0] - s[2, 0] - s[3, 0])
    x1 = 0.5 * (s[0, 1] + s[1, 1] - s[2, 1] - s[3, 1])
    x2 = 0.5 * (s[0, 2] + s[1, 2] - s[2, 2] - s[3, 2])
    n = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
    x0, x1, x2 = x0 / n, x1 / n, x2 / n
    y0 = 0.5 * (s[0, 0] + s[2, 0] - s[1, 0] - s[3, 0])
    y1 = 0.5 * (s[0, 1] + s[2, 1] - s[1, 1] - s[3, 1])
    y2 = 0.25 * (s[0, 2] + s[2, 2] - s[1, 2] - s[3, 2])
    d = y0 * x0 + y1 * x1 + y2 * x2
    y0, y1, y2 = y0 - d * x0, y1 - d * x1, y2 - d * x2
    n = math.sqrt(y0 * y0 + y1 * y1 + y2 * y2)
    y0, y1, y2 = y0 / n, y1 / n, y2 / n
    out[0, 0], out[1, 0], out[2, 0] = x0, x1, x2
    out[0, 1], out[1, 1], out[2, 1] = y0, y1, y2
    out[0, 2], out[1, 2], out[2, 2] = x1 * y2 - x2 * y1, x2 * y0 - x0 * y2, x0 * y1 - x1 * y0


@nb.njit(cache=True)
def _edge_dists(px, py, tri, sup, out):  # pragma: no cover - compiled
    """Signed x-y distances (positive inside) of ``(px, py)`` to the edge lines of the triangle of
    feet ``tri[sup[0..2]]`` into ``out (3,)``."""
    ax, ay = tri[sup[0], 0], tri[sup[0], 1]
    bx, by = tri[sup[1], 0], tri[sup[1], 1]
    cx, cy = tri[sup[2], 0], tri[sup[2], 1]
    orient = 1.0 if (bx - ax) * (cy - ay) - (by - ay) * (cx - ax) >= 0.0 else -1.0
    for e in range(3):
        if e == 0:
            ux, uy, vx, vy = ax, ay, bx, by
        elif e == 1:
            ux, uy, vx, vy = bx, by, cx, cy
        else:
            ux, uy, vx, vy = cx, cy, ax, ay
        ex, ey = vx - ux, vy - uy
        length = max(math.sqrt(ex * ex + ey * ey), 1e-12)
        out[e] = orient * (ex * (py - uy) - ey * (px - ux)) / length


@nb.njit(cache=True)
def _enter(p0x, p0y, p1x, p1y, tri, sup, margin, d0, d1):  # pragma: no cover - compiled
    """First point on ``p0 -> p1`` inside the triangle by ``margin`` (``p1`` should be)."""
    _edge_dists(p0x, p0y, tri, sup, d0)
    _edge_dists(p1x, p1y, tri, sup, d1)
    t = 0.0
    for e in range(3):
        if d0[e] < margin:
            den = d1[e] - d0[e]
            te = (margin - d0[e]) / den if den > 1e-15 else 1.0
            t = max(t, te)
    t = min(max(t, 0.0), 1.0)
    return p0x + t * (p1x - p0x), p0y + t * (p1y - p0y)


@nb.njit(cache=True)
def _leave(p0x, p0y, p1x, p1y, tri, sup, margin, d0, d1):  # pragma: no cover - compiled
    """Last point on ``p0 -> p1`` inside the triangle by ``margin`` (``p0`` should be)."""
    _edge_dists(p0x, p0y, tri, sup, d0)
    _edge_dists(p1x, p1y, tri, sup, d1)
    t = 1.0
    for e in range(3):
        if d1[e] < margin:
            den = d0[e] - d1[e]
            te = (d0[e] - margin) / den if den > 1e-15 else 0.0
            t = min(t, te)
    t = min(max(t, 0.0), 1.0)
    return p0x + t * (p1x - p0x), p0y + t * (p1y - p0y)


@nb.njit(cache=True)
def _step_poses(s, leg, nxt, targets, support, roles, weights, margin, height, pos, rot, feet):  # pragma: no cover - compiled
    """Nominal body poses of a step (see :func:`nominal_body_poses`) for ``K`` targets: row 0 is
    lift-off, rows ``1 + 3k + (0, 1, 2)`` touchdown, rest and the next step's lift-off of target
    ``k``. Fills ``pos (1 + 3K, 3)``, ``rot (1 + 3K, 3, 3)`` and ``feet (1 + 3K, 4, 3)``."""
    d0 = np.empty(3)
    d1 = np.empty(3)
    sup = support[leg]
    sup2 = support[nxt]
    cx = 0.25 * (s[0, 0] + s[1, 0] + s[2, 0] + s[3, 0])
    cy = 0.25 * (s[0, 1] + s[1, 1] + s[2, 1] + s[3, 1])
    cz = 0.25 * (s[0, 2] + s[1, 2] + s[2, 2] + s[3, 2])
    ro = roles[leg]
    ro2 = roles[nxt]
    tx = weights[0] * s[ro[0], 0] + weights[1] * s[ro[1], 0] + weights[2] * s[ro[2], 0]
    ty = weights[0] * s[ro[0], 1] + weights[1] * s[ro[1], 1] + weights[2] * s[ro[2], 1]
    b1x, b1y = _enter(cx, cy, tx, ty, s, sup, margin, d0, d1)
    pos[0, 0], pos[0, 1], pos[0, 2] = b1x, b1y, cz + height
    _rotation_into(s, rot[0])
    feet[0] = s
    after = np.empty((4, 3))
    for k in range(targets.shape[0]):
        after[:] = s
        after[leg, 0], after[leg, 1], after[leg, 2] = targets[k, 0], targets[k, 1], targets[k, 2]
        ax = 0.25 * (after[0, 0] + after[1, 0] + after[2, 0] + after[3, 0])
        ay = 0.25 * (after[0, 1] + after[1, 1] + after[2, 1] + after[3, 1])
        az = 0.25 * (after[0, 2] + after[1, 2] + after[2, 2] + after[3, 2]) + height
        nx_ = weights[0] * after[ro2[0], 0] + weights[1] * after[ro2[1], 0] + weights[2] * after[ro2[2], 0]
        ny_ = weights[0] * after[ro2[0], 1] + weights[1] * after[ro2[1], 1] + weights[2] * after[ro2[2], 1]
        b2x, b2y = _leave(b1x, b1y, nx_, ny_, s, sup, margin, d0, d1)
        bnx, bny = _enter(ax, ay, nx_, ny_, after, sup2, margin, d0, d1)
        r = 1 + 3 * k
        _rotation_into(after, rot[r])
        rot[r + 1] = rot[r]
        rot[r + 2] = rot[r]
        pos[r, 0], pos[r, 1], pos[r, 2] = b2x, b2y, az
        pos[r + 1, 0], pos[r + 1, 1], pos[r + 1, 2] = ax, ay, az
        pos[r + 2, 0], pos[r + 2, 1], pos[r + 2, 2] = bnx, bny, az
        feet[r] = after
        feet[r + 1] = after
        feet[r + 2] = after


@nb.njit(cache=True)
def _step_over_kernel(H, res, ox, oy, liftoff, targets, u, radius, limit, out):  # pragma: no cover - compiled
    """:meth:`LittleDogFootstepModel._step_over_ok`: ``out[k]`` whether the terrain sampled at the
    fractions ``u`` of the x-y segment from ``liftoff`` to ``targets[k]`` rises at most ``limit``
    above the higher foot centre's ground (``radius`` below it)."""
    lx, ly = liftoff[0], liftoff[1]
    for k in range(targets.shape[0]):
        dx = targets[k, 0] - lx
        dy = targets[k, 1] - ly
        top_h = -math.inf
        for j in range(u.shape[0]):
            h = surface_height_kernel(H, res, ox, oy, lx + u[j] * dx, ly + u[j] * dy, math.inf)
            if h > top_h:
                top_h = h
        top = max(liftoff[2], targets[k, 2]) - radius
        out[k] = top_h - top <= limit


@nb.njit(cache=True)
def _body_clear_kernel(H, res, ox, oy, pos, rot, local, clearance, out):  # pragma: no cover - compiled
    """:meth:`LittleDogFootstepModel._body_clear`: ``out[n]`` whether the box underside's sample
    points ``local (P, 3)`` (body frame) at pose ``n`` clear the terrain by ``clearance``."""
    for n in range(pos.shape[0]):
        low = math.inf
        for k in range(local.shape[0]):
            a, b, c = local[k, 0], local[k, 1], local[k, 2]
            o0 = rot[n, 0, 0] * a + rot[n, 0, 1] * b + rot[n, 0, 2] * c
            o1 = rot[n, 1, 0] * a + rot[n, 1, 1] * b + rot[n, 1, 2] * c
            o2 = rot[n, 2, 0] * a + rot[n, 2, 1] * b + rot[n, 2, 2] * c
            h = surface_height_kernel(H, res, ox, oy, pos[n, 0] + o0, pos[n, 1] + o1, -math.inf)
            v = pos[n, 2] + o2 - h
            if v < low or v != v:  # NaN propagates, as in numpy's min
                low = v
                if v != v:
                    break
        out[n] = low >= clearance


@nb.njit(cache=True)
def _reach_kernel(C, hips, pos, rot, feet, margin, out):  # pragma: no cover - compiled
    """:meth:`LittleDogFootstepModel._reachable`: ``out[n]`` whether all four legs reach their
    feet ``feet[n] (4, 3)`` (world) from the body pose ``pos[n], rot[n]``, and with ``margin > 0``
    also every foot pushed ``margin`` farther from its hip (the closed-form IK of
    :func:`stack.dog.kinematics.stance_ik`, one leg at a time)."""
    for n in range(pos.shape[0]):
        ok = True
        for i in range(4):
            d0 = feet[n, i, 0] - pos[n, 0]
            d1 = feet[n, i, 1] - pos[n, 1]
            d2 = feet[n, i, 2] - pos[n, 2]
            b0 = rot[n, 0, 0] * d0 + rot[n, 1, 0] * d1 + rot[n, 2, 0] * d2
            b1 = rot[n, 0, 1] * d0 + rot[n, 1, 1] * d1 + rot[n, 2, 1] * d2
            b2 = rot[n, 0, 2] * d0 + rot[n, 1, 2] * d1 + rot[n, 2, 2] * d2
            if _ik_leg_kernel(C[i], b0, b1, b2)[3] != 0:
                ok = False
                break
            if margin > 0.0:
                o0 = b0 - hips[i, 0]
                o1 = b1 - hips[i, 1]
                o2 = b2 - hips[i, 2]
                norm = math.sqrt(o0 * o0 + o1 * o1 + o2 * o2)
                if _ik_leg_kernel(C[i], b0 + margin * o0 / norm, b1 + margin * o1 / norm,
                                  b2 + margin * o2 / norm)[3] != 0:
                    ok = False
                    break
        out[n] = ok


@nb.njit(cache=True)
def _incircle_kernel(p, ia, ib, ic):  # pragma: no cover - compiled
    """:func:`stack.walk.stance.incircle_radius` of the x-y triangle ``p[ia], p[ib], p[ic]``."""
    ax, ay, bx, by, cx, cy = p[ia, 0], p[ia, 1], p[ib, 0], p[ib, 1], p[ic, 0], p[ic, 1]
    cross = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
    perimeter = (math.sqrt((bx - ax) * (bx - ax) + (by - ay) * (by - ay))
                 + math.sqrt((cx - bx) * (cx - bx) + (cy - by) * (cy - by))
                 + math.sqrt((ax - cx) * (ax - cx) + (ay - cy) * (ay - cy)))
    return abs(cross) / perimeter if perimeter > 0.0 else 0.0


@nb.njit(cache=True)
def _distance_kernel(p, i, j):  # pragma: no cover - compiled
    dx, dy, dz = p[i, 0] - p[j, 0], p[i, 1] - p[j, 1], p[i, 2] - p[j, 2]
    return math.sqrt(dx * dx + dy * dy + dz * dz)


@nb.njit(cache=True)
def _safety_kernel(s, leg, nxt, targets, support, min_incircle, max_diagonal, out):  # pragma: no cover - compiled
    """:func:`stack.walk.stance.check_steps` ``["safe"]`` of one stance ``s (4, 3)``, flight leg
    ``leg`` and ``K`` targets (``nxt``: the gait's next leg; the diagonals FL-HR and FR-HL)."""
    sup = support[leg]
    sup2 = support[nxt]
    incircle = _incircle_kernel(s, sup[0], sup[1], sup[2])
    after = s.copy()
    for k in range(targets.shape[0]):
        after[leg, 0], after[leg, 1], after[leg, 2] = targets[k, 0], targets[k, 1], targets[k, 2]
        next_incircle = _incircle_kernel(after, sup2[0], sup2[1], sup2[2])
        diagonal = max(_distance_kernel(after, 0, 3), _distance_kernel(after, 1, 2))
        out[k] = incircle >= min_incircle and next_incircle >= min_incircle and diagonal <= max_diagonal


@nb.njit(cache=True)
def _candidate_cells_kernel(ox, oy, c, sn, local, x0, y0, res, snap, snap_cost, cells, costs):  # pragma: no cover - compiled
    """The distinct foothold cells of the displacements ``local (D, 2)`` (stance frame at
    ``(ox, oy)``, yaw cosine / sine ``c``, ``sn``): each displacement's nearest grid point snapped
    to its foothold (``snap``, -1: none), in displacement order, the first displacement reaching a
    cell keeping its snap cost. Fills ``cells``, ``costs``; returns how many."""
    ny, nx = snap.shape
    n = 0
    for d in range(local.shape[0]):
        px = ox + c * local[d, 0] - sn * local[d, 1]
        py = oy + sn * local[d, 0] + c * local[d, 1]
        ix = int(np.rint((px - x0) / res))
        iy = int(np.rint((py - y0) / res))
        if ix < 0 or ix >= nx or iy < 0 or iy >= ny:
            continue
        cell = snap[iy, ix]
        if cell < 0:
            continue
        seen = False
        for j in range(n):
            if cells[j] == cell:
                seen = True
                break
        if seen:
            continue
        cells[n] = cell
        costs[n] = snap_cost[iy, ix]
        n += 1
    return n


@nb.njit(cache=True)
def _heading_cost_kernel(s, leg, targets, gx, gy, weight, fade_m, costs):  # pragma: no cover - compiled
    """Adds the heading cost to ``costs[k]``: ``weight`` times the stance frame's yaw after the step
    to ``targets[k]`` away from the bearing to the goal ``(gx, gy)`` [rad], faded in over the
    last ``fade_m`` to the goal (numpy's arithmetic of :meth:`LittleDogFootstepModel._evaluate`)."""
    after = s.copy()
    for k in range(targets.shape[0]):
        after[leg, 0], after[leg, 1], after[leg, 2] = targets[k, 0], targets[k, 1], targets[k, 2]
        ox = (after[0, 0] + after[1, 0] + after[2, 0] + after[3, 0]) / 4.0
        oy = (after[0, 1] + after[1, 1] + after[2, 1] + after[3, 1]) / 4.0
        dx = (after[0, 0] + after[1, 0]) / 2.0 - (after[2, 0] + after[3, 0]) / 2.0
        dy = (after[0, 1] + after[1, 1]) / 2.0 - (after[2, 1] + after[3, 1]) / 2.0
        tx = gx - ox
        ty = gy - oy
        dist = math.hypot(tx, ty)
        a = math.atan2(dy, dx) - math.atan2(ty, tx)
        off = abs(math.atan2(math.sin(a), math.cos(a)))
        costs[k] = costs[k] + weight * off * min(1.0, dist / fade_m)


#: The poses :func:`nominal_body_poses` returns, in the order of the rows of one target.
POSE_NAMES = ("touchdown", "rest", "next_lift_off")


def nominal_body_poses(stance: Any, leg: int, targets: Any, config: FootholdConfig = FootholdConfig(), *,
                       heightmap: Heightmap | None = None) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The nominal body poses at which a step's reachability is tested (appendix A.2).

    ``lift_off``: the stance before the step, the body at B1' -- the first point on the way from
    the feet's centroid to B1 (the support feet's average weighted by ``body_target_weights``)
    that is inside the support triangle by ``body_support_margin_m``. ``touchdown``: the stance
    after the step, the body at B2' -- the last point on the way from B1' to the next step's B1
    (from the stance after this one) that is still inside the
    current support triangle by the margin. ``rest``: the stance after the step, the body over its
    centroid. ``next_lift_off``: the next step's lift-off from the stance after this one (checked
    one step early, so a foothold that would leave the next leg stuck is never taken). Body height:
    ``nominal_body_height_m`` above the mean foot-centre height, or with ``heightmap`` given the
    step execution's rule (``config.body_heights``); orientation: appendix A.2's.

    Args:
        stance: ``(4, 3)`` the stance before the step; leg: the flight leg; targets: ``(K, 3)``.

    Returns:
        ``{"lift_off": (position (3,), rotation (3, 3)), name: (positions (K, 3), rotations
        (K, 3, 3)) for name in POSE_NAMES}``.
    """
    s = np.ascontiguousarray(np.asarray(stance, dtype=np.float64))
    t = np.ascontiguousarray(np.asarray(targets, dtype=np.float64).reshape(-1, 3))
    pos, rot, _ = _all_poses(s, int(leg), t, config, heightmap)
    out = {"lift_off": (pos[0], rot[0])}
    for i, name in enumerate(POSE_NAMES):
        out[name] = (pos[1 + i::3], rot[1 + i::3])
    return out


def _all_poses(s: np.ndarray, leg: int, t: np.ndarray, config: FootholdConfig, heightmap: Heightmap | None = None):
    gait = config.safety.gait_order
    nxt = gait[(gait.index(leg) + 1) % 4]
    n = 1 + 3 * t.shape[0]
    pos = np.empty((n, 3))
    rot = np.empty((n, 3, 3))
    feet = np.empty((n, 4, 3))
    w = np.asarray(config.body_target_weights, dtype=np.float64)
    _step_poses(s, leg, nxt, t, _SUPPORT, _ROLES, w / w.sum(), float(config.body_support_margin_m),
                float(config.nominal_body_height_m), pos, rot, feet)
    if config.body_heights is not None and heightmap is not None:
        # the heights the step execution will command (appendix A.2: terrain under body points)
        fallback = float(s[:, 2].mean()) - PARAMETERS.foot_radius_m
        pos[:, 2] = body_heights_m(heightmap, pos, rot, config.body_heights, fallback_ground_m=fallback)
    return pos, rot, feet


def standing_stance(heightmap: Heightmap, xy_in_world: Any, *, yaw_rad: float = 0.0,
                    half_length_m: float = 0.0667, half_width_m: float = 0.0735,
                    params: DogParameters = PARAMETERS) -> np.ndarray:
    """A standing start stance ``(4, 3)``: the standing footprint (``±half_length_m``,
    ``±half_width_m``; the standing pose's feet by default) around ``xy_in_world`` turned by
    ``yaw_rad``, each foot sphere resting on the terrain.

    Raises:
        InvalidInputError: (``xy_in_world``) a foot off the map.
    """
    xy = np.asarray(xy_in_world, dtype=np.float64)
    if xy.shape != (2,) or not np.all(np.isfinite(xy)):
        raise InvalidInputError("xy_in_world", "must be 2 finite numbers [m]", xy.shape)
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    local = _LEG_SIGNS * np.array([half_length_m, half_width_m])
    feet = xy + local @ np.array([[c, s], [-s, c]])
    z = resting_heights(heightmap, feet, params.foot_radius_m)
    if np.any(np.isnan(z)):
        raise InvalidInputError("xy_in_world", "the standing feet must lie on the terrain", xy.tolist())
    return np.column_stack([feet, z])


# =========================================================================== the model
class LittleDogFootstepModel:
    """The LittleDog footstep domain for :func:`planners.footstep.plan_footsteps` (thesis §3.4.1).

    Args:
        heightmap: the terrain (the controllers' known map).
        goal_xy: ``(2,)`` goal of the feet's centroid [m]; goal_radius_m: its radius [m].
        config: :class:`FootholdConfig`; params: the robot's parameter table.
        step_cost: the planner's step cost (the heuristic is in these units); 1.0.
    """

    gait_order: tuple[int, ...] = GAIT_ORDER

    def __init__(self, heightmap: Heightmap, goal_xy: Any, *, goal_radius_m: float = 0.05,
                 config: FootholdConfig = FootholdConfig(), params: DogParameters = PARAMETERS,
                 step_cost: float = 1.0) -> None:
        if not isinstance(heightmap, Heightmap):
            raise InvalidInputError("heightmap", "must be a Heightmap", type(heightmap).__name__)
        if not isinstance(config, FootholdConfig):
            raise InvalidInputError("config", "must be a FootholdConfig", type(config).__name__)
        goal = np.asarray(goal_xy, dtype=np.float64)
        if goal.shape != (2,) or not np.all(np.isfinite(goal)):
            raise InvalidInputError("goal_xy", "must be 2 finite numbers [m]", goal.shape)
        _positive("goal_radius_m", goal_radius_m)
        _positive("step_cost", step_cost)
        self.heightmap = heightmap
        self.goal_xy = goal
        self.goal_radius_m = float(goal_radius_m)
        self.config = config
        self.params = params
        self.step_cost = float(step_cost)
        self.map = foothold_map(heightmap, config, params)
        self._displacements = config.displacements()
        self._advance_per_step_m = config.max_stride_m / 4.0
        self._z_cache = np.full(heightmap.shape, np.nan)  # exact resting heights of grid points, filled on use
        self._x0, self._y0 = heightmap.origin_in_world
        self._res = float(heightmap.resolution_m)
        self._hips = np.array([[sx * params.hip_roll_x_m, sy * params.hip_roll_y_m, 0.0] for sx, sy in _LEG_SIGNS])
        self._xs = heightmap.x_m
        self._ys = heightmap.y_m
        # the compiled checks' inputs: the grid, the step-over samples (every 5 mm over up to
        # 0.3 m), the box underside's points, the IK constants
        self._heights = np.ascontiguousarray(heightmap.heights_m, dtype=np.float64)
        self._x0, self._y0 = float(self._x0), float(self._y0)
        self._step_over_u = np.linspace(0.0, 1.0, 1 + int(math.ceil(0.3 / 0.005)))
        self._underside_in_body = np.ascontiguousarray(box_underside_in_body(params), dtype=np.float64)
        self._ik_constants = _scalar_constant_array(params)
        self._snap = np.ascontiguousarray(self.map.snap, dtype=np.int64)
        self._snap_cost = np.ascontiguousarray(self.map.snap_cost, dtype=np.float64)
        self._local_displacements = tuple(
            np.ascontiguousarray(_LEG_SIGNS[leg] * np.array([config.nominal_half_length_m, config.nominal_half_width_m])
                                 + self._displacements) for leg in range(4))
        # compile (or load from numba's cache) the pose kernel now, not inside the first plan
        dummy = np.column_stack([_LEG_SIGNS * np.array([0.0667, 0.0735]), np.zeros(4)])
        _all_poses(dummy, 0, dummy[:1].copy(), config)

    # ------------------------------------------------------------------ protocol
    def at_goal(self, stance: np.ndarray) -> bool:
        c = np.asarray(stance, dtype=np.float64)[:, :2].mean(axis=0)
        return bool(np.hypot(*(c - self.goal_xy)) <= self.goal_radius_m)

    def heuristic(self, stance: np.ndarray) -> float:
        """Remaining x-y distance of the feet's centroid to the goal circle over the longest body
        advance per step (``max_stride_m / 4``: each foot moves once in four steps), in steps."""
        return float(self.heuristics(np.asarray(stance, dtype=np.float64)[None])[0])

    def heuristics(self, stances: np.ndarray) -> np.ndarray:
        c = np.asarray(stances, dtype=np.float64)[..., :, :2].mean(axis=-2)
        d = np.maximum(np.hypot(c[..., 0] - self.goal_xy[0], c[..., 1] - self.goal_xy[1]) - self.goal_radius_m, 0.0)
        return self.step_cost * d / self._advance_per_step_m

    def candidates(self, stance: np.ndarray, leg: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Targets ``(K, 3)``, extra costs ``(K,)`` and validity ``(K,)`` of leg ``leg``'s next
        footholds from ``stance``; the last candidate is the step in place."""
        targets, costs, valid, _ = self._evaluate(np.asarray(stance, dtype=np.float64), int(leg))
        return targets, costs, valid

    # ------------------------------------------------------------------ details
    def explain(self, stance: Any, leg: int) -> dict[str, np.ndarray]:
        """Per-candidate checks (``foothold``, ``separation``, ``safety``, ``ik``, ``valid``) and
        ``targets``, ``costs``: what :meth:`candidates` decided and why."""
        targets, costs, valid, checks = self._evaluate(np.asarray(stance, dtype=np.float64), int(leg))
        return {"targets": targets, "costs": costs, "valid": valid, **checks}

    def _nearest_cells(self, xy_in_world: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(on the map, iy, ix)`` of the grid points nearest to ``(K, 2)`` points (indices clipped)."""
        xy = np.asarray(xy_in_world, dtype=np.float64).reshape(-1, 2)
        ix = np.rint((xy[:, 0] - self._x0) / self._res).astype(np.int64)
        iy = np.rint((xy[:, 1] - self._y0) / self._res).astype(np.int64)
        ny, nx = self.map.valid.shape
        on = (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny)
        return on, np.clip(iy, 0, ny - 1), np.clip(ix, 0, nx - 1)

    def foothold_at(self, xy_in_world: Any) -> tuple[np.ndarray, np.ndarray]:
        """``(valid, cost)`` of the foothold map at the grid points nearest to ``(K, 2)`` points."""
        on, iy, ix = self._nearest_cells(xy_in_world)
        return on & self.map.valid[iy, ix], np.where(on, self.map.cost[iy, ix], np.inf)

    def slope_at(self, xy_in_world: Any) -> np.ndarray:
        """``(K,)`` plane-fit slope [rad] of the foothold map at the grid points nearest to
        ``(K, 2)`` points; 0 off the map and near its border (where the map has no slope)."""
        on, iy, ix = self._nearest_cells(xy_in_world)
        return np.where(on, np.nan_to_num(self.map.slope_rad[iy, ix], nan=0.0), 0.0)

    def step_reachable(self, stance: Any, leg: int, target: Any, *, look_ahead: bool = False) -> bool:
        """Whether all four legs reach their feet at the step's lift-off, touchdown and rest body
        poses (and, with ``look_ahead``, the next step's lift-off): the IK part of
        :meth:`candidates` for one step from any (e.g. measured) stance, for a safety monitor."""
        s = np.ascontiguousarray(np.asarray(stance, dtype=np.float64))
        t = np.ascontiguousarray(np.asarray(target, dtype=np.float64).reshape(1, 3))
        if s.shape != (4, 3) or not (np.all(np.isfinite(s)) and np.all(np.isfinite(t))):
            raise InvalidInputError("stance", "must be 4 finite foot positions (4, 3) and a finite target (3,)",
                                    s.shape)
        if isinstance(leg, bool) or not isinstance(leg, (int, np.integer)) or not 0 <= int(leg) < 4:
            raise InvalidInputError("leg", "must be a leg index 0-3", leg)
        pos, rot, feet = _all_poses(s, int(leg), t, self.config, self.heightmap)
        reach = self._reachable(pos, rot, feet)
        return bool(reach.all() if look_ahead else reach[:3].all())

    def _reachable(self, pos: np.ndarray, rot: np.ndarray, feet: np.ndarray) -> np.ndarray:
        """``(N,)``: all four legs reach their feet at the body poses, also with every foot pushed
        ``reach_margin_m`` farther from its hip (the IK of :func:`~stack.dog.kinematics.stance_ik`)."""
        return self._reachable_with(pos, rot, feet, float(self.config.reach_margin_m))

    def _reachable_with(self, pos: np.ndarray, rot: np.ndarray, feet: np.ndarray, margin_m: float) -> np.ndarray:
        """``(N,)`` :meth:`_reachable` with the push ``margin_m`` [m] (0: plain reachability), one
        compiled pass (the closed-form IK of :func:`stack.dog.kinematics.stance_ik`)."""
        out = np.empty(pos.shape[0], dtype=np.bool_)
        _reach_kernel(self._ik_constants, self._hips, np.ascontiguousarray(pos, dtype=np.float64),
                      np.ascontiguousarray(rot, dtype=np.float64), np.ascontiguousarray(feet, dtype=np.float64),
                      float(margin_m), out)
        return out

    def _step_over_ok(self, liftoff: np.ndarray, targets: np.ndarray) -> np.ndarray:
        """``(K,)``: the terrain between lift-off and each target (sampled every 5 mm along the
        x-y segment) rises at most ``max_step_over_m`` above the higher of the two foot centres'
        ground (the flight foot has to swing over it, appendix A.2's convex hull)."""
        out = np.empty(targets.shape[0], dtype=np.bool_)
        _step_over_kernel(self._heights, self._res, self._x0, self._y0, np.ascontiguousarray(liftoff, dtype=np.float64),
                          np.ascontiguousarray(targets, dtype=np.float64), self._step_over_u,
                          float(self.params.foot_radius_m), float(self.config.max_step_over_m), out)
        return out

    def _body_clear(self, pos: np.ndarray, rot: np.ndarray) -> np.ndarray:
        """``(N,)``: the body box's underside at the nominal poses (roll and pitch included)
        clears the terrain under its footprint (a 9 x 5 grid) by ``min_body_clearance_m``."""
        out = np.empty(pos.shape[0], dtype=np.bool_)
        _body_clear_kernel(self._heights, self._res, self._x0, self._y0, np.ascontiguousarray(pos, dtype=np.float64),
                           np.ascontiguousarray(rot, dtype=np.float64), self._underside_in_body,
                           float(self.config.min_body_clearance_m), out)
        return out

    def _evaluate(self, s: np.ndarray, leg: int):
        cfg = self.config
        origin, yaw = stance_frames(s)
        c, sn = math.cos(float(yaw)), math.sin(float(yaw))
        nx = self.map.valid.shape[1]
        # distinct footholds, in displacement order (the first displacement reaching each keeps
        # its snap cost)
        local = self._local_displacements[leg]
        cells = np.empty(local.shape[0], dtype=np.int64)
        cell_costs = np.empty(local.shape[0])
        n = _candidate_cells_kernel(float(origin[0]), float(origin[1]), c, sn, local, self._x0, self._y0, self._res,
                                    self._snap, self._snap_cost, cells, cell_costs)
        cells = cells[:n]
        tx = self._xs[cells % nx]
        ty = self._ys[cells // nx]
        txy = np.column_stack([tx, ty])
        tz = self._z_cache.flat[cells]
        todo = np.isnan(tz)
        if todo.any():
            tz[todo] = resting_heights(self.heightmap, txy[todo], self.params.foot_radius_m)
            self._z_cache.flat[cells[todo]] = tz[todo]
        targets = np.vstack([np.column_stack([txy, tz]), s[leg][None]])
        costs = np.concatenate([cell_costs[:n], [0.0]])
        if cfg.lateral_cost > 0.0:
            # keep the footprint's width: sideways distance of the foothold from the leg's nominal
            # line in the stance frame (the step in place pays for where the foot already is)
            lateral = -sn * (targets[:, 0] - origin[0]) + c * (targets[:, 1] - origin[1])
            dev = np.abs(lateral - _LEG_SIGNS[leg][1] * cfg.nominal_half_width_m) / _LATERAL_SCALE_M
            costs = costs + cfg.lateral_cost * dev * dev
        k = targets.shape[0]
        foothold = np.concatenate([np.isfinite(tz), [True]])
        others = np.array([j for j in range(4) if j != leg])
        sep = np.hypot(targets[:, None, 0] - s[others, 0][None], targets[:, None, 1] - s[others, 1][None]).min(axis=1)
        separation = sep >= cfg.min_foot_separation_m
        separation[-1] = True
        safe_targets = np.where(foothold[:, None], targets, s[leg][None])
        safety = np.empty(k, dtype=np.bool_)
        gait = cfg.safety.gait_order
        _safety_kernel(np.ascontiguousarray(s), leg, gait[(gait.index(leg) + 1) % 4], np.ascontiguousarray(safe_targets),
                       _SUPPORT, float(cfg.safety.min_incircle_radius_m), float(cfg.safety.max_diagonal_distance_m), safety)
        step_over = np.ones(k, dtype=bool)
        if cfg.max_step_over_m is not None:
            step_over = self._step_over_ok(s[leg], targets) | ~foothold
        ik = np.ones(k, dtype=bool)
        clear = np.ones(k, dtype=bool)
        if cfg.check_ik or cfg.min_body_clearance_m is not None:
            cand = np.flatnonzero(foothold & separation & safety & step_over)
            ik[:] = False
            clear[:] = False
            if cand.size:
                pos, rot, feet = _all_poses(s, leg, np.ascontiguousarray(targets[cand]), cfg, self.heightmap)
                reach = self._reachable(pos, rot, feet) if cfg.check_ik else np.ones(pos.shape[0], dtype=bool)
                if cfg.check_ik and not reach[0] and cfg.reach_margin_m > 0.0:
                    # the lift-off from the stance the robot stands in needs no slack: it is the
                    # next body move, not a prediction (a replan from a stretched measured stance
                    # otherwise found no step at all)
                    reach[0] = bool(self._reachable_with(pos[:1], rot[:1], feet[:1], 0.0)[0])
                if reach[0]:
                    ik[cand] = reach[1:].reshape(-1, 3).all(axis=1)
                    if cfg.reach_slack_cost > 0.0 and cfg.check_ik:
                        # soft: the poses the step moves to, with the extra push
                        roomy = self._reachable_with(pos[1:], rot[1:], feet[1:],
                                                     float(cfg.reach_margin_m + cfg.reach_slack_m)).reshape(-1, 3).all(axis=1)
                        costs[cand] += np.where(roomy, 0.0, cfg.reach_slack_cost)  # costs: this call's own array
                if cfg.min_body_clearance_m is None:
                    clear[cand] = True
                else:
                    ok = self._body_clear(pos, rot)
                    # the current pose (lift-off) is where the robot is: only the poses it moves to count
                    clear[cand] = ok[1:].reshape(-1, 3)[:, :2].all(axis=1)
        valid = foothold & separation & safety & step_over & ik & clear
        if cfg.heading_cost > 0.0:
            costs = np.ascontiguousarray(costs, dtype=np.float64)
            _heading_cost_kernel(np.ascontiguousarray(s), leg, np.ascontiguousarray(targets), float(self.goal_xy[0]),
                                 float(self.goal_xy[1]), float(cfg.heading_cost), _HEADING_FADE_M, costs)
        costs = np.where(valid, costs, np.inf)
        checks = {"foothold": foothold, "separation": separation, "safety": safety, "step_over": step_over,
                  "ik": ik, "body_clearance": clear}
        return targets, costs, valid, checks


def plan_crossing(heightmap: Heightmap, start_stance: Any, goal_xy: Any, *, goal_radius_m: float = 0.05,
                  first_leg: int | tuple[int, ...] | None = None, foothold_config: FootholdConfig = FootholdConfig(),
                  planner_config: FootstepPlannerConfig = FootstepPlannerConfig(),
                  model: LittleDogFootstepModel | None = None) -> FootstepPlan:
    """Plan footsteps from ``start_stance`` until the feet's centroid is within ``goal_radius_m``
    of ``goal_xy`` (thesis §3.4.1).

    Args:
        first_leg: the first flight leg (default ``GAIT_ORDER[0]``, FL), or a tuple of legs to
            start from at once (e.g. ``GAIT_ORDER`` for a replan whose next leg may be stuck).
        model: a prebuilt model of the same terrain and goal (skips the foothold map's
            precomputation when replanning; ``foothold_config`` and ``goal_*`` are then ignored).

    Returns:
        The :class:`~planners.footstep.FootstepPlan` (``status`` says why when none was found).
    """
    if model is None:
        model = LittleDogFootstepModel(heightmap, goal_xy, goal_radius_m=goal_radius_m, config=foothold_config,
                                       step_cost=planner_config.step_cost)
    legs = (GAIT_ORDER[0],) if first_leg is None else (first_leg,) if not isinstance(first_leg, (tuple, list)) \
        else tuple(first_leg)
    if not legs or any(isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not 0 <= int(v) < 4 for v in legs):
        raise InvalidInputError("first_leg", "must be a leg index 0-3 or a tuple of them", first_leg)
    start = np.asarray(start_stance, dtype=np.float64)
    if start.shape != (4, 3) or not np.all(np.isfinite(start)):
        raise InvalidInputError("start_stance", "must be 4 finite foot positions (4, 3) [m]", start.shape)
    return plan_footsteps(model, start, int(legs[0]) if len(legs) == 1 else tuple(int(v) for v in legs),
                          planner_config)
