"""Shared fixtures: scenarios and their full-horizon problems."""

from __future__ import annotations

import os

# Before anything imports mujoco: its GL backend is fixed at import (headless rendering).
os.environ.setdefault("MUJOCO_GL", "egl")

import pytest  # noqa: E402

from mcwalk.controller.horizon import Horizon, full_horizon  # noqa: E402
from mcwalk.controller.scenario import Scenario, load_scenario  # noqa: E402


@pytest.fixture(scope="session")
def scenarios() -> dict[str, Scenario]:
    return {n: load_scenario(n) for n in ("walk", "walk-hand", "jump", "stairs-hand")}


@pytest.fixture(scope="session")
def horizons(scenarios: dict[str, Scenario]) -> dict[str, Horizon]:
    return {n: full_horizon(s) for n, s in scenarios.items()}
