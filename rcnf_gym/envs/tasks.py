"""The LIBERO-10 tasks in one table: LIBERO name, prompt, objects of interest and fixtures.

Every part of the project names tasks the same way: the index 0-9, the LIBERO task name, or
the language prompt all resolve to one :class:`TaskSpec`.

>>> resolve_task(5).name
'STUDY_SCENE1_pick_up_the_book_and_place_it_in_the_back_compartment_of_the_caddy'
>>> resolve_task("put both moka pots on the stove").index
8
"""

from __future__ import annotations

from dataclasses import dataclass

from rcnf_gym.constants import HORIZON


@dataclass(frozen=True)
class ObjectOfInterest:
    """An object whose point set the detector sees: ``name`` in info, ``body`` the MuJoCo subtree root."""

    name: str
    body: str


@dataclass(frozen=True)
class TaskSpec:
    """One LIBERO-10 task: where its bddl file lives and what the monitor looks at."""

    index: int
    name: str
    prompt: str
    objects: tuple[ObjectOfInterest, ...]
    fixtures: tuple[str, ...]
    suite: str = "libero_10"
    family: str = "libero"  # which env class builds it: "libero" (LiberoEnv) or "fetch" (FetchPickPlaceEnv)
    max_steps: int = HORIZON  # actions per episode at most (libero_10's horizon; Fetch's are shorter)
    control_period_ms: float = 50.0  # one env step (LIBERO's controller runs at 20 Hz, Fetch's at 25 Hz)

    @property
    def object_names(self) -> tuple[str, ...]:
        return tuple(o.name for o in self.objects)


def _obj(name: str, body: str | None = None) -> ObjectOfInterest:
    return ObjectOfInterest(name, body or f"{name}_main")


LIBERO10_TASKS: tuple[TaskSpec, ...] = (
    TaskSpec(
        0,
        "LIVING_ROOM_SCENE2_put_both_the_alphabet_soup_and_the_tomato_sauce_in_the_basket",
        "put both the alphabet soup and the tomato sauce in the basket",
        (_obj("alphabet_soup_1"), _obj("tomato_sauce_1"), _obj("basket_1")),
        ("basket_1",),
    ),
    TaskSpec(
        1,
        "LIVING_ROOM_SCENE2_put_both_the_cream_cheese_box_and_the_butter_in_the_basket",
        "put both the cream cheese box and the butter in the basket",
        (_obj("cream_cheese_1"), _obj("butter_1"), _obj("basket_1")),
        ("basket_1",),
    ),
    TaskSpec(
        2,
        "KITCHEN_SCENE3_turn_on_the_stove_and_put_the_moka_pot_on_it",
        "turn on the stove and put the moka pot on it",
        (_obj("moka_pot_1"), _obj("flat_stove_1")),
        ("flat_stove_1",),
    ),
    TaskSpec(
        3,
        "KITCHEN_SCENE4_put_the_black_bowl_in_the_bottom_drawer_of_the_cabinet_and_close_it",
        "put the black bowl in the bottom drawer of the cabinet and close it",
        (_obj("akita_black_bowl_1"), _obj("white_cabinet_1_bottom_drawer", "white_cabinet_1_cabinet_bottom")),
        ("white_cabinet_1",),
    ),
    TaskSpec(
        4,
        "LIVING_ROOM_SCENE5_put_the_white_mug_on_the_left_plate_and_put_the_yellow_and_white_mug_on_the_right_plate",
        "put the white mug on the left plate and put the yellow and white mug on the right plate",
        (_obj("porcelain_mug_1"), _obj("white_yellow_mug_1"), _obj("plate_1"), _obj("plate_2")),
        ("plate_1", "plate_2"),
    ),
    TaskSpec(
        5,
        "STUDY_SCENE1_pick_up_the_book_and_place_it_in_the_back_compartment_of_the_caddy",
        "pick up the book and place it in the back compartment of the caddy",
        (_obj("black_book_1"), _obj("desk_caddy_1")),
        ("desk_caddy_1",),
    ),
    TaskSpec(
        6,
        "LIVING_ROOM_SCENE6_put_the_white_mug_on_the_plate_and_put_the_chocolate_pudding_to_the_right_of_the_plate",
        "put the white mug on the plate and put the chocolate pudding to the right of the plate",
        (_obj("porcelain_mug_1"), _obj("chocolate_pudding_1"), _obj("plate_1")),
        ("plate_1",),
    ),
    TaskSpec(
        7,
        "LIVING_ROOM_SCENE1_put_both_the_alphabet_soup_and_the_cream_cheese_box_in_the_basket",
        "put both the alphabet soup and the cream cheese box in the basket",
        (_obj("alphabet_soup_1"), _obj("cream_cheese_1"), _obj("basket_1")),
        ("basket_1",),
    ),
    TaskSpec(
        8,
        "KITCHEN_SCENE8_put_both_moka_pots_on_the_stove",
        "put both moka pots on the stove",
        (_obj("moka_pot_1"), _obj("moka_pot_2"), _obj("flat_stove_1")),
        ("flat_stove_1",),
    ),
    TaskSpec(
        9,
        "KITCHEN_SCENE6_put_the_yellow_and_white_mug_in_the_microwave_and_close_it",
        "put the yellow and white mug in the microwave and close it",
        (_obj("white_yellow_mug_1"), _obj("microwave_1")),
        ("microwave_1",),
    ),
)


BOOK_TASK_INDEX = 5

# The book task's wrong-compartment variants: real LIBERO-90 tasks on the same STUDY_SCENE1 scene.
# The spatial-misalignment anomaly drives the arm to these compartments, and the paper's
# supplementary trains on them as tasks of their own. Their indices continue after LIBERO-10.
BOOK_VARIANTS: tuple[TaskSpec, ...] = tuple(
    TaskSpec(
        10 + k,
        f"STUDY_SCENE1_pick_up_the_book_and_place_it_in_the_{where}_compartment_of_the_caddy",
        f"pick up the book and place it in the {where} compartment of the caddy",
        LIBERO10_TASKS[BOOK_TASK_INDEX].objects,
        ("desk_caddy_1",),
        suite="libero_90",
    )
    for k, where in enumerate(("left", "front", "right"))
)
ALL_TASKS: tuple[TaskSpec, ...] = LIBERO10_TASKS + BOOK_VARIANTS

# The second robot family (gymnasium-robotics): Fetch pick-and-place, one cube and a target that is
# on the table or in the air. The target is an object of interest too (a virtual cube at the goal),
# so the detector sees where the cube should go.
FETCH_TASK_INDEX = 13
FETCH_TASKS: tuple[TaskSpec, ...] = (
    TaskSpec(
        FETCH_TASK_INDEX,
        "FetchPickAndPlace",
        "pick up the cube and place it at the target",
        (ObjectOfInterest("object0", "object0"), ObjectOfInterest("target", "target0")),
        ("target",),
        suite="gymnasium_robotics",
        family="fetch",
        max_steps=100,
        control_period_ms=40.0,  # 20 MuJoCo substeps of 2 ms
    ),
)
INDEXED_TASKS: tuple[TaskSpec, ...] = ALL_TASKS + FETCH_TASKS  # position = task index


def task_by_index(index: int) -> TaskSpec:
    """Any task by its index: 0-9 LIBERO-10, 10-12 the book variants, 13 Fetch pick-and-place, and
    the other tasks of LIBERO's suites from 100 on (:mod:`rcnf_gym.envs.suites`).

    (:func:`resolve_task` reads a bare index below 100 as a LIBERO-10 index; this one reads every index.)

    >>> task_by_index(13).family
    'fetch'
    """
    if isinstance(index, bool):
        raise ValueError(_unknown_task_message(index))
    if 0 <= int(index) < len(INDEXED_TASKS):
        return INDEXED_TASKS[int(index)]
    from rcnf_gym.envs.suites import find_suite_task

    spec = find_suite_task(int(index)) if int(index) >= 100 else None
    if spec is None:
        raise ValueError(_unknown_task_message(index))
    return spec


def task_spec(task: int | str | TaskSpec) -> TaskSpec:
    """A task as given, by an index over every task (:func:`task_by_index`), or by name or prompt
    (:func:`resolve_task`): how the experts and the Fetch env take ``task``.

    >>> task_spec(13).name, task_spec("put both moka pots on the stove").index
    ('FetchPickAndPlace', 8)
    """
    if isinstance(task, TaskSpec):
        return task
    is_index = not isinstance(task, bool | str) and hasattr(task, "__index__")
    return task_by_index(int(task)) if is_index else resolve_task(task)


def find_task(name: str) -> TaskSpec | None:
    """The task of a name or prompt, or None for one no task has (a user's own task).

    >>> find_task("FetchPickAndPlace").family, find_task("my_own_task")
    ('fetch', None)
    """
    try:
        return resolve_task(name)
    except ValueError:
        return None


def task_names() -> list[str]:
    """The LIBERO names of the ten tasks, in index order."""
    return [t.name for t in LIBERO10_TASKS]


def resolve_task(task: int | str | TaskSpec) -> TaskSpec:
    """Return the task for an index 0-9 (or a suite task's global index, 100 on), a LIBERO task
    name or a language prompt.

    The book task's wrong-compartment variants (:data:`BOOK_VARIANTS`) and every task of LIBERO's
    suites (:mod:`rcnf_gym.envs.suites`) resolve by name or prompt (a prompt two suites' tasks
    share is refused with both). Anything else raises ``ValueError`` listing the valid tasks.
    """
    if isinstance(task, TaskSpec):
        return task
    if isinstance(task, bool):  # bool is an int; never a task index
        raise ValueError(_unknown_task_message(task))
    if isinstance(task, int) or (hasattr(task, "__index__") and not isinstance(task, str)):
        index = int(task)
        if 0 <= index < len(LIBERO10_TASKS):
            return LIBERO10_TASKS[index]
        if index >= 100:  # a suite task's global index (Spatial 100-109, Object 200-209, ...)
            from rcnf_gym.envs.suites import find_suite_task

            found = find_suite_task(index)
            if found is not None:
                return found
        raise ValueError(_unknown_task_message(task))
    if isinstance(task, str):
        key = task.strip()
        if key.isdigit():
            return resolve_task(int(key))
        for spec in INDEXED_TASKS:
            if key in (spec.name, spec.prompt) or key.lower().replace(" ", "_") in (
                spec.name.lower(),
                spec.prompt.replace(" ", "_"),
            ):
                return spec
        from rcnf_gym.envs.suites import find_suite_task

        found = find_suite_task(key)
        if found is not None:
            return found
    raise ValueError(_unknown_task_message(task))


def _unknown_task_message(task: object) -> str:
    listing = "\n".join(f"  {t.index}: {t.name}  ({t.prompt!r})" for t in INDEXED_TASKS)
    return (
        f"unknown task {task!r}; expected an index 0-9, a LIBERO-10 task name or its prompt "
        f"(or the name or prompt of a book-task variant, 10-12, of the Fetch task, 13, or of any task of "
        f"LIBERO's suites: see rcnf_gym.envs.suites, or LiberoEnv(suite=..., task=...)):\n{listing}"
    )
