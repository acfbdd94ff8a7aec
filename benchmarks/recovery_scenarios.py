"""The recovery benchmark's scenarios: the anomaly each injects and the handlers that act on its alarm.

``benchmarks/recovery.py`` imports this table (it sits beside the script). Every anomaly but the
knock is built with its family's defaults (``rcnf_gym.anomalies.make_anomaly(name)``); each scenario
runs the ``monitor only`` baseline and the handler meant for it:

- ``+ state rollback`` (knock, push, freeze): :class:`~rcnf_gym.wrappers.StateRollbackWrapper` homes
  the arm (gripper open) until the score is normal, then the expert re-plans (``expert.restart``);
- ``+ expert replan`` (relocate, fixture_change): :class:`~rcnf_gym.wrappers.ReplanWrapper` with an
  :class:`ExpertReplanner` callback that returns ``"continue"`` and asks the benchmark's loop to
  re-plan the scripted expert from the scene as it is, once per alarm (with a cooldown, a few times
  an episode at most);
- ``+ replan (ends the episode)`` (knock only): ReplanWrapper's default, never a success by itself.

>>> sorted(SCENARIOS), SCENARIOS["relocate"].handlers
(['fixture_change', 'freeze', 'knock', 'push', 'relocate'], ('monitor only', '+ expert replan'))
>>> parse_scenarios(["push:0,5", "relocate"], [5, 9])
{'push': [0, 5], 'relocate': [5, 9]}
>>> [(s.name, h) for s, h, _ in conditions_of([SCENARIOS["relocate"]], [None])]
[('relocate', 'monitor only'), ('relocate', '+ expert replan'), ('normal', 'monitor only'), ('normal', '+ expert replan')]
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

MONITOR = "monitor only"
ROLLBACK = "+ state rollback"
EXPERT_REPLAN = "+ expert replan"
REPLAN_END = "+ replan (ends the episode)"
HANDLERS = (MONITOR, ROLLBACK, EXPERT_REPLAN, REPLAN_END)  # the order of the tables' columns


@dataclass(frozen=True)
class Scenario:
    """One row of the benchmark: ``anomaly`` (a registered name; "" for none) under ``handlers``."""

    name: str
    anomaly: str
    handlers: tuple[str, ...]
    what: str  # one sentence for the report


SCENARIOS: dict[str, Scenario] = {
    s.name: s
    for s in (
        Scenario(
            "knock",
            "slippage",
            (MONITOR, ROLLBACK, REPLAN_END),
            "a transient Slippage: the finger friction is zero for --duration steps right after the lift",
        ),
        Scenario(
            "push",
            "push",
            (MONITOR, ROLLBACK),
            "Push (defaults): a growing force knocks the lifted object out of the grip onto the table",
        ),
        Scenario(
            "freeze",
            "freeze",
            (MONITOR, ROLLBACK),
            "Freeze (defaults): the controller holds the arm still for 20-60 steps after the lift",
        ),
        Scenario(
            "relocate",
            "relocate",
            (MONITOR, EXPERT_REPLAN),
            "Relocate (defaults): just before the grasp the object moves 10-18 cm on its support",
        ),
        Scenario(
            "fixture_change",
            "fixture_change",
            (MONITOR, EXPERT_REPLAN),
            "FixtureChange (defaults): while the object is carried the knob turns off / the drawer "
            "or door shuts, and a spring holds it there",
        ),
    )
}
NORMAL = Scenario("normal", "", (), "no anomaly: false alarms must not cost success")


def parse_scenarios(specs: list[str], default_tasks: list[int]) -> dict[str, list[int]]:
    """``name`` (on ``default_tasks``) or ``name:tasks`` (indices/names, comma-separated) -> tasks."""
    from rcnf_gym.data.collect import parse_tasks

    out: dict[str, list[int]] = {}
    for spec in specs:
        name, _, tasks = spec.partition(":")
        if name not in SCENARIOS:
            raise ValueError(f"--scenario {spec!r}; expected one of {sorted(SCENARIOS)}, optionally ':tasks'")
        out[name] = parse_tasks(tasks) if tasks else list(default_tasks)
    return out


def applies(scenario: Scenario, task: int) -> bool:
    """Whether the scenario's anomaly can happen on the task (its family's ``applies_to``)."""
    from rcnf_gym.data.benchmark import anomaly_applies

    return not scenario.anomaly or anomaly_applies(scenario.anomaly, task)


def build_anomaly(scenario: Scenario, knock: dict[str, Any]):
    """The anomaly instance: the knock's Slippage with ``knock`` kwargs, the others with defaults."""
    from rcnf_gym.anomalies import make_anomaly

    return make_anomaly(scenario.anomaly, **(knock if scenario.name == "knock" else {}))


class ExpertReplanner:
    """A :class:`~rcnf_gym.wrappers.ReplanWrapper` callback that keeps the episode going and asks
    for the expert to be re-planned: once per alarm (a run of alarmed steps), no sooner than
    ``cooldown`` steps after the last re-plan (an alarm that starts sooner is served once the
    cooldown is over, if it lasts), ``max_replans`` times an episode at most.

    The benchmark's loop calls :meth:`take` after every step and ``expert.restart(obs, info)``
    when it is True; :meth:`reset` at every episode.

    >>> r = ExpertReplanner(cooldown=5, max_replans=2)
    >>> [(t, r({"step": t}), r.take()) for t in (3, 4, 6)]  # one alarm from step 3 to 4, one at 6
    [(3, 'continue', True), (4, 'continue', False), (6, 'continue', False)]
    >>> r({"step": 8}), r.take(), r({"step": 9}), r.take(), r.replans
    ('continue', True, 'continue', False, 2)
    """

    def __init__(self, cooldown: int = 30, max_replans: int = 3) -> None:
        if cooldown < 0 or max_replans < 0:
            raise ValueError(f"cooldown={cooldown}, max_replans={max_replans}; expected ints >= 0")
        self.cooldown, self.max_replans = int(cooldown), int(max_replans)
        self.reset()

    def reset(self) -> None:
        self.replans, self.last_replan, self.last_alarm = 0, None, None
        self.served, self.pending = False, False

    def __call__(self, context: dict[str, Any]) -> str:
        step = int(context["step"])
        if self.last_alarm is None or step != self.last_alarm + 1:
            self.served = False  # a new alarm
        self.last_alarm = step
        cooled = self.last_replan is None or step - self.last_replan >= self.cooldown
        if not self.served and cooled and self.replans < self.max_replans:
            self.served, self.pending = True, True
            self.replans, self.last_replan = self.replans + 1, step
        return "continue"

    def take(self) -> bool:
        """Whether a re-plan was asked for since the last call (and clear the request)."""
        pending, self.pending = self.pending, False
        return pending


def conditions_of(scenarios: list[Scenario], thresholds: list) -> list[tuple[Scenario, str, Any]]:
    """(scenario, handler, threshold setting) to roll on a task: each scenario's handlers, and the
    normal episodes under all of them; monitor only once (its outcome does not depend on the threshold)."""
    used = {h for s in scenarios for h in s.handlers}
    normal = Scenario(NORMAL.name, "", tuple(h for h in HANDLERS if h in used), NORMAL.what)
    out = []
    for scenario in [*scenarios, normal]:
        out += [(scenario, MONITOR, None)] if MONITOR in scenario.handlers else []
        out += [(scenario, h, th) for th in thresholds for h in scenario.handlers if h != MONITOR]
    return out


def wrap(base, detector, scenario: Scenario, handler: str, threshold, args) -> tuple[Any, Any]:
    """The env stack of one condition and its replanner (None unless the handler is the expert replan)."""
    from rcnf_gym.wrappers import AnomalyInjectionWrapper, RCNFMonitorWrapper
    from rcnf_gym.wrappers.recovery import ReplanWrapper, StateRollbackWrapper

    env, replanner = base, None
    if scenario.anomaly:
        knock = {"delay": tuple(args.delay), "duration": args.duration}
        env = AnomalyInjectionWrapper(env, build_anomaly(scenario, knock))
    env = RCNFMonitorWrapper(env, detector, threshold=threshold)
    if handler == ROLLBACK:
        env = StateRollbackWrapper(
            env, target=args.target, cooldown=args.cooldown, max_recoveries=args.max_recoveries
        )
    elif handler == EXPERT_REPLAN:
        replanner = ExpertReplanner(cooldown=args.replan_cooldown, max_replans=args.max_replans)
        env = ReplanWrapper(env, replan=replanner)
    elif handler == REPLAN_END:
        env = ReplanWrapper(env)
    return env, replanner


def task_plan(scenario_tasks: dict[str, list[int]]) -> tuple[dict[int, list[Scenario]], list[str]]:
    """task -> the scenarios to run on it, and a note for each (scenario, task) its family refuses."""
    plan: dict[int, list[Scenario]] = {}
    skipped = []
    for name, tasks in scenario_tasks.items():
        for task in tasks:
            if applies(SCENARIOS[name], task):
                plan.setdefault(task, []).append(SCENARIOS[name])
            else:
                skipped.append(f"{name} on task {task} (the {SCENARIOS[name].anomaly} family does not apply)")
    return plan, skipped
