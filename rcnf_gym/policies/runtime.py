"""A trained imitation policy at run time: a plain ``(obs, info) -> action`` callable per episode.

:func:`load_policy` reads ``OUT/policy.pt`` (or its run folder) into a :class:`TrainedPolicy`;
``for_task(task)`` gives a :class:`LearnedPolicy`, which keeps the episode's frame history, acts
``execute`` actions of each predicted chunk, then predicts the next, and snaps the gripper command
to +-1 (the demonstrations' own). It has the expert's interface (``reset(seed)``, ``done``,
``phase``, ``params``), so the collection and live runners drive it as they drive an expert:
``done`` turns True once the env's own success check (``info["is_success"]``) has held, as a
LIBERO evaluation ends an episode on success, and from then on the policy holds still.
:class:`PolicyFactory` is the picklable ``(task_index, seed) -> policy`` that
:func:`~rcnf_gym.eval.live.evaluate_live` takes.

>>> policy = load_policy("runs/policy").for_task(5)  # doctest: +SKIP
>>> obs, info = env.reset(seed=0)  # doctest: +SKIP
>>> action = policy(obs, info)  # doctest: +SKIP
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from rcnf_gym.policies.data import ACTION_DIM, frame_features, history_frames
from rcnf_gym.policies.training import FORMAT_VERSION, POLICY_FILE, POLICY_KIND, PolicyConfig, build_network

REQUIRED_KEYS = (
    "kind",
    "format_version",
    "config",
    "vocabulary",
    "obs_dim",
    "num_points",
    "mean",
    "scale",
    "model",
)


class PolicyCheckpointError(ValueError):
    """A file that is not a policy checkpoint this version can read."""


def policy_file(path: str | os.PathLike) -> Path:
    """``path`` itself if it is a file, else ``path/policy.pt``."""
    path = Path(path)
    return path / POLICY_FILE if path.is_dir() else path


def read_policy_checkpoint(path: str | os.PathLike) -> dict[str, Any]:
    """The checked checkpoint dict of a trained policy (clear errors for anything else)."""
    import torch

    file = policy_file(path)
    if not file.is_file():
        raise FileNotFoundError(
            f"no policy checkpoint at {str(file)!r} (train one with `rcnf-gym train-policy`)"
        )
    try:
        ckpt = torch.load(file, map_location="cpu", weights_only=True)
    except Exception as err:  # torch raises many types for damaged files
        raise PolicyCheckpointError(
            f"{str(file)!r} is not a readable policy checkpoint (corrupt or truncated?): {type(err).__name__}: {err}"
        ) from err
    if not isinstance(ckpt, dict) or ckpt.get("kind") != POLICY_KIND:
        found = ckpt.get("kind") if isinstance(ckpt, dict) else type(ckpt).__name__
        hint = (
            " (a detector checkpoint: load it with rcnf_gym.detectors.load)"
            if isinstance(ckpt, dict) and "kind" in ckpt
            else ""
        )
        raise PolicyCheckpointError(
            f"{str(file)!r} is not a policy checkpoint: its kind is {found!r}, expected {POLICY_KIND!r}{hint}"
        )
    missing = [k for k in REQUIRED_KEYS if k not in ckpt]
    if missing:
        raise PolicyCheckpointError(f"{str(file)!r} is a damaged policy checkpoint: it lacks {missing}")
    if int(ckpt["format_version"]) > FORMAT_VERSION:
        raise PolicyCheckpointError(
            f"{str(file)!r} has policy format_version {ckpt['format_version']}; this rcnf-gym reads up to "
            f"{FORMAT_VERSION} (upgrade rcnf-gym)"
        )
    return ckpt


class TrainedPolicy:
    """A trained policy's network and what it was trained on; ``for_task`` makes episode policies."""

    def __init__(self, ckpt: dict[str, Any], device: str = "cpu", where: str = "") -> None:
        from rcnf_gym.errors import check_device

        self.device = check_device(device)
        self.config = PolicyConfig.from_dict(dict(ckpt["config"]))
        self.vocabulary: list[str] = list(ckpt["vocabulary"])
        self.num_points = int(ckpt["num_points"])
        self.mean = np.asarray(ckpt["mean"], np.float32)  # a CPU tensor or an array
        self.scale = np.asarray(ckpt["scale"], np.float32)
        self.history = list(ckpt.get("history", []))
        self.where = where
        self.net = build_network(self.config, int(ckpt["obs_dim"]), len(self.vocabulary))
        try:
            self.net.load_state_dict(ckpt["model"])
        except RuntimeError as err:
            raise PolicyCheckpointError(
                f"{where or 'the checkpoint'}: its weights do not fit its settings: {err}"
            ) from err
        self.net.to(self.device).eval()

    def task_id(self, task: int | str) -> int:
        """The vocabulary index of a task (index, LIBERO name or prompt); a clear error if the
        policy was not trained on it."""
        from rcnf_gym.envs.tasks import task_by_index, task_spec

        if isinstance(task, str) and task in self.vocabulary:  # a name as trained (a user's own task too)
            return self.vocabulary.index(task)
        spec = task_by_index(task) if isinstance(task, int | np.integer) else task_spec(task)
        if spec.name not in self.vocabulary:
            raise ValueError(
                f"the policy{' at ' + repr(self.where) if self.where else ''} was trained on tasks "
                f"{self.vocabulary}, not task {spec.index} ({spec.name})"
            )
        return self.vocabulary.index(spec.name)

    def check_fits(self, tasks: Iterable[int | str], num_points: int | None = None) -> None:
        """Refuse, before any rollout, tasks the policy was not trained on and an env whose frames
        hold another number of points (``None``: not checked)."""
        for task in dict.fromkeys(tasks):
            self.task_id(task)
        if num_points is not None and int(num_points) != self.num_points:
            raise ValueError(
                f"the policy at {self.where!r} was trained on {self.num_points} points a frame; "
                f"the env would give {num_points} (--num-points {self.num_points})"
            )

    def for_task(self, task: int | str, seed: int | None = None) -> LearnedPolicy:
        """A fresh episode policy for ``task``."""
        return LearnedPolicy(self, self.task_id(task), seed)

    def factory(self) -> PolicyFactory:
        """A ``policy_factory`` over this policy (it reloads from its file in worker processes)."""
        return PolicyFactory(self.where, self.device)


class LearnedPolicy:
    """One episode of a trained policy: ``policy(obs, info) -> action`` (see the module docs)."""

    phase_names = ("act", "done")
    driver = "policy"  # what a failed episode's reason names

    def __init__(self, trained: TrainedPolicy, task_id: int, seed: int | None = None) -> None:
        self.trained = trained
        self.task_id = task_id
        self.task_name = trained.vocabulary[task_id]
        self.reset(seed)

    def reset(self, seed: int | None = None) -> None:
        """Start a new episode (the flow head's noise is drawn from ``seed``)."""
        import torch

        self.seed = seed
        self.params: dict[str, Any] = {"policy": self.trained.where, "seed": seed}
        self.generator = torch.Generator(device=self.trained.device)
        self.generator.manual_seed(0 if seed is None else int(seed))
        self._robot_state: list[np.ndarray] = []
        self._points: list[np.ndarray] = []
        self._plan: np.ndarray | None = None
        self._planned_at = 0
        self._succeeded = False
        self._last = np.zeros(ACTION_DIM, np.float32)
        self._checked_task = False

    def restart(self, obs: dict | None = None, info: dict | None = None) -> None:
        """Act afresh from the scene as it is now (after a recovery handler homed the arm): forget
        the frame history and the chunk in progress; the episode's seed and its noise go on."""
        self._robot_state, self._points, self._plan, self._planned_at = [], [], None, 0

    @property
    def done(self) -> bool:
        """True once the env's success check has held (the episode is over, as in LIBERO's evaluation)."""
        return self._succeeded

    @property
    def phase(self) -> str:
        return "done" if self._succeeded else "act"

    def __call__(self, obs: dict, info: dict | None = None) -> np.ndarray:
        info = info or {}
        if not self._checked_task and "task_name" in info:
            if str(info["task_name"]) != self.task_name:
                raise ValueError(
                    f"this policy acts for task {self.task_name!r}, but the env runs {info['task_name']!r} "
                    "(make the policy with for_task of the env's task)"
                )
            self._checked_task = True
        if info.get("is_success"):
            self._succeeded = True
        if self._succeeded:
            hold = np.zeros(ACTION_DIM, np.float32)
            hold[-1] = self._last[-1]
            return hold
        rs, pts = self._checked(obs)
        self._robot_state.append(rs)
        self._points.append(pts)
        t = len(self._robot_state) - 1
        cfg = self.trained.config
        if self._plan is None or t - self._planned_at >= cfg.execute:
            self._plan = self._predict(t)
            self._planned_at = t
        action = self._plan[t - self._planned_at].copy()
        action[:6] = np.clip(action[:6], -1.0, 1.0)
        action[-1] = 1.0 if action[-1] >= 0 else -1.0
        self._last = action
        return action

    def _checked(self, obs: dict) -> tuple[np.ndarray, np.ndarray]:
        from rcnf_gym.envs.adapter import ROBOT_STATE_DIM

        missing = [k for k in ("robot_state", "points") if k not in obs]
        if missing:
            raise ValueError(
                f"observation lacks {missing}; the policy reads 'robot_state' and 'points' (has {sorted(obs)})"
            )
        rs = np.asarray(obs["robot_state"], np.float32)
        pts = np.asarray(obs["points"], np.float32)
        want_pts = (self.trained.num_points, 2)
        if rs.shape != (ROBOT_STATE_DIM,) or pts.shape != want_pts:
            raise ValueError(
                f"observation robot_state {rs.shape} and points {pts.shape}; the policy was trained on "
                f"({ROBOT_STATE_DIM},) and {want_pts} (an env with num_points={self.trained.num_points})"
            )
        if not (np.all(np.isfinite(rs)) and np.all(np.isfinite(pts))):
            raise ValueError(
                "observation has NaN or infinite values; the policy needs finite robot_state and points"
            )
        return rs, pts

    def _predict(self, t: int) -> np.ndarray:
        import torch

        cfg = self.trained.config
        idx = history_frames(t, cfg.frames, cfg.gap)
        rs = np.stack([self._robot_state[i] for i in idx])
        pts = np.stack([self._points[i] for i in idx])
        feat = frame_features(rs, pts, len(idx) - 1, len(idx), 1)
        x = torch.from_numpy((feat - self.trained.mean) / self.trained.scale)[None].to(self.trained.device)
        k = torch.tensor([self.task_id], device=self.trained.device)
        return self.trained.net.predict(x, k, self.generator)[0].cpu().numpy()


_LOADED: dict[tuple, TrainedPolicy] = {}


def load_policy(path: str | os.PathLike, device: str = "cpu") -> TrainedPolicy:
    """Read a trained policy (``OUT/policy.pt`` or its run folder ``OUT``)."""
    file = policy_file(path)
    return TrainedPolicy(read_policy_checkpoint(file), device, str(file))


class PolicyFactory:
    """``(task_index, seed) -> LearnedPolicy`` for :func:`~rcnf_gym.eval.live.evaluate_live` and
    the collection workers; picklable (it holds the path, each process loads the file once)."""

    def __init__(self, path: str | os.PathLike, device: str = "cpu") -> None:
        self.path, self.device = str(policy_file(path)), device

    def trained(self) -> TrainedPolicy:
        """The policy, read once per process (again if its file has changed since)."""
        stat = os.stat(self.path) if os.path.exists(self.path) else None
        key = (self.path, self.device, stat and (stat.st_mtime_ns, stat.st_size))
        if key not in _LOADED:
            for old in [k for k in _LOADED if k[:2] == key[:2]]:
                del _LOADED[old]
            _LOADED[key] = load_policy(self.path, self.device)
        return _LOADED[key]

    def __call__(self, task_index: int, seed: int | None = None) -> LearnedPolicy:
        return self.trained().for_task(int(task_index), seed)
