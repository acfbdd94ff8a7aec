"""Training the imitation policy: behaviour cloning of the demonstrations' action chunks.

:func:`train_policy` fits a :class:`~rcnf_gym.policies.network.ChunkPolicyNet` on the ``train``
split of a demonstrations file (the ``val`` split's loss is logged each epoch), with AdamW and a
cosine learning rate. After every epoch it writes ``OUT/last.pt`` (weights, optimiser, epoch,
random state) atomically, so ``resume=True`` goes on from the last finished epoch; at the end it
writes ``OUT/policy.pt``, what :func:`~rcnf_gym.policies.load_policy` reads.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from rcnf_gym.policies.config import PolicyConfig, PolicyTraining
from rcnf_gym.policies.data import feature_stats, load_policy_data

POLICY_KIND = "rcnf-gym-policy"
FORMAT_VERSION = 1
POLICY_FILE = "policy.pt"
LAST_FILE = "last.pt"


def build_network(config: PolicyConfig, obs_dim: int, num_tasks: int):
    from rcnf_gym.policies.data import ACTION_DIM
    from rcnf_gym.policies.network import ChunkPolicyNet

    return ChunkPolicyNet(
        obs_dim=obs_dim,
        num_tasks=num_tasks,
        chunk=config.chunk,
        action_dim=ACTION_DIM,
        hidden=config.hidden,
        depth=config.depth,
        task_dim=config.task_dim,
        head=config.head,
        flow_steps=config.flow_steps,
        dropout=config.dropout,
    )


def train_policy(
    data: str | Path,
    out: str | Path,
    config: PolicyConfig | None = None,
    training: PolicyTraining | None = None,
    tasks: Sequence[str] | None = None,
    resume: bool = False,
    progress: bool = True,
    log: Callable[[str], None] = print,
) -> Path:
    """Train on the ``train`` split of ``data`` (LIBERO task names ``tasks``, default all in the
    file); returns the path of ``OUT/policy.pt``. ``config`` and ``training``: their defaults
    when ``None``. See the module docs for resuming."""
    import torch
    from tqdm import tqdm

    from rcnf_gym.data.parts import write_text_atomic
    from rcnf_gym.detectors.base import atomic_torch_save
    from rcnf_gym.envs.adapter import ROBOT_STATE_DIM
    from rcnf_gym.errors import check_device

    config = config or PolicyConfig()
    training = training or PolicyTraining()
    device = check_device(training.device)
    out = Path(out)
    train = load_policy_data(data, ["train"], config.frames, config.gap, config.chunk, tasks)
    missing = sorted(set(tasks or ()) - set(train.vocabulary))
    if len(train) == 0 or missing:
        from rcnf_gym.data.episodes import episode_index

        has = sorted({a["task_name"] for a in episode_index(data).values() if a.get("split") == "train"})
        raise ValueError(
            f"{str(data)!r} has no successful training episodes (split 'train') of tasks "
            f"{missing or tasks or 'any'}; it has training episodes of {has or 'no task'}"
        )
    val = load_policy_data(data, ["val"], config.frames, config.gap, config.chunk, tasks, train.vocabulary)
    mean, scale = feature_stats(train.features)
    meta = {
        "kind": POLICY_KIND,
        "format_version": FORMAT_VERSION,
        "config": asdict(config),
        "training": asdict(training),
        "vocabulary": train.vocabulary,
        "obs_dim": int(train.features.shape[1]),
        "num_points": int((train.features.shape[1] // config.frames - ROBOT_STATE_DIM) // 2),
        "mean": torch.from_numpy(mean),
        "scale": torch.from_numpy(scale),
        "data": str(data),
    }
    torch.manual_seed(training.seed)
    net = build_network(config, meta["obs_dim"], len(train.vocabulary)).to(device)
    opt = torch.optim.AdamW(net.parameters(), lr=training.lr, weight_decay=training.weight_decay)
    steps_per_epoch = max(1, len(train) // training.batch_size)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=training.epochs * steps_per_epoch)
    history: list[dict[str, float]] = []
    start = 0
    rng = np.random.default_rng(training.seed)  # the batches' order
    last = out / LAST_FILE
    if resume and last.is_file():
        state = torch.load(last, map_location="cpu", weights_only=True)
        _refuse_other_run(state, meta, last)
        net.load_state_dict(state["model"])
        opt.load_state_dict(state["optimizer"])
        sched.load_state_dict(state["scheduler"])
        start, history = int(state["epoch"]), list(state["history"])
        torch.set_rng_state(state["torch_rng"])
        rng.bit_generator.state = state["numpy_rng"]
        log(f"resuming from {last} after epoch {start} of {training.epochs}")
    x_all = torch.from_numpy((train.features - mean) / scale)
    y_all = torch.from_numpy(train.chunks)
    k_all = torch.from_numpy(train.tasks)
    bar = tqdm(
        range(start, training.epochs),
        initial=start,
        total=training.epochs,
        unit="epoch",
        desc="train-policy",
        disable=not progress,
    )
    for epoch in bar:
        net.train()
        order = torch.from_numpy(rng.permutation(len(train)))
        total = 0.0
        for b in range(steps_per_epoch):
            idx = order[b * training.batch_size : (b + 1) * training.batch_size]
            x = x_all[idx].to(device)
            if config.obs_noise:
                x = x + config.obs_noise * torch.randn_like(x)
            loss = net.loss(x, k_all[idx].to(device), y_all[idx].to(device))
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(net.parameters(), 1.0)
            opt.step()
            sched.step()
            total += float(loss.detach())
        row = {"epoch": epoch + 1, "train_loss": total / steps_per_epoch}
        if len(val):
            row["val_loss"] = validation_loss(net, val, mean, scale, device)
        history.append(row)
        bar.set_postfix({k: f"{v:.4f}" for k, v in row.items() if k != "epoch"})
        atomic_torch_save(
            {
                **meta,
                "model": net.state_dict(),
                "optimizer": opt.state_dict(),
                "scheduler": sched.state_dict(),
                "epoch": epoch + 1,
                "history": history,
                "torch_rng": torch.get_rng_state(),
                "numpy_rng": rng.bit_generator.state,
            },
            last,
        )
    bar.close()
    net.cpu().eval()
    path = atomic_torch_save({**meta, "model": net.state_dict(), "history": history}, out / POLICY_FILE)
    write_text_atomic(out / "train_log.json", json.dumps(history, indent=1) + "\n")
    log(f"policy of {len(train.vocabulary)} task(s), {train.episodes} episodes, {len(train)} steps -> {path}")
    return path


def validation_loss(net: Any, val: Any, mean: np.ndarray, scale: np.ndarray, device: str) -> float:
    """The mean loss over the validation steps (the flow head's with fixed noise draws)."""
    import torch

    net.eval()
    gen_state = torch.get_rng_state()
    torch.manual_seed(12345)
    total, count = 0.0, 0
    with torch.no_grad():
        for i in range(0, len(val), 4096):
            x = torch.from_numpy((val.features[i : i + 4096] - mean) / scale).to(device)
            k = torch.from_numpy(val.tasks[i : i + 4096]).to(device)
            y = torch.from_numpy(val.chunks[i : i + 4096]).to(device)
            total += float(net.loss(x, k, y)) * len(x)
            count += len(x)
    torch.set_rng_state(gen_state)
    net.train()
    return total / count


def _refuse_other_run(state: dict[str, Any], meta: dict[str, Any], where: Path) -> None:
    """``--resume`` only continues the same run: same settings, tasks and features."""
    for key in ("config", "training", "vocabulary", "obs_dim"):
        if state.get(key) != meta[key]:
            raise ValueError(
                f"cannot resume from {str(where)!r}: its {key} is {state.get(key)!r}, this run's is {meta[key]!r} "
                "(leave out --resume, or use another --out)"
            )
