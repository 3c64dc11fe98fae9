"""Recorded closed-loop runs: the MCAP round trip, crash safety, determinism, bad logs.

Each closed-loop run of ``walk`` takes a few seconds, so one recorded run (a module
fixture, through the command line) serves the round trip and the determinism check. These
tests check the recording, not the walking: a run that falls is recorded all the same.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader

from mcwalk.errors import LogError
from mcwalk.sim import log_topics as topics
from mcwalk.sim.log_reader import read_log

# MuJoCo is imported inside the tests, not here: its GL backend is fixed at its first
# import, and tests/test_recorder.py renders video (MUJOCO_GL=egl set by replay_video).

IK_RATE_HZ = 250.0  # LoopOptions().ik_period = 4 ms


def _mcwalk(*args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "mcwalk", *args], capture_output=True,
                          text=True, timeout=timeout)


def _last_json(stdout: str) -> dict[str, Any]:
    return json.loads(stdout.strip().splitlines()[-1])  # type: ignore[no-any-return]


@pytest.fixture(scope="module")
def walk_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    path = tmp_path_factory.mktemp("run") / "walk.mcap"
    out = _mcwalk("run", "walk", "--planner", "aqp", "--json", "--out", str(path))
    assert "Traceback" not in out.stderr, out.stderr
    summary = _last_json(out.stdout)
    assert out.returncode == (1 if summary["fell"] else 0), out.stderr
    return path, summary


# ----------------------------------------------------------------------------- protobuf


def _varint(data: bytes, i: int) -> tuple[int, int]:
    value, shift = 0, 0
    while True:
        byte = data[i]
        value |= (byte & 0x7F) << shift
        i, shift = i + 1, shift + 7
        if byte < 0x80:
            return value, i


def _fields(data: bytes) -> list[tuple[int, Any]]:
    """(field number, value) of a protobuf message: ints, doubles or raw bytes."""
    out, i = [], 0
    while i < len(data):
        key, i = _varint(data, i)
        number, wire = key >> 3, key & 7
        if wire == 0:
            value, i = _varint(data, i)
        elif wire == 1:
            value, i = float(np.frombuffer(data[i:i + 8], "<f8")[0]), i + 8
        elif wire == 2:
            length, i = _varint(data, i)
            value, i = data[i:i + length], i + length
        else:
            raise ValueError(f"unexpected wire type {wire}")
        out.append((number, value))
    return out


def _transforms(message: bytes) -> list[dict[str, Any]]:
    """``foxglove.FrameTransforms``: per transform its stamp [ns], parent and child frames."""
    result = []
    for number, raw in _fields(message):
        assert number == 1
        fields = dict(_fields(raw))
        stamp = dict(_fields(fields.get(1, b"")))
        result.append({"stamp_ns": stamp.get(1, 0) * 10**9 + stamp.get(2, 0),
                       "parent": fields[2].decode(), "child": fields[3].decode()})
    return result


# ----------------------------------------------------------------------------- round trip


def test_round_trip_with_the_plain_mcap_reader(walk_run: tuple[Path, dict[str, Any]]) -> None:
    from mcwalk.sim.loop_options import LoopOptions
    from mcwalk.sim.run_provenance import options_from_json
    from mcwalk.sim.run_recording import RecordingRates

    path, summary = walk_run
    assert summary["log"] == str(path) and list(summary)[-1] == "log"
    schemas: dict[str, str] = {}
    times: dict[str, list[int]] = defaultdict(list)
    payloads: dict[str, list[bytes]] = defaultdict(list)
    with path.open("rb") as stream:
        reader = make_reader(stream)  # the indexed reader: the file must be complete
        stats = reader.get_summary()
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            assert schema is not None
            schemas[channel.topic] = schema.name
            times[channel.topic].append(message.log_time)
            payloads[channel.topic].append(message.data)
        attachments = {a.name for a in reader.iter_attachments()}
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    assert stats is not None and stats.statistics is not None
    assert stats.statistics.message_count == sum(len(v) for v in times.values())
    # Foxglove's own schemas where one fits, named JSON schemas elsewhere.
    assert schemas[topics.TF] == "foxglove.FrameTransforms"
    assert schemas[topics.SCENE] == "foxglove.SceneUpdate"
    assert set(schemas) == {topics.TF, topics.SCENE, *topics.JSON_SCHEMAS}
    for topic, (name, _) in topics.JSON_SCHEMAS.items():
        assert schemas[topic] == name
    # What a re-run needs is in the file.
    assert {"model.xml", "scenario.toml"} <= attachments
    assert any(a.startswith("assets/") and a.endswith(".stl") for a in attachments)
    run = metadata["mcwalk"]
    assert (run["scenario"], run["planner"], run["seed"]) == ("walk", "aqp", "0")
    assert options_from_json(run["loop_options"]) == LoopOptions()

    # Counts: one /mpc and /com/plan per MPC update, one /status and /summary, an /ik with
    # every /tf (every other IK tick), and each decimated topic at its rate.
    n_mpc = summary["mpc_updates"]
    assert len(times[topics.MPC]) == len(times[topics.COM_PLAN]) == n_mpc
    assert len(times[topics.STATUS]) == len(times[topics.SUMMARY]) == 1
    end_ns = int(round(summary["sim_time_s"] * 1e9))
    every = RecordingRates().every(IK_RATE_HZ)
    n_ik = int(summary["sim_time_s"] * IK_RATE_HZ + 1e-6) + 1  # IK ticks, t = 0 included
    assert abs(len(times[topics.IK]) - n_ik / every["tf"]) <= 2
    assert len(times[topics.IK]) == len(times[topics.TF])
    for topic, family in ((topics.TF, "tf"), (topics.QPOS, "qpos"),
                          (topics.JOINT_STATES, "qpos"), (topics.COM_MEASURED, "state"),
                          (topics.COM_REFERENCE, "state")):
        assert len(times[topic]) == -(-n_ik // every[family]), topic
    # Time stamps: non-decreasing per topic, within the run, rates as documented.
    for topic, stamps in times.items():
        assert np.all(np.diff(stamps) >= 0), topic
        assert 0 <= stamps[0] and stamps[-1] <= end_ns, topic
    gaps_s = {t: np.diff(np.asarray(times[t])).max() * 1e-9
              for t in (topics.TF, topics.QPOS, topics.CONTACTS)}
    assert gaps_s[topics.TF] <= 1 / 100 + 1e-9
    assert gaps_s[topics.QPOS] <= 1 / 30 + 1e-9
    assert gaps_s[topics.CONTACTS] <= 1 / 50 + 1e-9
    assert times[topics.SUMMARY][0] == end_ns
    mpc_ticks = np.asarray(times[topics.MPC]) * 1e-9
    assert np.allclose(np.diff(mpc_ticks), 0.1)
    # Each JSON message carries its log time as ``t``.
    for topic in topics.JSON_SCHEMAS:
        for stamp, data in zip(times[topic], payloads[topic], strict=True):
            assert int(round(json.loads(data)["t"] * 1e9)) == stamp, topic
    # /tf: world -> base and -> every other body, stamped with the log time.
    for stamp, data in list(zip(times[topics.TF], payloads[topics.TF], strict=True))[::50]:
        frames = _transforms(data)
        assert len(frames) == 32  # the bodies of the Romeo model besides the world
        assert {f["parent"] for f in frames} == {"world"}
        assert "base" in {f["child"] for f in frames}
        assert {f["stamp_ns"] for f in frames} == {stamp}
    # /mpc failures agree with the run's count; /summary is the run's summary.
    mpc = [json.loads(d) for d in payloads[topics.MPC]]
    assert sum(m["status"] != "solved" for m in mpc) == summary["mpc_failures"]
    recorded = json.loads(payloads[topics.SUMMARY][0])
    assert recorded["mpc_updates"] == n_mpc and recorded["fell"] == summary["fell"]
    status = json.loads(payloads[topics.STATUS][0])
    assert status["fell"] == summary["fell"] and status["reason"] == summary["fall_reason"]
    # In double support (0 .. 0.6 s), once settled, the feet carry the weight, as planned
    # and as measured.
    k = int(np.searchsorted(times[topics.CONTACTS], 0.4e9))
    contacts = json.loads(payloads[topics.CONTACTS][k])["contacts"]
    assert [c["name"] for c in contacts] == ["left_foot", "right_foot"]
    weight = sum(c["planned_force"]["z"] for c in contacts)
    assert weight > 300.0 and sum(c["measured_force"]["z"] for c in contacts) > 0.5 * weight


def test_walk_hand_log_has_the_hands_needed_force(tmp_path: Path) -> None:
    path = tmp_path / "walk-hand.mcap"
    out = _mcwalk("run", "walk-hand", "--planner", "aqp", "--json", "--out", str(path))
    summary = _last_json(out.stdout)
    contacts = read_log(path).topic(topics.CONTACTS)
    needed = [float(np.linalg.norm([c["needed_force"][k] for k in "xyz"]))
              for m in contacts.messages for c in m["contacts"]
              if c["name"] == "right_hand" and "needed_force" in c]
    assert all("needed_force" not in c for m in contacts.messages for c in m["contacts"]
               if c["name"] != "right_hand")
    # The hand's planned interval (1.8-2.6 s) at the log's 50 Hz: 39 samples or so.
    assert len(needed) > 30
    # The normal component the summary averages (51 N) is at most the magnitude logged.
    assert summary["hand_force"]["right_hand"]["needed_mean_n"] <= np.mean(needed) + 1e-6


def test_replay_summary_matches_the_run(walk_run: tuple[Path, dict[str, Any]]) -> None:
    path, summary = walk_run
    out = _mcwalk("replay", str(path), "--json")
    assert out.returncode == 0, out.stderr
    replay = _last_json(out.stdout)
    assert replay["truncated"] is False and list(replay)[-1] == "log"
    for key in ("scenario", "planner", "seed", "fell", "fall_reason", "mpc_updates",
                "mpc_failures", "final_com_error_m", "peak_torque_ratio"):
        assert replay[key] == summary[key], key


def test_verify_reports_an_identical_trajectory(walk_run: tuple[Path, dict[str, Any]]) -> None:
    path, _ = walk_run
    out = _mcwalk("replay", str(path), "--verify", "--json")
    assert out.returncode == 0, out.stderr
    check = _last_json(out.stdout)["verify"]
    assert check["identical"] is True and check["model_identical"] is True
    assert check["samples_compared"] == check["samples_logged"] > 100
    assert check["max_abs_difference"] == 0.0
    assert "identical" in out.stderr


# ----------------------------------------------------------------------------- crash safety


def test_killed_run_is_replayed_and_repaired(tmp_path: Path) -> None:
    path = tmp_path / "killed.mcap"
    proc = subprocess.Popen([sys.executable, "-m", "mcwalk", "run", "walk", "--planner",
                             "aqp", "--out", str(path)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)
    try:
        # Attachments and metadata are flushed at open; then one chunk per MPC update. Kill
        # once the file (read as a truncated log, as replay will) holds 2 MPC updates: a
        # threshold on the file's size alone raced with the attachments being written.
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            if path.exists() and path.stat().st_size > 1_000_000:
                try:
                    if len(read_log(path).topic(topics.MPC)) >= 2:
                        break
                except LogError:
                    pass  # not even the attachments yet
            time.sleep(0.05)
        assert proc.poll() is None, "the run ended before it could be killed"
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    with path.open("rb") as stream, pytest.raises(Exception):  # noqa: B017 (any mcap error)
        make_reader(stream).get_summary()  # the indexed reader needs the footer

    fixed = tmp_path / "fixed.mcap"
    out = _mcwalk("replay", str(path), "--json", "--repair", str(fixed))
    assert out.returncode == 0, out.stderr
    info = _last_json(out.stdout)
    assert info["truncated"] is True and info["mpc_updates"] >= 1
    recovered = info["recovered_messages"]
    assert "was truncated" in out.stderr and f"recovered {recovered} messages" in out.stderr
    with fixed.open("rb") as stream:
        reader = make_reader(stream)
        stats = reader.get_summary()
        assert stats is not None and stats.statistics is not None
        assert stats.statistics.message_count == recovered
        assert {"model.xml", "scenario.toml"} <= {a.name for a in reader.iter_attachments()}
    assert _last_json(_mcwalk("replay", str(fixed), "--json").stdout)["truncated"] is False


# ----------------------------------------------------------------------------- bad input


def _mcap_without_attachments(path: Path) -> Path:
    from mcap.writer import Writer

    with path.open("wb") as stream:
        writer = Writer(stream)
        writer.start()
        writer.finish()
    return path


@pytest.mark.parametrize("content", ["text", "empty", "no attachments", "missing"])
def test_bad_log_exit_2_one_line(tmp_path: Path, content: str) -> None:
    path = tmp_path / "bad.mcap"
    if content == "text":
        path.write_text("not a log\n")
    elif content == "empty":
        path.write_bytes(b"")
    elif content == "no attachments":
        _mcap_without_attachments(path)
    out = _mcwalk("replay", str(path), "--json")
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and str(path) in lines[0] and "Traceback" not in out.stderr
    assert out.stdout == ""


def test_verify_needs_run_metadata(tmp_path: Path) -> None:
    from mcwalk.sim.recorder_bench import synthetic_recorder, write_synthetic_run

    path = tmp_path / "synthetic.mcap"
    with synthetic_recorder(path) as rec:
        write_synthetic_run(rec, 20)
    out = _mcwalk("replay", str(path), "--verify")
    assert out.returncode == 2 and "cannot re-run" in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1


def test_loop_options_round_trip() -> None:
    from mcwalk.controller.limb_motion import LimbMotionOptions
    from mcwalk.sim.loop_options import LoopOptions
    from mcwalk.sim.run_provenance import options_from_json, options_to_json

    options = LoopOptions(settle_time=0.25, k_dcm=0.7, forced_mpc_failures=frozenset({3, 1}),
                          limbs=LimbMotionOptions(lift_height=0.08))
    assert options_from_json(options_to_json(options)) == options


def test_tf_encoder_matches_foxglove() -> None:
    from foxglove.messages import FrameTransform, FrameTransforms, Quaternion, Timestamp, Vector3

    from mcwalk.sim.tf_encoding import FrameTransformsEncoder

    rng = np.random.default_rng(0)
    parents, children = ["world"] * 3, ["base", "l_ankle", "torso"]
    encoder = FrameTransformsEncoder(parents, children)
    for stamp in (4_004_000_000, 300 * 10**9 + 5, 12_000_000):
        p, q = rng.normal(size=(3, 3)), rng.normal(size=(3, 4))
        if stamp == 12_000_000:
            p[1, 2] = q[2, 0] = 0.0  # zeros: foxglove omits them, the encoder writes them
        ref = FrameTransforms(transforms=[FrameTransform(
            timestamp=Timestamp(sec=stamp // 10**9, nsec=stamp % 10**9), parent_frame_id=a,
            child_frame_id=b, translation=Vector3(x=x[0], y=x[1], z=x[2]),
            rotation=Quaternion(x=r[0], y=r[1], z=r[2], w=r[3]))
            for a, b, x, r in zip(parents, children, p.tolist(), q.tolist(), strict=True)])
        mine = encoder.encode(stamp, p, q)
        if stamp >= 10**9 and np.all(p != 0) and np.all(q != 0):
            assert mine == ref.encode()
        decoded = [dict(_fields(raw)) for _, raw in _fields(mine)]
        assert _transforms(mine) == _transforms(ref.encode())
        for frame, x, r in zip(decoded, p, q, strict=True):
            assert [v for _, v in _fields(frame[4])] == x.tolist()
            assert [v for _, v in _fields(frame[5])] == r.tolist()
