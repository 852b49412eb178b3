"""Recover the bag of a recorder that did not close it: `formation bag recover BAG`.

A recorder that is killed leaves its MCAP file without a summary and the bag without
metadata.yaml, so that no reader opens it. The file holds every chunk closed before (the writer
closes one at least every second of log time and flushes it: bag/writer), and each chunk
the schemas and channels of the messages in it or an earlier one. Recovery reads the complete
chunks in order, writes their messages to a new bag with the recorder's own writer (the same
topics, types, definitions, QoS and serialization), then moves it in place: the recorder's file
is kept beside it as `<name>.mcap.unfinished` (nothing of a bag is ever deleted), the new file
takes its name, and metadata.yaml comes last. An interrupted recovery can be run again.
"""

from dataclasses import dataclass
import os
from pathlib import Path
import shutil
import struct
from typing import Iterator

from mcap.exceptions import McapError
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from rosbags.interfaces import Connection
from rosbags.rosbag2 import ReaderError
from rosbags.rosbag2.metadata import parse_qos

from formation_ros.bag.definitions import DefinitionError, type_definition
from formation_ros.bag.writer import BagWriter
from formation_ros.core.timing import seconds

METADATA_FILE = 'metadata.yaml'
UNFINISHED_SUFFIX = '.unfinished'  # the recorder's file, kept beside the recovered one
_MAGIC = b'\x89MCAP0\r\n'
_WORK_DIR = '.recovering'  # where the new bag is written, inside the bag directory
# What the end of a killed writer's file provokes in the MCAP stream reader.
_TRUNCATED = (McapError, struct.error, ValueError, UnicodeDecodeError)


class RecoveryError(Exception):
    """The path is not a bag this can recover (the message names it)."""


@dataclass(frozen=True)
class Recovery:
    """What a recovery wrote."""

    bag: Path
    messages: int
    topics: int
    start: int  # [ns] log time of the first message (0 without messages)
    end: int  # [ns] log time of the last one
    kept: Path  # the recorder's file, as it was left

    def describe(self, kept: bool = True) -> str:
        """What was recovered; where the recorder's file is kept, unless `kept` is False."""
        span = f', {seconds(self.end - self.start):.3f} s of log time' if self.messages else ''
        where = f"; the recorder's file is kept as {self.kept.name}" if kept else ''
        return (f'{self.bag}: recovered {self.messages} messages on {self.topics} topics'
                f'{span}{where}')


def needs_recovery(bag: Path) -> bool:
    """Whether `bag` is a bag directory whose writer did not finish it (no metadata.yaml)."""
    return bag.is_dir() and not (bag / METADATA_FILE).exists() and (
        any(bag.glob('*.mcap')) or any(bag.glob(f'*.mcap{UNFINISHED_SUFFIX}')))


def recover_bag(bag: Path) -> Recovery | None:
    """Rebuild the MCAP summary and metadata.yaml of `bag`; None when it is complete already.

    Raises RecoveryError when `bag` is not a bag directory with one MCAP file.
    """
    if not bag.is_dir():
        raise RecoveryError(f'{bag}: not a bag directory')
    if (bag / METADATA_FILE).exists():
        return None
    source, target = _files(bag)
    with open(source, 'rb') as stream:
        start = stream.read(len(_MAGIC))
    if start != _MAGIC[:len(start)]:  # empty: a recorder killed before its first flush
        raise RecoveryError(f'{source}: not an MCAP file')
    writers = _processes_writing(source)
    if writers:
        raise RecoveryError(f'{source}: open in process {", ".join(map(str, writers))} (a '
                            'recorder still writing it?); nothing was changed')
    work = bag / _WORK_DIR
    shutil.rmtree(work, ignore_errors=True)  # what an interrupted recovery left
    rebuilt = work / target.stem  # the writer names its file after its directory
    count, topics, start, end = _rewrite(source, rebuilt)
    kept = target.with_name(target.name + UNFINISHED_SUFFIX)
    if source == target:
        os.replace(target, kept)
    os.replace(rebuilt / target.name, target)
    os.replace(rebuilt / METADATA_FILE, bag / METADATA_FILE)
    shutil.rmtree(work)
    return Recovery(bag, count, topics, start, end, kept)


def _files(bag: Path) -> tuple[Path, Path]:
    """(the file to read, the name of the bag's MCAP file)."""
    kept = sorted(bag.glob(f'*.mcap{UNFINISHED_SUFFIX}'))
    files = sorted(bag.glob('*.mcap'))
    if kept:  # a recovery was interrupted after it set the recorder's file aside
        return kept[0], kept[0].with_name(kept[0].name.removesuffix(UNFINISHED_SUFFIX))
    if len(files) != 1:
        found = ', '.join(file.name for file in files) or 'none'
        raise RecoveryError(f'{bag}: not a bag directory: needs one MCAP file and '
                            f'{METADATA_FILE}, found MCAP files: {found}')
    return files[0], files[0]


def _processes_writing(file: Path) -> list[int]:
    """The ids of the live processes that hold the file open (Linux; none found elsewhere)."""
    target = str(file.resolve())
    pids = []
    for fds in Path('/proc').glob('[0-9]*/fd'):
        try:
            if any(os.readlink(fd) == target for fd in fds.iterdir()):
                pids.append(int(fds.parent.name))
        except OSError:
            continue
    return pids


def _rewrite(source: Path, rebuilt: Path) -> tuple[int, int, int, int]:
    """Write every message of the source's complete chunks to a new bag at `rebuilt`.

    Returns (messages, topics, first log time, last log time).
    """
    writer = BagWriter(rebuilt)
    writer.open()
    schemas: dict[int, Schema] = {}
    connections: dict[int, Connection] = {}
    count, start, end = 0, 0, 0
    try:
        for record in complete_records(source):
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel) and record.id not in connections:
                connections[record.id] = copied_connection(writer, record, schemas)
            elif isinstance(record, Message) and record.channel_id in connections:
                writer.write(connections[record.channel_id], record.log_time, record.data)
                start = record.log_time if not count else min(start, record.log_time)
                end = max(end, record.log_time)
                count += 1
    except BaseException:
        writer.abort()
        raise
    writer.close()
    return count, len(connections), start, end


def complete_records(source: Path) -> Iterator[object]:
    """The records of the file up to where it ends or breaks off (a partial chunk is dropped)."""
    with open(source, 'rb') as stream:
        try:
            yield from StreamReader(stream).records
        except _TRUNCATED:
            return


def copied_connection(writer: BagWriter, channel: Channel,
                      schemas: dict[int, Schema]) -> Connection:
    """The channel as a connection of the new bag, as the recorder added it."""
    schema = schemas.get(channel.schema_id)
    if schema is None:
        raise RecoveryError(f'channel {channel.topic} has no schema before it')
    try:
        rihs01 = type_definition(schema.name).rihs01
        qos = parse_qos(channel.metadata.get('offered_qos_profiles', ''))
    except (DefinitionError, ReaderError) as error:
        raise RecoveryError(f'{channel.topic}: {error}') from None
    return writer.add_connection(channel.topic, schema.name, msgdef=schema.data.decode(),
                                 rihs01=rihs01, serialization_format=channel.message_encoding,
                                 offered_qos_profiles=qos)
