"""Shared fixtures: short walks computed once per test session."""

from __future__ import annotations

import pytest

from hexapod.scenario import scenario_from_dict


def scenario(*overrides: str):
    return scenario_from_dict({}, list(overrides))


@pytest.fixture(scope="session")
def default_walk():
    """The default scenario (default timestep) over three gait cycles."""
    from hexapod.sim import simulate

    return simulate(scenario("simulation.duration_s=3.0"))
