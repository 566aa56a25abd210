"""Write a rosbag2-compatible MCAP bag folder from raw CDR bytes.

The layout is the one `ros2 bag record -s mcap` (Jazzy) writes: `<folder>/<name>_0.mcap`,
`_1.mcap`, ... and `metadata.yaml` (version 9).

Each file: header profile `ros2`; a schema per type (`pkg/msg/Type`, encoding `ros2msg`, the
full definition); a channel per topic (encoding `cdr`, metadata `offered_qos_profiles` as a
YAML string and `topic_type_hash`); a `rosbag2` metadata record at the end of each file.

Crash safety: `flush()` (the recorder calls it every flush period) closes the chunk being
built, hands everything to the OS and rewrites metadata.yaml atomically. A process killed at
any moment therefore leaves every message up to the last flush in complete chunks and a
metadata.yaml no older than that; only the footer and summary are missing, and
`reader.py` reads such a file record by record. No rclpy here.
"""
from __future__ import annotations

import errno
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Callable, Dict, List, Optional, Sequence

import yaml
from mcap.writer import CompressionType, Writer

from nmpcb_bag.qos import RecordedQos, qos_dicts, serialize_offered_qos

# metadata.yaml is rewritten on every flush: libyaml's emitter (same text) takes a fifth of the
# pure-Python one's time, which a recorder beside the control loop should not spend.
_YAML_DUMPER = getattr(yaml, 'CSafeDumper', yaml.SafeDumper)

METADATA_VERSION = 9
COMPRESSIONS = {'none': CompressionType.NONE, 'zstd': CompressionType.ZSTD,
                'lz4': CompressionType.LZ4}
LIBRARY = 'nmpcb recorder (mcap-python)'
# Bytes a message record adds to its payload inside a chunk (opcode, length, header fields).
_MESSAGE_OVERHEAD = 9 + 2 + 4 + 8 + 8


class BagWriteError(OSError):
    """Writing the bag failed (disk full, permissions, ...); the message says which file."""


@dataclass(frozen=True)
class TopicSpec:
    name: str
    type_name: str                      # 'sensor_msgs/msg/LaserScan'
    definition: str                     # full ros2msg text (definitions.message_definition)
    offered_qos: Sequence[RecordedQos] = ()
    type_hash: str = ''                 # 'RIHS01_...'
    definition_encoding: str = 'ros2msg'
    serialization_format: str = 'cdr'


@dataclass(frozen=True)
class WriterOptions:
    compression: str = 'none'           # 'none' | 'zstd' | 'lz4' (per chunk)
    chunk_size: int = 1024 * 1024       # bytes of a chunk before it is closed
    max_bag_size: int = 0               # data bytes per file before a split (its summary
    #                                     repeats the schemas on top); 0 = never
    max_bag_duration_s: float = 0.0     # seconds of messages per file before a split; 0 = never
    fsync: bool = False                 # also fsync on flush (survives power loss, costs I/O)
    ros_distro: str = 'jazzy'

    def __post_init__(self):
        if self.compression not in COMPRESSIONS:
            raise ValueError(f'compression must be one of {sorted(COMPRESSIONS)}, '
                             f'not {self.compression!r}')


@dataclass
class _FileStats:
    path: str
    message_count: int = 0
    start_ns: Optional[int] = None
    end_ns: Optional[int] = None


@dataclass
class _TopicStats:
    spec: TopicSpec
    message_count: int = 0


@dataclass
class _OpenFile:
    stream: IO[bytes]
    mcap: Writer
    channels: Dict[str, int] = field(default_factory=dict)
    pending_bytes: int = 0          # added to the chunk builder since the stream last grew
    last_tell: int = 0


def _span(start: Optional[int], end: Optional[int]) -> tuple:
    if start is None:
        return 0, 0
    return start, end - start


class BagWriter:
    """One bag folder. Not thread-safe: call from one thread (the recorder's executor)."""

    def __init__(self, folder: Path | str, options: WriterOptions = WriterOptions(),
                 opener: Callable[[str, str], IO[bytes]] = open):
        self.folder = Path(folder)
        self.options = options
        self._opener = opener
        if self.folder.exists() and (not self.folder.is_dir() or any(self.folder.iterdir())):
            raise FileExistsError(f'output {self.folder} already exists and is not an empty '
                                  f'folder; choose another name')
        self._guard(lambda: self.folder.mkdir(parents=True, exist_ok=True), self.folder)
        self.name = self.folder.name
        self._topics: Dict[str, _TopicStats] = {}
        self._files: List[_FileStats] = []
        self._file: Optional[_OpenFile] = None
        self._closed = False
        self._open_next_file()
        self.write_metadata()

    # -- public API -------------------------------------------------------------------------
    @property
    def message_count(self) -> int:
        return sum(f.message_count for f in self._files)

    @property
    def current_file(self) -> Path:
        return self.folder / self._files[-1].path

    @property
    def topics(self) -> Dict[str, TopicSpec]:
        return {name: t.spec for name, t in self._topics.items()}

    def add_topic(self, spec: TopicSpec) -> None:
        """Register a topic (schema + channel) before its first message.

        Re-adding the same name is a no-op.
        """
        self._check_open()
        if spec.name in self._topics:
            return
        self._topics[spec.name] = _TopicStats(spec)
        self._register(spec)

    def write(self, topic: str, data: bytes, log_time_ns: int,
              publish_time_ns: Optional[int] = None) -> None:
        self._check_open()
        if topic not in self._topics:
            raise KeyError(f'topic {topic!r} was not added to the bag')
        if self._should_split(log_time_ns):
            self.split()
        f = self._file
        channel = f.channels[topic]
        self._guard(lambda: f.mcap.add_message(channel, log_time=log_time_ns, data=data,
                                               publish_time=publish_time_ns or log_time_ns))
        self._note_growth(len(data) + _MESSAGE_OVERHEAD)
        stats = self._files[-1]
        stats.message_count += 1
        stats.start_ns = log_time_ns if stats.start_ns is None else min(stats.start_ns,
                                                                        log_time_ns)
        stats.end_ns = log_time_ns if stats.end_ns is None else max(stats.end_ns, log_time_ns)
        self._topics[topic].message_count += 1

    def flush(self) -> None:
        """Close the chunk in progress, push it to the OS and update metadata.yaml."""
        self._check_open()
        f = self._file
        self._guard(f.mcap.flush)
        if self.options.fsync:
            self._guard(lambda: os.fsync(f.stream.fileno()))
        self._note_growth(0)
        self.write_metadata(as_json=True)

    def split(self) -> None:
        """Finish the current file and continue in the next `<name>_<n>.mcap`."""
        self._check_open()
        self._finish_file()
        self._open_next_file()
        for stats in self._topics.values():
            self._register(stats.spec)
        self.write_metadata()

    def close(self) -> None:
        """Finish the file (footer, summary) and write the final metadata.yaml.

        Idempotent. After a write error the files are closed as they are (readable up to the
        last flush).
        """
        if self._closed:
            return
        self._closed = True
        try:
            self._finish_file()
        finally:
            self.write_metadata()

    def abandon(self) -> None:
        """Close the open file without writing anything more (after a write error)."""
        if self._closed:
            return
        self._closed = True
        if self._file is not None:
            try:
                self._file.stream.close()
            except OSError:
                pass
            self._file = None

    # -- metadata ---------------------------------------------------------------------------
    def bag_metadata(self) -> dict:
        """Return the `rosbag2_bagfile_information` mapping (rosbag2's key order)."""
        starts = [f.start_ns for f in self._files if f.start_ns is not None]
        ends = [f.end_ns for f in self._files if f.end_ns is not None]
        start, duration = _span(min(starts) if starts else None, max(ends) if ends else None)
        topics = []
        for stats in self._topics.values():
            spec = stats.spec
            topics.append({
                'topic_metadata': {
                    'name': spec.name,
                    'type': spec.type_name,
                    'serialization_format': spec.serialization_format,
                    'offered_qos_profiles': qos_dicts(spec.offered_qos),
                    'type_description_hash': spec.type_hash,
                },
                'message_count': stats.message_count,
            })
        files = []
        for f in self._files:
            f_start, f_duration = _span(f.start_ns, f.end_ns)
            files.append({'path': f.path,
                          'starting_time': {'nanoseconds_since_epoch': f_start},
                          'duration': {'nanoseconds': f_duration},
                          'message_count': f.message_count})
        return {
            'version': METADATA_VERSION,
            'storage_identifier': 'mcap',
            'duration': {'nanoseconds': duration},
            'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': self.message_count,
            'topics_with_message_count': topics,
            # rosbag2's own file/message compression; MCAP chunk compression is not that.
            'compression_format': '',
            'compression_mode': '',
            'relative_file_paths': [f.path for f in self._files],
            'files': files,
            'custom_data': None,
            'ros_distro': self.options.ros_distro,
        }

    def write_metadata(self, as_json: bool = False) -> None:
        """Rewrite metadata.yaml atomically (write a temporary file, then rename).

        A crash then leaves either the previous or the new one, never half of one. `as_json`
        writes it in JSON, which is YAML too (flow style): the recording's periodic rewrite,
        where PyYAML's representer took ~4 ms for 16 topics and JSON takes a fraction of it
        (on one line: json's C encoder writes no indentation).
        The final file is block-style YAML, as rosbag2 writes it.
        """
        information = {'rosbag2_bagfile_information': self.bag_metadata()}
        text = json.dumps(information) + '\n' if as_json else yaml.dump(
            information, Dumper=_YAML_DUMPER, sort_keys=False, default_flow_style=False)
        target = self.folder / 'metadata.yaml'
        temporary = self.folder / '.metadata.yaml.tmp'

        def write():
            with self._opener(str(temporary), 'wb') as out:
                out.write(text.encode('utf-8'))
            os.replace(temporary, target)
        self._guard(write, target)

    # -- internals --------------------------------------------------------------------------
    def _check_open(self) -> None:
        if self._closed:
            raise BagWriteError(errno.EBADF, f'bag {self.folder} is closed')

    def _guard(self, action: Callable[[], object], path: Optional[Path] = None):
        """Run a file operation; an OSError becomes a BagWriteError naming the file."""
        try:
            return action()
        except BagWriteError:
            raise
        except OSError as err:
            where = path if path is not None else self.current_file
            reason = 'disk full' if err.errno == errno.ENOSPC else (err.strerror or str(err))
            raise BagWriteError(err.errno, f'cannot write {where}: {reason}') from err

    def _open_next_file(self) -> None:
        path = f'{self.name}_{len(self._files)}.mcap'
        self._files.append(_FileStats(path))
        stream = self._guard(lambda: self._opener(str(self.folder / path), 'wb'))
        mcap = Writer(stream, chunk_size=self.options.chunk_size,
                      compression=COMPRESSIONS[self.options.compression])
        self._file = _OpenFile(stream, mcap)
        self._guard(lambda: mcap.start(profile='ros2', library=LIBRARY))
        self._file.last_tell = stream.tell()

    def _register(self, spec: TopicSpec) -> None:
        f = self._file

        def register():
            schema = f.mcap.register_schema(name=spec.type_name,
                                            encoding=spec.definition_encoding,
                                            data=spec.definition.encode('utf-8'))
            f.channels[spec.name] = f.mcap.register_channel(
                topic=spec.name, message_encoding=spec.serialization_format, schema_id=schema,
                metadata={'offered_qos_profiles': serialize_offered_qos(spec.offered_qos),
                          'topic_type_hash': spec.type_hash})
        self._guard(register)

    def _note_growth(self, added: int) -> None:
        f = self._file
        tell = f.stream.tell()
        if tell != f.last_tell:
            f.last_tell, f.pending_bytes = tell, 0
        else:
            f.pending_bytes += added

    def _should_split(self, log_time_ns: int) -> bool:
        stats = self._files[-1]
        if stats.message_count == 0:
            return False
        if self.options.max_bag_size > 0:
            f = self._file
            if f.last_tell + f.pending_bytes >= self.options.max_bag_size:
                return True
        if self.options.max_bag_duration_s > 0:
            if log_time_ns - stats.start_ns >= self.options.max_bag_duration_s * 1e9:
                return True
        return False

    def _finish_file(self) -> None:
        f = self._file
        if f is None:
            return
        self._file = None
        stats = self._files[-1]
        try:
            record = yaml.dump(self.bag_metadata(), Dumper=_YAML_DUMPER, sort_keys=False,
                               default_flow_style=False)
            self._guard(lambda: f.mcap.add_metadata('rosbag2', {'serialized_metadata': record}),
                        self.folder / stats.path)
            self._guard(f.mcap.finish, self.folder / stats.path)
        finally:
            try:
                f.stream.close()
            except OSError:
                pass
