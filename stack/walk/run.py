"""One crossing on the PyBullet backend, as the CLI, the scripts and the tests run it.

Glue only: builds the backend with the walking disturbances (``docs/walking.md``), stands the
robot at the start, runs :func:`stack.walk.crossing.cross_terrain`, records the trace.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace
from typing import Any

import numpy as np

from stack.dog.disturbances import DISTURBANCE_CHOICES, DISTURBANCE_PRESETS
from stack.errors import InvalidInputError
from stack.terrain.heightmap import Heightmap
from stack.walk.crossing import CrossingConfig, StepSource, cross_terrain

__all__ = ["run_crossing", "default_backend_config"]


def default_backend_config(seed: int = 0, *, disturbances: bool | str = True) -> Any:
    """The PyBullet backend settings every walking experiment uses: the fixed, documented
    disturbances of ``docs/walking.md`` (slips, low-friction patches, foot-placement noise,
    motion-capture noise) drawn from ``seed``. ``disturbances``: ``True`` or ``"standard"`` (the
    experiments' set), ``"heavy"`` (the first preset, twice the slips and placement noise),
    ``False`` or ``"off"`` (none).

    Raises:
        InvalidInputError: (``disturbances``) an unknown name.
    """
    from stack.dog.pybullet_backend import PyBulletBackendConfig, walking_disturbances

    if disturbances is True:
        disturbances = "standard"
    if disturbances is False or disturbances == "off":
        return PyBulletBackendConfig(seed=seed)
    if disturbances not in DISTURBANCE_PRESETS:
        raise InvalidInputError("disturbances", f"must be one of {', '.join(DISTURBANCE_CHOICES)}",
                                disturbances)
    return walking_disturbances(seed=seed, preset=disturbances)


def run_crossing(
    heightmap: Heightmap,
    *,
    start: tuple[float, float, float],
    goal_xy: tuple[float, float],
    seed: int = 0,
    config: CrossingConfig = CrossingConfig(),
    backend_config: Any = None,
    source: StepSource | None = None,
    record: bool = True,
    gui: bool = False,
    terrain_name: str = "",
) -> tuple[dict[str, Any], Any]:
    """Stand at ``start = (x, y, yaw)`` [m, m, rad] and cross to ``goal_xy``.

    Returns ``(summary dict, CrossingTrace or None)``. The summary has the CLI's fields
    (``reached``, ``sim_time_s``, ``planner_invocations``, ``planning_time_s``, ``steps``,
    ``falls``, ``speed_cm_s``, ...).

    Raises:
        InvalidInputError: start or goal off the terrain, bad numbers.
    """
    from stack.dog.pybullet_backend import PyBulletQuadrupedBackend, standing_start
    from stack.walk.trace import CrossingRecorder

    x, y, yaw = (float(v) for v in start)
    if not all(math.isfinite(v) for v in (x, y, yaw)):
        raise InvalidInputError("start", "must be 3 finite numbers (x [m], y [m], yaw [rad])", list(start))
    if not bool(heightmap.contains(np.array([[x, y]]))[0]):
        raise InvalidInputError("start", "must lie on the terrain", [x, y])
    gx, gy = (float(v) for v in goal_xy)
    if not bool(heightmap.contains(np.array([[gx, gy]]))[0]):
        raise InvalidInputError("goal", "must lie on the terrain", [gx, gy])
    cfg = backend_config if backend_config is not None else default_backend_config(seed)
    cfg = replace(cfg, seed=seed, gui=gui)
    wall0 = time.perf_counter()
    with PyBulletQuadrupedBackend(heightmap, cfg) as backend:
        surface = backend.terrain_heightmap
        body, q = standing_start(surface, xy_in_world=(x, y), yaw_rad=yaw, params=backend.params,
                                 half_width_m=config.footholds.nominal_half_width_m)
        backend.reset(body=body, joint_angles_rad=q)
        from stack.dog.backend import JointCommand

        for _ in range(30):  # settle onto the feet (0.3 s, not counted as execution)
            state = backend.step(JointCommand.hold(q))
        recorder = CrossingRecorder(terrain=heightmap, terrain_name=terrain_name or heightmap.name,
                                    start=(x, y, yaw), goal_xy=(gx, gy), goal_radius_m=config.goal_radius_m) if record else None
        result = cross_terrain(backend, surface, (gx, gy), config=config, source=source, recorder=recorder)
    summary = result.as_dict()
    summary["wall_s"] = round(time.perf_counter() - wall0, 3)
    trace = recorder.finish(summary) if recorder is not None else None
    return summary, trace
