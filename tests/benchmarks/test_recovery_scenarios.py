"""The recovery benchmark's scenario table, expert replanner and report, without a simulator."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))

import recovery  # noqa: E402
from recovery_scenarios import (  # noqa: E402
    EXPERT_REPLAN,
    MONITOR,
    REPLAN_END,
    ROLLBACK,
    SCENARIOS,
    ExpertReplanner,
    build_anomaly,
    conditions_of,
    parse_scenarios,
    task_plan,
)


def test_scenarios_name_their_family_and_handler():
    assert {n: s.anomaly for n, s in SCENARIOS.items()} == {
        "knock": "slippage",
        "push": "push",
        "freeze": "freeze",
        "relocate": "relocate",
        "fixture_change": "fixture_change",
    }
    for name in ("knock", "push", "freeze"):
        assert ROLLBACK in SCENARIOS[name].handlers
    for name in ("relocate", "fixture_change"):
        assert EXPERT_REPLAN in SCENARIOS[name].handlers
    assert all(s.handlers[0] == MONITOR for s in SCENARIOS.values())
    knock = build_anomaly(SCENARIOS["knock"], {"delay": (0, 4), "duration": 10})
    assert (knock.name, knock.delay_window) == ("slippage", (0, 4))
    assert build_anomaly(SCENARIOS["push"], {"delay": (0, 4)}).delay_window == (0, 5)  # its own defaults


def test_parse_scenarios_and_task_plan_skip_what_does_not_apply():
    assert parse_scenarios(["knock"], [5]) == {"knock": [5]}
    assert parse_scenarios(["push:0,5", "fixture_change"], [2, 3]) == {
        "push": [0, 5],
        "fixture_change": [2, 3],
    }
    with pytest.raises(ValueError, match="expected one of"):
        parse_scenarios(["wobble"], [5])
    plan, skipped = task_plan({"relocate": [0, 2], "fixture_change": [0, 2]})
    assert {t: [s.name for s in ss] for t, ss in plan.items()} == {
        0: ["relocate"],
        2: ["relocate", "fixture_change"],
    }
    assert skipped == ["fixture_change on task 0 (the fixture_change family does not apply)"]


def test_normal_episodes_run_under_every_handler_of_the_task():
    conditions = conditions_of([SCENARIOS["push"], SCENARIOS["relocate"]], [None, -1.5])
    normal = [(h, th) for s, h, th in conditions if s.name == "normal"]
    assert normal == [
        (MONITOR, None),
        (ROLLBACK, None),
        (EXPERT_REPLAN, None),
        (ROLLBACK, -1.5),
        (EXPERT_REPLAN, -1.5),
    ]
    knock = [h for s, h, _ in conditions_of([SCENARIOS["knock"]], [None]) if s.name == "knock"]
    assert knock == [MONITOR, ROLLBACK, REPLAN_END]


def test_expert_replanner_restarts_once_per_alarm_with_a_cooldown():
    r = ExpertReplanner(cooldown=10, max_replans=2)
    asked = []
    for step in range(1, 60):
        alarm = 5 <= step <= 6 or 9 <= step <= 30 or 40 <= step <= 45
        if alarm:
            assert r({"step": step}) == "continue"
        if r.take():
            asked.append(step)
    # the first alarm at once; the second, which starts within the cooldown, once it is over (and only
    # once while it lasts); the third finds the two re-plans spent
    assert asked == [5, 15]
    r.reset()
    assert (r.replans, r.take()) == (0, False)
    r({"step": 3})
    assert r.take()


def test_report_per_scenario_task_and_handler():
    def episode(scenario, handler, task, success, length, t_anomaly=-1, scores=(0.0,) * 20, **kw):
        return {
            "scenario": scenario,
            "handler": handler,
            "task": task,
            "threshold_setting": None,
            "init_state_id": 40,
            "seed": 1,
            "success": success,
            "length": length,
            "t_anomaly": t_anomaly,
            "verified": True if t_anomaly >= 0 else None,
            "scores": list(scores),
            "threshold": 1.0,
            "recoveries": 0,
            "timeouts": 0,
            "homing_steps": 0,
            "expert_replans": kw.get("replans", 0),
            "replan_requested": False,
            "seconds": 1.0,
        }

    alarm = [0.0] * 10 + [2.0] * 10
    episodes = [
        episode("relocate", MONITOR, 0, False, 300, 8, alarm),
        episode("relocate", EXPERT_REPLAN, 0, True, 400, 8, alarm, replans=1),
        episode("normal", MONITOR, 0, True, 250),
        episode("normal", EXPERT_REPLAN, 0, True, 250),
    ]
    results = recovery.results_of(episodes, ["relocate"], [None], window=4)
    got = {(r["scenario"], r["handler"]): r for r in results}
    replan = got[("relocate", EXPERT_REPLAN)]
    assert (replan["successes"], replan["detected"], replan["injected"], replan["mean_delay_steps"]) == (
        1,
        1,
        1,
        3,
    )
    assert (replan["mean_extra_steps"], replan["expert_replans_per_episode"]) == (150, 1)
    report = {
        "detector": "a test detector",
        "tasks": [0],
        "tasks_done": [0],
        "calibrated_thresholds": {0: 1.0},
        "scenarios": {"relocate": {"what": "moved", "tasks": [0]}},
        "skipped": [],
        "episodes_per_task": 1,
        "knock": {"delay": [0, 4], "duration": 10},
        "horizon": {0: 520},
        "rollback": {"target": "last_normal", "cooldown": 20, "max_recoveries": 3},
        "replan": {"cooldown": 30, "max_replans": 3},
        "seconds": 60.0,
        "results": results,
    }
    table = recovery.markdown(report)
    assert "| relocate | 0 | calibrated (1.000) | 0/1 (0%) | 1/1 (100%) |" in table
    assert "| normal | 0 | calibrated (1.000) | 1/1 (100%) | 1/1 (100%) |" in table


def test_result_names_of_the_knock_are_unchanged():
    assert recovery.result_stem([5], ["knock"]) == "recovery"
    assert recovery.result_stem([13], ["knock"]) == "recovery_fetch"
    assert recovery.result_stem([9, 3], ["knock"]) == "recovery_tasks_9-3"
    assert recovery.result_stem([0, 2], ["push", "relocate"]) == "recovery_families"
    assert recovery.result_stem([0], ["push"]) == "recovery_push"


def test_a_done_task_is_not_replanned():
    class Expert:
        restarts = 0

        def restart(self, obs, info):
            self.restarts += 1

    expert = Expert()
    assert not recovery.restart(expert, {}, {"is_success": True})
    assert recovery.restart(expert, {}, {"is_success": False}) and expert.restarts == 1
