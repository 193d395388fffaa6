"""The named disturbance sets of the walking experiments (issue 6 §5, ``docs/walking.md``).

Plain data, no simulator: the :class:`~stack.dog.pybullet_backend.PyBulletBackendConfig` fields
each set changes (:func:`stack.dog.pybullet_backend.walking_disturbances` builds the config), so
that command-line parsers can offer the names without importing PyBullet.
"""

from __future__ import annotations

from types import MappingProxyType
from typing import Any, Mapping

__all__ = ["EXPERIMENT_DISTURBANCES", "HEAVY_DISTURBANCES", "DISTURBANCE_PRESETS", "DISTURBANCE_CHOICES"]

#: The disturbances of every walking experiment (issue 6 §5; ``docs/dog_backend.md``): the
#: :class:`~stack.dog.pybullet_backend.PyBulletBackendConfig` fields
#: :func:`~stack.dog.pybullet_backend.walking_disturbances` sets, everything else at the
#: defaults. Slips: 0.1 per foot per second, friction 0.1 for 0.1 s; low-friction patches: 5 % of
#: the terrain in 3 cm discs of friction 0.25; foot placement: 2.5 mm per axis per swing; motion
#: capture: 1 mm and 0.005 rad (Vicon, thesis §1.2.2). Joint encoders stay exact. Calibrated
#: (fourteenth session, ``docs/walking.md``) to the real robot's replanning: half the rates, cover
#: and placement noise of :data:`HEAVY_DISTURBANCES`, the largest of the levels measured at which
#: sequential execution averages at most 5 planner invocations per rocks crossing (the thesis'
#: robot: "about 3-5 on average", 3.8 in its Table 3.1).
EXPERIMENT_DISTURBANCES: Mapping[str, Any] = MappingProxyType({
    "slip_rate_per_s": 0.1,
    "slip_duration_s": 0.1,
    "slip_friction": 0.1,
    "low_friction_patch_fraction": 0.05,
    "low_friction_patch_radius_m": 0.03,
    "low_friction_patch_friction": 0.25,
    "foot_placement_noise_std_m": 0.0025,
    "position_noise_std_m": 0.001,
    "orientation_noise_std_rad": 0.005,
})

#: The first preset (the walking experiments of sessions 5-13): twice the slip rate, cover and
#: placement noise of :data:`EXPERIMENT_DISTURBANCES`, the same motion capture. Sequential
#: execution replans about twice as often as the real robot did under it (9-11 invocations per
#: modular-rocks crossing); kept for comparison (``walking_disturbances(preset="heavy")``).
HEAVY_DISTURBANCES: Mapping[str, Any] = MappingProxyType({
    **EXPERIMENT_DISTURBANCES,
    "slip_rate_per_s": 0.2,
    "low_friction_patch_fraction": 0.1,
    "foot_placement_noise_std_m": 0.005,
})

#: The named disturbance sets of :func:`~stack.dog.pybullet_backend.walking_disturbances`.
DISTURBANCE_PRESETS: Mapping[str, Mapping[str, Any]] = MappingProxyType({
    "standard": EXPERIMENT_DISTURBANCES,
    "heavy": HEAVY_DISTURBANCES,
})

#: What a ``--disturbances`` option accepts: a preset name, or ``"off"`` (none).
DISTURBANCE_CHOICES: tuple[str, ...] = (*DISTURBANCE_PRESETS, "off")
