"""``AnomalyInjectionWrapper``: adds one anomaly event to any env whose unwrapped env is a LiberoEnv.

Policy-agnostic: it acts on the simulator and on the action the policy sends, so it works around
an expert, an SB3 model or a VLA alike. Every step's (and reset's) ``info`` gets

- ``anomaly_label``: 0 before ``t_anomaly``, 1 from it on (always an int);
- ``anomaly_type``: the anomaly's name;
- ``t_anomaly``: -1 until it happens, then the step at which it started;
- ``anomaly_active``: whether it is in effect now.

Frames are counted from the reset's observation (frame 0). The anomaly starts acting on the
action taken at some frame ``k``; the first frame it affects, ``k + 1``, is ``t_anomaly``, and the
label of frame ``t`` is 1 exactly when ``t >= t_anomaly``.

``anomaly=None`` (or ``""``) gives normal episodes with the same info keys (label 0,
``anomaly_type`` ``""``). The reset option ``{"anomaly": name | Anomaly | None, "anomaly_kwargs":
{...}}`` switches the anomaly from that episode on (the previous one is undone first), so one
sub-env of a vector env can run a different anomaly, or none, in every episode.

>>> import gymnasium as gym, rcnf_gym
>>> env = gym.make("LiberoAnomaly-Slippage-v0", task=5)  # doctest: +SKIP
>>> obs, info = env.reset(seed=0)  # doctest: +SKIP
>>> info["anomaly_label"], info["t_anomaly"]  # doctest: +SKIP
(0, -1)
>>> obs, info = env.reset(seed=1, options={"anomaly": None})  # doctest: +SKIP
>>> info["anomaly_type"]  # doctest: +SKIP
''
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from rcnf_gym.wrappers.anomalies import Anomaly, GripperOpen, Slippage
from rcnf_gym.wrappers.misplacement import Misplace, SpatialMisalignment

RESET_OPTIONS = ("anomaly", "anomaly_kwargs")

ANOMALIES: dict[str, type[Anomaly]] = {
    cls.name: cls for cls in (GripperOpen, Slippage, SpatialMisalignment, Misplace)
}


def make_anomaly(anomaly: str | Anomaly, **kwargs: Any) -> Anomaly:
    """An anomaly by name (``gripper_open``, ``slippage``, ``spatial_misalignment``,
    ``misplace``) or as given.

    >>> make_anomaly("slippage").name
    'slippage'
    """
    if isinstance(anomaly, Anomaly):
        if kwargs:
            raise ValueError(f"anomaly kwargs {sorted(kwargs)} given with an Anomaly instance")
        return anomaly
    key = str(anomaly).lower().replace("-", "_")
    key = {"gripperopen": "gripper_open", "spatialmisalignment": "spatial_misalignment"}.get(key, key)
    if key not in ANOMALIES:
        raise ValueError(f"unknown anomaly {anomaly!r}; expected one of {sorted(ANOMALIES)}")
    return ANOMALIES[key](**kwargs)


class NoAnomaly(Anomaly):
    """The anomaly of a normal episode: never triggers, draws nothing, changes nothing."""

    name = ""

    def reset(self, env, np_random: np.random.Generator) -> None:
        self.delay, self.target = 0, None

    def triggered(self, env, obs: dict, info: dict, action: np.ndarray) -> bool:
        return False

    def params(self) -> dict[str, Any]:
        return {}


def build_anomaly(anomaly: str | Anomaly | None, **kwargs: Any) -> Anomaly:
    """:func:`make_anomaly`, plus ``None`` or ``""`` for :class:`NoAnomaly` (a normal episode).

    >>> build_anomaly(None).name, build_anomaly("slippage", delay=(0, 3)).delay_window
    ('', (0, 3))
    """
    if anomaly is None or anomaly == "":
        if kwargs:
            raise ValueError(f"anomaly kwargs {sorted(kwargs)} given for no anomaly (anomaly={anomaly!r})")
        return NoAnomaly()
    return make_anomaly(anomaly, **kwargs)


class AnomalyInjectionWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Inject ``anomaly`` (a name, an :class:`Anomaly`, or None for none) once per episode.

    Reset options (popped before the inner env sees them): ``anomaly`` switches the anomaly from
    this episode on, ``anomaly_kwargs`` are its arguments (only together with ``anomaly``).
    """

    def __init__(self, env: gym.Env, anomaly: str | Anomaly | None, **anomaly_kwargs: Any) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, anomaly=anomaly, **anomaly_kwargs)
        gym.Wrapper.__init__(self, env)
        self.anomaly = build_anomaly(anomaly, **anomaly_kwargs)
        self.t = 0
        self.t_trigger = -1
        self.t_anomaly = -1
        self._last_obs: dict | None = None
        self._last_info: dict | None = None

    @property
    def anomaly_active(self) -> bool:
        return self.t_anomaly >= 0

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        self.anomaly.undo(self.env)
        options = dict(options or {})
        if "anomaly" in options:
            kwargs = options.pop("anomaly_kwargs", None) or {}
            if not isinstance(kwargs, dict):
                raise ValueError(f"reset option anomaly_kwargs={kwargs!r}; expected a dict")
            self.anomaly = build_anomaly(options.pop("anomaly"), **kwargs)
        elif "anomaly_kwargs" in options:
            raise ValueError(
                f"reset option anomaly_kwargs={options['anomaly_kwargs']!r} without 'anomaly'; "
                "expected both, e.g. {'anomaly': 'slippage', 'anomaly_kwargs': {'delay': (0, 5)}}"
            )
        obs, info = self.env.reset(seed=seed, options=options or None)
        self.anomaly.reset(self.env, self.np_random)
        self.t, self.t_trigger, self.t_anomaly = 0, -1, -1
        self._last_obs, self._last_info = obs, info
        return obs, self._label(info)

    def step(self, action):
        action = np.asarray(action, dtype=np.float32)
        if self.t_anomaly < 0:
            if self.t_trigger < 0 and self.anomaly.triggered(
                self.env, self._last_obs, self._last_info, action
            ):
                self.t_trigger = self.t
            if self.t_trigger >= 0 and self.t >= self.t_trigger + self.anomaly.delay:
                self.t_anomaly = self.t + 1  # the first frame this step's action affects
                self.anomaly.start(self.env, self._last_obs, self._last_info)
        if self.anomaly_active:
            action = self.anomaly.transform_action(action, self._last_obs, self._last_info)
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.t += 1
        self._last_obs, self._last_info = obs, info
        return obs, reward, terminated, truncated, self._label(info)

    def anomaly_params(self) -> dict[str, Any]:
        """This episode's anomaly parameters (``{}`` for a normal episode), as benchmark files record them."""
        return dict(self.anomaly.params())

    def close(self) -> None:
        self.anomaly.undo(self.env)
        super().close()

    def _label(self, info: dict) -> dict:
        info = dict(info)
        info["anomaly_label"] = int(self.t_anomaly >= 0 and self.t >= self.t_anomaly)
        info["anomaly_type"] = self.anomaly.name
        info["t_anomaly"] = int(self.t_anomaly)
        # an anomaly that ends by itself (a transient one) says so through its ``active``
        info["anomaly_active"] = bool(self.anomaly_active and getattr(self.anomaly, "active", True))
        return info


def make_anomaly_env(
    anomaly: str | Anomaly | None = "slippage", anomaly_kwargs: dict | None = None, **env_kwargs: Any
) -> AnomalyInjectionWrapper:
    """Entry point of the ``LiberoAnomaly-*`` ids: a LiberoEnv (same kwargs as ``Libero10-v0``) with an
    anomaly (``None``: normal episodes until a reset option picks one)."""
    from rcnf_gym.envs.libero_env import LiberoEnv

    return AnomalyInjectionWrapper(LiberoEnv(**env_kwargs), anomaly, **(anomaly_kwargs or {}))


def make_fetch_anomaly_env(
    anomaly: str | Anomaly | None = "slippage", anomaly_kwargs: dict | None = None, **env_kwargs: Any
) -> AnomalyInjectionWrapper:
    """Entry point of the ``FetchAnomaly-*`` ids: a FetchPickPlaceEnv (same kwargs as
    ``FetchPickPlace-v0``) with an anomaly, as :func:`make_anomaly_env` does for LIBERO."""
    from rcnf_gym.envs.fetch_env import FetchPickPlaceEnv

    return AnomalyInjectionWrapper(FetchPickPlaceEnv(**env_kwargs), anomaly, **(anomaly_kwargs or {}))
