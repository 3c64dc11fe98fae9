"""Reading an mcwalk log back: per-topic time stamps and messages, metadata, attachments.

:func:`read_log` uses the non-seeking scan of :mod:`mcwalk.sim.log_scan`, so a log whose
writer was killed still yields every message written before the last flush, and says that
it was truncated. JSON topics are decoded; ``/tf`` and ``/scene`` (Foxglove protobuf, for
Foxglove's 3D panel only) are kept as raw bytes.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mcwalk.errors import LogError
from mcwalk.sim import log_topics as topics
from mcwalk.sim.log_scan import scan_records


@dataclass(frozen=True)
class TopicData:
    """The messages of one topic, in file order.

    Attributes:
        topic: Topic name.
        schema_name: E.g. ``foxglove.FrameTransforms`` or ``mcwalk.MpcTick``.
        message_encoding: ``json`` or ``protobuf``.
        log_times_ns: MCAP log times, in [ns] (simulation time), shape (n,).
        messages: Decoded JSON objects (``json`` topics) or raw bytes (others).
    """

    topic: str
    schema_name: str
    message_encoding: str
    log_times_ns: np.ndarray
    messages: tuple[Any, ...]

    @property
    def times(self) -> np.ndarray:
        """Log times in [s], shape (n,)."""
        return self.log_times_ns.astype(float) * 1e-9

    def __len__(self) -> int:
        return len(self.messages)

    def values(self, key: str) -> np.ndarray:
        """A scalar field of every message as floats (missing or ``null`` -> NaN), (n,)."""
        out = np.full(len(self.messages), np.nan)
        for i, msg in enumerate(self.messages):
            value = msg.get(key) if isinstance(msg, dict) else None
            if isinstance(value, int | float) and not isinstance(value, bool):
                out[i] = value
        return out

    def vectors(self, key: str) -> np.ndarray:
        """A ``{x, y, z}`` field of every message, shape (n, 3) (missing -> NaN)."""
        out = np.full((len(self.messages), 3), np.nan)
        for i, msg in enumerate(self.messages):
            v = msg.get(key) if isinstance(msg, dict) else None
            if isinstance(v, dict):
                out[i] = [_num(v.get("x")), _num(v.get("y")), _num(v.get("z"))]
        return out


def _num(value: Any) -> float:
    return float(value) if isinstance(value, int | float) else float("nan")


def _empty(topic: str) -> TopicData:
    return TopicData(topic, "", "", np.zeros(0, dtype=np.int64), ())


@dataclass(frozen=True)
class LogData:
    """Everything recovered from one log file.

    Attributes:
        path: The file read.
        topics: Topic name -> its messages.
        metadata: Metadata record name -> its key/value strings (``mcwalk`` holds the
            run's provenance).
        attachments: Attachment name -> bytes (``model.xml``, ``scenario.toml``,
            ``assets/...``).
        truncated: Whether the file was not closed (no footer): its writer was killed.
        recovered_messages: Number of messages read.
        bytes_read: Bytes of the file made of complete records.
        file_size: Size of the file, in bytes.
        run: The ``mcwalk`` metadata record (empty if absent).
    """

    path: Path
    topics: Mapping[str, TopicData]
    metadata: Mapping[str, Mapping[str, str]]
    attachments: Mapping[str, bytes]
    truncated: bool
    recovered_messages: int
    bytes_read: int
    file_size: int
    run: Mapping[str, str] = field(default_factory=dict)

    def topic(self, name: str) -> TopicData:
        """The messages of topic ``name`` (empty if the log has none)."""
        return self.topics.get(name) or _empty(name)

    @property
    def end_time_s(self) -> float:
        """The last log time over all topics, in [s] (0 for a log without messages)."""
        ends = [int(d.log_times_ns.max()) for d in self.topics.values() if len(d)]
        return max(ends, default=0) * 1e-9


def read_log(path: str | Path, *, require_attachments: bool = True) -> LogData:
    """Read an mcwalk MCAP log, intact or truncated.

    Args:
        path: The ``.mcap`` file.
        require_attachments: Fail if ``model.xml`` or ``scenario.toml`` is missing (a log
            must be enough to re-run and to render its run).

    Returns:
        The log's contents.

    Raises:
        LogError: The file does not exist, is empty, is not MCAP, has an undecodable JSON
            message, or lacks the required attachments.
    """
    scan = scan_records(path)
    attachments = {a.name: bytes(a.data) for a in scan.attachments}
    missing = [n for n in topics.REQUIRED_ATTACHMENTS if n not in attachments]
    if require_attachments and missing:
        has = ", ".join(sorted(attachments)) or "none"
        raise LogError(f"{scan.path}: not a complete mcwalk log: attachment(s) "
                       f"{', '.join(missing)} missing (has: {has})")
    by_channel: dict[int, tuple[list[int], list[Any]]] = {}
    for msg in scan.messages:
        times, payloads = by_channel.setdefault(msg.channel_id, ([], []))
        times.append(msg.log_time)
        payloads.append(msg.data)
    topic_data: dict[str, TopicData] = {}
    for channel_id, (times, payloads) in by_channel.items():
        channel = scan.channels.get(channel_id)
        if channel is None:
            continue  # a message before its channel record: not from a valid writer
        schema = scan.schemas.get(channel.schema_id)
        if channel.message_encoding == "json":
            try:
                payloads = [json.loads(p) for p in payloads]
            except ValueError as exc:
                raise LogError(f"{scan.path}: topic {channel.topic}: a message is not valid "
                               f"JSON ({exc})") from exc
        else:
            payloads = [bytes(p) for p in payloads]
        topic_data[channel.topic] = TopicData(
            topic=channel.topic, schema_name=schema.name if schema else "",
            message_encoding=channel.message_encoding,
            log_times_ns=np.asarray(times, dtype=np.int64), messages=tuple(payloads))
    metadata = {m.name: dict(m.metadata) for m in scan.metadata}
    return LogData(
        path=scan.path, topics=topic_data, metadata=metadata, attachments=attachments,
        truncated=scan.truncated, recovered_messages=len(scan.messages),
        bytes_read=scan.bytes_read, file_size=scan.file_size,
        run=metadata.get(topics.METADATA_NAME, {}))
