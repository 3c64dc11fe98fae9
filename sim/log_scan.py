"""A non-seeking scan of an MCAP file that survives truncation (``kill -9`` mid-write).

An intact MCAP file ends with a summary section, a footer and the magic bytes; a file whose
writer was killed ends anywhere, possibly inside a record. The indexed (seeking) reader
starts from the footer and so rejects such a file. This scan walks the records from the
start instead: it frames them by their length prefix, stops before the first record that is
incomplete (or whose length is the ``0xFFFF...`` placeholder of a chunk being streamed),
and parses the complete ones with the ``mcap`` package's sequential
:class:`~mcap.stream_reader.StreamReader`, validating chunk CRCs.
"""

from __future__ import annotations

import io
import struct
from dataclasses import dataclass
from pathlib import Path

import zstandard
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, Message, Metadata, Schema
from mcap.stream_reader import CRCValidationError, StreamReader

from mcwalk.errors import LogError

MAGIC = b"\x89MCAP0\r\n"
_RECORD_HEADER = 9  # opcode (1 byte) + length (8 bytes)


@dataclass(frozen=True)
class RecordScan:
    """The records recovered from an MCAP file, in file order.

    Attributes:
        path: The file scanned.
        schemas: Schema id -> schema record.
        channels: Channel id -> channel record.
        messages: Every complete message record.
        attachments: Every complete attachment record.
        metadata: Every complete metadata record.
        truncated: Whether the file lacks its footer (the writer did not close it).
        bytes_read: Bytes of the file up to the end of the last complete record.
        file_size: Size of the file, in bytes.
    """

    path: Path
    schemas: dict[int, Schema]
    channels: dict[int, Channel]
    messages: list[Message]
    attachments: list[Attachment]
    metadata: list[Metadata]
    truncated: bool
    bytes_read: int
    file_size: int


def complete_prefix(data: bytes) -> tuple[int, bool]:
    """Length of the prefix of ``data`` made of whole records, and whether it is a full file.

    Args:
        data: The file's bytes, starting with the MCAP magic.

    Returns:
        ``(end, complete)``: ``data[:end]`` holds the magic and only whole records;
        ``complete`` is true when they end with a footer followed by the closing magic.
    """
    offset = len(MAGIC)
    while offset + _RECORD_HEADER <= len(data):
        opcode = data[offset]
        (length,) = struct.unpack_from("<Q", data, offset + 1)
        end = offset + _RECORD_HEADER + length
        if opcode == 0 or end > len(data):  # opcode 0 is reserved: zero-filled tail
            break
        if opcode == Opcode.FOOTER:
            if data[end:end + len(MAGIC)] == MAGIC:
                return end + len(MAGIC), True
            break
        offset = end
    return offset, False


def scan_records(path: str | Path) -> RecordScan:
    """Read every complete record of an MCAP file, intact or truncated.

    Args:
        path: The ``.mcap`` file.

    Returns:
        The recovered records.

    Raises:
        LogError: The file does not exist, is empty, or is not MCAP.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise LogError(f"{path}: cannot read log: {exc.strerror or exc}") from exc
    if not data:
        raise LogError(f"{path}: empty file, not an MCAP log")
    if not data.startswith(MAGIC):
        if MAGIC.startswith(data):
            raise LogError(f"{path}: truncated before the end of the MCAP magic bytes")
        raise LogError(f"{path}: not an MCAP file (it does not start with the MCAP magic)")
    end, complete = complete_prefix(data)
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    messages: list[Message] = []
    attachments: list[Attachment] = []
    metadata: list[Metadata] = []
    reader = StreamReader(io.BytesIO(data[:end]), validate_crcs=True)
    clean = True
    try:
        for record in reader.records:
            if isinstance(record, Message):
                messages.append(record)
            elif isinstance(record, Channel):
                channels.setdefault(record.id, record)
            elif isinstance(record, Schema):
                schemas.setdefault(record.id, record)
            elif isinstance(record, Attachment):
                attachments.append(record)
            elif isinstance(record, Metadata):
                metadata.append(record)
    except (McapError, CRCValidationError, zstandard.ZstdError, struct.error, ValueError):
        # The end of a truncated file (EndOfFile after the last whole record), or a record
        # whose bytes are damaged: keep what came before it.
        clean = False
    return RecordScan(
        path=path, schemas=schemas, channels=channels, messages=messages,
        attachments=attachments, metadata=metadata, truncated=not (complete and clean),
        bytes_read=end, file_size=len(data))
