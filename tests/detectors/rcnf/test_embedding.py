"""Task embeddings on the radius-5 hypersphere and the task vocabulary."""

from __future__ import annotations

import numpy as np
import pytest

from rcnf_gym.detectors.rcnf.embedding import TaskVocabulary, sphere_points


def _min_distance(p):
    d = np.linalg.norm(p[:, None] - p[None], axis=-1)
    np.fill_diagonal(d, np.inf)
    return d.min()


def test_up_to_2T_tasks_form_the_cross_polytope():
    p = sphere_points(6, 3)  # the paper's T = 3, six-task example
    np.testing.assert_allclose(np.abs(p).max(axis=1), 5.0, atol=1e-6)
    np.testing.assert_allclose(np.sort(np.abs(p).round(6), axis=None)[-6:], 5.0)
    ten = sphere_points(10, 12)
    np.testing.assert_allclose(np.linalg.norm(ten, axis=1), 5.0)
    assert _min_distance(ten) == pytest.approx(5.0 * np.sqrt(2), rel=1e-6)


def test_many_tasks_are_spread_and_on_the_sphere():
    p = sphere_points(30, 12)
    np.testing.assert_allclose(np.linalg.norm(p, axis=1), 5.0)
    # random points on this sphere come far closer (median min distance of 30 random ones ~ 3.9)
    assert _min_distance(p) > 5.5


def test_deterministic_and_adding_tasks_does_not_move_existing_ones():
    a = sphere_points(13, 4)
    np.testing.assert_array_equal(a, sphere_points(13, 4))
    more = sphere_points(20, 4, existing=a)
    np.testing.assert_array_equal(more[:13], a)
    # the new points are as well spread as when all 20 are placed at once
    assert _min_distance(more) == pytest.approx(_min_distance(sphere_points(20, 4)), rel=1e-6)


def test_vocabulary_lookup_by_key_prompt_and_loose_prompt():
    v = TaskVocabulary.build(
        ["KITCHEN_SCENE3_turn_on_the_stove", "LIVING_ROOM_pick_book"],
        {"LIVING_ROOM_pick_book": "Pick up the book"},
        dim=12,
    )
    assert v.index("LIVING_ROOM_pick_book") == 1
    assert v.index("Pick up the book") == 1
    assert v.index("pick up the   book") == 1
    assert v.resolve("kitchen scene3 turn on the stove") == "KITCHEN_SCENE3_turn_on_the_stove"
    np.testing.assert_array_equal(
        v.embed(["Pick up the book", "LIVING_ROOM_pick_book"]), v.embeddings[[1, 1]]
    )
    with pytest.raises(KeyError, match=r"unknown task 'open the drawer'; this detector knows the tasks \["):
        v.index("open the drawer")


def test_vocabulary_extend_and_roundtrip():
    v = TaskVocabulary.build(["a", "b"], dim=6)
    w = v.extend(["b", "c"], {"c": "the c task"})
    assert w.keys == ["a", "b", "c"] and w.resolve("the c task") == "c"
    np.testing.assert_array_equal(w.embeddings[:2], v.embeddings)
    back = TaskVocabulary.from_dict(w.to_dict())
    assert back.keys == w.keys and back.prompts == w.prompts
    np.testing.assert_array_equal(back.embeddings, w.embeddings)
    with pytest.raises(ValueError, match="unique"):
        TaskVocabulary(["a", "a"], {}, np.zeros((2, 3)), 5.0)
