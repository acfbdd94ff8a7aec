import pytest

from rcnf_gym.envs.tasks import LIBERO10_TASKS, resolve_task, task_names


def test_ten_tasks_with_distinct_names_and_prompts():
    assert len(LIBERO10_TASKS) == 10
    assert len(set(task_names())) == 10
    assert len({t.prompt for t in LIBERO10_TASKS}) == 10
    assert [t.index for t in LIBERO10_TASKS] == list(range(10))


@pytest.mark.parametrize("spec", LIBERO10_TASKS, ids=lambda t: str(t.index))
def test_every_spelling_resolves_to_the_same_task(spec):
    assert resolve_task(spec.index) is spec
    assert resolve_task(str(spec.index)) is spec
    assert resolve_task(spec.name) is spec
    assert resolve_task(spec.prompt) is spec
    assert resolve_task(spec.prompt.replace(" ", "_")) is spec


@pytest.mark.parametrize("bad", [10, -1, True, "pick up the spoon", "", 3.5])
def test_unknown_task_lists_the_valid_ones(bad):
    with pytest.raises(ValueError) as err:
        resolve_task(bad)
    message = str(err.value)
    assert repr(bad) in message
    assert LIBERO10_TASKS[5].name in message and "0-9" in message


def test_matches_the_installed_libero_benchmark():
    from rcnf_gym.envs.libero_scene import prepare_environment

    prepare_environment()
    from libero.libero import benchmark

    suite = benchmark.get_benchmark("libero_10")()
    for spec in LIBERO10_TASKS:
        task = suite.get_task(spec.index)
        assert (task.name, task.language) == (spec.name, spec.prompt)


def test_book_variants_resolve_by_name_and_prompt_and_share_the_scene():
    from rcnf_gym.envs.tasks import BOOK_VARIANTS

    book = LIBERO10_TASKS[5]
    assert [v.prompt.split()[-5] for v in BOOK_VARIANTS] == ["left", "front", "right"]
    for variant in BOOK_VARIANTS:
        assert resolve_task(variant.name) is variant and resolve_task(variant.prompt) is variant
        assert variant.objects == book.objects and variant.suite == "libero_90"


def test_book_variant_env_uses_its_own_libero_goal():
    from rcnf_gym.envs.libero_env import LiberoEnv

    env = LiberoEnv(task="pick up the book and place it in the left compartment of the caddy")
    try:
        obs, info = env.reset(seed=0)
        assert info["task_index"] == 10 and env.observation_space.contains(obs)
        assert env.libero.env.parsed_problem["goal_state"] == [
            ["in", "black_book_1", "desk_caddy_1_left_contain_region"]
        ]
    finally:
        env.close()
