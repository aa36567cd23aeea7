"""The recipe's fall-back chosen per robot and cost (``fallback="auto"``, the default):
``costmodel.learn.recipe.DEFAULT_FALLBACKS``, else the shrink; a named rule is kept."""

from __future__ import annotations

import pytest
from tests.testkit.synthetic import synthetic_run

import costmodel
from costmodel.learn.recipe import AUTO, DEFAULT_FALLBACKS, DEFAULT_RECIPE, fallback_for
from costmodel.model.network import ARCHITECTURE_ID


def test_auto_is_the_robots_rule_for_the_cost_and_a_named_rule_is_kept():
    assert DEFAULT_RECIPE.fallback == AUTO
    assert fallback_for(AUTO, "scarab2", "velocity") == DEFAULT_FALLBACKS[("scarab2", "velocity")] == "constant"
    assert fallback_for(AUTO, "scarab2", "slope") == fallback_for(AUTO, "my-custom-robot", "velocity") == "shrink"
    assert fallback_for("shrink", "scarab2", "velocity") == "shrink"
    assert fallback_for(None, "scarab2", "slope") is None


@pytest.fixture(scope="module")
def runs():
    return [synthetic_run(seed, size=40, poses=200) for seed in range(5)]


@pytest.mark.parametrize(("cost", "given", "rule"), [("velocity", {}, "constant"), ("slope", {}, "shrink"),
                                                     ("velocity", {"fallback": "shrink"}, "shrink")])
def test_a_training_records_the_rule_it_used(runs, cost, given, rule):
    model = costmodel.train(runs, robot="scarab2", cost=cost, epochs=1, seed=0, architecture_id=ARCHITECTURE_ID,
                            **given)
    assert model.card["training"]["fallback"]["rule"] == rule
