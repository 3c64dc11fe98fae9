"""The command line: outputs, exit codes and one-line error messages."""

from __future__ import annotations

import json
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
import tomli_w

from mcwalk.controller.scenario import builtin_scenarios


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "mcwalk", *args], capture_output=True,
                          text=True, timeout=300)


def test_scenarios_lists_builtins() -> None:
    out = _run("scenarios")
    assert out.returncode == 0
    assert {"walk", "walk-hand", "jump", "stairs-hand"} <= set(out.stdout.split())


def test_plan_json_and_save(tmp_path: Path) -> None:
    npz = tmp_path / "walk.npz"
    out = _run("plan", "walk", "--planner", "aqp", "--json", "--save", str(npz),
               "--plot", str(tmp_path))
    assert out.returncode == 0, out.stderr
    info = json.loads(out.stdout.strip().splitlines()[-1])
    for key in ("scenario", "planner", "K", "dt", "qp_solves", "iterations", "solve_ms",
                "objective_history", "balance_residual_max", "max_slack", "feasible"):
        assert key in info
    assert info["K"] == 45 and info["feasible"] is True
    assert info["balance_residual_max"] < 0.01 * 36.66 * 9.81
    data = np.load(npz)
    assert data["com"].shape == (46, 3) and data["t"].shape == (46,)
    assert data["contact_points"].shape == (46, 8, 3)
    assert data["contact_active"].dtype == bool
    assert (data["alpha"][~data["contact_active"]] == 0).all()
    assert float(data["mass"]) == pytest.approx(36.66)
    assert sorted(p.name for p in tmp_path.glob("*.png")) == ["walk_aqp_xy.png",
                                                              "walk_aqp_z.png"]


def _bad_scenario(tmp_path: Path, edit) -> Path:  # type: ignore[no-untyped-def]
    data = tomllib.loads(builtin_scenarios()["walk"].read_text())
    edit(data)
    path = tmp_path / "bad.toml"
    path.write_text(tomli_w.dumps(data))
    return path


@pytest.mark.parametrize("field,edit", [
    ("com.a_max", lambda d: d["com"].pop("a_max")),
    ("contacts[0].kind", lambda d: d["contacts"][0].update(kind="blob")),
    ("contacts[1].mu", lambda d: d["contacts"][1].update(mu=0.0)),
    ("timing.duration", lambda d: d["timing"].update(duration=4.55)),
])
def test_bad_scenario_exit_2_one_line(tmp_path: Path, field: str, edit) -> None:  # type: ignore[no-untyped-def]
    out = _run("plan", str(_bad_scenario(tmp_path, edit)), "--planner", "aqp")
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and field in lines[0]
    assert "Traceback" not in out.stderr


def test_unknown_planner_and_scenario_exit_2() -> None:
    out = _run("plan", "walk", "--planner", "ipopt")
    assert out.returncode == 2 and "--planner" in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1
    out = _run("plan", "nowhere", "--planner", "aqp")
    assert out.returncode == 2 and "nowhere" in out.stderr and "walk" in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1


def test_unbalanceable_plan_exits_1(tmp_path: Path) -> None:
    # An a_max far below what the sway needs: AQP returns its best, which is not balanced.
    path = _bad_scenario(tmp_path, lambda d: d["com"].update(a_max=0.2))
    out = _run("plan", str(path), "--planner", "aqp", "--json")
    assert out.returncode == 1
    assert json.loads(out.stdout.strip().splitlines()[-1])["feasible"] is False


def test_run_set_parses_loop_settings() -> None:
    from mcwalk.errors import InputError
    from mcwalk.sim.cli import parse_loop_settings

    got = parse_loop_settings(["k_dcm=0.9", "near_sole_size = [0.22, 0.08]",
                               "foot_yaw_latch_force=none", "warm_start=false"])
    assert got == {"k_dcm": 0.9, "near_sole_size": [0.22, 0.08],
                   "foot_yaw_latch_force": None, "warm_start": False}
    for bad, match in (("k_dcm", "KEY=VALUE"), ("kdcm=1", "unknown closed-loop setting"),
                       ("k_dcm=abc", "TOML")):
        with pytest.raises(InputError, match=match):
            parse_loop_settings([bad])


def test_run_set_unknown_key_exits_2() -> None:
    result = _run("run", "walk", "--planner", "aqp", "--set", "kdcm=1", "--json")
    assert result.returncode == 2
    assert "kdcm" in result.stderr and "Traceback" not in result.stderr


def test_run_text_output_states_the_targets_the_flight_and_the_hands() -> None:
    from mcwalk.sim.cli import _target_lines

    summary = {"fell": False, "final_foot_error_m": 0.014, "max_torso_yaw_deg": 7.5,
               "final_com_error_m": 0.002, "longest_flight_s": 0.0,
               "hand_force": {"right_hand": {"measured_mean_n": 44.8, "planned_mean_n": 64.6,
                                             "fraction_in_contact": 1.0,
                                             "measured_min_n": 6.69,
                                             "needed_mean_n": 51.2}}}
    lines = _target_lines(summary)
    assert lines[0].endswith("met") and "worst foot 1.4 cm" in lines[0]
    assert lines[1] == ("right_hand: 45 N measured against 65 N planned (51 N needed at "
                        "least by the planned CoM), force positive over 100.0 % of its "
                        "interval (at least 6.7 N)")
    # A summary without the needed force (an older log's) leaves it out.
    del summary["hand_force"]["right_hand"]["needed_mean_n"]  # type: ignore[index]
    assert "needed" not in _target_lines(summary)[1]
    missed = _target_lines({**summary, "final_foot_error_m": 0.03, "hand_force": {},
                            "longest_flight_s": 0.324})
    assert missed[0].endswith("missed")
    assert missed[1] == "longest flight (no foot or hand in contact) 0.324 s"
    assert len(missed) == 2


def test_bench_loop_prints_a_table_without_json(monkeypatch: pytest.MonkeyPatch,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    from mcwalk.sim import bench, cli

    def run(name: str, fell: bool, same: bool) -> dict:  # type: ignore[type-arg]
        return {"fell": fell, "sim_time_s": 5.5, "wall_time_s": 2.5,
                "wall_split_s": {"physics": 0.2, "ik": 0.8, "mpc": 1.1, "other": 0.4},
                "mpc_solver_s": 0.7, "realtime_factor": 2.2, "recording_overhead": 0.12,
                "realtime_factor_solver_only": 2.75, "same_trajectory_with_recorder": same}

    result = {"repeats": 1, "runs": {"walk/fpp-sca": run("walk", False, True),
                                     "jump/fpp-sca": run("jump", True, False)}}
    monkeypatch.setattr(bench, "bench_loop", lambda repeats, progress: result)
    assert cli.main(["bench", "loop"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split()[:2] == ["run", "fell"] and set(lines[1]) <= {"-", " "}
    walk = next(line for line in lines if line.startswith("walk/fpp-sca"))
    assert walk.split() == ["walk/fpp-sca", "no", "5.50", "2.50",
                            "0.20/0.80/1.10(0.70)/0.40", "2.20x", "12", "%", "2.75x"]
    assert next(line for line in lines if line.startswith("jump/fpp-sca")).split()[1] == "yes"
    assert "the recorder changed the trajectory of: jump/fpp-sca" in lines
    assert cli.main(["bench", "loop", "--json"]) == 0  # --json keeps every field
    assert json.loads(capsys.readouterr().out)["runs"]["walk/fpp-sca"]["mpc_solver_s"] == 0.7
