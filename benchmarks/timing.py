"""Timing in alternating blocks, shared by the benchmarks: every contender runs ``block`` steps in
turn, so load from other processes on a shared machine hits them alike and ratios stay fair."""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np


def time_blocks(
    step_fns: Mapping[str, Callable[[Any], Any]],
    actions: np.ndarray,
    block: int,
    before_block: Callable[[str, int], Any] | None = None,
) -> dict[str, float]:
    """Seconds per step for each stepping function, run in alternating blocks of ``block`` steps.

    ``before_block(name, start)``, if given, runs untimed before each block (e.g. a reset).

    >>> per_step = time_blocks({"a": lambda x: x, "b": lambda x: x}, np.zeros((4, 2)), block=2)
    >>> sorted(per_step)
    ['a', 'b']
    """
    spent = dict.fromkeys(step_fns, 0.0)
    for start in range(0, len(actions), block):
        for name, fn in step_fns.items():
            if before_block is not None:
                before_block(name, start)
            t0 = time.perf_counter()
            for a in actions[start : start + block]:
                fn(a)
            spent[name] += time.perf_counter() - t0
    return {name: s / len(actions) for name, s in spent.items()}


def markdown_table(columns: Mapping[str, Callable[[Any], str]], rows: list[Any]) -> list[str]:
    """A markdown table's lines: one column per ``header: cell formatter`` of ``columns``, one line a row.

    >>> markdown_table({"n": str, "ms": lambda r: f"{r:.1f}"}, [2.0])
    ['| n | ms |', '|---|---|', '| 2.0 | 2.0 |']
    """
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(fmt(r) for fmt in columns.values()) + " |" for r in rows]
    return lines
