"""config/exo_pneumatic.yaml: a valid ROS 2 parameter file whose values are the defaults."""

import math
import os

from exo_pneumatic.model.geometry import DriveGeometry
from exo_pneumatic.model.joints import default_spec
from exo_pneumatic.model.joints import JOINT_NAMES
from exo_pneumatic.ros.drive_parameters import ASSIST
from exo_pneumatic.ros.drive_parameters import TUNING
from exo_pneumatic.ros.stack_options import default_params_file
from exo_pneumatic.runtime.node_parameters import JOINT_FIELDS
import pytest
import yaml

PATH = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), 'config',
                    'exo_pneumatic.yaml')


@pytest.fixture(scope='module')
def config():
    with open(PATH) as handle:
        return yaml.safe_load(handle)


def test_the_executables_find_this_file_in_the_source_tree():
    # bringup and session start with the source tree's file (share/'s only when installed)
    assert os.path.samefile(default_params_file(), PATH)


def test_every_section_is_a_node_with_ros_parameters(config):
    for node, section in config.items():
        assert set(section) == {'ros__parameters'}, node
    for joint in JOINT_NAMES:
        assert config['{}_drive'.format(joint)]['ros__parameters'] == {'joint': joint}
    assert config['sim_plant']['ros__parameters']['joint_names'] == list(JOINT_NAMES)


def test_shared_values_are_the_built_in_defaults(config):
    shared = config['/**']['ros__parameters']
    geometry = DriveGeometry()
    for field, value in shared['geometry'].items():
        assert value == pytest.approx(getattr(geometry, field)), field
    for name, (_, default, _, low, high) in TUNING.items():
        assert shared[name] == pytest.approx(default), name
        assert low <= shared[name] <= high
    for name, (_, default, _, low, high) in ASSIST.items():
        value = shared['assist'][name.split('.', 1)[1]]
        assert value == pytest.approx(default), name
        assert low <= value <= high
    assert {'assist.' + field for field in shared['assist']} == set(ASSIST)
    for joint in JOINT_NAMES:
        spec = default_spec(joint)
        assert set(shared[joint]) == set(JOINT_FIELDS), joint
        for field, value in shared[joint].items():
            assert value == pytest.approx(getattr(spec, field), abs=1e-6), (joint, field)


def test_ranges_are_the_papers(config):
    shared = config['/**']['ros__parameters']
    degrees = {1: 15.0, 2: 15.0, 3: 120.0, 4: 120.0, 5: 150.0, 6: 135.0}
    for joint in JOINT_NAMES:
        span = shared[joint]['upper_rad'] - shared[joint]['lower_rad']
        assert math.degrees(span) == pytest.approx(degrees[int(joint[-1])], abs=1e-3)
