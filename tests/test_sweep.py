"""``mcwalk sweep`` (issue 7): bisection, the incremental table, processes and Ray."""

from __future__ import annotations

import importlib.util
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import pytest
from test_disturbances import stand_scenario

from mcwalk.sim.disturbances import Disturbances, parse_push
from mcwalk.sim.sweep import (
    Bisection,
    ProcessRunner,
    RayRunner,
    SweepTask,
    Table,
    bisect_thresholds,
    read_table,
    run_tasks,
)


def test_bisection_brackets_a_threshold_within_the_tolerance() -> None:
    true_threshold = 13.3
    b = Bisection(first_ns=10.0, ceiling_ns=30.0, tolerance_ns=0.5)
    while (j := b.next_probe()) is not None:
        b.record(j, fell=j > true_threshold)
    assert b.survived_ns <= true_threshold < b.fell_ns  # type: ignore[operator]
    assert b.fell_ns - b.survived_ns <= 0.5  # type: ignore[operator]
    assert b.probes[:2] == [(10.0, False), (30.0, True)]
    strong = Bisection(first_ns=10.0, ceiling_ns=30.0, tolerance_ns=0.5)
    while (j := strong.next_probe()) is not None:
        strong.record(j, fell=False)
    assert (strong.fell_ns, strong.threshold_ns, len(strong.probes)) == (None, 30.0, 2)


class _FakeRunner:
    """Yields a made-up row per task; raises KeyboardInterrupt after ``stop_after`` rows."""

    def __init__(self, threshold: float = 12.0, stop_after: int | None = None) -> None:
        self.threshold = threshold
        self.stop_after = stop_after
        self.calls = 0

    def run(self, tasks: Sequence[SweepTask]) -> Iterator[tuple[SweepTask, dict[str, Any]]]:
        for task in tasks:
            if self.stop_after is not None and self.calls >= self.stop_after:
                raise KeyboardInterrupt
            self.calls += 1
            impulse = sum(p.impulse_ns for p in task.disturbance.pushes)
            yield task, {"scenario": task.scenario, "planner": task.planner,
                         "seed": task.seed, "fell": impulse > self.threshold,
                         **dict(task.tags)}

    def close(self) -> None:
        pass


def _task(seed: int, impulse: float = 0.0) -> SweepTask:
    pushes = (parse_push(f"t=0.1,impulse={impulse:g},dir=lateral"),) if impulse else ()
    return SweepTask("walk", "aqp", seed, Disturbances(pushes=pushes),
                     tags=(("impulse_ns", f"{impulse:g}"),))


def test_an_interrupted_sweep_leaves_the_finished_rows(tmp_path: Path) -> None:
    table = Table(tmp_path / "runs.csv")
    with pytest.raises(KeyboardInterrupt):
        run_tasks([_task(s) for s in range(5)], _FakeRunner(stop_after=2), table)
    # Read while the table is still open: every finished row is already on disk.
    rows = read_table(tmp_path / "runs.csv")
    assert [r["seed"] for r in rows] == ["0", "1"]
    table.close()
    again = Table(tmp_path / "runs.csv")  # appending keeps one header
    again.append({"scenario": "walk", "seed": 9})
    again.close()
    assert [r["seed"] for r in read_table(tmp_path / "runs.csv")] == ["0", "1", "9"]


def test_bisect_thresholds_runs_every_cell_and_records_each_probe(tmp_path: Path) -> None:
    cells = {d: (Bisection(5.0, 20.0, 1.0), lambda j, d=d: _task(d, j)) for d in (0, 1)}
    table = Table(tmp_path / "runs.csv")
    bisect_thresholds(cells, _FakeRunner(threshold=12.0), table)  # type: ignore[arg-type]
    table.close()
    for b, _ in cells.values():
        assert b.survived_ns <= 12.0 < b.fell_ns  # type: ignore[operator]
    assert len(read_table(tmp_path / "runs.csv")) == sum(len(b.probes) for b, _ in
                                                         cells.values())


@pytest.fixture(scope="module")
def stand(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return stand_scenario(tmp_path_factory.mktemp("stand"))


def _tiny_grid(stand: Path) -> list[SweepTask]:
    push = parse_push("t=0.1,impulse=4,dir=forward")
    return [SweepTask(str(stand), "aqp", 0, Disturbances(), settle_time=0.2,
                      tags=(("condition", "base"),)),
            SweepTask(str(stand), "aqp", 1, Disturbances(pushes=(push,)), settle_time=0.2,
                      tags=(("condition", "push"),))]


def _check_tiny_grid(rows: list[dict[str, str]]) -> None:
    assert sorted(r["condition"] for r in rows) == ["base", "push"]
    for r in rows:
        assert r["error"] == "" and r["fell"] == "False"
        assert float(r["sim_time_s"]) > 0.7


@pytest.mark.parametrize("make_runner", [
    pytest.param(ProcessRunner, id="local-processes"),
    pytest.param(RayRunner, id="ray-local", marks=pytest.mark.skipif(
        importlib.util.find_spec("ray") is None,
        reason="Ray is not installed (pip install 'mcwalk[ray]')")),
])
def test_a_tiny_grid_on_each_runner(make_runner: Any, stand: Path, tmp_path: Path) -> None:
    runner = make_runner(workers=2)
    table = Table(tmp_path / "runs.csv")
    try:
        run_tasks(_tiny_grid(stand), runner, table)
    finally:
        runner.close()
        table.close()
    _check_tiny_grid(read_table(tmp_path / "runs.csv"))


def test_grid_table_counts_survivals_per_phase_and_impulse() -> None:
    from mcwalk.sim.sweep_report import grid_table

    def row(moment: str, impulse: str, fell: bool, error: str = "") -> dict[str, str]:
        return {"planner": "aqp", "direction": "forward", "phase": "ds2", "moment": moment,
                "impulse_ns": impulse, "fell": str(fell), "error": error}

    rows = [row("ds2@25%", "5", False), row("ds2@50%", "5", True), row("ds2@75%", "5", False),
            row("ds2@25%", "10", True), row("ds2@50%", "10", False, error="InputError"),
            row("ds2@75%", "10", True)]
    table = grid_table(rows).splitlines()
    assert table[0] == "| planner | direction | phase | 5 N s | 10 N s |"
    assert table[2] == "| aqp | forward | ds2 | 2/3 | 0/3 |"


# ------------------------------------------------------------------ neighbouring settings


def test_meets_targets_checks_each_target() -> None:
    from mcwalk.sim.sweep import meets_targets

    good = {"fell": False, "max_torso_yaw_deg": 9.9, "final_com_error_m": 0.049,
            "final_foot_error_m": 0.019}
    assert meets_targets(good)
    for key, bad in (("fell", True), ("max_torso_yaw_deg", 10.1),
                     ("final_com_error_m", 0.051), ("final_foot_error_m", 0.021)):
        assert not meets_targets({**good, key: bad}), key
    # With a hand: its measured force must be positive over its whole planned interval.
    def hand(fraction: float) -> dict[str, Any]:
        return {"hand_force": {"right_hand": {"fraction_in_contact": fraction}}}

    assert meets_targets({**good, **hand(1.0)})
    assert not meets_targets({**good, **hand(0.99)})


def test_a_table_of_other_columns_is_not_appended_to(tmp_path: Path) -> None:
    from mcwalk.errors import InputError

    old = tmp_path / "runs.csv"
    old.write_text("scenario,planner,fell\nwalk,aqp,False\n")
    with pytest.raises(InputError, match="hand_in_contact"):
        Table(old)
    assert old.read_text() == "scenario,planner,fell\nwalk,aqp,False\n"  # untouched


def test_hand_in_contact_is_the_worst_hand_or_empty_without_hands() -> None:
    from mcwalk.sim.sweep import hand_in_contact

    assert hand_in_contact({"hand_force": {}}) == ""
    assert hand_in_contact({}) == ""
    assert hand_in_contact({"hand_force": {"right_hand": {"fraction_in_contact": 1.0},
                                           "left_hand": {"fraction_in_contact": 0.8}}}) == 0.8


def test_neighbour_settings_scale_the_runs_own_values(stand: Path) -> None:
    from mcwalk.sim.sweep import NEIGHBOURS, neighbour_settings

    runs = neighbour_settings(str(stand), "aqp")
    assert runs[0] == ()  # the run at its own settings first
    assert [dict(r) for r in runs[1:]] == [
        {"k_dcm": 0.9}, {"k_dcm": 1.1}, {"velocity_filter_tau": 0.03},
        {"velocity_filter_tau": 0.08}, {"ik_period": 0.002}]
    assert len(runs) == 1 + len(NEIGHBOURS)
    # With --set, every run keeps the override and the neighbours are taken from it.
    runs = neighbour_settings(str(stand), "aqp", {"k_dcm": 2.0})
    assert dict(runs[0]) == {"k_dcm": 2.0}
    assert dict(runs[1]) == {"k_dcm": 1.8} and dict(runs[3]) == {"k_dcm": 2.0,
                                                                  "velocity_filter_tau": 0.03}


def test_a_task_with_loop_settings_records_them_and_the_targets(stand: Path) -> None:
    from mcwalk.sim.sweep import run_task

    row = run_task(SweepTask(str(stand), "aqp", 0, Disturbances(), settle_time=0.2,
                             loop_settings=(("k_dcm", 0.9), ("ik_period", 0.002))))
    assert row["error"] == "" and row["loop_settings"] == "k_dcm=0.9 ik_period=0.002"
    assert row["fell"] is False and row["targets_met"] is True
    assert row["hand_in_contact"] == ""  # no hand in this scenario
    # An IK period the physics step does not divide is refused (it used to be rounded).
    row = run_task(SweepTask(str(stand), "aqp", 0, Disturbances(), settle_time=0.2,
                             loop_settings=(("ik_period", 0.005),)))
    assert "not a multiple" in row["error"]


def test_sweep_modes_exclude_each_other(capsys: pytest.CaptureFixture[str]) -> None:
    from mcwalk.sim.cli import main

    assert main(["sweep", "--neighbours", "--mismatch-set"]) == 2
    assert "exclude each other" in capsys.readouterr().err
    assert main(["sweep", "--neighbours", "--set", "k_dcmm=1"]) == 2
    assert "unknown closed-loop setting 'k_dcmm'" in capsys.readouterr().err


def test_the_sweep_figures_render_from_thresholds_and_rows(tmp_path: Path) -> None:
    import matplotlib.image

    from mcwalk.sim.sweep_plots import (
        Threshold,
        plot_survival_from_rows,
        plot_survival_from_thresholds,
        plot_thresholds,
    )

    def cell(planner: str, direction: str, moment: str, kind: str,
             fell: float | None) -> Threshold:
        survived = 9.0 if fell is None else fell - 2.0
        return Threshold("walk", planner, direction, moment, kind, 1.0, survived, fell,
                         survived if fell is None else fell - 1.0, 17.5, 10.0, 5)

    cells = [cell("aqp", "forward", "ds2@50%", "ds", 12.0),
             cell("aqp", "forward", "ss2@50%", "ss", None),
             cell("fpp-sca", "lateral", "ds2@50%", "ds", 8.0)]
    rows = [{"direction": "forward", "planner": "aqp", "phase": "ds2", "impulse_ns": j,
             "fell": str(j > 10.0), "error": ""} for j in (5.0, 10.0, 15.0)]
    written = [plot_thresholds(cells, tmp_path / "thresholds.png", "thresholds"),
               plot_survival_from_thresholds(cells, tmp_path / "bisect.png", "bisect"),
               plot_survival_from_rows(rows, tmp_path / "grid.png", "grid")]
    for path in written:
        image = matplotlib.image.imread(path)
        # Two direction panels side by side (one for the rows) at 110 dpi: wider than tall.
        assert image.ndim == 3 and image.shape[1] > image.shape[0] > 100
        assert image[..., :3].std() > 0.01  # not a blank canvas
