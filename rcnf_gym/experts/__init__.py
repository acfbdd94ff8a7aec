"""Privileged-state scripted experts for every LIBERO-10 task, the book task's variants, Fetch, and
LIBERO-Spatial's and LIBERO-Object's tasks.

>>> from rcnf_gym.experts import make_expert
>>> expert = make_expert(5, seed=0)  # doctest: +SKIP
>>> action = expert(obs, info); expert.phase  # doctest: +SKIP
'approach'
"""

from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING

from rcnf_gym.envs.tasks import TaskSpec, task_spec
from rcnf_gym.errors import BadValueError

if TYPE_CHECKING:
    from rcnf_gym.experts.base import Expert

# task index -> "module:Class"; modules load only when an expert is made
EXPERTS: dict[int, str] = {
    0: "rcnf_gym.experts.basket:BasketExpert",
    1: "rcnf_gym.experts.basket:BasketExpert",
    7: "rcnf_gym.experts.basket:BasketExpert",
    2: "rcnf_gym.experts.stove:StoveMokaExpert",
    8: "rcnf_gym.experts.stove:TwoMokaPotsExpert",
    3: "rcnf_gym.experts.drawer:BowlDrawerExpert",
    4: "rcnf_gym.experts.mugs:TwoMugsPlatesExpert",
    6: "rcnf_gym.experts.mugs:MugPuddingExpert",
    5: "rcnf_gym.experts.book:BookExpert",
    10: "rcnf_gym.experts.book:BookExpert",
    11: "rcnf_gym.experts.book:BookExpert",
    12: "rcnf_gym.experts.book:BookExpert",
    9: "rcnf_gym.experts.microwave:MicrowaveExpert",
    13: "rcnf_gym.experts.fetch:FetchExpert",
    **{k: "rcnf_gym.experts.spatial:BowlOnPlateExpert" for k in range(100, 110)},  # LIBERO-Spatial
    **{k: "rcnf_gym.experts.basket:ObjectBasketExpert" for k in range(200, 210)},  # LIBERO-Object
}


def check_has_expert(task: int | str | TaskSpec) -> TaskSpec:
    """The task's spec if it has a scripted expert, else a :class:`~rcnf_gym.errors.BadValueError`
    that says which tasks have one and where other tasks' demonstrations come from.

    >>> check_has_expert(300)  # LIBERO-Goal task 0  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    rcnf_gym.errors.BadValueError: task without a scripted expert: got 300, expected ...
    """
    spec = task_spec(task)
    if spec.index not in EXPERTS:
        raise BadValueError(
            "task without a scripted expert",
            spec.index,
            "0-13 (LIBERO-10, the book variants, Fetch), 100-109 (LIBERO-Spatial) or 200-209 "
            f"(LIBERO-Object); for {spec.name!r} bring demonstrations in with `rcnf-gym "
            "import-demos` or collect them with `collect --policy`",
        )
    return spec


def make_expert(task: int | str, seed: int | None = None) -> Expert:
    """The scripted expert of a task: an index over every task (0-9 LIBERO-10, 10-12 the book
    variants, 13 Fetch, 100-109 Spatial, 200-209 Object; :func:`~rcnf_gym.envs.tasks.task_by_index`),
    a task name or a prompt. A task without an expert (LIBERO-Goal, LIBERO-90) is a ValueError
    that points to ``import-demos``."""
    spec = check_has_expert(task)
    module_name, class_name = EXPERTS[spec.index].split(":")
    cls = getattr(import_module(module_name), class_name)
    return cls(task=spec, seed=seed)


__all__ = ["EXPERTS", "check_has_expert", "make_expert"]
