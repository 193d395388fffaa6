"""The analytic marble-maze simulator: the planners' model (thesis §1.2.1).

State ``(x, y, dx, dy)`` [m, m/s]; action ``(fx, fy)`` [N], a force applied to the marble.
Sliding-block physics with Coulomb-style friction opposing the motion; wall hits are found exactly
on the (piecewise-parabolic) path, the normal velocity is negated and scaled by the coefficient
of restitution 0.7, friction is recomputed and the rest of the time slice is simulated, repeating
for further hits inside the same slice. Holes and the goal are events on the swept path.

Details and every parameter: ``docs/maze_physics.md``.

Within one *segment* (the time between two events) the acceleration is constant:
``a = F/m - mu*g*v0/|v0|`` with the friction direction of the segment's start (the sliding-block
simplification). A segment also ends when the velocity component along ``v0`` reaches zero (a
"stop" event), so friction never pushes the marble backwards and a force-free marble stops
exactly at the closed-form distance ``|v0|^2 / (2 mu g)``. Resting contact with walls is modelled:
a bounce slower than ``rest_speed_m_s`` leaves the marble in contact, and force or acceleration
into a wall in contact is cancelled (the wall's normal force), so a marble pushed into a corner
comes to rest instead of bouncing forever.

Two entry points share one compiled kernel: :meth:`MazeModel.step` (one state) and
:meth:`MazeModel.step_batch` (``states[N, 4]``, ``actions[N, 2]``, parallel over N).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numba as nb
import numpy as np

from stack.errors import InvalidInputError
from stack.maze.layout import Maze

__all__ = [
    "MazePhysicsConfig",
    "StepResult",
    "BatchStepResult",
    "MazeModel",
    "STATUS_RUNNING",
    "STATUS_GOAL",
    "STATUS_HOLE",
    "STATUS_NAMES",
]

STATUS_RUNNING = 0
STATUS_GOAL = 1
STATUS_HOLE = 2
STATUS_NAMES = ("running", "goal", "hole")

GRAVITY_M_S2 = 9.81  # [m/s^2]


@dataclass(frozen=True, kw_only=True)
class MazePhysicsConfig:
    """Parameters of the analytic simulator (defaults documented in ``docs/maze_physics.md``).

    Attributes:
        dt_s: integration step [s]; chapter 3's policies and plants act every 1/30 s (the camera
            rate), chapter 2's dynamic programming uses 1/60 s.
        friction_coefficient: Coulomb-style rolling-friction coefficient mu (dimensionless);
            friction force = mu * m * g = 0.000412 N for the default marble, below the smallest
            non-zero action used anywhere (0.0007375 N), so the marble can always be moved.
        restitution: coefficient of restitution of wall hits (thesis: 0.7).
        gravity_m_s2: gravitational acceleration [m/s^2].
        noise_scale: std of the Gaussian noise added to each force component, per unit speed
            [N/(m/s)]; 0 disables noise (thesis §1.2.1).
        rest_speed_m_s: a bounce leaving the wall slower than this [m/s] becomes resting contact.
        max_events_per_step: safety cap on events (hits, stops) inside one step; when reached, the
            marble is left at rest at the last event for the remainder of the step.
    """

    dt_s: float = 1.0 / 30.0
    friction_coefficient: float = 0.005
    restitution: float = 0.7
    gravity_m_s2: float = GRAVITY_M_S2
    noise_scale: float = 0.0
    rest_speed_m_s: float = 1e-3
    max_events_per_step: int = 64

    def __post_init__(self) -> None:
        for name in ("dt_s", "gravity_m_s2", "rest_speed_m_s"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise InvalidInputError(name, "must be a positive finite number", value)
        for name in ("friction_coefficient", "noise_scale"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise InvalidInputError(name, "must be a non-negative finite number", value)
        if not (0.0 <= self.restitution <= 1.0):
            raise InvalidInputError("restitution", "must lie in [0, 1]", self.restitution)
        if not (isinstance(self.max_events_per_step, int) and self.max_events_per_step >= 1):
            raise InvalidInputError("max_events_per_step", "must be a positive integer", self.max_events_per_step)


@dataclass(frozen=True)
class StepResult:
    """Result of one step from one state.

    Attributes:
        state: ``(x, y, dx, dy)`` at the end of the step, or at the event when one happened.
        status: ``STATUS_RUNNING``, ``STATUS_GOAL`` or ``STATUS_HOLE``.
        t_s: time within the step at which it ended [s] (``dt_s`` when running).
        bounces: wall hits during the step.
    """

    state: np.ndarray
    status: int
    t_s: float
    bounces: int

    @property
    def status_name(self) -> str:
        return STATUS_NAMES[self.status]


@dataclass(frozen=True)
class BatchStepResult:
    """Result of :meth:`MazeModel.step_batch`: arrays over the N input states."""

    states: np.ndarray  # (N, 4)
    status: np.ndarray  # (N,) int8
    t_s: np.ndarray  # (N,)
    bounces: np.ndarray  # (N,) int32


# ============================================================================ kernel
# Geometry arrays passed to the kernel:
#   caps  (K, 5): ax, ay, bx, by, R  with R = wall half thickness + ball radius (inflated capsule)
#   edges (4,): xmin, xmax, ymin, ymax of the ball centre (board minus one ball radius)
#   holes (H, 3): cx, cy, r
#   goal  (3,): cx, cy, r
#   params (8,): mass, mu*g, restitution, rest_speed, max_events, contact_tol, push_eps, noise_scale

_CONTACT_TOL = 1e-8  # [m] gap below which a wall is "in contact" at a segment start
_PUSH_EPS = 1e-10  # [m] after a hit the centre is placed this far outside the inflated wall
_ROOT_TOL = 1e-13  # [s] bisection tolerance on event times
_TINY_SPEED = 1e-12  # [m/s] speeds below this are zero
# Batches smaller than this run on one thread: a parallel launch costs ~10 us on an idle machine
# and milliseconds when the cores are busy (thread hand-off), more than stepping a few states.
_PARALLEL_MIN_BATCH = 512


@nb.njit(cache=True, inline="always")
def _poly(c0: float, c1: float, c2: float, c3: float, c4: float, t: float) -> float:
    return c0 + t * (c1 + t * (c2 + t * (c3 + t * c4)))


@nb.njit(cache=True)
def _bisect_root(c0, c1, c2, c3, c4, lo, hi, deriv):
    """Root of the polynomial (or its derivative when ``deriv``) on [lo, hi] with a sign change;
    returns the right end of the final bracket (where the sign is that of ``hi``)."""
    if deriv:
        d0, d1, d2, d3, d4 = c1, 2.0 * c2, 3.0 * c3, 4.0 * c4, 0.0
    else:
        d0, d1, d2, d3, d4 = c0, c1, c2, c3, c4
    flo = _poly(d0, d1, d2, d3, d4, lo)
    for _ in range(200):
        if hi - lo <= _ROOT_TOL:
            break
        mid = 0.5 * (lo + hi)
        fm = _poly(d0, d1, d2, d3, d4, mid)
        if (fm > 0.0) == (flo > 0.0):
            lo = mid
            flo = fm
        else:
            hi = mid
    return hi


@nb.njit(cache=True)
def _first_entry(c0, c1, c2, c3, c4, T, inside_at_zero_counts):
    """Earliest t in [0, T] where g(t) = c0 + ... + c4 t^4 goes from > 0 to <= 0.

    The interval is split into pieces on which g is monotone (via the roots of g'' then g'), so no
    crossing can be missed however short. Returns ``inf`` when there is none. When ``g(0) <= 0``
    returns 0 if ``inside_at_zero_counts`` (holes, goal), else looks only for later re-entries.
    """
    if c0 <= 0.0 and inside_at_zero_counts:
        return 0.0
    # Split points of g' monotonicity: roots of g''(t) = 2 c2 + 6 c3 t + 12 c4 t^2.
    qa = 12.0 * c4
    qb = 6.0 * c3
    qc = 2.0 * c2
    s = np.empty(6)
    ns = 0
    s[ns] = 0.0
    ns += 1
    if qa != 0.0:
        disc = qb * qb - 4.0 * qa * qc
        if disc >= 0.0:
            sq = math.sqrt(disc)
            r1 = (-qb - sq) / (2.0 * qa)
            r2 = (-qb + sq) / (2.0 * qa)
            if r1 > r2:
                r1, r2 = r2, r1
            if 0.0 < r1 < T:
                s[ns] = r1
                ns += 1
            if 0.0 < r2 < T and r2 > r1:
                s[ns] = r2
                ns += 1
    elif qb != 0.0:
        r = -qc / qb
        if 0.0 < r < T:
            s[ns] = r
            ns += 1
    s[ns] = T
    ns += 1
    # Roots of g' on each piece where g' is monotone.
    p = np.empty(10)
    npts = 0
    p[npts] = 0.0
    npts += 1
    for k in range(ns - 1):
        lo = s[k]
        hi = s[k + 1]
        if hi <= lo:
            continue
        dlo = _poly(c1, 2.0 * c2, 3.0 * c3, 4.0 * c4, 0.0, lo)
        dhi = _poly(c1, 2.0 * c2, 3.0 * c3, 4.0 * c4, 0.0, hi)
        if (dlo > 0.0) != (dhi > 0.0):
            r = _bisect_root(c0, c1, c2, c3, c4, lo, hi, True)
            if lo < r < hi:
                p[npts] = r
                npts += 1
        if hi < T:
            p[npts] = hi
            npts += 1
    p[npts] = T
    npts += 1
    # g is monotone on each [p[k], p[k+1]]: find the first piece where it goes from > 0 to <= 0.
    glo = c0
    for k in range(npts - 1):
        lo = p[k]
        hi = p[k + 1]
        if hi < lo:
            continue
        ghi = _poly(c0, c1, c2, c3, c4, hi)
        if glo > 0.0 and ghi <= 0.0:
            return _bisect_root(c0, c1, c2, c3, c4, lo, hi, False)
        glo = ghi
    return np.inf


@nb.njit(cache=True, inline="always")
def _disc_entry(x, y, vx, vy, ax, ay, cx, cy, r, T, inside_at_zero_counts):
    """First time in [0, T] the parabola ``p + v t + a t^2/2`` enters the disc ``(cx, cy, r)``:
    the first entry of the quartic ``|w + v t + a t^2/2|^2 - r^2`` with ``w = p - c``."""
    wx = x - cx
    wy = y - cy
    return _first_entry(
        wx * wx + wy * wy - r * r,
        2.0 * (wx * vx + wy * vy),
        vx * vx + vy * vy + wx * ax + wy * ay,
        vx * ax + vy * ay,
        0.25 * (ax * ax + ay * ay),
        T,
        inside_at_zero_counts,
    )


@nb.njit(cache=True, inline="always")
def _extent(x0, v, a, T):
    """Min and max over t in [0, T] of x0 + v t + a t^2 / 2."""
    x1 = x0 + v * T + 0.5 * a * T * T
    lo = min(x0, x1)
    hi = max(x0, x1)
    if a != 0.0:
        te = -v / a
        if 0.0 < te < T:
            xe = x0 + v * te + 0.5 * a * te * te
            lo = min(lo, xe)
            hi = max(hi, xe)
    return lo, hi


@nb.njit(cache=True, inline="always")
def _closest_on_segment(px, py, ax, ay, bx, by):
    dx = bx - ax
    dy = by - ay
    l2 = dx * dx + dy * dy
    u = 0.0
    if l2 > 0.0:
        u = ((px - ax) * dx + (py - ay) * dy) / l2
        if u < 0.0:
            u = 0.0
        elif u > 1.0:
            u = 1.0
    return ax + u * dx, ay + u * dy


@nb.njit(cache=True)
def _project_cone(ux, uy, nx, ny, nc):
    """Closest vector to ``u`` with ``u . n_i >= 0`` for the ``nc`` contact normals."""
    feasible = True
    for i in range(nc):
        if ux * nx[i] + uy * ny[i] < 0.0:
            feasible = False
            break
    if feasible:
        return ux, uy
    best_x = 0.0
    best_y = 0.0
    best_norm = -1.0
    for i in range(nc):
        d = ux * nx[i] + uy * ny[i]
        if d >= 0.0:
            continue
        cx = ux - d * nx[i]
        cy = uy - d * ny[i]
        ok = True
        for j in range(nc):
            if cx * nx[j] + cy * ny[j] < -1e-15 * (abs(cx) + abs(cy) + 1e-300):
                ok = False
                break
        if ok:
            n2 = cx * cx + cy * cy
            if n2 > best_norm:
                best_norm = n2
                best_x = cx
                best_y = cy
    if best_norm < 0.0:
        return 0.0, 0.0
    return best_x, best_y


@nb.njit(cache=True)
def _step_one(x, y, vx, vy, fx, fy, dt, caps, edges, holes, goal, params):
    """Advance one state by ``dt`` under force ``(fx, fy)``.

    Returns ``(x, y, vx, vy, status, t_end, bounces)``.
    """
    mass = params[0]
    mug = params[1]  # friction deceleration mu*g [m/s^2]
    restitution = params[2]
    rest_speed = params[3]
    max_events = int(params[4])
    contact_tol = params[5]
    push_eps = params[6]
    n_caps = caps.shape[0]
    n_holes = holes.shape[0]
    xmin = edges[0]
    xmax = edges[1]
    ymin = edges[2]
    ymax = edges[3]
    cnx = np.empty(n_caps + 4)
    cny = np.empty(n_caps + 4)

    # ---- resolve penetration of states that start inside a wall (e.g. grid states of the DP):
    # push the centre to the nearest point outside and drop the inward velocity.
    for _ in range(4):
        moved = False
        if x < xmin:
            x = xmin
            vx = max(vx, 0.0)
            moved = True
        if x > xmax:
            x = xmax
            vx = min(vx, 0.0)
            moved = True
        if y < ymin:
            y = ymin
            vy = max(vy, 0.0)
            moved = True
        if y > ymax:
            y = ymax
            vy = min(vy, 0.0)
            moved = True
        for k in range(n_caps):
            R = caps[k, 4]
            if x < min(caps[k, 0], caps[k, 2]) - R or x > max(caps[k, 0], caps[k, 2]) + R:
                continue
            if y < min(caps[k, 1], caps[k, 3]) - R or y > max(caps[k, 1], caps[k, 3]) + R:
                continue
            qx, qy = _closest_on_segment(x, y, caps[k, 0], caps[k, 1], caps[k, 2], caps[k, 3])
            wx = x - qx
            wy = y - qy
            d = math.sqrt(wx * wx + wy * wy)
            if d < R - contact_tol:
                if d > 0.0:
                    nx_ = wx / d
                    ny_ = wy / d
                else:
                    sx = caps[k, 2] - caps[k, 0]
                    sy = caps[k, 3] - caps[k, 1]
                    sl = math.sqrt(sx * sx + sy * sy)
                    if sl > 0.0:
                        nx_ = -sy / sl
                        ny_ = sx / sl
                    else:
                        nx_ = 0.0
                        ny_ = 1.0
                x = qx + nx_ * (R + push_eps)
                y = qy + ny_ * (R + push_eps)
                vn = vx * nx_ + vy * ny_
                if vn < 0.0:
                    vx -= vn * nx_
                    vy -= vn * ny_
                moved = True
        if not moved:
            break

    # ---- events at the very start: already in a hole or at the goal.
    for h in range(n_holes):
        ddx = x - holes[h, 0]
        ddy = y - holes[h, 1]
        if ddx * ddx + ddy * ddy <= holes[h, 2] * holes[h, 2]:
            return x, y, vx, vy, STATUS_HOLE, 0.0, 0
    ddx = x - goal[0]
    ddy = y - goal[1]
    if ddx * ddx + ddy * ddy <= goal[2] * goal[2]:
        return x, y, vx, vy, STATUS_GOAL, 0.0, 0

    t = 0.0
    events = 0
    bounces = 0
    while t < dt:
        T = dt - t
        # ---- contacts at the segment start.
        nc = 0
        if x - xmin <= contact_tol:
            cnx[nc] = 1.0
            cny[nc] = 0.0
            nc += 1
        if xmax - x <= contact_tol:
            cnx[nc] = -1.0
            cny[nc] = 0.0
            nc += 1
        if y - ymin <= contact_tol:
            cnx[nc] = 0.0
            cny[nc] = 1.0
            nc += 1
        if ymax - y <= contact_tol:
            cnx[nc] = 0.0
            cny[nc] = -1.0
            nc += 1
        for k in range(n_caps):
            R = caps[k, 4] + contact_tol
            if x < min(caps[k, 0], caps[k, 2]) - R or x > max(caps[k, 0], caps[k, 2]) + R:
                continue
            if y < min(caps[k, 1], caps[k, 3]) - R or y > max(caps[k, 1], caps[k, 3]) + R:
                continue
            qx, qy = _closest_on_segment(x, y, caps[k, 0], caps[k, 1], caps[k, 2], caps[k, 3])
            wx = x - qx
            wy = y - qy
            d = math.sqrt(wx * wx + wy * wy)
            if d <= R and d > 0.0:
                cnx[nc] = wx / d
                cny[nc] = wy / d
                nc += 1
        # The wall cancels velocity into it (only numerical residue after a resting bounce).
        if nc > 0:
            vx, vy = _project_cone(vx, vy, cnx, cny, nc)
            # Only walls the marble stays on (not moving away from) constrain its acceleration.
            kept = 0
            for i in range(nc):
                if vx * cnx[i] + vy * cny[i] <= 1e-9:
                    cnx[kept] = cnx[i]
                    cny[kept] = cny[i]
                    kept += 1
            nc = kept

        # ---- constant acceleration of this segment.
        speed = math.sqrt(vx * vx + vy * vy)
        if speed > _TINY_SPEED:
            ax_ = fx / mass - mug * vx / speed
            ay_ = fy / mass - mug * vy / speed
            if nc > 0:
                ax_, ay_ = _project_cone(ax_, ay_, cnx, cny, nc)
        else:
            vx = 0.0
            vy = 0.0
            speed = 0.0
            gx = fx
            gy = fy
            if nc > 0:
                gx, gy = _project_cone(fx, fy, cnx, cny, nc)
            g = math.sqrt(gx * gx + gy * gy)
            if g <= mug * mass:
                # Static friction (and the walls) hold the marble for the rest of the step.
                return x, y, 0.0, 0.0, STATUS_RUNNING, dt, bounces
            ax_ = gx / mass - mug * gx / g
            ay_ = gy / mass - mug * gy / g

        # ---- earliest event of this segment.
        t_hit = T
        kind = 0  # 0 none, 1 stop, 2 wall, 3 hole, 4 goal
        hit_k = -1  # capsule index, or -1..-4 for the edges xmin, xmax, ymin, ymax
        if speed > 0.0:
            along = (ax_ * vx + ay_ * vy) / speed
            if along < 0.0:
                ts = speed / (-along)
                if ts < t_hit:
                    t_hit = ts
                    kind = 1
        bx0, bx1 = _extent(x, vx, ax_, t_hit)
        by0, by1 = _extent(y, vy, ay_, t_hit)
        # Board edges: ball-centre half-planes.
        if bx0 < xmin:
            te = _first_entry(x - xmin, vx, 0.5 * ax_, 0.0, 0.0, t_hit, False)
            if te < t_hit:
                t_hit = te
                kind = 2
                hit_k = -1
        if bx1 > xmax:
            te = _first_entry(xmax - x, -vx, -0.5 * ax_, 0.0, 0.0, t_hit, False)
            if te < t_hit:
                t_hit = te
                kind = 2
                hit_k = -2
        if by0 < ymin:
            te = _first_entry(y - ymin, vy, 0.5 * ay_, 0.0, 0.0, t_hit, False)
            if te < t_hit:
                t_hit = te
                kind = 2
                hit_k = -3
        if by1 > ymax:
            te = _first_entry(ymax - y, -vy, -0.5 * ay_, 0.0, 0.0, t_hit, False)
            if te < t_hit:
                t_hit = te
                kind = 2
                hit_k = -4
        # Capsules: the two long sides (with the foot on the segment) and the two end discs.
        for k in range(n_caps):
            R = caps[k, 4]
            ax0 = caps[k, 0]
            ay0 = caps[k, 1]
            ax1 = caps[k, 2]
            ay1 = caps[k, 3]
            if bx1 < min(ax0, ax1) - R or bx0 > max(ax0, ax1) + R:
                continue
            if by1 < min(ay0, ay1) - R or by0 > max(ay0, ay1) + R:
                continue
            sx = ax1 - ax0
            sy = ay1 - ay0
            L = math.sqrt(sx * sx + sy * sy)
            if L > 0.0:
                dxn = sx / L
                dyn = sy / L
                nxn = -dyn
                nyn = dxn
                wx = x - ax0
                wy = y - ay0
                s0 = nxn * wx + nyn * wy
                s1 = nxn * vx + nyn * vy
                s2 = 0.5 * (nxn * ax_ + nyn * ay_)
                for side in (1.0, -1.0):
                    te = _first_entry(side * s0 - R, side * s1, side * s2, 0.0, 0.0, t_hit, False)
                    if te < t_hit:
                        px = wx + vx * te + 0.5 * ax_ * te * te
                        py = wy + vy * te + 0.5 * ay_ * te * te
                        u = px * dxn + py * dyn
                        if 0.0 <= u <= L:
                            t_hit = te
                            kind = 2
                            hit_k = k
            for end in range(2):
                te = _disc_entry(x, y, vx, vy, ax_, ay_, caps[k, 2 * end], caps[k, 2 * end + 1], R, t_hit, False)
                if te < t_hit:
                    t_hit = te
                    kind = 2
                    hit_k = k
        # Holes and goal: entering the disc of the centre ends the run where it happens.
        for h in range(n_holes):
            r = holes[h, 2]
            if bx1 < holes[h, 0] - r or bx0 > holes[h, 0] + r or by1 < holes[h, 1] - r or by0 > holes[h, 1] + r:
                continue
            te = _disc_entry(x, y, vx, vy, ax_, ay_, holes[h, 0], holes[h, 1], r, t_hit, True)
            if te <= t_hit:
                t_hit = te
                kind = 3
        r = goal[2]
        if not (bx1 < goal[0] - r or bx0 > goal[0] + r or by1 < goal[1] - r or by0 > goal[1] + r):
            te = _disc_entry(x, y, vx, vy, ax_, ay_, goal[0], goal[1], r, t_hit, True)
            if te < t_hit or (te == t_hit and kind != 3):
                t_hit = te
                kind = 4

        # ---- advance to the event.
        x = x + vx * t_hit + 0.5 * ax_ * t_hit * t_hit
        y = y + vy * t_hit + 0.5 * ay_ * t_hit * t_hit
        vx = vx + ax_ * t_hit
        vy = vy + ay_ * t_hit
        t = t + t_hit
        if kind == 3:
            return x, y, vx, vy, STATUS_HOLE, t, bounces
        if kind == 4:
            return x, y, vx, vy, STATUS_GOAL, t, bounces
        if kind == 0:
            break
        events += 1
        if kind == 1:
            # Velocity along the segment's initial direction has reached zero.
            if math.sqrt(vx * vx + vy * vy) <= 1e-9 * (speed + 1.0):
                vx = 0.0
                vy = 0.0
        else:
            # Wall hit: normal and exact placement just outside the inflated wall.
            if hit_k == -1:
                nx_, ny_ = 1.0, 0.0
                x = xmin + push_eps
            elif hit_k == -2:
                nx_, ny_ = -1.0, 0.0
                x = xmax - push_eps
            elif hit_k == -3:
                nx_, ny_ = 0.0, 1.0
                y = ymin + push_eps
            elif hit_k == -4:
                nx_, ny_ = 0.0, -1.0
                y = ymax - push_eps
            else:
                qx, qy = _closest_on_segment(x, y, caps[hit_k, 0], caps[hit_k, 1], caps[hit_k, 2], caps[hit_k, 3])
                wx = x - qx
                wy = y - qy
                d = math.sqrt(wx * wx + wy * wy)
                if d > 0.0:
                    nx_ = wx / d
                    ny_ = wy / d
                else:
                    nx_ = 0.0
                    ny_ = 1.0
                R = caps[hit_k, 4]
                x = qx + nx_ * (R + push_eps)
                y = qy + ny_ * (R + push_eps)
            vn = vx * nx_ + vy * ny_
            if vn < 0.0:
                bounces += 1
                vx -= (1.0 + restitution) * vn * nx_
                vy -= (1.0 + restitution) * vn * ny_
                if -restitution * vn < rest_speed:
                    # Too slow to leave the wall: resting contact.
                    vn2 = vx * nx_ + vy * ny_
                    vx -= vn2 * nx_
                    vy -= vn2 * ny_
        if events >= max_events:
            return x, y, 0.0, 0.0, STATUS_RUNNING, dt, bounces
    return x, y, vx, vy, STATUS_RUNNING, dt, bounces


@nb.njit(cache=True)
def _step_single(state, action, noise, dt, caps, edges, holes, goal, params):
    speed = math.sqrt(state[2] * state[2] + state[3] * state[3])
    fx = action[0] + params[7] * speed * noise[0]
    fy = action[1] + params[7] * speed * noise[1]
    return _step_one(state[0], state[1], state[2], state[3], fx, fy, dt, caps, edges, holes, goal, params)


@nb.njit(cache=True, inline="always")
def _step_row(i, states, actions, noise, use_noise, dt, caps, edges, holes, goal, params, out, status, t_end, bounces):
    """One row of a batch step: its action plus speed-scaled noise, integrated by ``_step_one``."""
    fx = actions[i, 0]
    fy = actions[i, 1]
    if use_noise:
        speed = math.sqrt(states[i, 2] * states[i, 2] + states[i, 3] * states[i, 3])
        fx += params[7] * speed * noise[i, 0]
        fy += params[7] * speed * noise[i, 1]
    x, y, vx, vy, st, te, nb_ = _step_one(
        states[i, 0], states[i, 1], states[i, 2], states[i, 3], fx, fy, dt, caps, edges, holes, goal, params
    )
    out[i, 0] = x
    out[i, 1] = y
    out[i, 2] = vx
    out[i, 3] = vy
    status[i] = st
    t_end[i] = te
    bounces[i] = nb_


@nb.njit(cache=True, parallel=True)
def _step_many(states, actions, noise, use_noise, dt, caps, edges, holes, goal, params, out, status, t_end, bounces):
    for i in nb.prange(states.shape[0]):
        _step_row(i, states, actions, noise, use_noise, dt, caps, edges, holes, goal, params, out, status, t_end, bounces)


@nb.njit(cache=True)
def _step_many_serial(states, actions, noise, use_noise, dt, caps, edges, holes, goal, params, out, status, t_end, bounces):
    for i in range(states.shape[0]):
        _step_row(i, states, actions, noise, use_noise, dt, caps, edges, holes, goal, params, out, status, t_end, bounces)


@nb.njit(cache=True)
def _rollout_serial(states, actions, n_steps, dt, caps, edges, holes, goal, params, trail, status, t_total, steps_done):
    """Hold each row's action for up to ``n_steps`` periods (noise-free), stopping a row at its
    first event; ``trail[j, i]`` is row i's state after period j."""
    n = states.shape[0]
    for i in range(n):
        x = states[i, 0]
        y = states[i, 1]
        vx = states[i, 2]
        vy = states[i, 3]
        st = STATUS_RUNNING
        total = 0.0
        k = 0
        while k < n_steps:
            x, y, vx, vy, st, te, nb_ = _step_one(x, y, vx, vy, actions[i, 0], actions[i, 1], dt, caps, edges, holes, goal, params)
            trail[k, i, 0] = x
            trail[k, i, 1] = y
            trail[k, i, 2] = vx
            trail[k, i, 3] = vy
            total += te
            k += 1
            if st != STATUS_RUNNING:
                break
        status[i] = st
        t_total[i] = total
        steps_done[i] = k


# ============================================================================ model


class MazeModel:
    """The analytic simulator of one maze (thesis §1.2.1): the planners' model.

    Args:
        maze: the layout.
        config: physics parameters (time step, friction, restitution, noise scale).
        rng: generator for the force noise (required only when ``config.noise_scale > 0``);
            pass ``np.random.default_rng(seed)`` for reproducible noise.
    """

    def __init__(
        self,
        maze: Maze,
        config: MazePhysicsConfig | None = None,
        *,
        rng: np.random.Generator | None = None,
    ) -> None:
        self.maze = maze
        self.config = config if config is not None else MazePhysicsConfig()
        self.rng = rng
        r = maze.ball.radius_m
        walls = maze.walls_array
        caps = np.zeros((walls.shape[0], 5))
        caps[:, 0:4] = walls[:, 0:4]
        caps[:, 4] = walls[:, 4] + r
        self._caps = np.ascontiguousarray(caps)
        self._edges = np.array([r, maze.width_m - r, r, maze.height_m - r])
        self._holes = np.ascontiguousarray(maze.holes_array)
        self._goal = maze.goal_array
        self._zero2 = np.zeros(2)
        cfg = self.config
        self._params = np.array(
            [
                maze.ball.mass_kg,
                cfg.friction_coefficient * cfg.gravity_m_s2,
                cfg.restitution,
                cfg.rest_speed_m_s,
                float(cfg.max_events_per_step),
                _CONTACT_TOL,
                _PUSH_EPS,
                cfg.noise_scale,
            ]
        )

    # ---------------------------------------------------------------- helpers
    @property
    def friction_force_n(self) -> float:
        """Magnitude of the friction force [N] (mu * m * g)."""
        return self.config.friction_coefficient * self.config.gravity_m_s2 * self.maze.ball.mass_kg

    @property
    def dt_s(self) -> float:
        return self.config.dt_s

    def _dt(self, dt_s: float | None) -> float:
        if dt_s is None:
            return self.config.dt_s
        if not (math.isfinite(dt_s) and dt_s > 0):
            raise InvalidInputError("dt_s", "must be a positive finite number", dt_s)
        return float(dt_s)

    def _noisy(self) -> bool:
        return self.config.noise_scale > 0.0

    def _require_rng(self) -> np.random.Generator:
        if self.rng is None:
            raise InvalidInputError("rng", "noise_scale > 0 needs a seeded numpy Generator (rng=...)")
        return self.rng

    # ------------------------------------------------------------------ steps
    def step(self, state: np.ndarray, action: np.ndarray, *, dt_s: float | None = None) -> StepResult:
        """Advance one state ``(x, y, dx, dy)`` under force ``action = (fx, fy)`` [N] for ``dt_s``.

        An event (goal, hole) ends the step where it happens: the returned state and ``t_s`` are
        those of the event.
        """
        s = np.asarray(state, dtype=np.float64)
        a = np.asarray(action, dtype=np.float64)
        if s.shape != (4,) or a.shape != (2,):
            raise InvalidInputError("state/action", "must have shapes (4,) and (2,)", (s.shape, a.shape))
        if not (np.isfinite(s).all() and np.isfinite(a).all()):
            raise InvalidInputError("state/action", "must be finite")
        noise = self._require_rng().standard_normal(2) if self._noisy() else self._zero2
        x, y, vx, vy, st, te, nb_ = _step_single(
            s, a, noise, self._dt(dt_s), self._caps, self._edges, self._holes, self._goal, self._params
        )
        return StepResult(state=np.array([x, y, vx, vy]), status=int(st), t_s=float(te), bounces=int(nb_))

    def step_batch(self, states: np.ndarray, actions: np.ndarray, *, dt_s: float | None = None) -> BatchStepResult:
        """Vectorised :meth:`step` over ``states (N, 4)`` and ``actions (N, 2)`` (or one ``(2,)``
        action for all). Identical, state by state, to :meth:`step` (same kernel)."""
        s = np.ascontiguousarray(np.asarray(states, dtype=np.float64))
        a = np.asarray(actions, dtype=np.float64)
        if s.ndim != 2 or s.shape[1] != 4:
            raise InvalidInputError("states", "must have shape (N, 4)", s.shape)
        if a.shape == (2,):
            a = np.broadcast_to(a, (s.shape[0], 2))
        a = np.ascontiguousarray(a)
        if a.shape != (s.shape[0], 2):
            raise InvalidInputError("actions", f"must have shape ({s.shape[0]}, 2) or (2,)", a.shape)
        if not (np.isfinite(s).all() and np.isfinite(a).all()):
            raise InvalidInputError("states/actions", "must be finite")
        n = s.shape[0]
        if self._noisy():
            noise = self._require_rng().standard_normal((n, 2))
        else:
            noise = np.zeros((1, 2))
        out = np.empty((n, 4))
        status = np.empty(n, dtype=np.int8)
        t_end = np.empty(n)
        bounces = np.empty(n, dtype=np.int32)
        kernel = _step_many if n >= _PARALLEL_MIN_BATCH else _step_many_serial
        kernel(
            s, a, noise, self._noisy(), self._dt(dt_s), self._caps, self._edges, self._holes, self._goal,
            self._params, out, status, t_end, bounces,
        )
        return BatchStepResult(states=out, status=status, t_s=t_end, bounces=bounces)

    def rollout_batch(
        self, states: np.ndarray, actions: np.ndarray, n_steps: int, *, dt_s: float | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Hold each action for up to ``n_steps`` steps from each state, noise-free, in one compiled
        call (the A* action multiplier). Returns ``trail (n_steps, N, 4)``, ``status (N,)``,
        ``t_s (N,)`` (total time, shorter when an event ended the row) and ``steps (N,)``
        (periods simulated). Identical to ``n_steps`` successive noise-free :meth:`step_batch`
        calls that drop rows after their event."""
        s = np.ascontiguousarray(np.asarray(states, dtype=np.float64))
        a = np.ascontiguousarray(np.broadcast_to(np.asarray(actions, dtype=np.float64), (s.shape[0], 2)))
        if s.ndim != 2 or s.shape[1] != 4:
            raise InvalidInputError("states", "must have shape (N, 4)", s.shape)
        if not (isinstance(n_steps, (int, np.integer)) and n_steps >= 1):
            raise InvalidInputError("n_steps", "must be a positive integer", n_steps)
        n = s.shape[0]
        trail = np.zeros((int(n_steps), n, 4))
        status = np.empty(n, dtype=np.int8)
        t_total = np.empty(n)
        steps = np.empty(n, dtype=np.int64)
        _rollout_serial(s, a, int(n_steps), self._dt(dt_s), self._caps, self._edges, self._holes, self._goal,
                        self._params, trail, status, t_total, steps)
        return trail, status, t_total, steps

    def step_with_noise(
        self, state: np.ndarray, action: np.ndarray, noise: np.ndarray, *, dt_s: float | None = None
    ) -> StepResult:
        """:meth:`step` with explicit standard-normal noise samples ``noise (2,)`` (scaled inside by
        ``noise_scale * speed``), for callers that manage their own random streams."""
        s = np.asarray(state, dtype=np.float64)
        a = np.asarray(action, dtype=np.float64)
        z = np.asarray(noise, dtype=np.float64)
        x, y, vx, vy, st, te, nb_ = _step_single(
            s, a, z, self._dt(dt_s), self._caps, self._edges, self._holes, self._goal, self._params
        )
        return StepResult(state=np.array([x, y, vx, vy]), status=int(st), t_s=float(te), bounces=int(nb_))
