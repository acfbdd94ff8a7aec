"""Registration of every rcnf-gym environment id with gymnasium (string entry points, no heavy import).

The Fetch family: ``FetchPickPlace-v0`` (:class:`rcnf_gym.envs.fetch_env.FetchPickPlaceEnv`, a
``TimeLimit`` of 100 steps) and ``FetchAnomaly-<Name>-v0`` for each anomaly that applies to it (and
``FetchAnomaly-v0``, ``anomaly=``) wrapping it the same way.

``gym.make("Libero10-v0", task=5)`` builds :class:`rcnf_gym.envs.libero_env.LiberoEnv` behind a
``TimeLimit`` of :data:`~rcnf_gym.constants.HORIZON` (520) steps (lerobot/OpenVLA's libero_10 horizon; ``max_episode_steps=`` changes it).
``gym.make("Libero-v0", suite="libero_spatial", task=3)`` builds any task of LIBERO's five suites
(:mod:`rcnf_gym.envs.suites`); the env truncates at the task's own horizon (220 Spatial, 280 Object,
300 Goal, 520 LIBERO-10, 400 LIBERO-90; ``horizon=`` changes it).
``LiberoAnomaly-<Name>-v0`` wrap it in :class:`~rcnf_gym.wrappers.AnomalyInjectionWrapper` (same
kwargs, plus ``anomaly=`` for ``LiberoAnomaly-v0`` and ``anomaly_kwargs=`` for all), one id per
built-in family; an anomaly that applies to some tasks only builds its :data:`DEFAULT_TASKS` entry.
"""

from __future__ import annotations

import gymnasium as gym

from rcnf_gym.constants import HORIZON

LIBERO_ENTRY_POINT = "rcnf_gym.envs.libero_env:LiberoEnv"
ANOMALY_ENTRY_POINT = "rcnf_gym.wrappers.anomaly_injection:make_anomaly_env"
FETCH_ENTRY_POINT = "rcnf_gym.envs.fetch_env:FetchPickPlaceEnv"
FETCH_ANOMALY_ENTRY_POINT = "rcnf_gym.wrappers.anomaly_injection:make_fetch_anomaly_env"
MAX_EPISODE_STEPS = HORIZON
FETCH_MAX_EPISODE_STEPS = 100
FETCH_ANOMALY_IDS = {
    "FetchAnomaly-GripperOpen-v0": "gripper_open",
    "FetchAnomaly-Slippage-v0": "slippage",
    "FetchAnomaly-Misplace-v0": "misplace",
    "FetchAnomaly-Freeze-v0": "freeze",
    "FetchAnomaly-Push-v0": "push",
    "FetchAnomaly-Relocate-v0": "relocate",
}
FETCH_EPISODE_STEPS = {"FetchAnomaly-Freeze-v0": FETCH_MAX_EPISODE_STEPS + 60}
"""ids whose episodes need longer than Fetch's 100 steps (a freeze stalls the arm for up to 60)"""
ANOMALY_IDS = {
    "LiberoAnomaly-GripperOpen-v0": "gripper_open",
    "LiberoAnomaly-Slippage-v0": "slippage",
    "LiberoAnomaly-SpatialMisalignment-v0": "spatial_misalignment",
    "LiberoAnomaly-Freeze-v0": "freeze",
    "LiberoAnomaly-Push-v0": "push",
    "LiberoAnomaly-Relocate-v0": "relocate",
    "LiberoAnomaly-FixtureChange-v0": "fixture_change",
}
DEFAULT_TASKS = {"spatial_misalignment": 5, "fixture_change": 9}
"""the task an id builds unless ``task=`` says otherwise, for anomalies that apply to some tasks only
(the book task's compartments; the microwave door of task 9, also the drawer of 3, the knob of 2 and 8)"""


def register_envs() -> None:
    """Register the env ids once; safe to call again."""
    if "Libero10-v0" not in gym.registry:
        gym.register(
            id="Libero10-v0",
            entry_point=LIBERO_ENTRY_POINT,
            max_episode_steps=MAX_EPISODE_STEPS,
            kwargs={"horizon": None},
        )
    if "Libero-v0" not in gym.registry:  # takes suite=; truncates itself at the task's horizon
        gym.register(id="Libero-v0", entry_point=LIBERO_ENTRY_POINT)
    if "LiberoAnomaly-v0" not in gym.registry:  # takes anomaly=
        gym.register(
            id="LiberoAnomaly-v0",
            entry_point=ANOMALY_ENTRY_POINT,
            max_episode_steps=MAX_EPISODE_STEPS,
            kwargs={"horizon": None},
        )
    for env_id, anomaly in ANOMALY_IDS.items():
        if env_id not in gym.registry:
            kwargs = {"horizon": None, "anomaly": anomaly}
            if anomaly in DEFAULT_TASKS:
                kwargs["task"] = DEFAULT_TASKS[anomaly]
            gym.register(
                id=env_id, entry_point=ANOMALY_ENTRY_POINT, max_episode_steps=MAX_EPISODE_STEPS, kwargs=kwargs
            )
    fetch_ids = {
        "FetchPickPlace-v0": (FETCH_ENTRY_POINT, {}),
        "FetchAnomaly-v0": (FETCH_ANOMALY_ENTRY_POINT, {}),
    }
    fetch_ids |= {k: (FETCH_ANOMALY_ENTRY_POINT, {"anomaly": a}) for k, a in FETCH_ANOMALY_IDS.items()}
    for env_id, (entry_point, kwargs) in fetch_ids.items():
        if env_id not in gym.registry:
            gym.register(
                id=env_id,
                entry_point=entry_point,
                max_episode_steps=FETCH_EPISODE_STEPS.get(env_id, FETCH_MAX_EPISODE_STEPS),
                kwargs={"horizon": None, **kwargs},
            )
