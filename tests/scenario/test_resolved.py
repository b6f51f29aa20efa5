"""The resolved scenario's file (`scenario.resolved`) reads back to the same scenario: what the
launcher hands the world is what it resolved."""

import dataclasses

import numpy as np
import pytest

from bus_schemas.messages import encode
from scenario.files import load_scenario, shipped_scenarios
from scenario.overrides import Overrides
from scenario.resolved import write_scenario
from scenario.worldmap import world_map


@pytest.mark.parametrize("name", shipped_scenarios())
def test_a_written_scenario_reads_back_the_same(name, tmp_path):
    s = load_scenario(name).with_overrides(
        Overrides(seed=3, samples=17, beta=0.031, kl_budget_bits=1.5, prior="gaussian:sigma=0.3")
    )
    back = load_scenario(write_scenario(s, tmp_path / "scenario.toml"))
    assert encode(world_map(back, "free")) == encode(world_map(s, "free"))
    assert (back.name, back.description) == (s.name, s.description)
    assert (back.episode, back.limits, back.weights) == (s.episode, s.limits, s.weights)
    for a, b in zip(s.agents, back.agents, strict=True):
        assert np.array_equal(a.start, b.start) and np.array_equal(a.goal, b.goal)
        assert dataclasses.replace(a, start=None, goal=None) == dataclasses.replace(
            b, start=None, goal=None
        )


def test_overrides_as_a_value_or_as_keywords_are_the_same():
    s = load_scenario("passage")
    assert s.with_overrides(Overrides(samples=9, order="simultaneous")) == s.with_overrides(
        num_samples=9, order="simultaneous"
    )
