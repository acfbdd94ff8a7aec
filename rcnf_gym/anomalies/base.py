"""The hook contract every anomaly implements, and the anomaly of a normal episode.

An anomaly is policy-agnostic: it watches the scene for its trigger (a state predicate), starts
``delay`` steps later (drawn from the wrapper's ``np_random``, so ``t_anomaly`` is reproducible per
seed), may edit the simulation when it starts, may replace the policy's action from then on,
observes every step after it, says whether its physical outcome really happened, and undoes every
change at reset.

:class:`~rcnf_gym.wrappers.AnomalyInjectionWrapper` calls the hooks in this order each episode::

    reset(env, np_random)                                 # after the env's reset
    triggered(env, obs, info, action) -> bool             # every step until it is True
    start(env, obs, info)                                 # once, at t_anomaly
    transform_action(env, action, obs, info) -> action    # every step from t_anomaly on
    after_step(env, obs, info)                            # after every env step from t_anomaly on
    outcome(env) -> dict                                  # when the episode's verdict is asked for
    undo(env)                                             # at the next reset and at close

``obs`` and ``info`` are those of the frame the action is taken at; ``after_step`` gets the new
frame's. ``active`` says whether the anomaly is in effect now (a freeze or a push ends by itself);
``finished`` that its scenario is over and the episode should end (the wrapper then truncates it).
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np


class Anomaly:
    """Base class. Subclasses set ``name`` and override the hooks they need.

    Args:
        delay: ``(low, high)`` steps between the trigger and ``t_anomaly`` (inclusive).

    A minimal user anomaly (``rcnf_gym.anomalies.register(Nudge)`` would make ``"nudge"`` a name):

    >>> class Nudge(Anomaly):
    ...     name = "nudge"
    ...     def triggered(self, env, obs, info, action):
    ...         return True
    ...     def transform_action(self, env, action, obs, info):
    ...         return action + 0.1
    >>> Nudge(delay=(2, 2)).delay_window
    (2, 2)
    """

    name: ClassVar[str] = "anomaly"
    default_delay: ClassVar[tuple[int, int]] = (0, 0)
    check: ClassVar[str] = ""
    """What :meth:`outcome` verifies, in words (empty: this anomaly declares no physical check)."""

    def __init__(self, delay: tuple[int, int] | None = None) -> None:
        low, high = delay if delay is not None else self.default_delay
        if not (0 <= int(low) <= int(high)):
            raise ValueError(f"delay={delay!r}; expected (low, high) with 0 <= low <= high")
        self.delay_window = (int(low), int(high))
        self.delay = 0
        self.target: str | None = None

    @classmethod
    def applies_to(cls, task) -> bool:
        """Whether this anomaly can happen on ``task`` (a :class:`~rcnf_gym.envs.tasks.TaskSpec`)."""
        return True

    def reset(self, env, np_random: np.random.Generator) -> None:
        """A new episode: draw this episode's parameters."""
        self.delay = int(np_random.integers(self.delay_window[0], self.delay_window[1] + 1))
        self.target = None

    def triggered(self, env, obs: dict, info: dict, action: np.ndarray) -> bool:
        """True once the moment this anomaly is tied to has come (before ``delay`` is added)."""
        raise NotImplementedError

    def start(self, env, obs: dict, info: dict) -> None:
        """Called once at ``t_anomaly``: edit the simulation here."""

    def transform_action(self, env, action: np.ndarray, obs: dict, info: dict) -> np.ndarray:
        """Called every step from ``t_anomaly`` on, with the policy's action; returns the one sent."""
        return action

    def after_step(self, env, obs: dict, info: dict) -> None:
        """Called after every env step from ``t_anomaly`` on, with the new frame (measure here)."""

    def outcome(self, env) -> dict[str, Any]:
        """Whether the anomaly did what it says, with the measured quantity.

        ``{"verified": True | False, ...}``; ``{"verified": None}`` for an anomaly that declares no
        check (the base class) or one that never started.
        """
        return {"verified": None}

    def undo(self, env) -> None:
        """Undo every change ``start`` made (called at reset and close)."""

    @property
    def active(self) -> bool:
        """Whether the anomaly is in effect now, once started (a transient one ends by itself)."""
        return True

    @property
    def finished(self) -> bool:
        """Whether the anomaly's own scenario is over (its controller released and retreated), so
        the episode ends there; most anomalies never finish an episode themselves."""
        return False

    def params(self) -> dict[str, Any]:
        """This episode's parameters, recorded with benchmark episodes."""
        return {"delay": self.delay, "target": self.target}


class NoAnomaly(Anomaly):
    """The anomaly of a normal episode: never triggers, draws nothing, changes nothing."""

    name = ""

    def reset(self, env, np_random: np.random.Generator) -> None:
        self.delay, self.target = 0, None

    def triggered(self, env, obs: dict, info: dict, action: np.ndarray) -> bool:
        return False

    def params(self) -> dict[str, Any]:
        return {}
