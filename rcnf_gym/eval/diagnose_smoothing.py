"""Would a causal aggregation of the per-window score over time, or one score scale for every task,
raise the pooled frame AUC / AP? The table of ``rcnf-gym diagnose --smoothing``.

A setting names the rows it adds (:func:`parse_setting`): ``K`` the max and the mean over the last
K scores, ``max:K`` or ``mean:K`` one of them, ``margin`` each frame's score minus its threshold.
The first row is always the detector's own score (``evaluate``'s Table 1). Settings are chosen on
a validation benchmark; a benchmark built on the test split is read for one chosen row only
(:func:`check_test_settings`).

>>> causal(np.array([0.0, 3.0, 1.0, 0.0]), 2, "max").tolist()
[0.0, 3.0, 3.0, 1.0]
>>> parse_setting("5"), parse_setting("mean:10"), parse_setting("margin")
([('max', 5), ('mean', 5)], [('mean', 10)], [('margin', None)])
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import replace

import numpy as np

from rcnf_gym.eval.metrics import EpisodeScores, summarize

AGGREGATIONS = ("max", "mean")
Row = tuple[str, int | None]
"""One row of the table: ``(how, k)``, ``how`` one of :data:`AGGREGATIONS` or ``"margin"``
(``k`` ``None``), or ``("score", None)``: the detector's own score."""


def causal(scores: np.ndarray, k: int, how: str) -> np.ndarray:
    """Each frame's max (or mean) over itself and the ``k - 1`` frames before it: what a monitor
    could compute online (the first frames over the frames there are)."""
    padded = np.r_[np.full(k - 1, np.nan), np.asarray(scores, np.float64)]
    windows = np.lib.stride_tricks.sliding_window_view(padded, k)
    return np.nanmax(windows, axis=1) if how == "max" else np.nanmean(windows, axis=1)


def smoothed(episodes: Iterable[EpisodeScores], k: int, how: str) -> list[EpisodeScores]:
    """The episodes with each one's scores replaced by :func:`causal` ``(scores, k, how)``."""
    return [replace(e, scores=causal(e.scores, k, how)) for e in episodes]


def threshold_margin(episodes: Iterable[EpisodeScores]) -> list[EpisodeScores]:
    """Each frame's score minus its threshold (its task's; FailDetect: the band's level at that
    frame), the threshold becoming 0: every task on the scale a monitor's alarm tests.

    >>> e = EpisodeScores("e", "t", "", np.array([1.0, 4.0]), np.zeros(2), threshold=3.0)
    >>> threshold_margin([e])[0].scores.tolist()
    [-2.0, 1.0]
    """
    return [replace(e, scores=e.scores - e.threshold, threshold=0.0) for e in episodes]


def parse_setting(text: str) -> list[Row]:
    """The rows a ``--smoothing`` value names: ``K`` (max and mean), ``max:K``, ``mean:K``, ``margin``.

    >>> parse_setting("max:0")
    Traceback (most recent call last):
    ...
    rcnf_gym.errors.BadValueError: --smoothing: got 'max:0', expected K, max:K or mean:K (K an integer >= 1), or margin
    """
    from rcnf_gym.errors import BadValueError

    text = text.strip()
    if text == "margin":
        return [("margin", None)]
    how, _, k = text.rpartition(":")
    if how in ("", *AGGREGATIONS) and k.isdigit() and int(k) >= 1:
        return [(h, int(k)) for h in ((how,) if how else AGGREGATIONS)]
    raise BadValueError("--smoothing", text, "K, max:K or mean:K (K an integer >= 1), or margin")


def check_test_settings(settings: Sequence[str], split: str) -> list[Row]:
    """The rows of ``settings``, refusing on a benchmark of the ``test`` split anything but one
    setting that names one row (``max:K``, ``mean:K`` or ``margin``: the one chosen on validation).

    >>> check_test_settings(["3", "margin"], "val")
    [('max', 3), ('mean', 3), ('margin', None)]
    >>> check_test_settings(["3"], "test")
    Traceback (most recent call last):
    ...
    rcnf_gym.errors.ConflictingOptionsError: --smoothing 3 on a test-split benchmark: ...
    """
    from rcnf_gym.errors import ConflictingOptionsError

    rows = list(dict.fromkeys(r for s in settings for r in parse_setting(s)))
    if split == "test" and len(rows) != 1:
        raise ConflictingOptionsError(
            f"--smoothing {' '.join(settings)} on a test-split benchmark: settings are chosen on the "
            "validation benchmark and the test one is read for the chosen one only; expected one "
            "max:K, mean:K or margin (or a --benchmark built with --split val)"
        )
    return rows


def row_label(row: Row) -> str:
    """``score``, ``margin``, ``max k=3``."""
    how, k = row
    return how if k is None else f"{how} k={k}"


def smoothing_table(episodes: Sequence[EpisodeScores], rows: Sequence[Row], warmup: int) -> list[dict]:
    """The pooled and per-task AUC / AP per anomaly (and their average) of the detector's own
    scores (the first row, ``evaluate``'s) and of each row's transformed scores (``summarize``'s)."""
    out = []
    for row in [("score", None), *rows]:
        how, k = row
        if how == "score":
            transformed = list(episodes)
        elif how == "margin":
            transformed = threshold_margin(episodes)
        else:
            transformed = smoothed(episodes, k, how)
        result = summarize(transformed, warmup)
        out.append(
            {
                "row": row_label(row),
                "how": how,
                "k": k,
                "results": {
                    kind: {key: r[key] for key in ("auc", "ap", "task_auc", "task_ap")}
                    for kind, r in result.items()
                },
            }
        )
    return out


def smoothing_markdown(table: Sequence[Mapping], title: str = "Score smoothing") -> str:
    """:func:`smoothing_table` as a markdown table of pooled AUC / AP per anomaly."""
    kinds = list(dict.fromkeys(k for r in table for k in r["results"]))
    lines = [
        f"# {title}",
        "",
        "Pooled frame AUC / AP. score: the detector's own (evaluate's Table 1); max/mean k=K: over "
        "each frame's last K scores (causal); margin: the score minus the frame's threshold.",
        "",
        "| row | " + " | ".join(kinds) + " |",
        "|---" * (len(kinds) + 1) + "|",
    ]
    for r in table:
        cells = [f"{r['results'][k]['auc']:.3f} / {r['results'][k]['ap']:.3f}" for k in kinds]
        lines.append(f"| {r['row']} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
