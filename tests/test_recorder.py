"""The MCAP recorder, the truncation-tolerant reader, repair, and signal handling."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import textwrap
from dataclasses import replace
from pathlib import Path

import foxglove
import numpy as np
import pytest
from mcap.reader import make_reader

from mcwalk.errors import InputError, LogError
from mcwalk.sim import log_topics as topics
from mcwalk.sim.log_reader import TopicData, read_log
from mcwalk.sim.log_repair import repair
from mcwalk.sim.recorder import Recorder
from mcwalk.sim.recorder_bench import (
    CONTROL_DT,
    MINIMAL_MJCF,
    bench_recorder,
    make_tick,
    synthetic_recorder,
    write_synthetic_run,
    write_tick,
)
from mcwalk.sim.replay import com_tracking_errors, summarize
from mcwalk.sim.replay_plots import plot_log
from mcwalk.sim.replay_video import load_model, render_gif, render_video

N_TICKS = 50
MPC_EVERY = 5
PER_TICK = (topics.TF, topics.JOINT_STATES, topics.QPOS, topics.COM_MEASURED,
            topics.COM_REFERENCE, topics.ZMP, topics.CONTACTS, topics.BALANCE, topics.IK)

# A fake loop in a child process: prints the tick index after each flush, then sleeps.
PRODUCER = textwrap.dedent("""
    import sys, time
    from mcwalk.sim.recorder_bench import synthetic_recorder, write_synthetic_run
    from mcwalk.sim.recorder_signals import install_signal_handlers

    def on_flush(k):
        print(k, flush=True)
        time.sleep(0.005)

    with synthetic_recorder(sys.argv[1]) as rec, install_signal_handlers(rec):
        write_synthetic_run(rec, 10**6, on_flush=on_flush)
""")


@pytest.fixture(scope="module")
def log_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("log") / "run.mcap"
    with synthetic_recorder(path) as rec:
        write_synthetic_run(rec, N_TICKS, mpc_every=MPC_EVERY)
    return path


def test_round_trip_with_the_plain_mcap_reader(log_path: Path) -> None:
    with log_path.open("rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        assert summary is not None
        schema_of = {c.topic: summary.schemas[c.schema_id].name
                     for c in summary.channels.values()}
        assert schema_of[topics.TF] == "foxglove.FrameTransforms"
        assert schema_of[topics.SCENE] == "foxglove.SceneUpdate"
        for topic, (name, _) in topics.JSON_SCHEMAS.items():
            assert schema_of[topic] == name
        counts: dict[str, int] = {}
        last_time: dict[str, int] = {}
        for _, channel, message in reader.iter_messages(log_time_order=False):
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            assert message.log_time >= last_time.get(channel.topic, 0), channel.topic
            last_time[channel.topic] = message.log_time
            if channel.message_encoding == "json":
                assert json.loads(message.data)["t"] * 1e9 == pytest.approx(message.log_time)
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        attachments = {a.name: a.data for a in reader.iter_attachments()}
    n_mpc = len(range(0, N_TICKS, MPC_EVERY))
    for topic in PER_TICK:
        assert counts[topic] == N_TICKS, topic
    assert counts[topics.MPC] == counts[topics.COM_PLAN] == n_mpc
    assert counts[topics.SCENE] == N_TICKS + n_mpc  # contacts + one CoM-plan update each
    assert counts[topics.STATUS] == counts[topics.SUMMARY] == 1
    assert last_time[topics.TF] == round((N_TICKS - 1) * CONTROL_DT * 1e9)
    run = metadata[topics.METADATA_NAME]
    assert (run["scenario"], run["planner"], run["seed"]) == ("synthetic", "aqp", "0")
    assert run["version.mcap"] and run["version.foxglove-sdk"] and run["git_revision"]
    assert attachments["model.xml"] == MINIMAL_MJCF
    assert attachments["scenario.toml"].startswith(b"name")


def test_read_log_agrees_with_the_indexed_reader(log_path: Path) -> None:
    log = read_log(log_path)
    with log_path.open("rb") as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None and summary.statistics is not None
    assert not log.truncated
    assert log.recovered_messages == summary.statistics.message_count
    assert log.bytes_read == log.file_size == log_path.stat().st_size
    assert log.run["planner"] == "aqp"
    assert log.attachments["model.xml"] == MINIMAL_MJCF
    com = log.topic(topics.COM_MEASURED).vectors("position")
    assert com.shape == (N_TICKS, 3)
    assert com[-1] == pytest.approx(make_tick(N_TICKS - 1).com)
    assert log.topic(topics.MPC).values("solve_ms")[1] == pytest.approx(3.0 + MPC_EVERY % 7)
    assert len(log.topic("/absent")) == 0


def test_flush_puts_the_messages_on_disk(tmp_path: Path) -> None:
    path = tmp_path / "open.mcap"
    probe = ("import sys; from mcwalk.sim.log_reader import read_log; d = read_log(sys.argv[1]);"
             "print(d.truncated, len(d.topic('/tf')), len(d.topic('/mpc')))")
    with synthetic_recorder(path) as rec:
        for k in range(12):
            write_tick(rec, make_tick(k), mpc_every=MPC_EVERY)  # flushes at k = 0, 5, 10
        # Read by another process while this one still holds the file open.
        out = subprocess.run([sys.executable, "-c", probe, str(path)], capture_output=True,
                             text=True, check=True, timeout=60).stdout.split()
    assert out == ["True", "11", "3"]


def _run_producer(path: Path, flushes: int) -> tuple[subprocess.Popen[str], int]:
    """Start the fake loop and wait until it has flushed ``flushes`` times."""
    proc = subprocess.Popen([sys.executable, "-c", PRODUCER, str(path)],
                            stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    last = -1
    for _ in range(flushes):
        line = proc.stdout.readline()
        if not line:
            proc.kill()
            pytest.fail(f"producer exited early with {proc.wait()}")
        last = int(line)
    return proc, last


def test_sigkill_mid_run_then_read_and_repair(tmp_path: Path) -> None:
    path = tmp_path / "killed.mcap"
    proc, last_flushed_tick = _run_producer(path, flushes=20)
    proc.send_signal(signal.SIGKILL)
    assert proc.wait(timeout=30) == -signal.SIGKILL
    with path.open("rb") as stream, pytest.raises(Exception):  # noqa: B017
        make_reader(stream).get_summary()  # the indexed reader needs the footer

    log = read_log(path)
    assert log.truncated
    mpc_times = log.topic(topics.MPC).times
    assert mpc_times[-1] >= last_flushed_tick * CONTROL_DT - 1e-9
    n_ticks = len(log.topic(topics.TF))
    assert n_ticks >= last_flushed_tick + 1
    assert n_ticks % MPC_EVERY == 1  # every flush ends right after an MPC tick
    for topic in PER_TICK:
        assert len(log.topic(topic)) == n_ticks, topic
    assert log.recovered_messages > 0 and log.bytes_read <= log.file_size

    result = repair(path, tmp_path / "repaired.mcap")
    assert result.input_truncated and result.messages == log.recovered_messages
    with result.path_out.open("rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.statistics.message_count == log.recovered_messages
        assert {a.name for a in reader.iter_attachments()} == {"model.xml", "scenario.toml"}
        assert sum(1 for _ in reader.iter_messages(topics=[topics.MPC])) == len(mpc_times)
    repaired = read_log(result.path_out)
    assert not repaired.truncated
    assert repaired.run == log.run


@pytest.mark.parametrize(("sig", "status"), [(signal.SIGTERM, -signal.SIGTERM),
                                              (signal.SIGINT, -signal.SIGINT)])
def test_signal_closes_the_file_properly(tmp_path: Path, sig: int, status: int) -> None:
    path = tmp_path / "stopped.mcap"
    proc, last_flushed_tick = _run_producer(path, flushes=5)
    proc.send_signal(sig)
    assert proc.wait(timeout=30) == status
    log = read_log(path)
    assert not log.truncated
    assert len(log.topic(topics.TF)) >= last_flushed_tick + 1
    with path.open("rb") as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None and summary.statistics is not None
    assert summary.statistics.message_count == log.recovered_messages


def test_unreadable_logs_raise_log_error(tmp_path: Path) -> None:
    text = tmp_path / "notes.mcap"
    text.write_text("hello, not a log\n")
    empty = tmp_path / "empty.mcap"
    empty.touch()
    bare = tmp_path / "bare.mcap"
    context = foxglove.Context()
    writer = foxglove.open_mcap(bare, context=context)
    foxglove.Channel("/x", context=context).log({"a": 1}, log_time=0)
    writer.close()
    cases = {text: "not an MCAP file", empty: "empty file", bare: "model.xml, scenario.toml",
             tmp_path / "missing.mcap": "cannot read"}
    for path, words in cases.items():
        with pytest.raises(LogError, match=words) as info:
            read_log(path)
        assert isinstance(info.value, InputError)  # the CLI's exit code 2
        assert "\n" not in str(info.value)
    assert read_log(bare, require_attachments=False).recovered_messages == 1


def test_recorder_rejects_misuse(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="scenario.toml"):
        Recorder(tmp_path / "a.mcap", {}, {"model.xml": b""})
    rec = synthetic_recorder(tmp_path / "b.mcap")
    with pytest.raises(ValueError, match="lacks iterations"):
        rec.mpc(0.0, {"status": "solved", "solve_ms": 1.0, "objective": 0.0,
                      "max_slack": 0.0, "failures": 0})
    with pytest.raises(ValueError, match="finite"):
        rec.zmp(float("nan"), [0.0, 0.0, 0.0])
    rec.close()
    rec.close()  # idempotent
    with pytest.raises(ValueError, match="closed"):
        rec.zmp(0.0, [0.0, 0.0, 0.0])


def test_non_finite_values_are_written_as_null(tmp_path: Path) -> None:
    path = tmp_path / "nan.mcap"
    with synthetic_recorder(path) as rec:
        rec.mpc(0.0, {"status": "failed", "iterations": 0, "solve_ms": 1.0,
                      "objective": float("nan"), "max_slack": 0.0, "failures": 1})
    message = read_log(path).topic(topics.MPC).messages[0]
    assert message["objective"] is None and message["status"] == "failed"


def test_summary_recomputes_the_run_fields(log_path: Path) -> None:
    summary = summarize(read_log(log_path))
    n_mpc = len(range(0, N_TICKS, MPC_EVERY))
    assert summary["mpc_updates"] == n_mpc and summary["mpc_failures"] == 0
    solve_ms = [3.0 + k % 7 for k in range(0, N_TICKS, MPC_EVERY)]
    assert summary["mpc_solve_ms"]["max"] == pytest.approx(max(solve_ms))
    assert summary["mpc_solve_ms"]["p50"] == pytest.approx(float(np.median(solve_ms)))
    assert summary["sim_time_s"] == pytest.approx((N_TICKS - 1) * CONTROL_DT)
    assert summary["fell"] is False and summary["fall_reason"] is None
    # The synthetic plan is the measured path itself: only interpolation error is left.
    assert 0.0 <= summary["com_tracking_rmse_m"] < 1e-3
    assert summary["max_angular_momentum_rate"] == pytest.approx(
        max(abs(0.1 * np.sin(k * CONTROL_DT)) for k in range(N_TICKS)))
    assert summary["realtime_factor"] == pytest.approx(summary["sim_time_s"] / 1.0)
    assert "com_tracking_rmse_m" not in summary["from_summary"]
    assert summary["peak_torque_ratio"] == 0.5
    json.dumps(summary, allow_nan=False)


def test_tracking_error_against_the_current_plan() -> None:
    measured = TopicData("/com/measured", "", "json", np.array([0, 10**9, 2 * 10**9]),
                         tuple({"position": {"x": x, "y": 0.0, "z": 0.0}}
                               for x in (0.0, 1.0, 5.0)))
    plans = TopicData("/com/plan", "", "json", np.array([0, 2 * 10**9]), (
        {"times": [0.0, 2.0], "positions": [[0, 0, 0], [4, 0, 0]]},
        {"times": [2.0, 3.0], "positions": [[2, 0, 0], [3, 0, 0]]}))
    assert com_tracking_errors(measured, plans) == pytest.approx([0.0, 1.0, 3.0])


def test_needed_force_is_written_for_the_contacts_that_have_one(tmp_path: Path) -> None:
    from mcwalk.sim.replay_plots import _force_series, plot_contact_forces

    path = tmp_path / "needed.mcap"
    names = ["left_foot", "right_hand"]
    with synthetic_recorder(path) as rec:
        for k, hand in enumerate([np.nan, 40.0, 50.0]):
            needed = np.array([[np.nan] * 3, [0.0, hand, 0.0]])
            rec.contacts(0.02 * k, names, np.zeros((2, 3)), np.zeros((2, 3)),
                         needed_forces=needed)
    contacts = read_log(path).topic(topics.CONTACTS)
    entries = [{c["name"]: c for c in m["contacts"]} for m in contacts.messages]
    assert all("needed_force" not in e["left_foot"] for e in entries)
    assert "needed_force" not in entries[0]["right_hand"]  # NaN: no force balances it
    assert entries[2]["right_hand"]["needed_force"]["y"] == 50.0
    series = _force_series(contacts, "needed_force")
    np.testing.assert_array_equal(series["right_hand"], [np.nan, 40.0, 50.0])
    assert np.isnan(series["left_foot"]).all()
    plot = plot_contact_forces(read_log(path), tmp_path / "contact_forces.png")
    assert plot.stat().st_size > 10_000


def test_plots_and_video(log_path: Path, tmp_path: Path) -> None:
    log = read_log(log_path)
    written = plot_log(log, tmp_path / "plots")
    assert [p.name for p in written] == ["com_xy.png", "com_z.png", "contact_forces.png",
                                         "mpc_solve_ms.png", "balance.png"]
    assert all(p.stat().st_size > 10_000 for p in written)
    video = render_video(log, tmp_path / "run.mp4", fps=30, width=160, height=128)
    assert video.frames == len(np.arange(0.0, (N_TICKS - 1) * CONTROL_DT + 1e-9, 1 / 30))
    import imageio.v2 as imageio

    frame = imageio.get_reader(video.path).get_data(0)
    assert frame.shape == (128, 160, 3) and frame.std() > 1.0  # not a blank frame
    gif = render_gif(log, tmp_path / "run.gif", width=80, height=64)
    assert gif.size_bytes < 3_000_000


def test_video_needs_the_model_assets(log_path: Path, tmp_path: Path) -> None:
    log = read_log(log_path)
    mesh_model = MINIMAL_MJCF.replace(b"<worldbody>", b'<asset><mesh file="foot.obj"/></asset>'
                                      b"<worldbody>")
    broken = replace(log, attachments={**log.attachments, "model.xml": mesh_model})
    with pytest.raises(LogError, match="does not load"):
        load_model(broken, tmp_path)
    cube = _obj_cube()
    fixed = replace(broken, attachments={**broken.attachments, "assets/foot.obj": cube})
    assert load_model(fixed, tmp_path / "ok").nmesh == 1
    escaping = replace(log, attachments={**log.attachments, "assets/../x.obj": cube})
    with pytest.raises(LogError, match="outside"):
        load_model(escaping, tmp_path / "bad")


def _obj_cube() -> bytes:
    corners = [(x, y, z) for x in (0, 0.1) for y in (0, 0.1) for z in (0, 0.1)]
    faces = [(1, 2, 4), (1, 4, 3), (5, 7, 8), (5, 8, 6), (1, 5, 6), (1, 6, 2),
             (3, 4, 8), (3, 8, 7), (1, 3, 7), (1, 7, 5), (2, 6, 8), (2, 8, 4)]
    lines = [f"v {x} {y} {z}" for x, y, z in corners] + [f"f {a} {b} {c}" for a, b, c in faces]
    return ("\n".join(lines) + "\n").encode()


def test_bench_recorder_returns_ms_per_tick() -> None:
    ms = bench_recorder(20)
    assert 0.0 < ms < 100.0


def test_json_messages_parse_as_the_standard_librarys_and_drop_non_finite_floats() -> None:
    import json

    import numpy as np

    from mcwalk.sim.log_json import dumps, stdlib_dumps

    rng = np.random.default_rng(0)
    values = [float(rng.normal() * 10.0 ** int(e)) for e in rng.integers(-12, 12, 2000)]
    message = {"t": 1.25, "values": values, "odd": [float("nan"), float("inf"), -1e-300],
               "nested": {"flag": True, "name": "left_foot", "none": None, "count": 3}}
    fast, slow = json.loads(dumps(message)), json.loads(stdlib_dumps(message))
    assert fast == slow and fast["values"] == values  # every float round-trips exactly
    assert fast["odd"][:2] == [None, None]
    assert json.loads(dumps({1: np.float64(0.5)})) == {"1": 0.5}  # the fallback's int keys
