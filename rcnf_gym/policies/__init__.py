"""Learned imitation policies trained on the demonstrations, to monitor a policy's own failures.

``rcnf-gym train-policy --data DEMOS --out runs/policy`` trains one (:func:`train_policy`);
:func:`load_policy` reads it back, ``load_policy(path).for_task(task)`` is a plain
``(obs, info) -> action`` callable for one episode, and :class:`PolicyFactory` is the
``policy_factory`` :func:`~rcnf_gym.eval.live.evaluate_live` and ``build-benchmark --policy`` take.

- :mod:`~rcnf_gym.policies.network`: the pure ``nn.Module`` (:class:`ChunkPolicyNet`);
- :mod:`~rcnf_gym.policies.data`: features and action chunks from a demonstrations file;
- :mod:`~rcnf_gym.policies.training`: the training loop, resumable;
- :mod:`~rcnf_gym.policies.runtime`: the trained policy at run time.

Names load on first use, so importing this package does not import torch:

>>> import rcnf_gym.policies as p
>>> sorted(n for n in dir(p) if n[0].isupper())[:3]
['ChunkPolicyNet', 'LearnedPolicy', 'PolicyCheckpointError']
"""

from __future__ import annotations

from rcnf_gym._lazy import lazy_exports

_NAMES = {
    "ChunkPolicyNet": "network",
    "PolicyConfig": "config",
    "PolicyTraining": "config",
    "train_policy": "training",
    "LearnedPolicy": "runtime",
    "PolicyCheckpointError": "runtime",
    "PolicyFactory": "runtime",
    "TrainedPolicy": "runtime",
    "load_policy": "runtime",
}
__all__ = sorted(_NAMES)
__getattr__, __dir__ = lazy_exports(__name__, _NAMES, globals())
