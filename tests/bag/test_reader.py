"""The reader on every bag real rosbag2 wrote, on the real LiDAR recordings, and on bad input.

The rosbag2 bags are ros2/rosbag2's MCAP test resources; the bad input is damaged or
inconsistent.
"""
from __future__ import annotations

import shutil
import subprocess
from collections import Counter
from pathlib import Path

import pytest
import yaml
from bag_testkit import CCNY, FR079, PYTHON, ROSBAG2_FILES, needs_fr079, subprocess_env

from nmpcb_bag.reader import Bag, BagError, read_messages

PY_MCAP = 'rosbag2_py/test/resources/mcap'
CPP_BAGS = 'rosbag2_cpp/test/rosbag2_cpp/bags'
# Message counts per bag, as `mcap` and rosbag2's own tests see them.
ROSBAG2_BAGS = {
    f'{PY_MCAP}/convert_a': 150, f'{PY_MCAP}/convert_b': 75, f'{PY_MCAP}/talker': 20,
    f'{PY_MCAP}/wbag': 6074, f'{PY_MCAP}/reindex_test_bags/multiple_files': 3177,
    f'{CPP_BAGS}/only_topics.mcap': 7, f'{CPP_BAGS}/only_services.mcap': 12,
    f'{CPP_BAGS}/topics_and_services.mcap': 13,
}

def mcap_counts(path: Path) -> Counter:
    """Messages per topic by the mcap library's own sequential reader (an independent count)."""
    from mcap.records import Channel, Message
    from mcap.stream_reader import StreamReader
    topics, counts = {}, Counter()
    with open(path, 'rb') as fh:
        for record in StreamReader(fh).records:
            if isinstance(record, Channel):
                topics[record.id] = record.topic
            elif isinstance(record, Message):
                counts[topics[record.channel_id]] += 1
    return counts


@pytest.mark.parametrize('relative', sorted(ROSBAG2_BAGS))
def test_reads_every_rosbag2_test_bag(relative):
    path = ROSBAG2_FILES / relative
    bag = Bag(path)
    raw = Counter(m.topic for m in bag.messages())
    files = [path] if path.is_file() else sorted(path.glob('*.mcap'))
    expected = sum((mcap_counts(f) for f in files), Counter())
    assert raw == expected and sum(raw.values()) == ROSBAG2_BAGS[relative]
    assert {t: i.message_count for t, i in bag.topics.items() if i.message_count} == dict(raw)
    assert not [p for p in bag.problems if 'metadata.yaml' not in p]


@pytest.mark.parametrize('path, counts', [
    pytest.param(FR079, {'/scan': 2000, '/odom': 2000}, id='fr079', marks=needs_fr079),
    pytest.param(CCNY, {'/scan': 360}, id='ccny')])
def test_real_lidar_recordings_decode(path, counts):
    got = Counter()
    for topic, type_name, _, msg in read_messages(path):
        got[topic] += 1
        if topic == '/scan':
            assert type_name == 'sensor_msgs/msg/LaserScan' and msg.header.frame_id == 'laser'
    assert got == counts


def test_recorded_qos_in_old_forms_is_understood():
    # convert_a: channels carry '' and metadata.yaml (version 5) a string with integer codes.
    convert_a = Bag(ROSBAG2_FILES / PY_MCAP / 'convert_a')
    a_empty = convert_a.topics['a_empty'].offered_qos
    assert [q.depth for q in a_empty] == [1, 2] and a_empty[0].history == 'keep_last'
    # talker (version 4): zero durations, transient-local /topic
    talker = Bag(ROSBAG2_FILES / PY_MCAP / 'talker')
    assert talker.topics['/topic'].offered_qos[0].durability == 'volatile'
    assert talker.topics['/rosout'].offered_qos[0].lifespan_ns == 10_000_000_000
    # wbag: nothing recorded at all
    assert Bag(ROSBAG2_FILES / PY_MCAP / 'wbag').topics['AAA'].offered_qos == ()


def test_zero_message_channels_from_the_summary_are_topics():
    bag = Bag(ROSBAG2_FILES / CPP_BAGS / 'topics_and_services.mcap')
    assert bag.topics['/rosout'].message_count == 0
    assert bag.topics['/rosout'].type_name == 'rcl_interfaces/msg/Log'
    assert bag.topics['/add_two_ints2/_service_event'].message_count == 0


def test_service_events_and_unknown_types_are_skipped_with_a_reason():
    bag = Bag(ROSBAG2_FILES / CPP_BAGS / 'topics_and_services.mcap')
    decoded = Counter(topic for topic, *_ in bag.decoded())
    assert decoded == {'/parameter_events': 7}
    assert any('example_interfaces/srv/AddTwoInts_Event' in p for p in bag.problems)
    # test_msgs is not installed: nothing decodes, the raw bytes are all there
    convert_a = Bag(ROSBAG2_FILES / PY_MCAP / 'convert_a')
    assert list(convert_a.decoded()) == []
    assert any('test_msgs/msg/Empty' in p for p in convert_a.problems)
    assert sum(1 for _ in convert_a.messages()) == 150


def test_topic_names_match_with_or_without_the_slash():
    assert Counter(t for t, *_ in read_messages(ROSBAG2_FILES / PY_MCAP / 'talker',
                                                ['topic'])) == {'/topic': 10}
    with pytest.raises(BagError, match=r"'nope' is not in .*talker.*/rosout"):
        list(read_messages(ROSBAG2_FILES / PY_MCAP / 'talker', ['nope']))


@pytest.mark.parametrize('make, message', [
    (lambda d: d / 'missing', 'no such bag'),
    (lambda d: (d / 'notes.txt').write_text('hi') and d / 'notes.txt', 'neither a bag folder'),
    (lambda d: (d / 'x.mcap').write_bytes(b'not an mcap at all') and d / 'x.mcap',
     'not an MCAP file'),
    (lambda d: (d / 'empty').mkdir() or d / 'empty', 'neither metadata.yaml nor any .mcap'),
])
def test_bad_paths_raise_bag_errors_that_name_the_problem(tmp_path, make, message):
    with pytest.raises(BagError, match=message):
        Bag(make(tmp_path))


def test_truncated_file_yields_what_precedes_the_cut(tmp_path):
    """A file cut anywhere opens without an exception.

    Longer prefixes never hold fewer messages; the whole data section gives every message.
    """
    source = (ROSBAG2_FILES / PY_MCAP / 'talker' / 'talker.mcap').read_bytes()
    previous = -1
    for cut in list(range(8, len(source), 157)) + [len(source) - 1]:
        path = tmp_path / 'cut.mcap'
        path.write_bytes(source[:cut])
        try:
            bag = Bag(path)
        except BagError as err:
            assert cut < 40, err          # only a bare header is "nothing readable"
            continue
        count = sum(1 for _ in bag.messages())
        assert count >= previous
        previous = count
        assert bag.problems or count == 20   # a cut in the closing magic loses nothing
    assert previous == 20


@needs_fr079
def test_corrupt_chunk_is_skipped_and_reported(tmp_path):
    from mcap.reader import make_reader
    with open(FR079, 'rb') as fh:
        chunks = make_reader(fh).get_summary().chunk_indexes
    data = bytearray(FR079.read_bytes())
    victim = chunks[2]
    middle = victim.chunk_start_offset + victim.chunk_length // 2
    data[middle:middle + 64] = bytes(64)
    data_end = chunks[-1].chunk_start_offset + chunks[-1].chunk_length
    for name, blob in (('indexed.mcap', data), ('no_footer.mcap', data[:data_end])):
        path = tmp_path / name
        path.write_bytes(bytes(blob))
        bag = Bag(path)
        times = [m.log_time_ns for m in bag.messages()]
        assert 0 < len(times) < 4000
        assert not any(victim.message_start_time <= t <= victim.message_end_time for t in times)
        assert any(f'chunk at byte {victim.chunk_start_offset} is corrupt' in p
                   for p in bag.problems), bag.problems


@needs_fr079
def test_damaged_record_header_ends_reading_there(tmp_path):
    from mcap.reader import make_reader
    with open(FR079, 'rb') as fh:
        chunks = make_reader(fh).get_summary().chunk_indexes
    data = bytearray(FR079.read_bytes()[:chunks[-1].chunk_start_offset + chunks[-1].chunk_length])
    third = chunks[3].chunk_start_offset
    data[third + 1:third + 9] = (2 ** 62).to_bytes(8, 'little')
    path = tmp_path / 'damaged.mcap'
    path.write_bytes(bytes(data))
    bag = Bag(path)
    before = sum(1 for m in Bag(FR079).messages() if m.log_time_ns < chunks[3].message_start_time)
    assert sum(1 for _ in bag.messages()) == bag.message_count == before > 0
    assert any('damage' in p and str(third) in p for p in bag.problems)


def copy_wbag(tmp_path) -> Path:
    target = tmp_path / 'wbag'
    shutil.copytree(ROSBAG2_FILES / PY_MCAP / 'wbag', target)
    for p in target.iterdir():
        p.chmod(0o644)
    target.chmod(0o755)
    return target


def edit_metadata(folder: Path, change) -> None:
    path = folder / 'metadata.yaml'
    document = yaml.safe_load(path.read_text())
    change(document['rosbag2_bagfile_information'])
    path.write_text(yaml.safe_dump(document))


def test_metadata_that_disagrees_with_the_files_is_reported_and_the_files_win(tmp_path):
    folder = copy_wbag(tmp_path)

    def change(info):
        info['relative_file_paths'] = ['wbag_0.mcap', 'wbag_1.mcap', 'gone_9.mcap']
        info['topics_with_message_count'][0]['message_count'] = 1
    edit_metadata(folder, change)
    bag = Bag(folder)
    assert sum(1 for _ in bag.messages()) == 6074
    assert [f.path.name for f in bag.files] == [f'wbag_{i}.mcap' for i in range(5)]
    problems = ' | '.join(bag.problems)
    assert 'lists gone_9.mcap, which is missing' in problems
    assert 'wbag_4.mcap is not listed in metadata.yaml' in problems
    assert 'metadata.yaml counts 1 messages on HHH; the files hold 726' in problems


def test_unreadable_metadata_falls_back_to_the_files(tmp_path):
    folder = copy_wbag(tmp_path)
    (folder / 'metadata.yaml').write_text('rosbag2_bagfile_information: [unclosed')
    bag = Bag(folder)
    assert sum(1 for _ in bag.messages()) == 6074
    assert any('metadata.yaml is unreadable' in p for p in bag.problems)


@pytest.mark.parametrize('change, message', [
    (lambda i: i.update(storage_identifier='sqlite3'), "stored as 'sqlite3'"),
    (lambda i: i.update(compression_mode='FILE', compression_format='zstd'), 'decompress'),
])
def test_bags_we_cannot_read_say_why(tmp_path, change, message):
    folder = copy_wbag(tmp_path)
    edit_metadata(folder, change)
    with pytest.raises(BagError, match=message):
        Bag(folder)


def test_cli_prints_bag_errors_without_a_traceback(tmp_path, ros_domain):
    result = subprocess.run([PYTHON, '-m', 'nmpcb_bringup.cli', 'replay', str(tmp_path)],
                            env=subprocess_env(ros_domain), capture_output=True, text=True, timeout=60)
    assert result.returncode == 2
    assert 'neither metadata.yaml nor any .mcap' in result.stderr
    assert 'Traceback' not in result.stderr
