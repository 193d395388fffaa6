"""The crossing trace (``stack dog cross --trace FILE``): one walk across a terrain as a ``.npz``
archive in the format ``stack-dog-trace/1`` (``docs/walk_trace.md``; the maze's
``stack-trace/1`` is the model: a format tag, validation with one-line errors naming the field,
atomic writes, no pickles).

Contents: the terrain (name, ``Heightmap.content_hash()``, optionally the heightmap itself so
``stack dog show`` needs nothing else), start ``(x, y, yaw)``, goal ``(x, y)`` and radius; per
control tick (100 Hz) the time, body pose, measured and commanded joint angles and foot
contacts; per step the leg, the stance at its start, the target, start / end time and outcome;
the planner invocations (time, planning duration, status, plan length, reason); a JSON summary.

:class:`CrossingRecorder` builds a trace while the robot walks: ``record_tick`` appends references
to the state's (read-only) arrays, so a tick costs a few microseconds; ``finish`` stacks them.
Plain numpy; no simulator, no plotting (the picture is :mod:`stack.walk.figures`).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from stack._files import write_npz_atomic
from stack.dog.model import LEG_NAMES, NUM_JOINTS
from stack.errors import InvalidInputError
from stack.terrain.heightmap import Heightmap, heightmap_from_arrays

__all__ = [
    "TRACE_FORMAT",
    "STEP_OUTCOMES",
    "SUMMARY_KEYS",
    "CrossingTrace",
    "CrossingRecorder",
    "save_crossing_trace",
    "load_crossing_trace",
]

TRACE_FORMAT = "stack-dog-trace/1"

#: Step outcomes a trace may hold: executed, refused by the safety monitor, a foot could not
#: reach its target, the robot fell, the step ran out of time.
STEP_OUTCOMES: tuple[str, ...] = ("done", "unsafe", "unreachable", "fall", "timeout", "no_touchdown", "tipping")

#: Summary entries every trace has (``finish`` fills what the caller leaves out from the recording).
SUMMARY_KEYS: tuple[str, ...] = ("reached", "sim_time_s", "planner_invocations", "planning_time_s", "steps",
                                 "falls", "speed_cm_s")

# array key -> (trailing shape, kind) of the per-tick / per-step / per-plan arrays
_TICK_ARRAYS: dict[str, tuple[tuple[int, ...], str]] = {
    "tick_time_s": ((), "f"),
    "body_position_in_world_m": ((3,), "f"),
    "body_quaternion_xyzw": ((4,), "f"),
    "joint_angles_rad": ((NUM_JOINTS,), "f"),
    "commanded_joint_angles_rad": ((NUM_JOINTS,), "f"),
    "foot_contacts": ((4,), "b"),
}
_OPTIONAL_TICK_ARRAYS: dict[str, tuple[tuple[int, ...], str]] = {
    "measured_body_position_in_world_m": ((3,), "f"),
    "measured_body_quaternion_xyzw": ((4,), "f"),
}
_STEP_ARRAYS: dict[str, tuple[tuple[int, ...], str]] = {
    "step_leg": ((), "i"),
    "step_stance": ((4, 3), "f"),
    "step_target": ((3,), "f"),
    "step_start_time_s": ((), "f"),
    "step_end_time_s": ((), "f"),
    "step_outcome": ((), "s"),
}
_PLAN_ARRAYS: dict[str, tuple[tuple[int, ...], str]] = {
    "plan_time_s": ((), "f"),
    "plan_planning_time_s": ((), "f"),
    "plan_status": ((), "s"),
    "plan_steps": ((), "i"),
    "plan_reason": ((), "s"),
}
_HEIGHTMAP_FIELDS = {"heights": "heightmap_heights_m", "resolution": "heightmap_resolution_m",
                     "origin": "heightmap_origin_in_world"}


def _array(value: Any, name: str, trailing: tuple[int, ...], kind: str, rows: int | None) -> np.ndarray:
    """``value`` as a ``(rows, *trailing)`` array of ``kind`` (f: finite float64, i: int64, b: bool,
    s: str), or an :class:`InvalidInputError` naming ``name``."""
    try:
        a = np.asarray(value)
    except Exception:  # noqa: BLE001 - anything numpy rejects
        raise InvalidInputError(name, "must be an array", type(value).__name__) from None
    if a.size == 0 and a.ndim <= 1:
        a = a.reshape((0, *trailing))
    if a.ndim != 1 + len(trailing) or a.shape[1:] != trailing:
        raise InvalidInputError(name, f"must have shape (N{''.join(f', {n}' for n in trailing)})", a.shape)
    if rows is not None and a.shape[0] != rows:
        raise InvalidInputError(name, f"must have {rows} rows (one per entry)", a.shape[0])
    if kind == "s":
        if a.size and a.dtype.kind not in "US":
            raise InvalidInputError(name, "must hold strings", str(a.dtype))
        return np.array([str(v) for v in a.tolist()], dtype=str).reshape(a.shape) if a.size else np.zeros(a.shape, dtype="<U1")
    if kind == "b":
        if a.size and a.dtype.kind not in "bui":
            raise InvalidInputError(name, "must hold booleans", str(a.dtype))
        return a.astype(bool)
    if a.size and a.dtype.kind not in "biuf":
        raise InvalidInputError(name, "must hold numbers", str(a.dtype))
    if kind == "i":
        if a.size and a.dtype.kind == "f" and not np.all(a == np.round(a)):
            raise InvalidInputError(name, "must hold integers", a.tolist()[:4])
        return a.astype(np.int64)
    a = a.astype(np.float64)
    if not np.all(np.isfinite(a)):
        raise InvalidInputError(name, "must be finite")
    return a


def _vector(value: Any, name: str, n: int) -> np.ndarray:
    """``value`` as ``n`` finite floats, or an :class:`InvalidInputError` naming ``name``."""
    try:
        a = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise InvalidInputError(name, f"must be {n} numbers", value) from None
    if a.shape != (n,) or not np.all(np.isfinite(a)):
        raise InvalidInputError(name, f"must be {n} finite numbers", a.tolist()[:6])
    a.setflags(write=False)
    return a


def _scalar(value: Any, name: str) -> float:
    try:
        v = float(np.asarray(value, dtype=np.float64).reshape(()))
    except (TypeError, ValueError):
        raise InvalidInputError(name, "must be a number", value) from None
    if not math.isfinite(v):
        raise InvalidInputError(name, "must be finite", v)
    return v


def _leg_number(leg: Any) -> int:
    if isinstance(leg, str):
        if leg not in LEG_NAMES:
            raise InvalidInputError("leg", f"must be one of {', '.join(LEG_NAMES)} or 0-3", leg)
        return LEG_NAMES.index(leg)
    if isinstance(leg, bool) or not isinstance(leg, (int, np.integer)) or not 0 <= int(leg) <= 3:
        raise InvalidInputError("leg", f"must be one of {', '.join(LEG_NAMES)} or 0-3", leg)
    return int(leg)


@dataclass(frozen=True, kw_only=True, eq=False)
class CrossingTrace:
    """One recorded crossing (format ``stack-dog-trace/1``). Arrays are validated on construction.

    Attributes:
        terrain_name, terrain_hash: the terrain walked on (``Heightmap.content_hash()``).
        start: ``(3,)`` body start ``(x [m], y [m], yaw [rad])``.
        goal_xy: ``(2,)`` goal [m]; ``goal_radius_m``: reached when the body centre is this close (x-y).
        tick_time_s: ``(T,)`` backend time of each control tick [s].
        body_position_in_world_m, body_quaternion_xyzw: ``(T, 3)``, ``(T, 4)`` body pose: the true
            pose when the backend knows it (simulation), else the measured one.
        joint_angles_rad: ``(T, 12)`` measured joint angles; commanded_joint_angles_rad: ``(T, 12)``
            the command held over the tick that ended there.
        foot_contacts: ``(T, 4)`` bool (FL, FR, HL, HR).
        measured_body_position_in_world_m, measured_body_quaternion_xyzw: optional ``(T, 3)``,
            ``(T, 4)`` what motion capture gave the controller (only when different from the truth).
        step_leg: ``(S,)`` flight leg 0-3 (FL, FR, HL, HR); step_stance: ``(S, 4, 3)`` the four
            foot centres at the step's start [m]; step_target: ``(S, 3)`` the flight foot's target
            [m]; step_start_time_s, step_end_time_s: ``(S,)`` [s]; step_outcome: ``(S,)`` one of
            :data:`STEP_OUTCOMES`.
        plan_time_s, plan_planning_time_s: ``(K,)`` when the planner was invoked and how long it
            took [s]; plan_status, plan_reason: ``(K,)`` str; plan_steps: ``(K,)`` steps planned.
        summary: JSON-friendly dict with at least :data:`SUMMARY_KEYS`.
        heightmap: the terrain itself (optional; its hash must be ``terrain_hash``).
    """

    terrain_name: str = ""
    terrain_hash: str = ""
    start: np.ndarray
    goal_xy: np.ndarray
    goal_radius_m: float
    tick_time_s: np.ndarray
    body_position_in_world_m: np.ndarray
    body_quaternion_xyzw: np.ndarray
    joint_angles_rad: np.ndarray
    commanded_joint_angles_rad: np.ndarray
    foot_contacts: np.ndarray
    step_leg: np.ndarray
    step_stance: np.ndarray
    step_target: np.ndarray
    step_start_time_s: np.ndarray
    step_end_time_s: np.ndarray
    step_outcome: np.ndarray
    plan_time_s: np.ndarray
    plan_planning_time_s: np.ndarray
    plan_status: np.ndarray
    plan_steps: np.ndarray
    plan_reason: np.ndarray
    summary: dict[str, Any] = field(default_factory=dict)
    heightmap: Heightmap | None = None
    measured_body_position_in_world_m: np.ndarray | None = None
    measured_body_quaternion_xyzw: np.ndarray | None = None

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        for name in ("terrain_name", "terrain_hash"):
            if not isinstance(getattr(self, name), str):
                raise InvalidInputError(name, "must be a string", getattr(self, name))
        set_(self, "start", _vector(self.start, "start", 3))
        set_(self, "goal_xy", _vector(self.goal_xy, "goal_xy", 2))
        radius = _scalar(self.goal_radius_m, "goal_radius_m")
        if radius <= 0.0:
            raise InvalidInputError("goal_radius_m", "must be positive [m]", radius)
        set_(self, "goal_radius_m", radius)
        for group in (_TICK_ARRAYS, _STEP_ARRAYS, _PLAN_ARRAYS):
            rows = None
            for name, (trailing, kind) in group.items():
                a = _array(getattr(self, name), name, trailing, kind, rows)
                rows = a.shape[0]
                a.setflags(write=False)
                set_(self, name, a)
            if group is _TICK_ARRAYS:
                for opt, (trailing, kind) in _OPTIONAL_TICK_ARRAYS.items():
                    if getattr(self, opt) is not None:
                        a = _array(getattr(self, opt), opt, trailing, kind, rows)
                        a.setflags(write=False)
                        set_(self, opt, a)
        if np.any(np.diff(self.tick_time_s) < 0.0):
            raise InvalidInputError("tick_time_s", "must not decrease")
        norms = np.linalg.norm(self.body_quaternion_xyzw, axis=1)
        if np.any(np.abs(norms - 1.0) > 1e-6):
            raise InvalidInputError("body_quaternion_xyzw", "must hold unit quaternions", float(norms[np.argmax(np.abs(norms - 1.0))]))
        if np.any((self.step_leg < 0) | (self.step_leg > 3)):
            raise InvalidInputError("step_leg", "must hold legs 0-3 (FL, FR, HL, HR)", self.step_leg.tolist()[:8])
        bad = [o for o in self.step_outcome.tolist() if o not in STEP_OUTCOMES]
        if bad:
            raise InvalidInputError("step_outcome", f"must be one of {', '.join(STEP_OUTCOMES)}", bad[0])
        if np.any(self.step_end_time_s < self.step_start_time_s):
            raise InvalidInputError("step_end_time_s", "must not be before step_start_time_s")
        if np.any(self.plan_planning_time_s < 0.0):
            raise InvalidInputError("plan_planning_time_s", "must be >= 0 [s]")
        if np.any(self.plan_steps < 0):
            raise InvalidInputError("plan_steps", "must be >= 0")
        set_(self, "summary", _checked_summary(self.summary))
        if self.heightmap is not None:
            if not isinstance(self.heightmap, Heightmap):
                raise InvalidInputError("heightmap", "must be a stack.terrain Heightmap or None", type(self.heightmap).__name__)
            digest = self.heightmap.content_hash()
            if not self.terrain_hash:
                set_(self, "terrain_hash", digest)
            elif self.terrain_hash != digest:
                raise InvalidInputError("terrain_hash", "does not match the embedded heightmap", self.terrain_hash[:12])

    # ------------------------------------------------------------------ views
    @property
    def num_ticks(self) -> int:
        return int(self.tick_time_s.shape[0])

    @property
    def num_steps(self) -> int:
        return int(self.step_leg.shape[0])

    @property
    def num_plans(self) -> int:
        return int(self.plan_time_s.shape[0])

    def body_xy_at(self, time_s: Any) -> np.ndarray:
        """``(..., 2)`` body x-y [m] at the given times, linear between ticks (clamped at the ends);
        NaN when there are no ticks."""
        t = np.asarray(time_s, dtype=np.float64)
        if self.num_ticks == 0:
            return np.full((*t.shape, 2), np.nan)
        xy = self.body_position_in_world_m[:, :2]
        return np.stack([np.interp(t, self.tick_time_s, xy[:, 0]), np.interp(t, self.tick_time_s, xy[:, 1])], axis=-1)


def _checked_summary(summary: Any) -> dict[str, Any]:
    if not isinstance(summary, Mapping):
        raise InvalidInputError("summary", "must be a dict", type(summary).__name__)
    out = dict(summary)
    for key in SUMMARY_KEYS:
        if key not in out:
            raise InvalidInputError(f"summary.{key}", "is missing")
    if not isinstance(out["reached"], bool):
        raise InvalidInputError("summary.reached", "must be true or false", out["reached"])
    for key in SUMMARY_KEYS[1:]:
        v = out[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
            raise InvalidInputError(f"summary.{key}", "must be a number >= 0", v)
    for key in ("planner_invocations", "steps", "falls"):
        if int(out[key]) != out[key]:
            raise InvalidInputError(f"summary.{key}", "must be an integer", out[key])
    try:
        return json.loads(json.dumps(out, allow_nan=False))
    except (TypeError, ValueError) as exc:
        raise InvalidInputError("summary", f"must be JSON-serialisable ({exc})") from None


class CrossingRecorder:
    """Builds a :class:`CrossingTrace` while the robot walks (append-only, cheap per tick).

    Args:
        terrain: the heightmap walked on (hashed; embedded when ``embed_heightmap``), or ``None``.
        terrain_name: label (defaults to the heightmap's name).
        start: ``(x, y, yaw)`` [m, m, rad]; goal_xy: ``(x, y)`` [m]; goal_radius_m: [m].
        embed_heightmap: store the heightmap in the trace (``stack dog show`` then needs nothing
            else); True.
        terrain_hash: the terrain's hash when no heightmap is given.
    """

    def __init__(self, *, terrain: Heightmap | None = None, terrain_name: str = "", start: Any, goal_xy: Any,
                 goal_radius_m: float, embed_heightmap: bool = True, terrain_hash: str = "") -> None:
        if terrain is not None and not isinstance(terrain, Heightmap):
            raise InvalidInputError("terrain", "must be a stack.terrain Heightmap or None", type(terrain).__name__)
        self.terrain = terrain
        self.terrain_name = str(terrain_name or (terrain.name if terrain is not None else ""))
        self.terrain_hash = terrain.content_hash() if terrain is not None else str(terrain_hash)
        self.embed_heightmap = bool(embed_heightmap)
        self.start = _vector(start, "start", 3)
        self.goal_xy = _vector(goal_xy, "goal_xy", 2)
        self.goal_radius_m = _scalar(goal_radius_m, "goal_radius_m")
        if self.goal_radius_m <= 0.0:
            raise InvalidInputError("goal_radius_m", "must be positive [m]", self.goal_radius_m)
        self._ticks: list[tuple[Any, ...]] = []
        self._measured: list[tuple[np.ndarray, np.ndarray]] = []
        self._measured_differs = False
        self._steps: list[tuple[Any, ...]] = []
        self._plans: list[tuple[Any, ...]] = []

    # ------------------------------------------------------------------ recording
    def record_tick(self, *, state: Any, commanded_joint_angles_rad: Any) -> None:
        """One control tick: the :class:`~stack.dog.backend.QuadrupedState` after it and the
        joint angles commanded over it. Stores references to the state's read-only arrays (no
        copies) and a copy of the command; validated at :meth:`finish`."""
        truth = state.truth if state.truth is not None else state
        contacts = state.foot_contacts if state.foot_contacts is not None else _NO_CONTACTS
        self._ticks.append((state.time_s, truth.body_position_in_world_m, truth.body_quaternion_xyzw,
                            state.joint_angles_rad, np.array(commanded_joint_angles_rad, dtype=np.float64), contacts))
        measured = (state.body_position_in_world_m, state.body_quaternion_xyzw)
        self._measured.append(measured)
        if truth is not state:
            self._measured_differs = True

    def record_step(self, *, leg: Any, stance: Any, target: Any, start_time_s: float, end_time_s: float,
                    outcome: str) -> None:
        """One step: flight ``leg`` (0-3 or a name), the ``(4, 3)`` stance at its start [m], the
        ``(3,)`` target [m], its start / end time [s] and outcome (:data:`STEP_OUTCOMES`)."""
        if outcome not in STEP_OUTCOMES:
            raise InvalidInputError("outcome", f"must be one of {', '.join(STEP_OUTCOMES)}", outcome)
        stance = _vector(stance, "stance", 12).reshape(4, 3)
        target = _vector(target, "target", 3)
        self._steps.append((_leg_number(leg), stance, target, _scalar(start_time_s, "start_time_s"),
                            _scalar(end_time_s, "end_time_s"), outcome))

    def record_plan(self, *, time_s: float, planning_time_s: float, status: Any = "", steps: int = 0,
                    reason: Any = "") -> None:
        """One planner invocation: when [s], how long it took [s], its status, the number of steps
        planned and why it was invoked (``"start"``, ``"unsafe"``, ...)."""
        self._plans.append((_scalar(time_s, "time_s"), _scalar(planning_time_s, "planning_time_s"), str(status),
                            int(steps), str(reason)))

    @property
    def num_ticks(self) -> int:
        return len(self._ticks)

    # ------------------------------------------------------------------ result
    def finish(self, summary: Mapping[str, Any] | None = None) -> CrossingTrace:
        """The trace so far. ``summary`` entries win; missing :data:`SUMMARY_KEYS` are computed
        from the recording (steps, plans and planning time counted, falls = ``fall`` outcomes,
        reached = last body position within the goal radius, speed = start-goal distance over the
        recorded time). The recorder can keep recording afterwards."""
        ticks, steps, plans = self._ticks, self._steps, self._plans

        def column(rows: list[tuple[Any, ...]], k: int, trailing: tuple[int, ...], dtype: Any) -> np.ndarray:
            if not rows:
                return np.zeros((0, *trailing), dtype=dtype)
            return np.array([r[k] for r in rows], dtype=dtype)

        tick_time = column(ticks, 0, (), np.float64)
        body = column(ticks, 1, (3,), np.float64)
        sim_time = float(tick_time[-1] - tick_time[0]) if len(ticks) > 1 else 0.0
        reached = bool(len(ticks) and np.linalg.norm(body[-1, :2] - self.goal_xy) <= self.goal_radius_m)
        distance = float(np.linalg.norm(self.goal_xy - self.start[:2]))
        computed: dict[str, Any] = {
            "reached": reached,
            "sim_time_s": sim_time,
            "planner_invocations": len(plans),
            "planning_time_s": float(sum(p[1] for p in plans)),
            "steps": len(steps),
            "falls": int(sum(s[5] == "fall" for s in steps)),
            "speed_cm_s": 100.0 * distance / sim_time if sim_time > 0 else 0.0,
        }
        merged = {**computed, **(dict(summary) if summary is not None else {})}
        measured: dict[str, Any] = {}
        if self._measured_differs:
            measured = dict(measured_body_position_in_world_m=column(self._measured, 0, (3,), np.float64),
                            measured_body_quaternion_xyzw=column(self._measured, 1, (4,), np.float64))
        return CrossingTrace(
            terrain_name=self.terrain_name, terrain_hash=self.terrain_hash, start=self.start, goal_xy=self.goal_xy,
            goal_radius_m=self.goal_radius_m, tick_time_s=tick_time, body_position_in_world_m=body,
            body_quaternion_xyzw=column(ticks, 2, (4,), np.float64), joint_angles_rad=column(ticks, 3, (NUM_JOINTS,), np.float64),
            commanded_joint_angles_rad=column(ticks, 4, (NUM_JOINTS,), np.float64),
            foot_contacts=column(ticks, 5, (4,), bool),
            step_leg=column(steps, 0, (), np.int64), step_stance=column(steps, 1, (4, 3), np.float64),
            step_target=column(steps, 2, (3,), np.float64), step_start_time_s=column(steps, 3, (), np.float64),
            step_end_time_s=column(steps, 4, (), np.float64),
            step_outcome=np.array([s[5] for s in steps], dtype=str) if steps else np.zeros(0, dtype="<U1"),
            plan_time_s=column(plans, 0, (), np.float64), plan_planning_time_s=column(plans, 1, (), np.float64),
            plan_status=np.array([p[2] for p in plans], dtype=str) if plans else np.zeros(0, dtype="<U1"),
            plan_steps=column(plans, 3, (), np.int64),
            plan_reason=np.array([p[4] for p in plans], dtype=str) if plans else np.zeros(0, dtype="<U1"),
            summary=merged, heightmap=self.terrain if self.embed_heightmap else None, **measured)


_NO_CONTACTS = np.zeros(4, dtype=bool)
_NO_CONTACTS.setflags(write=False)


# --------------------------------------------------------------------------- files
def save_crossing_trace(trace: CrossingTrace, path: str | Path) -> Path:
    """Write ``trace`` to ``path`` (``.npz``, compressed; a temporary file in the same directory,
    then renamed, so readers never see half a file). Returns the path."""
    if not isinstance(trace, CrossingTrace):
        raise InvalidInputError("trace", "must be a CrossingTrace", type(trace).__name__)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload: dict[str, np.ndarray] = {
        "format": np.array(TRACE_FORMAT),
        "terrain_name": np.array(trace.terrain_name),
        "terrain_hash": np.array(trace.terrain_hash),
        "start": trace.start,
        "goal_xy": trace.goal_xy,
        "goal_radius_m": np.array(trace.goal_radius_m),
        "summary_json": np.array(json.dumps(trace.summary, sort_keys=True)),
    }
    for name in (*_TICK_ARRAYS, *_STEP_ARRAYS, *_PLAN_ARRAYS):
        payload[name] = getattr(trace, name)
    for name in _OPTIONAL_TICK_ARRAYS:
        if getattr(trace, name) is not None:
            payload[name] = getattr(trace, name)
    if trace.heightmap is not None:
        hm = trace.heightmap
        payload["heightmap_heights_m"] = hm.heights_m
        payload["heightmap_resolution_m"] = np.array(hm.resolution_m)
        payload["heightmap_origin_in_world"] = np.array(hm.origin_in_world)
        payload["heightmap_name"] = np.array(hm.name)
    return write_npz_atomic(path, **payload)


def load_crossing_trace(path: str | Path) -> CrossingTrace:
    """Read a trace written by :func:`save_crossing_trace`.

    Raises:
        InvalidInputError: missing file, not a ``stack-dog-trace/1`` archive, a missing or
            malformed field (named in the one-line message).
    """
    path = Path(path)
    source = str(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            keys = set(data.files)
            if "format" not in keys:
                raise InvalidInputError("format", f"is missing: not a {TRACE_FORMAT} file")
            tag = str(data["format"])
            if tag != TRACE_FORMAT:
                raise InvalidInputError("format", f"must be {TRACE_FORMAT!r}", tag)
            required = ("start", "goal_xy", "goal_radius_m", "summary_json", *_TICK_ARRAYS, *_STEP_ARRAYS, *_PLAN_ARRAYS)
            for key in required:
                if key not in keys:
                    raise InvalidInputError(key, "required field is missing")
            try:
                summary = json.loads(str(data["summary_json"]))
            except ValueError:
                raise InvalidInputError("summary_json", "is not valid JSON") from None
            heightmap = None
            if "heightmap_heights_m" in keys:
                for key in ("heightmap_resolution_m", "heightmap_origin_in_world"):
                    if key not in keys:
                        raise InvalidInputError(key, "required with heightmap_heights_m, missing")
                try:
                    heightmap = heightmap_from_arrays(
                        data["heightmap_heights_m"], data["heightmap_resolution_m"], data["heightmap_origin_in_world"],
                        name=str(data["heightmap_name"]) if "heightmap_name" in keys else "")
                except InvalidInputError as exc:
                    raise InvalidInputError(_HEIGHTMAP_FIELDS.get(exc.field, exc.field), exc.reason, exc.value) from None
            arrays = {k: data[k] for k in (*_TICK_ARRAYS, *_STEP_ARRAYS, *_PLAN_ARRAYS, *_OPTIONAL_TICK_ARRAYS) if k in keys}
            return CrossingTrace(
                terrain_name=str(data["terrain_name"]) if "terrain_name" in keys else "",
                terrain_hash=str(data["terrain_hash"]) if "terrain_hash" in keys else "",
                start=data["start"], goal_xy=data["goal_xy"], goal_radius_m=data["goal_radius_m"],
                summary=summary, heightmap=heightmap, **arrays)
    except FileNotFoundError:
        raise InvalidInputError("trace", "no such file", source=source) from None
    except InvalidInputError as exc:
        if not exc.source:
            raise InvalidInputError(exc.field, exc.reason, exc.value, source=source) from None
        raise
    except (OSError, ValueError, KeyError, EOFError) as exc:
        raise InvalidInputError("trace", f"cannot be read as .npz ({exc.__class__.__name__})", source=source) from None
