"""rosbag2-compatible MCAP bags: writing, reading with clear errors, and recovery.

Follows rosbag2_storage_mcap (Jazzy): profile ``ros2``; one ``ros2msg`` schema
per type with its dependencies; channels with ``cdr`` encoding and metadata
``offered_qos_profiles`` (rosbag2's QoS YAML) and ``topic_type_hash``; chunked,
compressed, with statistics and indexes; at close a metadata record
``rosbag2`` whose ``serialized_metadata`` is the bag's metadata.yaml.

Message bytes are what rclpy serialises (CDR). ROS-free apart from the
message definitions that ``msgdefs`` reads from the installed packages.
"""
from __future__ import annotations

import argparse
import errno
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import yaml
from mcap.reader import make_reader
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from .msgdefs import full_definition, type_hash

ROS_DISTRO = "jazzy"
METADATA_VERSION = 9   # rosbag2 metadata version whose QoS policies are names, not numbers
INFINITE = {"sec": 9223372036, "nsec": 854775807}  # RMW_DURATION_INFINITE
COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}


@dataclass(frozen=True)
class Qos:
    """The QoS a topic was offered with, in rosbag2's words."""

    reliability: str = "reliable"      # or best_effort
    durability: str = "volatile"       # or transient_local
    depth: int = 10
    history: str = "keep_last"

    def to_yaml(self):
        """rosbag2's offered_qos_profiles: a YAML list with one profile."""
        return yaml.safe_dump([{
            "history": self.history, "depth": self.depth, "reliability": self.reliability,
            "durability": self.durability, "deadline": INFINITE, "lifespan": INFINITE,
            "liveliness": "automatic", "liveliness_lease_duration": INFINITE,
            "avoid_ros_namespace_conventions": False}], sort_keys=False)

    @classmethod
    def from_yaml(cls, text):
        """The first profile of an offered_qos_profiles string (names or rosbag2's old numbers)."""
        profiles = yaml.safe_load(text) if text else None
        if not profiles:
            return cls()
        p = profiles[0]
        names = {"reliability": {1: "reliable", 2: "best_effort"},
                 "durability": {1: "transient_local", 2: "volatile"},
                 "history": {1: "keep_last", 2: "keep_all"}}

        def name(key, default):
            value = p.get(key, default)
            return names[key].get(value, default) if isinstance(value, int) else str(value)
        return cls(name("reliability", "reliable"), name("durability", "volatile"),
                   int(p.get("depth", 10) or 10), name("history", "keep_last"))


class BagWriter:
    """Write one rosbag2-compatible .mcap file.

    ``write`` never raises on I/O errors: the first failure (disk full, an
    unwritable path) stops recording, is kept in ``error`` and ``write`` returns
    False from then on; what was written before stays readable (``recover``)."""

    def __init__(self, path, compression="zstd", chunk_size=1 << 20):
        self.path = Path(path)
        self.error = None
        self.closed = False
        self._topics = {}      # topic -> [channel_id, type, qos, count]
        self._schemas = {}     # type -> schema_id
        self._start_ns = None
        self._end_ns = 0
        self._count = 0
        self._file = None
        try:
            # chunks (~chunk_size) are larger than the file buffer and go to the OS as they
            # close, so a killed process leaves every finished chunk on disk
            self._file = open(self.path, "wb")
            self._writer = Writer(self._file, chunk_size=chunk_size, compression=COMPRESSION[compression])
            self._writer.start(profile="ros2", library="sph_ros")
        except OSError as exc:
            self._fail(exc)

    def _fail(self, exc):
        reason = "the disk is full" if getattr(exc, "errno", None) == errno.ENOSPC else str(exc)
        self.error = f"recording to {self.path} stopped: {reason}"

    @property
    def message_count(self):
        return self._count

    @property
    def ok(self):
        return self.error is None and not self.closed

    def add_topic(self, topic, type_name, qos=Qos(), definition=None, hash_string=None):
        """Declare a topic of ``type_name`` ('pkg/msg/Type') before writing to it; the schema
        text and type hash default to the installed package's (``msgdefs``)."""
        if not self.ok or topic in self._topics:
            return
        hash_string = hash_string or type_hash(type_name)
        try:
            if type_name not in self._schemas:
                data = definition if definition is not None else full_definition(type_name).encode()
                self._schemas[type_name] = self._writer.register_schema(
                    name=type_name, encoding="ros2msg", data=data)
            channel = self._writer.register_channel(
                topic=topic, message_encoding="cdr", schema_id=self._schemas[type_name],
                metadata={"offered_qos_profiles": qos.to_yaml(), "topic_type_hash": hash_string})
        except OSError as exc:
            self._fail(exc)
            return
        self._topics[topic] = [channel, type_name, qos, 0, hash_string]

    def write(self, topic, data, log_time_ns, publish_time_ns=None):
        """Append serialized ``data`` (CDR bytes) on ``topic``; False once recording stopped."""
        if not self.ok:
            return False
        entry = self._topics[topic]
        try:
            self._writer.add_message(channel_id=entry[0], log_time=log_time_ns, data=data,
                                     publish_time=publish_time_ns if publish_time_ns is not None else log_time_ns,
                                     sequence=entry[3])
        except OSError as exc:
            self._fail(exc)
            return False
        entry[3] += 1
        self._count += 1
        self._start_ns = log_time_ns if self._start_ns is None else min(self._start_ns, log_time_ns)
        self._end_ns = max(self._end_ns, log_time_ns)
        return True

    def metadata(self):
        """The rosbag2 metadata.yaml content of what was written so far."""
        start = self._start_ns or 0
        topics = [{"topic_metadata": {"name": t, "type": e[1], "serialization_format": "cdr",
                                      "offered_qos_profiles": e[2].to_yaml(),
                                      "type_description_hash": e[4]},
                   "message_count": e[3]} for t, e in self._topics.items()]
        duration = max(0, self._end_ns - start)
        return {"rosbag2_bagfile_information": {
            "version": METADATA_VERSION, "storage_identifier": "mcap",
            "duration": {"nanoseconds": duration}, "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": self._count, "topics_with_message_count": topics,
            "compression_format": "", "compression_mode": "",
            "relative_file_paths": [self.path.name],
            "files": [{"path": self.path.name, "starting_time": {"nanoseconds_since_epoch": start},
                       "duration": {"nanoseconds": duration}, "message_count": self._count}],
            "custom_data": {}, "ros_distro": ROS_DISTRO}}

    def close(self):
        """Write the rosbag2 metadata record and the summary; safe to call twice."""
        if self.closed:
            return
        try:
            if self.error is None:
                self._writer.add_metadata("rosbag2", {"serialized_metadata": yaml.safe_dump(self.metadata())})
                self._writer.finish()
        except OSError as exc:
            self._fail(exc)
        finally:
            self.closed = True
            if self._file is not None:
                try:
                    self._file.close()
                except OSError as exc:
                    self._fail(exc)


class BagError(RuntimeError):
    """A bag that cannot be read, with what to do about it."""


@dataclass(frozen=True)
class BagTopic:
    name: str
    type_name: str
    qos: Qos
    message_count: int


class Bag:
    """A bag opened for reading: ``topics`` up front, ``messages()`` streamed in log-time order.

    Any corrupt or truncated file raises BagError pointing to ``recover``."""

    def __init__(self, path):
        self.path = Path(path)
        if not self.path.is_file():
            raise BagError(f"{self.path}: no such file")
        with self._reading() as reader:
            summary = reader.get_summary()
            if summary is None:
                raise BagError(f"{self.path} has no summary (was the recording killed?); "
                               f"salvage it with: recover {self.path} OUT.mcap")
            counts = summary.statistics.channel_message_counts if summary.statistics else {}
            self.topics = {
                c.topic: BagTopic(c.topic, summary.schemas[c.schema_id].name,
                                  Qos.from_yaml(c.metadata.get("offered_qos_profiles", "")),
                                  counts.get(c.id, 0))
                for c in summary.channels.values()}
            self.profile = reader.get_header().profile

    def _reading(self):
        bag = self

        class _Context:
            def __enter__(self):
                self.f = open(bag.path, "rb")
                try:
                    return make_reader(self.f)
                except Exception as exc:
                    self.f.close()
                    raise bag._error(exc) from None

            def __exit__(self, kind, exc, tb):
                self.f.close()
                if exc is not None and not isinstance(exc, (BagError, GeneratorExit)):
                    raise bag._error(exc) from None
        return _Context()

    def _error(self, exc):
        return BagError(f"{self.path} is corrupt or truncated ({type(exc).__name__}: {exc}); "
                        f"salvage what it holds with: recover {self.path} OUT.mcap")

    def messages(self, topics=None):
        """(topic, log_time_ns, CDR bytes) in log-time order, optionally only ``topics``."""
        with self._reading() as reader:
            for _, channel, message in reader.iter_messages(topics=topics, log_time_order=True):
                yield channel.topic, message.log_time, message.data


def recover(source, target):
    """Copy every complete record of a damaged bag (e.g. after SIGKILL) into a valid one.

    Returns (messages recovered, whether the source ended cleanly)."""
    schemas, channels, count, clean = {}, {}, 0, True
    out = BagWriter(target)
    if not out.ok:
        raise BagError(out.error)
    with open(source, "rb") as f:
        try:
            for record in StreamReader(f, emit_chunks=False).records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                    schema = schemas.get(record.schema_id)
                    if schema is not None:
                        out.add_topic(record.topic, schema.name,
                                      Qos.from_yaml(record.metadata.get("offered_qos_profiles", "")),
                                      definition=schema.data, hash_string=record.metadata.get("topic_type_hash"))
                elif isinstance(record, Message) and record.channel_id in channels:
                    out.write(channels[record.channel_id].topic, record.data, record.log_time,
                              record.publish_time)
                    count += 1
        except Exception:  # any damage (struct, zstd, CRC, EOF) ends the salvage; the rest is kept
            clean = False
    out.close()
    if out.error:
        raise BagError(out.error)
    return count, clean


def recover_main(argv=None):
    p = argparse.ArgumentParser(description="Salvage the messages of a damaged or truncated .mcap "
                                            "(e.g. from a killed recording) into a valid bag.")
    p.add_argument("source")
    p.add_argument("target")
    args = p.parse_args(argv)
    t0 = time.perf_counter()
    try:
        count, clean = recover(args.source, args.target)
    except (BagError, OSError) as exc:
        print(f"recover: {exc}", file=sys.stderr)
        return 1
    print(f"recovered {count} messages into {args.target} in {time.perf_counter() - t0:.1f} s"
          + ("" if clean else f"; {args.source} ended in a damaged record, dropped"))
    return 0
