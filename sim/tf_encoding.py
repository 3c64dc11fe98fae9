"""A vectorized protobuf encoder of ``foxglove.FrameTransforms`` for a fixed set of frames.

Why: building one ``FrameTransform`` object per body and tick through foxglove-sdk's Python
classes costs about 4 us a frame (130 us for Romeo's 32 bodies, 125 times a simulated
second), the largest single cost of recording a run. The frames of a run never change,
only their poses and the time stamp, so the message is a fixed byte layout: a template
is built once (per time-stamp length) and each tick writes the stamp and the 7 doubles of
each frame into it with two NumPy scatters.

Wire format (proto3, ``foxglove/FrameTransforms.proto``): ``FrameTransforms`` is
``repeated FrameTransform transforms = 1``; ``FrameTransform`` is ``timestamp = 1``
(``google.protobuf.Timestamp``: ``seconds = 1``, ``nanos = 2``), ``parent_frame_id = 2``,
``child_frame_id = 3``, ``translation = 4`` (``Vector3``: ``x, y, z = 1, 2, 3``, doubles)
and ``rotation = 5`` (``Quaternion``: ``x, y, z, w = 1..4``, doubles). Every double is
written, zeros included (a proto3 encoder may omit them; decoders read both the same).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

_DOUBLES = 7  # translation x, y, z; rotation x, y, z, w


def _varint(value: int) -> bytes:
    out = bytearray()
    while True:
        byte = value & 0x7F
        value >>= 7
        if value:
            out.append(byte | 0x80)
        else:
            out.append(byte)
            return bytes(out)


def _field(number: int, payload: bytes) -> bytes:
    """A length-delimited field (wire type 2)."""
    return _varint(number << 3 | 2) + _varint(len(payload)) + payload


def timestamp_field(log_time_ns: int) -> bytes:
    """Field 1 of a ``FrameTransform``: the ``Timestamp`` of a time in [ns] (>= 0)."""
    sec, nsec = divmod(int(log_time_ns), 10**9)
    return _field(1, b"\x08" + _varint(sec) + b"\x10" + _varint(nsec))


class FrameTransformsEncoder:
    """Encodes ``foxglove.FrameTransforms`` messages of fixed (parent, child) frame pairs.

    Args:
        parents: Parent frame of each transform.
        children: Child frame of each transform (same length).
    """

    def __init__(self, parents: Sequence[str], children: Sequence[str]) -> None:
        if len(parents) != len(children) or not parents:
            raise ValueError(f"need as many parents as children (>= 1), got {len(parents)} "
                             f"and {len(children)}")
        self.num_frames = len(parents)
        self._names = [_field(2, p.encode()) + _field(3, c.encode())
                       for p, c in zip(parents, children, strict=True)]
        zeros3, zeros4 = b"".join(b"\x00" * 9 for _ in range(3)), b"\x00" * 36
        self._vector = _field(4, zeros3)
        self._quaternion = _field(5, zeros4)
        self._layouts: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    def _layout(self, stamp_length: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Template bytes, stamp byte indices (F, L) and double byte indices (F, 7, 8)."""
        template, stamp_at, double_at = bytearray(), [], []
        for names in self._names:
            body_length = stamp_length + len(names) + len(self._vector) + len(self._quaternion)
            template += b"\x0a" + _varint(body_length)
            stamp_at.append(len(template))
            template += b"\x00" * stamp_length + names
            doubles: list[int] = []
            for header, count in ((self._vector, 3), (self._quaternion, 4)):
                start = len(template) + len(header) - 9 * count  # after tag + length
                template += header
                for i in range(count):
                    position = start + 9 * i
                    template[position] = (i + 1) << 3 | 1  # field i+1, wire type 1 (double)
                    doubles.append(position + 1)
            double_at.append(doubles)
        stamp_idx = np.asarray(stamp_at)[:, None] + np.arange(stamp_length)
        double_idx = np.asarray(double_at)[:, :, None] + np.arange(8)
        return np.frombuffer(bytes(template), dtype=np.uint8), stamp_idx, double_idx

    def encode(self, log_time_ns: int, translations: np.ndarray, rotations_xyzw: np.ndarray
               ) -> bytes:
        """One message: every frame stamped ``log_time_ns``.

        Args:
            log_time_ns: Time stamp, in [ns].
            translations: Child origin in the parent frame, in [m], shape (F, 3).
            rotations_xyzw: Child orientation in the parent frame, unit quaternions in
                ``x, y, z, w`` order, shape (F, 4).
        """
        stamp = timestamp_field(log_time_ns)
        layout = self._layouts.get(len(stamp))
        if layout is None:
            layout = self._layouts[len(stamp)] = self._layout(len(stamp))
        template, stamp_idx, double_idx = layout
        values = np.empty((self.num_frames, _DOUBLES), dtype="<f8")
        values[:, :3] = translations
        values[:, 3:] = rotations_xyzw
        buffer = template.copy()
        buffer[stamp_idx] = np.frombuffer(stamp, dtype=np.uint8)
        buffer[double_idx] = values.view(np.uint8).reshape(self.num_frames, _DOUBLES, 8)
        return buffer.tobytes()
