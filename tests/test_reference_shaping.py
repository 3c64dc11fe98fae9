"""``reference_lead``: the MPC's straight-line reference taken ahead (off by default)."""

from __future__ import annotations

import numpy as np
import pytest

from mcwalk.controller.aqp import AqpPlanner
from mcwalk.controller.mpc import MpcOptions, RecedingHorizonMpc
from mcwalk.controller.scenario import load_run_scenario, load_scenario
from mcwalk.errors import InputError
from mcwalk.sim.loop import ClosedLoop
from mcwalk.sim.loop_options import loop_options_for


def _mpc(name: str, **options: float) -> RecedingHorizonMpc:
    sc = load_scenario(name)
    return RecedingHorizonMpc(sc, AqpPlanner(), sc.mass or 40.0, MpcOptions(**options))


def test_reference_lead_takes_the_straight_line_ahead_and_keeps_the_height() -> None:
    plain, lead = _mpc("walk"), _mpc("walk", reference_lead=0.5)
    sc = plain.scenario
    x, v = sc.com_initial_position, np.zeros(3)
    for t in (0.0, 1.3, 4.0):  # 4.0: a holding horizon, the line clipped at x(T)
        a, b = plain.horizon_at(t, x, v, None), lead.horizon_at(t, x, v, None)
        ahead = sc.com_reference(a.times + 0.5)
        np.testing.assert_allclose(b.com_reference[:, :2], ahead[:, :2], atol=1e-12)
        np.testing.assert_allclose(b.com_reference[:, 2], a.com_reference[:, 2], atol=1e-12)
        np.testing.assert_allclose(a.com_reference, sc.com_reference(a.times), atol=1e-12)
        assert not np.allclose(a.com_reference[:, 0], b.com_reference[:, 0])
    end = lead.horizon_at(4.0, x, v, None).com_reference
    np.testing.assert_allclose(end[:, :2], np.tile(sc.com_final_position[:2], (len(end), 1)))
    with pytest.raises(InputError, match="reference_lead"):
        MpcOptions(reference_lead=-0.1)


def test_reference_lead_also_leads_the_guide() -> None:
    calls = []

    class _Recording(AqpPlanner):
        def solve(self, horizon, warm_start=None):  # type: ignore[no-untyped-def]
            calls.append(horizon)
            return super().solve(horizon, warm_start)

    sc = load_scenario("walk")
    mpc = RecedingHorizonMpc(sc, _Recording(), sc.mass or 40.0, MpcOptions(reference_lead=0.5))
    mpc.update(0.0, sc.com_initial_position, np.zeros(3))
    guide = calls[0]
    assert guide.num_steps == sc.num_steps
    np.testing.assert_allclose(guide.com_reference[:, :2],
                               sc.com_reference(guide.times + 0.5)[:, :2], atol=1e-12)


def test_the_loop_hands_reference_lead_to_its_mpc_and_keeps_it_off() -> None:
    sc = load_run_scenario("walk-hand")
    default = ClosedLoop(sc, "fpp-sca", loop_options_for(sc, "fpp-sca"))
    assert default.mpc.options.reference_lead == 0.0
    loop = ClosedLoop(sc, "fpp-sca", loop_options_for(sc, "fpp-sca", reference_lead=0.8))
    assert loop.mpc.options.reference_lead == 0.8
