"""Repair of a truncated log: a valid, indexed copy of every record that survived.

The copy is written with the ``mcap`` package's :class:`~mcap.writer.Writer` (chunked, zstd,
with message and chunk indexes and statistics), so the indexed (seeking) reader and
Foxglove open it at once. Schemas, channels, messages (with their log and publish times
and sequence numbers), attachments and metadata are copied as they are.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from mcap.writer import Writer

from mcwalk.errors import LogError
from mcwalk.sim.log_scan import scan_records


@dataclass(frozen=True)
class RepairResult:
    """What :func:`repair` copied.

    Attributes:
        path_out: The repaired file.
        input_truncated: Whether the input lacked its footer.
        messages: Messages copied.
        attachments: Attachments copied.
        bytes_recovered: Bytes of the input made of complete records.
        input_size: Size of the input, in bytes.
    """

    path_out: Path
    input_truncated: bool
    messages: int
    attachments: int
    bytes_recovered: int
    input_size: int


def repair(path_in: str | Path, path_out: str | Path) -> RepairResult:
    """Write a valid indexed copy of an MCAP log, intact or truncated.

    Args:
        path_in: The log to repair.
        path_out: Where to write the copy (replaced if it exists; must differ from
            ``path_in``).

    Returns:
        What was copied.

    Raises:
        LogError: ``path_in`` is unreadable, empty or not MCAP, or is ``path_out``.
    """
    path_in, path_out = Path(path_in), Path(path_out)
    if path_out.exists() and path_out.resolve() == path_in.resolve():
        raise LogError(f"{path_out}: the repaired copy must not overwrite its input")
    scan = scan_records(path_in)
    with path_out.open("wb") as stream:
        writer = Writer(stream)
        writer.start(profile="", library="mcwalk log_repair")
        schema_ids = {
            old_id: writer.register_schema(s.name, s.encoding, s.data)
            for old_id, s in scan.schemas.items()
        }
        channel_ids = {
            old_id: writer.register_channel(
                c.topic, c.message_encoding, schema_ids.get(c.schema_id, 0), dict(c.metadata))
            for old_id, c in scan.channels.items()
        }
        for a in scan.attachments:
            writer.add_attachment(a.create_time, a.log_time, a.name, a.media_type, a.data)
        for m in scan.metadata:
            writer.add_metadata(m.name, dict(m.metadata))
        copied = 0
        for msg in scan.messages:
            channel_id = channel_ids.get(msg.channel_id)
            if channel_id is None:
                continue
            writer.add_message(channel_id, msg.log_time, msg.data, msg.publish_time,
                               msg.sequence)
            copied += 1
        writer.finish()
    return RepairResult(path_out=path_out, input_truncated=scan.truncated, messages=copied,
                        attachments=len(scan.attachments), bytes_recovered=scan.bytes_read,
                        input_size=scan.file_size)
