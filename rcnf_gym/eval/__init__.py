"""Evaluation: frame-level AUC/AP, detection delay and TPR/TNR on the LIBERO-Anomaly-10 benchmark,
offline (a benchmark file, :func:`evaluate`) or on live rollouts (:func:`evaluate_live`).

>>> from rcnf_gym.eval import evaluate, evaluate_live
>>> evaluate("data/libero_anomaly10.h5", ["runs/rcnf"], "runs/eval")  # doctest: +SKIP
>>> evaluate_live(["runs/rcnf"], "runs/eval_live", tasks=[5], episodes=2)  # doctest: +SKIP

``rcnf_gym.eval.evaluate`` is the function here; its module is ``sys.modules["rcnf_gym.eval.evaluate"]``
(``from rcnf_gym.eval.evaluate import ...`` reads the module as before).
"""

from rcnf_gym.eval.evaluate import evaluate
from rcnf_gym.eval.live import evaluate_live, run_live
from rcnf_gym.eval.metrics import EpisodeScores, summarize
from rcnf_gym.eval.offline import score_benchmark

__all__ = ["EpisodeScores", "evaluate", "evaluate_live", "run_live", "score_benchmark", "summarize"]
