"""The one trace format of every maze command (``--trace FILE``): a ``.npz`` archive.

Keys (see ``docs/trace_format.md``):

* ``format`` — ``"stack-trace/1"``;
* ``t`` (T+1,) [s] — times of the recorded states, ``t[0] = 0``;
* ``states`` (T+1, 4) [m, m/s] — ``(x, y, dx, dy)`` at those times (for plants with noisy sensing:
  the true state when known, else the observation);
* ``actions`` (T, 2) [N] — force held from ``t[k]`` to ``t[k+1]``;
* ``outcome`` — ``"goal"``, ``"hole"``, ``"timeout"`` or ``"running"``;
* ``maze_name``, ``maze_hash`` — the layout the trace was recorded on;
* optional ``observations`` (T+1, 4) — what the controller saw;
* optional ``action_origins`` (T, 2) [m] — where each action was originally planned (the position
  of the library entry that supplied it, thesis fig. 3.7); defaults to the state positions;
* ``bounces`` — wall hits in the whole trace (int).

The last state is the state at the event (goal, hole) when the trace ended with one, so ``t[-1]``
may be shorter than a whole control period after ``t[-2]``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from stack._files import write_npz_atomic
from stack.errors import InvalidInputError

__all__ = ["TRACE_FORMAT", "Trace", "save_trace", "load_trace"]

TRACE_FORMAT = "stack-trace/1"
_OUTCOMES = ("goal", "hole", "timeout", "running")


@dataclass(frozen=True)
class Trace:
    """A recorded maze run. Arrays are validated on construction."""

    t: np.ndarray
    states: np.ndarray
    actions: np.ndarray
    outcome: str
    maze_name: str = ""
    maze_hash: str = ""
    bounces: int = 0
    observations: np.ndarray | None = None
    action_origins: np.ndarray | None = None

    def __post_init__(self) -> None:
        t = np.asarray(self.t, dtype=np.float64).reshape(-1)
        states = np.asarray(self.states, dtype=np.float64)
        actions = np.asarray(self.actions, dtype=np.float64).reshape(-1, 2)
        if states.ndim != 2 or states.shape[1] != 4:
            raise InvalidInputError("states", "must have shape (T+1, 4)", states.shape)
        if t.shape[0] != states.shape[0]:
            raise InvalidInputError("t", f"must have one time per state ({states.shape[0]})", t.shape[0])
        if actions.shape[0] != max(states.shape[0] - 1, 0):
            raise InvalidInputError("actions", f"must have one action per interval ({states.shape[0] - 1})", actions.shape[0])
        if self.outcome not in _OUTCOMES:
            raise InvalidInputError("outcome", f"must be one of {', '.join(_OUTCOMES)}", self.outcome)
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(states)) and np.all(np.isfinite(actions))):
            raise InvalidInputError("trace", "arrays must be finite")
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "states", states)
        object.__setattr__(self, "actions", actions)
        if self.observations is not None:
            obs = np.asarray(self.observations, dtype=np.float64)
            if obs.shape != states.shape:
                raise InvalidInputError("observations", f"must have shape {states.shape}", obs.shape)
            object.__setattr__(self, "observations", obs)
        if self.action_origins is not None:
            origins = np.asarray(self.action_origins, dtype=np.float64).reshape(-1, 2)
            if origins.shape[0] != actions.shape[0]:
                raise InvalidInputError("action_origins", f"must have one row per action ({actions.shape[0]})", origins.shape[0])
            object.__setattr__(self, "action_origins", origins)

    @property
    def origins(self) -> np.ndarray:
        """Where each action was planned (defaults to the state positions)."""
        if self.action_origins is not None:
            return self.action_origins
        return self.states[:-1, 0:2]


def save_trace(trace: Trace, path: str | Path) -> Path:
    """Write ``trace`` to ``path`` (``.npz``; written to a temporary file, then renamed)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload: dict[str, np.ndarray] = {
        "format": np.array(TRACE_FORMAT),
        "t": trace.t,
        "states": trace.states,
        "actions": trace.actions,
        "outcome": np.array(trace.outcome),
        "maze_name": np.array(trace.maze_name),
        "maze_hash": np.array(trace.maze_hash),
        "bounces": np.array(int(trace.bounces)),
    }
    if trace.observations is not None:
        payload["observations"] = trace.observations
    if trace.action_origins is not None:
        payload["action_origins"] = trace.action_origins
    return write_npz_atomic(path, **payload)


def load_trace(path: str | Path) -> Trace:
    """Read a trace written by :func:`save_trace`.

    Raises:
        InvalidInputError: missing file, not a trace, or inconsistent arrays.
    """
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            keys = set(data.files)
            if "format" not in keys or str(data["format"]) != TRACE_FORMAT:
                raise InvalidInputError("format", f"not a {TRACE_FORMAT} file", source=str(path))
            for key in ("t", "states", "actions", "outcome"):
                if key not in keys:
                    raise InvalidInputError(key, "required array is missing", source=str(path))
            return Trace(
                t=data["t"],
                states=data["states"],
                actions=data["actions"],
                outcome=str(data["outcome"]),
                maze_name=str(data["maze_name"]) if "maze_name" in keys else "",
                maze_hash=str(data["maze_hash"]) if "maze_hash" in keys else "",
                bounces=int(data["bounces"]) if "bounces" in keys else 0,
                observations=data["observations"] if "observations" in keys else None,
                action_origins=data["action_origins"] if "action_origins" in keys else None,
            )
    except FileNotFoundError:
        raise InvalidInputError("trace", "no such file", source=str(path)) from None
    except InvalidInputError as exc:
        if not exc.source:
            raise InvalidInputError(exc.field, exc.reason, exc.value, source=str(path)) from None
        raise
    except (OSError, ValueError, KeyError) as exc:
        raise InvalidInputError("trace", f"cannot be read as .npz ({exc.__class__.__name__})", source=str(path)) from None
