"""The monitoring core: what every monitor, the evaluators and the window datasets share.

A detector scores *windows*: the last ``T`` frames of an episode ending at frame ``t``. Every
place in rcnf-gym that cuts or scores windows goes through this module, so that an episode gets
the same windows, scores, thresholds and verdicts wherever it is judged: the gymnasium monitors
(:class:`~rcnf_gym.wrappers.RCNFMonitorWrapper`, :class:`~rcnf_gym.wrappers.VectorRCNFMonitor`),
the stable-baselines3 one (:class:`~rcnf_gym.wrappers.SB3RCNFMonitor`), the live and offline
evaluations and the window datasets that detectors train and calibrate on.

- **window and start padding**: :func:`window_frames` (the frame indices of a window; frames before
  0 repeat frame 0, the robot at rest after the settle steps), :func:`padded_windows` (all windows of
  a recorded episode), :class:`FrameWindow` (the window of a running episode, one frame at a time);
- **batching**: :func:`window_batch` and :func:`score_windows` (one checked ``detector.score`` call
  over some windows, each cut to the detector's ``T``);
- **the threshold at a frame**: :func:`threshold_at` (the user's value, else the detector's
  calibrated one; FailDetect's functional band gives its level at that frame);
- **the verdict**: :func:`verdict` (one frame) and :func:`frame_verdicts` (a whole episode): an
  alarm is ``score > threshold`` once the window is full, i.e. from frame ``T - 1`` on (from the
  detector's ``warmup`` where it sets one: :func:`detector_warmup`);
- :class:`MonitorCore` and :class:`EpisodeMonitor`: the state a monitor keeps per episode and the
  one batched call that scores the episodes due (``score_every``).

Scores depend on where an episode is scored only through the batch a window is scored in, and
only to float32 rounding (:func:`score_rtol`). On a CPU where its C++ inference form is built,
RC-NF scores every window alike in any batch, bit for bit. Elsewhere it scores batches of fewer
than ``EAGER_BATCH`` (64) windows with its inference form (through ONNX Runtime where installed,
else TorchScript) and larger ones, on a CPU, with the eager training form: the two round
differently, and agree to a relative :data:`NETWORK_SCORE_RTOL` = 1e-4 (for the LIBERO-10 RC-NF, `rcnf-gym export --detector
runs/rcnf --check-data data/libero10_demos.h5` measured the inference form against the training
form on 256 validation windows: at most 2.0e-5 absolute, 3.9e-6 relative). FailDetect's
float32 U-Net agrees to the same 1e-4 (measured: 2.2e-7 at the default size, up to 1.6e-5 for
the tests' tiny model, whose squared-norm score cancels more); the NumPy baselines (Mahalanobis,
kNN) to :data:`SCORE_RTOL` (about 1e-14 measured). Thresholds and verdicts come from those scores
through the same code everywhere (``tests/monitoring`` checks all of it).

>>> window_frames([0, 1, 5], 3).tolist()
[[0, 0, 0], [0, 0, 1], [3, 4, 5]]
>>> padded_windows(np.arange(4), 3).tolist()
[[0, 0, 0], [0, 0, 1], [0, 1, 2], [1, 2, 3]]
>>> frame_verdicts(np.array([5.0, 5.0, 0.5, 5.0]), 1.0, window=2).tolist()
[False, True, False, True]
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from rcnf_gym.errors import BadValueError, IncompatibleEnvError

SCORE_RTOL = 1e-6
"""Relative tolerance within which one window's score agrees across batch sizes: the NumPy
detectors (at most about 1e-14 measured)."""

NETWORK_SCORE_RTOL = 1e-4
"""The same for the float32 networks: RC-NF (its inference form at small batches against its eager
training form at large ones) and FailDetect's U-Net."""

FAILDETECT_SCORE_RTOL = NETWORK_SCORE_RTOL
""":data:`NETWORK_SCORE_RTOL`, under the name it had when FailDetect was the only network with it."""

NETWORK_KINDS = ("rcnf", "faildetect")

FRAME_KEYS = ("points", "robot_state")
"""What a monitor reads off each observation."""

MONITOR_KEYS = ("anomaly_score", "anomaly_threshold", "anomaly_detected")
"""What a monitor adds to each info: a float, a float and a bool."""


# ---------------------------------------------------------------------------------------- windows
def window_frames(ends: Any, window: int) -> np.ndarray:
    """Frame indices ``(..., window)`` of the windows ending at frames ``ends``, oldest first;
    frames before 0 are frame 0 (the one start padding every window in rcnf-gym uses)."""
    ends = np.asarray(ends, dtype=np.int64)
    return np.clip(ends[..., None] - np.arange(window - 1, -1, -1), 0, None)


def padded_windows(frames: np.ndarray, window: int, ends: Any = None) -> np.ndarray:
    """The windows ``(len(ends), window, ...)`` of a per-frame array ending at ``ends`` (default:
    every frame), padded with frame 0 at the start."""
    ends = np.arange(len(frames)) if ends is None else ends
    return np.asarray(frames)[window_frames(ends, window)]


class FrameWindow:
    """The last ``length`` frames of one running episode, padded with its first frame until full:
    :meth:`arrays` is what :func:`padded_windows` gives for the same frames."""

    def __init__(self, length: int) -> None:
        if isinstance(length, bool) or not isinstance(length, int | np.integer) or length < 1:
            raise BadValueError("window length", length, "an int >= 1 (frames)")
        self.length = int(length)
        self.points: deque[np.ndarray] = deque(maxlen=self.length)
        self.robot_state: deque[np.ndarray] = deque(maxlen=self.length)
        self.count = 0

    def restart(self, obs: Mapping[str, Any]) -> None:
        """Forget the episode; ``obs`` is the new one's frame 0."""
        self.points.clear()
        self.robot_state.clear()
        self.count = 0
        self.push(obs)

    def push(self, obs: Mapping[str, Any]) -> None:
        """Add the next frame (its ``points`` and ``robot_state``, which must be finite)."""
        points = np.asarray(obs["points"], dtype=np.float32)
        state = np.asarray(obs["robot_state"], dtype=np.float32)
        if not (np.isfinite(points).all() and np.isfinite(state).all()):
            raise ValueError(
                "observation has NaN or inf in 'points' or 'robot_state'; the monitor needs finite frames"
            )
        self.points.append(points)
        self.robot_state.append(state)
        self.count += 1

    @property
    def full(self) -> bool:
        """Whether the window holds ``length`` real frames (no padding)."""
        return self.count >= self.length

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """``(T, N, 2)`` points and ``(T, 16)`` robot state of the window ending at the last frame."""
        if not self.count:
            raise RuntimeError("the window has no frame yet: restart(obs) first")
        held = window_frames(self.count - 1, self.length) - max(0, self.count - self.length)
        return np.stack(self.points)[held], np.stack(self.robot_state)[held]


# -------------------------------------------------------------------------- detector and threshold
def detector_window(detector: Any) -> int:
    """The window length T a detector scores (its ``window``, part of the
    :class:`~rcnf_gym.detectors.Detector` interface).

    >>> class Four:
    ...     window = 4
    >>> detector_window(Four())
    4
    """
    value = getattr(detector, "window", None)
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
        raise BadValueError(
            f"{type(detector).__name__}.window",
            value,
            "the detector's window length T, an int >= 1 (every Detector has one; fit it first, "
            "or give the monitor window=)",
        )
    return int(value)


def detector_warmup(detector: Any) -> int:
    """The frames of an episode before a detector's first possible alarm: its ``warmup`` where it
    sets one (a detector calibrated on windows padded at the start, whose long context needs no
    full window: the context monitor), else ``window - 1`` (the first full window).

    >>> class Four:
    ...     window = 4
    >>> class Padded(Four):
    ...     warmup = 1
    >>> detector_warmup(Four()), detector_warmup(Padded())
    (3, 1)
    """
    window = detector_window(detector)
    value = getattr(detector, "warmup", None)
    if value is None:
        return window - 1
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or not 0 <= value < window:
        raise BadValueError(
            f"{type(detector).__name__}.warmup",
            value,
            f"an int in [0, {window - 1}] (frames before its first alarm)",
        )
    return int(value)


def score_rtol(detector: Any) -> float:
    """The relative tolerance within which ``detector`` scores a window the same in any batch:
    :data:`NETWORK_SCORE_RTOL` if a network scores (RC-NF or FailDetect: itself, a member, or the
    base), else :data:`SCORE_RTOL`.

    >>> class Knn:
    ...     kind = "knn"
    >>> score_rtol(Knn())
    1e-06
    """
    parts = [detector, getattr(detector, "base", None), *getattr(detector, "members", {}).values()]
    if any(getattr(p, "kind", None) in NETWORK_KINDS for p in parts if p is not None):
        return NETWORK_SCORE_RTOL
    if any(p is not detector and p is not None and score_rtol(p) > SCORE_RTOL for p in parts):
        return NETWORK_SCORE_RTOL
    return SCORE_RTOL


def checked_score_every(score_every: Any) -> int:
    """``score_every`` as an int, or a :class:`~rcnf_gym.errors.BadValueError` naming the bad value."""
    if isinstance(score_every, bool) or not isinstance(score_every, int | np.integer) or score_every < 1:
        raise BadValueError("score_every", score_every, "an int >= 1 (steps)")
    return int(score_every)


def threshold_at(detector: Any, task: str, t: Any, threshold: float | Mapping | None = None) -> Any:
    """The threshold of ``task``'s window ending at frame ``t`` (an int, or an array of frames).

    ``threshold`` is the user's setting: a float for every task, a mapping per task, or None for the
    detector's calibrated one. A detector with a time-varying threshold (``threshold_at(task, t)``:
    FailDetect's functional band) gives its level at ``t`` (an array for an array ``t``); every other
    one its static per-task threshold (a float). Every monitor and evaluation asks this function.

    >>> class Calibrated:
    ...     def threshold(self, task):
    ...         return {"a": 1.5}[task]
    >>> threshold_at(Calibrated(), "a", 7), threshold_at(Calibrated(), "a", 7, threshold={"a": 2.0})
    (1.5, 2.0)
    """
    if isinstance(threshold, Mapping):
        if task not in threshold:
            raise BadValueError("threshold", dict(threshold), f"a threshold for task {task!r}")
        return float(threshold[task])
    if threshold is not None:
        return float(threshold)
    if hasattr(detector, "threshold_at"):
        return detector.threshold_at(task, t)
    return float(detector.threshold(task))


def verdict(score: float, threshold: float, full: bool) -> tuple[float, float, bool]:
    """What a monitor reports for one scored window: score, threshold, alarm (only once ``full``:
    past the detector's :func:`detector_warmup`).

    >>> verdict(2.0, 1.0, full=True), verdict(2.0, 1.0, full=False)
    ((2.0, 1.0, True), (2.0, 1.0, False))
    """
    return float(score), float(threshold), bool(full and score > threshold)


def frame_verdicts(scores: Any, thresholds: Any, window: int, warmup: int | None = None) -> np.ndarray:
    """:func:`verdict`'s alarm for every frame of an episode at once (frames before ``warmup``,
    default ``window - 1``, never alarm), what :meth:`~rcnf_gym.eval.metrics.EpisodeScores.alarms`
    counts with the same ``warmup``."""
    scores = np.asarray(scores, dtype=np.float64)
    first = window - 1 if warmup is None else warmup
    return (np.arange(len(scores)) >= first) & (scores > np.asarray(thresholds, dtype=np.float64))


# --------------------------------------------------------------------------------------- batching
def window_batch(
    arrays: Sequence[tuple[np.ndarray, np.ndarray]], tasks: Sequence[str], length: int | None = None
) -> dict[str, Any]:
    """The detector batch of some windows (:meth:`FrameWindow.arrays` each) and their tasks;
    ``length`` keeps each window's last ``length`` frames (a window padded to a longer T holds the
    shorter one: the padding repeats frame 0 either way)."""
    points = np.stack([a[0] for a in arrays])
    states = np.stack([a[1] for a in arrays])
    if length is not None:
        points, states = points[:, -length:], states[:, -length:]
    return {"points": points, "robot_state": states, "task": [str(t) for t in tasks]}


def score_batch(detector: Any, batch: Mapping[str, Any]) -> np.ndarray:
    """``detector.score(batch)`` as float64 ``(B,)``, checked to hold one score per window: the one
    call through which every monitor and evaluation scores."""
    n = len(batch["task"])
    scores = np.asarray(detector.score(batch), dtype=np.float64).reshape(-1)
    if scores.shape != (n,):
        raise ValueError(
            f"{type(detector).__name__}.score returned {scores.shape[0]} scores for a batch of "
            f"{n} windows; expected one per window"
        )
    return scores


def score_windows(
    detector: Any,
    arrays: Sequence[tuple[np.ndarray, np.ndarray]],
    tasks: Sequence[str],
    length: int | None = None,
) -> np.ndarray:
    """:func:`score_batch` of the windows' :func:`window_batch` (none: no call, no scores)."""
    if not len(arrays):
        return np.zeros(0)
    return score_batch(detector, window_batch(arrays, tasks, length))


# ------------------------------------------------------------------------------- what an env gives
ENV_EXPECTED = (
    "an env whose observations are a Dict holding 'points' (N, 2) and 'robot_state' (16,) and whose "
    "reset info names its 'task_name' (any rcnf-gym env stack: LiberoEnv, FetchPickPlaceEnv, their "
    "anomaly wrappers)"
)


def check_monitored_space(space: Any, who: str) -> None:
    """Refuse an observation space a monitor cannot read (``who``: the monitor and its env), with an
    :class:`~rcnf_gym.errors.IncompatibleEnvError` naming what is missing and what is expected."""
    import gymnasium as gym

    if not isinstance(space, gym.spaces.Dict):
        found = (
            f"its observation space is {type(space).__name__}{getattr(space, 'shape', '') or ''}, not a Dict"
        )
        raise IncompatibleEnvError(who, f"{found} (no {', '.join(map(repr, FRAME_KEYS))})", ENV_EXPECTED)
    missing = [k for k in FRAME_KEYS if k not in space.spaces]
    if missing:
        raise IncompatibleEnvError(
            who, f"its observations lack {missing} (they hold {sorted(space.spaces)})", ENV_EXPECTED
        )


def info_task(info: Mapping[str, Any], who: str) -> str:
    """The ``task_name`` of a reset info, or an :class:`~rcnf_gym.errors.IncompatibleEnvError`."""
    if "task_name" not in info:
        raise IncompatibleEnvError(
            who, f"its reset info has no 'task_name' (it holds {sorted(info)})", ENV_EXPECTED
        )
    return str(info["task_name"])


def env_name(env: Any) -> str:
    """How an error names an env: its registered id, else its class."""
    spec = getattr(env, "spec", None)
    return getattr(spec, "id", None) or type(getattr(env, "unwrapped", env)).__name__


# ------------------------------------------------------------------------------------ the monitor
class EpisodeMonitor:
    """One episode as a monitor follows it: its window, task, frame index and last verdict."""

    def __init__(self, length: int, obs: Mapping[str, Any], task: str) -> None:
        self.window = FrameWindow(length)
        self.window.restart(obs)
        self.task = str(task)
        self.t = 0
        self.last: tuple[float, float, bool] = (float("nan"), float("nan"), False)

    def push(self, obs: Mapping[str, Any]) -> None:
        """The episode's next frame."""
        self.window.push(obs)
        self.t += 1

    def info(self, info: Mapping[str, Any]) -> dict[str, Any]:
        """A copy of ``info`` with the last verdict's three keys (float, float, bool)."""
        out = dict(info)
        out.update(zip(MONITOR_KEYS, self.last, strict=True))
        return out


class MonitorCore:
    """A detector, its window length, the threshold setting and ``score_every``: what each monitor
    holds once, and the one batched call that scores the episodes due.

    An episode is scored at its frames 0, k, 2k, ... (``score_every=k``) and repeats its last
    score, threshold and verdict in between. The threshold is :func:`threshold_at` the scored frame.

    >>> class Step:  # the largest change of the points within the window
    ...     window = 2
    ...     def score(self, batch):
    ...         return np.abs(np.diff(batch["points"], axis=1)).reshape(len(batch["task"]), -1).max(1)
    ...     def threshold(self, task):
    ...         return 0.5
    >>> core = MonitorCore(Step())
    >>> frame = lambda x: {"points": np.full((3, 2), x), "robot_state": np.zeros(16)}
    >>> episode = core.start(frame(0.0), "a")
    >>> scored = core.update([episode]); episode.last
    (0.0, 0.5, False)
    >>> episode.push(frame(1.0))
    >>> scored = core.update([episode]); episode.last
    (1.0, 0.5, True)
    """

    def __init__(
        self,
        detector: Any,
        window: int | None = None,
        threshold: float | Mapping | None = None,
        score_every: int = 1,
    ) -> None:
        if not callable(getattr(detector, "score", None)):
            raise BadValueError("detector", type(detector).__name__, "a Detector, with a score(batch) method")
        self.score_every = checked_score_every(score_every)
        self.detector = detector
        self.window = detector_window(detector) if window is None else FrameWindow(window).length
        self.warmup = detector_warmup(detector) if window is None else self.window - 1
        """Frames before an episode's first possible alarm (:func:`detector_warmup`)."""
        self.threshold = threshold

    def start(self, obs: Mapping[str, Any], task: str) -> EpisodeMonitor:
        """A new episode whose frame 0 is ``obs``."""
        return EpisodeMonitor(self.window, obs, task)

    def due(self, episode: EpisodeMonitor) -> bool:
        """Whether ``episode``'s current frame is one to score."""
        return episode.t % self.score_every == 0

    def threshold_at(self, task: str, t: Any) -> Any:
        """:func:`threshold_at` with this monitor's detector and threshold setting."""
        return threshold_at(self.detector, task, t, self.threshold)

    def judge(self, episode: EpisodeMonitor, score: float) -> None:
        """Set ``episode.last`` to the verdict of ``score``, the score of its current window."""
        threshold = float(self.threshold_at(episode.task, episode.t))
        episode.last = verdict(score, threshold, self.ready(episode))

    def ready(self, episode: EpisodeMonitor) -> bool:
        """Whether ``episode``'s current frame can alarm (past the warmup)."""
        return episode.t >= self.warmup

    def batch(self, episodes: Sequence[EpisodeMonitor]) -> dict[str, Any]:
        """The detector batch of the episodes' current windows."""
        return window_batch([e.window.arrays() for e in episodes], [e.task for e in episodes])

    def update(self, episodes: Sequence[EpisodeMonitor]) -> list[EpisodeMonitor]:
        """Score the episodes due in one batched call and set their ``last``; returns those scored."""
        due = [e for e in episodes if self.due(e)]
        scores = score_windows(self.detector, [e.window.arrays() for e in due], [e.task for e in due])
        for episode, score in zip(due, scores, strict=True):
            self.judge(episode, float(score))
        return due
