"""The episode reader: an MCAP file written by :mod:`hsim.log.writer` -> typed records.

Decoding uses ``mcap`` with ``mcap_protobuf.decoder.DecoderFactory`` for the
Foxglove (protobuf) topics and ``json`` for hsim's own JSON topics, so any tool
with those two packages can read a log. hsim's own topics come back as the
message dataclasses the writer logged (:mod:`hsim.log.messages`).

- :func:`read_episode` reads a whole file into an :class:`EpisodeLog`
  (optionally only some topics, optionally without decoding the images).
- :func:`iter_records` streams records one by one in log-time order, e.g. one
  topic for training, without holding the file in memory.

A file cut short (hard kill) has no summary and no closing magic bytes; it is
read again with the non-seeking stream reader up to the cut and reported by
:class:`hsim.errors.TruncatedMcap` (a :class:`~hsim.errors.McapReadError`) whose
one-line message says so and how many messages were recovered; the recovered
records ride along on the exception (``exc.recovered``), or are returned with
``allow_truncated=True``.

A damaged file (a flipped bit, a bad length) is refused as a
:class:`~hsim.errors.McapReadError`: every chunk is checked against its CRC as
it is read and a complete file's summary section against the footer's CRC
before a protobuf decoder is built from its schemas; reads never ask for more
bytes than the file holds.

Times are simulation time in seconds (``log_time * 1e-9``).
"""

from __future__ import annotations

import json
import struct
import zlib
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from mcap_protobuf.decoder import DecoderFactory

from hsim.errors import McapReadError, TruncatedMcap
from hsim.log.messages import MESSAGE_OF_TOPIC
from hsim.log.records import (  # noqa: F401 - the records are read from here too
    _RECORD_OF_TOPIC,
    CalibrationRecord,
    DecisionRecord,
    DepthRecord,
    EpisodeLog,
    EpisodeRecord,
    EventRecord,
    ImageRecord,
    JointStatesRecord,
    LabelRecord,
    Pose,
    Record,
    TopicStats,
    TransformsRecord,
    WristRecord,
    decode_image,
)
from hsim.log.writer import WORLD_FRAME
from hsim.schema import from_jsonable

MCAP_MAGIC = b"\x89MCAP0\r\n"


# -- decoding ----------------------------------------------------------------------


def _camera_of(topic: str) -> tuple[str, str] | None:
    parts = topic.split("/")
    if len(parts) == 4 and parts[0] == "" and parts[1] == "camera":
        return parts[2], parts[3]
    return None


def _opt(msg: Any, name: str) -> float:
    return float(getattr(msg, name)) if msg.HasField(name) else float("nan")


class _Decoders:
    """Per-channel record decoders, built once per channel id."""

    def __init__(self, decode_images: bool) -> None:
        self._protobuf = DecoderFactory()
        self._by_channel: dict[int, Callable[[Message], Record | None]] = {}
        self.decode_images = decode_images

    def decode(self, schema: Schema | None, channel: Channel, message: Message) -> Record | None:
        fn = self._by_channel.get(channel.id)
        if fn is None:
            fn = self._by_channel[channel.id] = self._make(schema, channel)
        return fn(message)

    def _make(self, schema: Schema | None, channel: Channel) -> Callable[[Message], Record | None]:
        topic = channel.topic
        if channel.message_encoding == "json":
            cls = MESSAGE_OF_TOPIC.get(topic)
            if cls is None:
                return lambda m: None
            record_type = _RECORD_OF_TOPIC[topic]

            def json_record(m: Message) -> Record:
                try:
                    message = from_jsonable(cls, json.loads(m.data))
                except (ValueError, TypeError, KeyError) as exc:
                    raise McapReadError(f"{topic}: a message does not match {cls.__name__} ({exc})") from None
                return record_type(m.log_time * 1e-9, message)
            return json_record
        if channel.message_encoding != "protobuf" or schema is None:
            return lambda m: None
        pb = self._protobuf.decoder_for(channel.message_encoding, schema)
        if pb is None:
            return lambda m: None
        name = schema.name
        cam = _camera_of(topic)
        if name == "foxglove.CompressedImage" and cam is not None:
            camera, kind = cam
            decode_images = self.decode_images

            def image(m: Message) -> Record:
                msg = pb(m.data)
                data = bytes(msg.data)
                return ImageRecord(m.log_time * 1e-9, camera, kind, msg.format, data,
                                   decode_image(data) if decode_images else None)
            return image
        if name == "foxglove.RawImage" and cam is not None:
            camera = cam[0]

            def depth(m: Message) -> Record:
                msg = pb(m.data)
                if msg.encoding != "32FC1":
                    raise McapReadError(f"{topic}: depth encoding {msg.encoding!r}, expected 32FC1")
                rows = np.frombuffer(msg.data, dtype="<f4").reshape(msg.height, msg.step // 4)
                return DepthRecord(m.log_time * 1e-9, camera, rows[:, : msg.width].astype(np.float32))
            return depth
        if name == "foxglove.CameraCalibration" and cam is not None:
            camera = cam[0]

            def calibration(m: Message) -> Record:
                msg = pb(m.data)
                return CalibrationRecord(m.log_time * 1e-9, camera, np.array(msg.K, dtype=np.float64).reshape(3, 3),
                                         int(msg.width), int(msg.height))
            return calibration
        if name == "foxglove.FrameTransforms":
            def transforms(m: Message) -> Record:
                msg = pb(m.data)
                poses = {}
                for tf in msg.transforms:
                    if tf.parent_frame_id != WORLD_FRAME:
                        continue
                    tr, r = tf.translation, tf.rotation
                    poses[tf.child_frame_id] = Pose(np.array([tr.x, tr.y, tr.z]), np.array([r.w, r.x, r.y, r.z]))
                return TransformsRecord(m.log_time * 1e-9, poses)
            return transforms
        if name == "foxglove.JointStates":
            def joint_states(m: Message) -> Record:
                msg = pb(m.data)
                js = list(msg.joints)
                return JointStatesRecord(
                    m.log_time * 1e-9, [j.name for j in js],
                    np.array([_opt(j, "position") for j in js]), np.array([_opt(j, "velocity") for j in js]),
                    np.array([_opt(j, "effort") for j in js]),
                )
            return joint_states
        return lambda m: None


# -- reading -----------------------------------------------------------------------


class _Bounded:
    """A binary file whose reads never ask for more than the file holds: a damaged length field in a
    record then reads short (a cut, which the MCAP reader reports) instead of allocating gigabytes."""

    def __init__(self, f: Any) -> None:
        self._f = f
        f.seek(0, 2)
        self._size = f.tell()
        f.seek(0)

    def read(self, n: int = -1) -> bytes:
        left = max(0, self._size - self._f.tell())
        return self._f.read(left if n is None or n < 0 else min(n, left))

    def seek(self, offset: int, whence: int = 0) -> int:
        return self._f.seek(offset, whence)

    def tell(self) -> int:
        return self._f.tell()

    def __getattr__(self, name: str) -> Any:
        return getattr(self._f, name)


def _corrupt_errors() -> tuple[type[BaseException], ...]:
    """What the MCAP, zstd, protobuf and JSON decoders raise on damaged bytes."""
    from google.protobuf.message import DecodeError

    errors: list[type[BaseException]] = [McapError, struct.error, DecodeError, ValueError, KeyError, IndexError,
                                         TypeError, AttributeError, EOFError, OverflowError, RecursionError,
                                         MemoryError, OSError]  # OSError: a seek to a damaged offset
    try:
        import zstandard

        errors.append(zstandard.ZstdError)
    except ImportError:
        pass
    return tuple(errors)


def _corrupt(path: Path, exc: BaseException) -> McapReadError:
    detail = " ".join(str(exc).split())[:160]
    return McapReadError(f"{path}: corrupt MCAP file ({type(exc).__name__}: {detail}); it cannot be read")


def _check_file(path: Path) -> int:
    if not path.exists():
        raise McapReadError(f"{path}: no such file")
    if path.is_dir():
        raise McapReadError(f"{path}: is a folder, not an MCAP file")
    size = path.stat().st_size
    with path.open("rb") as f:
        head = f.read(len(MCAP_MAGIC))
    if head != MCAP_MAGIC:
        raise McapReadError(f"{path}: not an MCAP file (bad magic bytes{', empty file' if size == 0 else ''})")
    return size


def _is_complete(path: Path, size: int) -> bool:
    if size < 2 * len(MCAP_MAGIC):
        return False
    with path.open("rb") as f:
        f.seek(size - len(MCAP_MAGIC))
        return f.read() == MCAP_MAGIC


_FOOTER = struct.Struct("<BQQQI")  # opcode, record length, summary_start, summary_offset_start, summary_crc
_FOOTER_OPCODE = 0x02


def _check_summary(path: Path, size: int) -> None:
    """Check a complete file's footer and summary section against the footer's CRC.

    The seeking reader takes the schemas from the summary section, and the protobuf decoders are built
    from those bytes; a damaged schema there can corrupt the protobuf library's memory, so it must be
    refused before any decoder sees it (the chunks are checked against their own CRCs as they are read).
    """
    if size < 2 * len(MCAP_MAGIC) + _FOOTER.size:
        raise McapReadError(f"{path}: corrupt MCAP file (too short for its footer)")
    with path.open("rb") as f:
        f.seek(size - len(MCAP_MAGIC) - _FOOTER.size)
        footer = f.read(_FOOTER.size)
        opcode, length, summary_start, _offsets, crc = _FOOTER.unpack(footer)
        if opcode != _FOOTER_OPCODE or length != _FOOTER.size - 9 or summary_start >= size:
            raise McapReadError(f"{path}: corrupt MCAP file (its footer is damaged)")
        if summary_start == 0 or crc == 0:
            return  # no summary section, or a writer that left its CRC out
        f.seek(summary_start)
        covered = f.read(size - len(MCAP_MAGIC) - 4 - summary_start)
    if zlib.crc32(covered) != crc:
        raise McapReadError(f"{path}: corrupt MCAP file (its summary section fails its CRC); it cannot be read")


def _topic_filter(topics: Iterable[str] | str | None) -> set[str] | None:
    if topics is None:
        return None
    return {topics} if isinstance(topics, str) else set(topics)


def _stream_messages(path: Path, wanted: set[str] | None) -> Iterator[tuple[Schema | None, Channel, Message]]:
    """Messages in file order with the non-seeking reader, stopping at the cut."""
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    with path.open("rb") as f:
        try:
            for rec in StreamReader(_Bounded(f), skip_magic=False, validate_crcs=True).records:
                if isinstance(rec, Schema):
                    schemas[rec.id] = rec
                elif isinstance(rec, Channel):
                    channels[rec.id] = rec
                elif isinstance(rec, Message):
                    ch = channels.get(rec.channel_id)
                    if ch is None or (wanted is not None and ch.topic not in wanted):
                        continue
                    yield schemas.get(ch.schema_id), ch, rec
        except (McapError, EOFError, ValueError, OSError, struct.error):
            return  # the cut (or garbage after it)


def _seeking_messages(path: Path, wanted: set[str] | None) -> Iterator[tuple[Schema | None, Channel, Message]]:
    with path.open("rb") as f:
        try:
            reader = SeekingReader(_Bounded(f), validate_crcs=True)
            yield from reader.iter_messages(topics=None if wanted is None else sorted(wanted), log_time_order=True)
        except McapError as exc:
            raise McapReadError(f"{path}: corrupt MCAP file ({type(exc).__name__}: {exc})") from None


def iter_records(path: str | Path, topics: Iterable[str] | str | None = None, *,
                 decode_images: bool = True) -> Iterator[Record]:
    """Decoded records of a complete file in log-time order, lazily.

    Args:
        path: an episode MCAP file.
        topics: only these topics (e.g. ``"/camera/hsim_perception/image"``); None: all.
        decode_images: decode PNG/JPEG to RGB arrays (else ``ImageRecord.rgb`` is None).
    Raises:
        McapReadError: missing / not MCAP / corrupt; TruncatedMcap: cut short.
    """
    path = Path(path)
    size = _check_file(path)
    if not _is_complete(path, size):
        read_episode(path, topics, decode_images=False)  # raises TruncatedMcap with the count
    _check_summary(path, size)
    decoders = _Decoders(decode_images)
    try:
        for schema, channel, message in _seeking_messages(path, _topic_filter(topics)):
            rec = decoders.decode(schema, channel, message)
            if rec is not None:
                yield rec
    except McapReadError:
        raise
    except _corrupt_errors() as exc:
        raise _corrupt(path, exc) from None


def _collect(path: Path, messages: Iterator[tuple[Schema | None, Channel, Message]],
             decode_images: bool) -> EpisodeLog:
    log = EpisodeLog(path=path)
    decoders = _Decoders(decode_images)
    for schema, channel, message in messages:
        t_s = message.log_time * 1e-9
        stats = log.topics.get(channel.topic)
        if stats is None:
            stats = log.topics[channel.topic] = TopicStats(channel.topic, schema.name if schema else "", 0, t_s, t_s)
        stats.count += 1
        stats.first_t_s = min(stats.first_t_s, t_s)
        stats.last_t_s = max(stats.last_t_s, t_s)
        log.message_count += 1
        rec = decoders.decode(schema, channel, message)
        if rec is not None:
            log.add(rec)
    _attach_camera_poses(log)
    return log


def _attach_camera_poses(log: EpisodeLog) -> None:
    """Give each calibration the ``world -> <camera>`` pose logged with it (same or latest earlier time)."""
    if not log.calibrations:
        return
    out = []
    for cal in log.calibrations:
        pose = None
        for tf in log.transforms:
            if tf.t_s > cal.t_s + 1e-9:
                break
            pose = tf.poses.get(cal.camera, pose)
        T = pose.matrix() if pose is not None else None
        out.append(CalibrationRecord(cal.t_s, cal.camera, cal.K, cal.width, cal.height, T))
    log.calibrations = out


def read_episode(path: str | Path, topics: Iterable[str] | str | None = None, *,
                 decode_images: bool = True, allow_truncated: bool = False) -> EpisodeLog:
    """Read an episode file into typed records.

    Args:
        path: an episode MCAP file.
        topics: only these topics; None reads all.
        decode_images: decode PNG/JPEG into RGB arrays (False is faster; ``ImageRecord.decode()``).
        allow_truncated: return what a cut-short file holds (``EpisodeLog.truncated`` True)
            instead of raising.
    Raises:
        McapReadError: the file is missing, not MCAP, or corrupt.
        TruncatedMcap: the file was cut short; the message gives the recovered count and
            ``exc.recovered`` the recovered :class:`EpisodeLog`.
    """
    path = Path(path)
    size = _check_file(path)
    wanted = _topic_filter(topics)
    try:
        if _is_complete(path, size):
            _check_summary(path, size)
            return _collect(path, _seeking_messages(path, wanted), decode_images)
        log = _collect(path, _stream_messages(path, wanted), decode_images)
    except McapReadError:
        raise
    except _corrupt_errors() as exc:
        raise _corrupt(path, exc) from None
    log.truncated = True
    if allow_truncated:
        return log
    raise TruncatedMcap(truncation_message(log, size), recovered_messages=log.message_count, recovered=log)


def truncation_message(log: EpisodeLog, size_bytes: int | None = None) -> str:
    """One line: the file is truncated, what was recovered, what is missing."""
    size = f" ({size_bytes} bytes)" if size_bytes is not None else ""
    if log.message_count:
        got = (f"recovered {log.message_count} messages on {len(log.topics)} topics, "
               f"sim time {log.start_t_s:.2f}-{log.end_t_s:.2f} s")
    else:
        got = "recovered 0 messages"
    missing = "" if log.outcome is not None else "; no /hsim/episode outcome"
    return (f"{log.path}: truncated MCAP file{size}, cut short before its end (killed writer or partial copy): "
            f"{got}{missing}")
