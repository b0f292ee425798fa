"""
metadata.yaml as yaml.safe_dump writes it, read by yaml-cpp as rosbag2 reads it; the setup record.

rosbag2's reader of ``metadata.yaml`` (``ros2 bag info``, ``ros2 bag play``) is yaml-cpp:
``test/yaml_cpp_metadata.cpp`` decodes every field with the calls rosbag2 Jazzy's converters
make (``rosbag2_storage`` ``yaml.hpp``, ``qos.cpp``) and prints what it read; the test compiles
it (g++ and Debian's libyaml-cpp-dev; skipped without them) and compares it with what the
package wrote, for awkward ``custom_data`` (a parameter file's text of many lines, quotes,
colons, numbers as text, empty text, non-ASCII).  No ROS graph.
"""

import hashlib
import json
import os
import shutil
import subprocess

from exo_pneumatic.bag import metadata as bag_metadata
from exo_pneumatic.bag import provenance
from exo_pneumatic.bag.writer import BagWriter
import pytest
import yaml

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CHECKER = os.path.join(REPO, 'test', 'yaml_cpp_metadata.cpp')
PARAMS_TEXT = ('# a parameter file\n/**:\n  ros__parameters:\n    ramp_rate_pa_s: 50000.0  '
               '# Pa/s: "quoted"\n    name: \'it\'\'s\'\n\ttab: 1\n  trailing space   \n'
               '- list: [a, b]\n')
CUSTOM_DATA = {
    'recorder': 'exo_pneumatic.bag.record_node',
    'subject_id': '017',
    'exercise': 'Shoulder flexion: "slow", [1]',
    'empty': '',
    'yes': 'yes',
    'setup': provenance.setup_json({'program': 'session', 'contents': PARAMS_TEXT}),
    'contents': PARAMS_TEXT,
    'unicode': 'Übung für Schulter – 肩',
    'long': 'x' * 500 + ' ' + 'y' * 300,
}
QOS = [{'history': 'keep_last', 'depth': 10, 'reliability': 'reliable',
        'durability': 'transient_local', 'deadline': {'sec': 0, 'nsec': 0},
        'lifespan': {'sec': 9223372036, 'nsec': 854775807}, 'liveliness': 'automatic',
        'liveliness_lease_duration': {'sec': 9223372036, 'nsec': 854775807},
        'avoid_ros_namespace_conventions': False},
       {'history': 'unknown', 'depth': 0, 'reliability': 'best_effort',
        'durability': 'volatile', 'deadline': {'sec': 1, 'nsec': 5},
        'lifespan': {'sec': 2, 'nsec': 6}, 'liveliness': 'manual_by_topic',
        'liveliness_lease_duration': {'sec': 3, 'nsec': 7},
        'avoid_ros_namespace_conventions': True}]


def write_bag(path):
    """Write a small finalised bag with the awkward custom data; return its metadata dict."""
    with BagWriter(str(path), custom_data=CUSTOM_DATA) as writer:
        writer.add_topic('/exo/mode', 'std_msgs/msg/String', bag_metadata.qos_yaml(QOS))
        writer.add_topic('/exo/right_j5/effort', 'std_msgs/msg/Float64',
                         bag_metadata.qos_yaml(QOS[1:]))
        for i in range(3):
            writer.write('/exo/right_j5/effort', b'\x00\x01\x00\x00' + bytes(8), 10 ** 9 + i)
    return bag_metadata.read_metadata(str(path))


@pytest.fixture(scope='module')
def yaml_cpp(tmp_path_factory):
    """Return the compiled yaml-cpp reader (skip without g++ or yaml-cpp)."""
    compiler = shutil.which('g++')
    if compiler is None:
        pytest.skip('g++ is not installed (apt-get install g++)')
    if not os.path.isfile('/usr/include/yaml-cpp/yaml.h'):
        pytest.skip('yaml-cpp is not installed (apt-get install libyaml-cpp-dev)')
    binary = str(tmp_path_factory.mktemp('yaml_cpp') / 'yaml_cpp_metadata')
    build = subprocess.run([compiler, '-std=c++17', '-O1', '-o', binary, CHECKER, '-lyaml-cpp'],
                           capture_output=True, text=True, timeout=240)
    assert build.returncode == 0, build.stderr
    return binary


def test_dump_is_safe_dump_in_rosbag2s_key_order_and_round_trips():
    value = {'rosbag2_bagfile_information': {'version': 9, 'custom_data': CUSTOM_DATA,
                                             'topics': [], 'files': [{'a': 1}], 'none': {}}}
    text = bag_metadata.dump(value)
    assert yaml.safe_load(text) == value
    assert text.index('version') < text.index('custom_data') < text.index('topics')
    assert "subject_id: '017'" in text  # a number-like text stays text
    # a text of several lines is a literal block where one holds it exactly
    assert bag_metadata.dump({'a': 'one\ntwo\n'}) == 'a: |\n  one\n  two'
    assert 'contents: "# a parameter file' in text  # trailing spaces, tab: quoted instead
    assert bag_metadata.qos_yaml([]) == '[]'


def test_yaml_cpp_reads_the_metadata_as_rosbag2_does(yaml_cpp, tmp_path):
    info = write_bag(tmp_path / 'bag')
    run = subprocess.run([yaml_cpp, str(tmp_path / 'bag' / 'metadata.yaml')],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    read = json.loads(run.stdout)
    assert read['custom_data'] == CUSTOM_DATA
    assert read['custom_data']['contents'] == PARAMS_TEXT  # byte for byte, tab and spaces
    assert read['version'] == 9 and read['storage_identifier'] == 'mcap'
    assert read['message_count'] == info['message_count'] == 3
    assert read['duration_ns'] == 2 and read['starting_time_ns'] == 10 ** 9
    assert read['relative_file_paths'] == ['bag_0.mcap']
    assert read['files'][0]['message_count'] == 3
    topics = {t['name']: t for t in read['topics']}
    assert topics['/exo/mode']['offered_qos_profiles'] == QOS
    assert topics['/exo/right_j5/effort']['offered_qos_profiles'] == QOS[1:]
    assert topics['/exo/right_j5/effort']['message_count'] == 3
    assert topics['/exo/mode']['type_description_hash'].startswith('RIHS01_')


def test_yaml_cpp_reads_the_channel_qos_text(yaml_cpp, tmp_path):
    path = tmp_path / 'qos.yaml'
    path.write_text(bag_metadata.qos_yaml(QOS))
    run = subprocess.run([yaml_cpp, '--qos', str(path)], capture_output=True, text=True,
                         timeout=60)
    assert run.returncode == 0, run.stderr
    assert json.loads(run.stdout) == QOS


def test_yaml_cpp_reader_fails_on_what_rosbag2_refuses(yaml_cpp, tmp_path):
    # The checker is no pushover: a custom_data value that is a map, as a naive writer of a
    # nested setup would emit, is refused by rosbag2's map<string, string> decode.
    write_bag(tmp_path / 'bag')
    path = tmp_path / 'bag' / 'metadata.yaml'
    document = yaml.safe_load(path.read_text())
    document['rosbag2_bagfile_information']['custom_data']['setup'] = {'program': 'session'}
    path.write_text(yaml.safe_dump(document))
    run = subprocess.run([yaml_cpp, str(path)], capture_output=True, text=True, timeout=60)
    assert run.returncode == 1 and 'yaml-cpp' in run.stderr


# -- the setup record ---------------------------------------------------------------------------


def test_params_files_are_read_from_the_rclpy_arguments_in_order():
    args = ['session', '--ros-args', '--params-file', '/pkg.yaml', '--', '--duration', '8',
            '--ros-args', '-p', 'x:=1', '--params-file', 'hw.yaml', '--params-file', 'u.yaml']
    assert provenance.params_files(args) == ['/pkg.yaml', 'hw.yaml', 'u.yaml']
    # --params-file outside --ros-args is a program option, not rcl's
    assert provenance.params_files(['record', '--params-file', 'x']) == []
    assert provenance.params_files(None) == []


def test_file_roles_and_records(tmp_path):
    package = tmp_path / 'config' / 'exo_pneumatic.yaml'
    hardware = tmp_path / 'config' / 'hardware' / 'lab.yaml'
    user = tmp_path / 'mine.yaml'
    for path in (package, hardware, user):
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(PARAMS_TEXT)
    assert provenance.params_file_role(str(package), str(package)) == provenance.PACKAGE_ROLE
    assert provenance.params_file_role(str(hardware), str(package)) == provenance.HARDWARE_ROLE
    assert provenance.params_file_role(str(user), str(package)) == provenance.USER_ROLE
    record = provenance.file_record('mine.yaml', provenance.USER_ROLE, cwd=str(tmp_path))
    assert record['path'] == str(user)
    assert record['sha256'] == hashlib.sha256(PARAMS_TEXT.encode()).hexdigest()
    assert record['contents'] == PARAMS_TEXT and record['size_bytes'] == len(PARAMS_TEXT)
    missing = provenance.file_record(str(tmp_path / 'gone.yaml'), provenance.USER_ROLE)
    assert 'error' in missing and 'sha256' not in missing


def test_setup_names_the_commit_of_a_checkout_and_says_when_there_is_none(tmp_path):
    source = provenance.package_source()
    assert source['version'] == '0.1.0'
    if os.path.exists(os.path.join(REPO, '.git')) and shutil.which('git'):
        head = subprocess.run(['git', '-C', REPO, 'rev-parse', 'HEAD'], capture_output=True,
                              text=True).stdout.strip()
        assert source['git_commit'] == head and source['source'] == 'git checkout'
        assert isinstance(source['git_dirty'], bool)
    # an installed package: a folder without .git
    installed = provenance.package_source(str(tmp_path))
    assert installed['git_commit'] is None and installed['git_dirty'] is None
    assert installed['source'] == 'installed package, no git checkout: commit unknown'
    assert 'commit unknown' in provenance.commit_text(installed)


def test_setup_round_trips_through_custom_data_and_prints(tmp_path, monkeypatch):
    params = tmp_path / 'p.yaml'
    params.write_text(PARAMS_TEXT)
    monkeypatch.chdir(tmp_path)
    setup = provenance.make_setup(
        'session', ['--seed', '3', '--ros-args', '--params-file', 'p.yaml'],
        ['session', '--ros-args', '--params-file', 'p.yaml'], options={'seed': 3},
        files=[(provenance.EXERCISE_ROLE, None)])
    back = provenance.read_setup({bag_metadata.SETUP_KEY: provenance.setup_json(setup)})
    assert back == setup and back['seed'] == 3 and back['files'] == []
    assert back['params_files'][0]['path'] == str(params)
    lines = provenance.format_setup(back, contents=True)
    assert 'command: session --seed 3 --ros-args --params-file p.yaml' in lines
    assert any(line.startswith('params file (user): {} sha256 '.format(params))
               for line in lines)
    assert '  |     ramp_rate_pa_s: 50000.0  # Pa/s: "quoted"' in lines
    with pytest.raises(ValueError, match='not JSON'):
        provenance.read_setup({bag_metadata.SETUP_KEY: '{'})
    assert provenance.read_setup({}) is None


def test_file_differences_name_the_change_with_a_diff(tmp_path):
    params = tmp_path / 'p.yaml'
    params.write_text(PARAMS_TEXT)
    record = provenance.file_record(str(params), provenance.USER_ROLE)
    assert provenance.file_differences(record, str(params)) == []
    params.write_text(PARAMS_TEXT.replace('50000.0', '70000.0'))
    lines = provenance.file_differences(record, str(params))
    assert 'changed since the recording' in lines[0]
    assert '  -    ramp_rate_pa_s: 50000.0  # Pa/s: "quoted"' in lines
    assert '  +    ramp_rate_pa_s: 70000.0  # Pa/s: "quoted"' in lines
    os.remove(params)
    assert 'No such file' in provenance.file_differences(record, str(params))[0]
    assert 'no such file' in provenance.file_differences(record, None)[0]
