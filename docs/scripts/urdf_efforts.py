"""Each leg joint's peak actuator force in one closed-loop run, against the URDF's effort.

A diagnostic (README, the closed loop's `stairs-hand`): the run summary's
``peak_torque_ratio`` is measured against the actuator variant's limits, so a run that
saturates the `jump` variant's 3x legs reads 1.0 like one that saturates the URDF's. This
runs ``mcwalk run SCENARIO --planner P``'s loop, keeps the largest ``|actuator_force|`` of
every actuator over the loop's ticks (where the summary's own peaks are taken) and prints
the joints with the largest peak over the URDF's effort limit.

Usage: ``python docs/scripts/urdf_efforts.py [SCENARIO] [PLANNER]`` (default ``stairs-hand
aqp``).
"""

from __future__ import annotations

import sys

import numpy as np

from mcwalk.controller.scenario import load_run_scenario
from mcwalk.models.constants import EFFORT_LIMITS
from mcwalk.sim.loop import ClosedLoop
from mcwalk.sim.loop_options import loop_options_for


def main(name: str = "stairs-hand", planner: str = "aqp", shown: int = 8) -> None:
    """Run ``name`` with ``planner`` and print the ``shown`` largest ratios."""
    scenario = load_run_scenario(name)
    loop = ClosedLoop(scenario, planner, loop_options_for(scenario, planner))
    peak = np.zeros(loop.model.nu)
    accumulate = loop._accumulate

    def tapped() -> None:  # the summary's per-tick metrics, with the peak kept beside
        np.maximum(peak, np.abs(loop.data.actuator_force), out=peak)
        accumulate()

    loop._accumulate = tapped  # type: ignore[method-assign]
    summary = loop.run()
    joints = [loop.model.joint(int(loop.model.actuator_trnid[i, 0])).name
              for i in range(loop.model.nu)]
    ratio = {j: peak[i] / EFFORT_LIMITS[j] for i, j in enumerate(joints) if j in EFFORT_LIMITS}
    top = sorted(ratio.items(), key=lambda kv: -kv[1])[:shown]
    print(f"{name} / {planner}: fell {summary['fell']}, variant {summary['robot_variant']}, "
          f"peak_torque_ratio (of the variant's limits) {summary['peak_torque_ratio']:.2f}")
    print("peak force / URDF effort: " + ", ".join(f"{j} {r:.2f}" for j, r in top))


if __name__ == "__main__":
    main(*sys.argv[1:3])
