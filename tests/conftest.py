"""Shared fixtures: scenarios and their full-horizon problems."""

from __future__ import annotations

import pytest

from mcwalk.controller.horizon import Horizon, full_horizon
from mcwalk.controller.scenario import Scenario, load_scenario


@pytest.fixture(scope="session")
def scenarios() -> dict[str, Scenario]:
    return {n: load_scenario(n) for n in ("walk", "walk-hand", "jump", "stairs-hand")}


@pytest.fixture(scope="session")
def horizons(scenarios: dict[str, Scenario]) -> dict[str, Horizon]:
    return {n: full_horizon(s) for n, s in scenarios.items()}
