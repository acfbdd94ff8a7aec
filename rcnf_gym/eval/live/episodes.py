"""One live episode's record and the benchmark's rule for keeping it.

An anomalous episode counts if its anomaly happened and its outcome check did not fail; a normal
one if the policy finished and the task's success predicate holds. A wrong-task episode's anomaly
is its policy's parting from the intended task (``t_part``), labelled from there on.

>>> from rcnf_gym.data.collect import EpisodeJob
>>> episode = LiveEpisode(EpisodeJob(5, 0, 1), sub_env=0, labels=[0, 0, 0])
>>> finish(episode, {"is_success": True}, params={})
>>> episode.kept, episode.reason
(True, '')
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from rcnf_gym.data.collect import EpisodeJob
from rcnf_gym.data.wrong_task import WRONG_TASK, parting_labels, wrong_task_params


@dataclass
class LiveEpisode:
    """One job's rollout in one sub-env: its per-frame labels and scores, and how it ended."""

    job: EpisodeJob
    sub_env: int
    policy: Any = None
    task_name: str = ""
    labels: list[int] = field(default_factory=list)
    scores: dict[str, list[float]] = field(default_factory=dict)
    length: int = 0
    idle: int = 0
    kept: bool = False
    reason: str = ""
    t_anomaly: int = -1
    params: dict = field(default_factory=dict)
    anomaly_type: str = ""
    outcome: dict = field(default_factory=dict)

    def summary(self) -> dict[str, Any]:
        """What ``live_episodes.json`` records of the episode."""
        return {
            **asdict(self.job),
            "name": self.job.name,
            "task_name": self.task_name,
            "sub_env": self.sub_env,
            "kept": self.kept,
            "reason": self.reason,
            "length": self.length,
            "t_anomaly": self.t_anomaly,
            "anomaly_params": self.params,
            "anomaly_outcome": self.outcome,
        }


def finish(
    episode: LiveEpisode, info: dict, params: dict, outcome: dict | None = None, unverified: bool = False
) -> None:
    """Close ``episode`` by the benchmark's rule (see the module docs); ``info`` is its last info,
    ``params`` and ``outcome`` its anomaly's, ``unverified``: keep an anomalous episode whose
    outcome check failed all the same."""
    if episode.job.anomaly == WRONG_TASK:
        episode.t_anomaly = int(getattr(episode.policy, "t_part", -1))
        episode.labels = parting_labels(len(episode.labels), episode.t_anomaly).tolist()
        params = wrong_task_params(episode.job, episode.policy, info)
    else:
        episode.t_anomaly = int(info.get("t_anomaly", -1))
        episode.anomaly_type = str(info.get("anomaly_type", ""))
    episode.params = {k: v.item() if isinstance(v, np.generic) else v for k, v in params.items()}
    episode.outcome = dict(outcome or {})
    if episode.job.anomaly:
        verified = episode.outcome.get("verified")
        episode.kept = episode.t_anomaly >= 0 and (verified is not False or unverified)
        if episode.t_anomaly < 0:
            episode.reason = "the anomaly never triggered"
        elif not episode.kept:
            episode.reason = f"the anomaly's outcome was not verified ({episode.outcome})"
        return
    done = bool(getattr(episode.policy, "done", True))
    success = bool(info.get("is_success", False))
    episode.kept = done and success
    if not done:
        phase = getattr(episode.policy, "phase", None)
        episode.reason = f"policy not done after {episode.length} steps" + (
            f" (stuck in phase {phase!r})" if phase else ""
        )
    elif not success:
        episode.reason = "LIBERO's success predicate is false at the end"
