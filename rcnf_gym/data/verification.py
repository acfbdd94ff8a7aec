"""How often each anomaly really did what it says: verified rates per anomaly and task.

Every anomalous benchmark episode carries its anomaly's outcome check
(``attrs["anomaly_outcome"]``, :meth:`~rcnf_gym.anomalies.base.Anomaly.outcome`). ``build-benchmark``
leaves unverified episodes out of the file (their failure records say so) unless told to keep them;
the rates here count both, so a file tells how reliable each injection was.

>>> kept = [{"anomaly_type": "slippage", "task_index": 5, "anomaly_outcome": {"verified": True}}]
>>> dropped = [{"anomaly": "slippage", "task_index": 5, "verified": False}]
>>> verification_rates(kept, dropped)["slippage"]["5"]
{'triggered': 2, 'verified': 1, 'unchecked': 0, 'rate': 0.5}
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

VERIFICATION_ATTR = "anomaly_verification"
"""the file attribute (JSON) that holds :func:`verification_rates` of a benchmark file"""


def episode_verified(attrs: Mapping[str, Any]) -> bool | None:
    """An episode's verdict: True / False from its outcome check, None for a normal episode or an
    anomaly that declares no check."""
    return (attrs.get("anomaly_outcome") or {}).get("verified")


def verification_rates(
    kept: Iterable[Mapping[str, Any]], failures: Iterable[Mapping[str, Any]] = ()
) -> dict[str, dict[str, dict]]:
    """anomaly -> task index (as a string, and ``"all"``) -> triggered, verified, unchecked, rate.

    ``kept``: the attributes of a file's episodes; ``failures``: failure records of episodes left
    out for an unverified outcome (``verified: False``; the anomaly's name in ``anomaly_type``,
    else ``anomaly``). Normal episodes and anomalies that never
    triggered do not count. ``rate`` is verified / (triggered - unchecked).
    """
    counts: dict[str, dict[str, list[int]]] = {}

    def add(anomaly: str, task: int, verified: bool | None) -> None:
        for key in (str(task), "all"):
            c = counts.setdefault(anomaly, {}).setdefault(key, [0, 0, 0])
            c[0] += 1
            c[1] += verified is True
            c[2] += verified is None

    for attrs in kept:
        anomaly = str(attrs.get("anomaly_type", ""))
        if anomaly and int(attrs.get("t_anomaly", 0)) >= 0:
            add(anomaly, int(attrs["task_index"]), episode_verified(attrs))
    for record in failures:
        if record.get("verified") is False:
            add(str(record.get("anomaly_type") or record["anomaly"]), int(record["task_index"]), False)
    return {
        anomaly: {
            task: {
                "triggered": t,
                "verified": v,
                "unchecked": u,
                "rate": round(v / (t - u), 4) if t > u else None,
            }
            for task, (t, v, u) in sorted(by_task.items(), key=lambda kv: (kv[0] == "all", kv[0].zfill(3)))
        }
        for anomaly, by_task in sorted(counts.items())
    }


def rates_table(rates: Mapping[str, Mapping[str, dict]]) -> str:
    """Markdown: verified / triggered per anomaly, over all tasks and per task.

    >>> print(rates_table({"slippage": {"5": {"triggered": 2, "verified": 1, "unchecked": 0, "rate": 0.5},
    ...                                 "all": {"triggered": 2, "verified": 1, "unchecked": 0, "rate": 0.5}}}))
    | anomaly | verified (all tasks) | per task |
    |---|---|---|
    | slippage | 1/2 (50.0%) | 5: 1/2 |
    <BLANKLINE>
    """
    rows = ["| anomaly | verified (all tasks) | per task |", "|---|---|---|"]
    for anomaly, by_task in rates.items():
        total = by_task.get("all", {})
        share = "" if total.get("rate") is None else f" ({100 * total['rate']:.1f}%)"
        unchecked = f", {total['unchecked']} unchecked" if total.get("unchecked") else ""
        tasks = ", ".join(
            f"{task}: {c['verified']}/{c['triggered'] - c['unchecked']}"
            for task, c in by_task.items()
            if task != "all"
        )
        rows.append(
            f"| {anomaly} | {total.get('verified', 0)}/{total.get('triggered', 0) - total.get('unchecked', 0)}"
            f"{share}{unchecked} | {tasks} |"
        )
    return "\n".join(rows) + "\n"
