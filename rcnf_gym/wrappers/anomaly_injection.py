"""``AnomalyInjectionWrapper``: adds one anomaly event to any env whose unwrapped env is a LiberoEnv.

Policy-agnostic: it acts on the simulator and on the action the policy sends, so it works around
an expert, an SB3 model or a VLA alike. Every step's (and reset's) ``info`` gets

- ``anomaly_label``: 0 before ``t_anomaly``, 1 from it on (always an int);
- ``anomaly_type``: the anomaly's name;
- ``t_anomaly``: -1 until it happens, then the step at which it started;
- ``anomaly_active``: whether it is in effect now.

``anomaly_outcome()`` says whether the anomaly's physical outcome happened (recorded with
benchmark episodes); see :mod:`rcnf_gym.anomalies.base` for the hooks and their order.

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

from rcnf_gym.anomalies import ANOMALIES, Anomaly, build_anomaly, make_anomaly

RESET_OPTIONS = ("anomaly", "anomaly_kwargs")
__all__ = ["ANOMALIES", "AnomalyInjectionWrapper", "build_anomaly", "make_anomaly", "make_anomaly_env"]


class AnomalyInjectionWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Inject ``anomaly`` (a registered name, a ``"module:Class"`` path, an :class:`Anomaly` class or
    instance, or None for none) once per episode.

    Reset options (popped before the inner env sees them): ``anomaly`` switches the anomaly from
    this episode on, ``anomaly_kwargs`` are its arguments (only together with ``anomaly``).
    An anomaly that does not apply to the env's task (``Anomaly.applies_to``) is refused at reset.
    Once the anomaly's own scenario is over (``Anomaly.finished``, e.g. a misalignment's controller
    has released the object and retreated), the step returns ``truncated=True``.
    """

    def __init__(self, env: gym.Env, anomaly: str | type | Anomaly | None, **anomaly_kwargs: Any) -> None:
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
        """Whether the anomaly has started this episode."""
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
        check_applies(self.anomaly, self.env)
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
            action = np.asarray(
                self.anomaly.transform_action(self.env, action, self._last_obs, self._last_info),
                dtype=np.float32,
            )
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.t += 1
        if self.anomaly_active:
            self.anomaly.after_step(self.env, obs, info)
            truncated = bool(truncated or self.anomaly.finished)
        self._last_obs, self._last_info = obs, info
        return obs, reward, terminated, truncated, self._label(info)

    def anomaly_params(self) -> dict[str, Any]:
        """This episode's anomaly parameters (``{}`` for a normal episode), as benchmark files record them."""
        return dict(self.anomaly.params())

    def anomaly_outcome(self) -> dict[str, Any]:
        """Whether this episode's anomaly did what it says so far (``Anomaly.outcome``):
        ``{"verified": True | False | None, <the measured quantity>}``; ``{}`` for a normal episode."""
        if not self.anomaly.name:
            return {}
        if not self.anomaly_active:
            return {"verified": None, "reason": "the anomaly never started"}
        return dict(self.anomaly.outcome(self.env))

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


def check_applies(anomaly: Anomaly, env: gym.Env) -> None:
    """Raise ``ValueError`` when ``anomaly`` cannot happen on ``env``'s task, naming the tasks it can."""
    spec = getattr(env.unwrapped, "spec_task", None)
    if spec is None or anomaly.applies_to(spec):
        return
    from rcnf_gym.envs.tasks import INDEXED_TASKS

    fits = [t.index for t in INDEXED_TASKS if anomaly.applies_to(t)]
    raise ValueError(
        f"anomaly {anomaly.name!r} does not apply to task {spec.index} ({spec.name}); "
        f"it applies to task indices {fits}"
    )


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
