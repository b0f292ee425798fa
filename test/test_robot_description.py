"""
The robot description: the URDF agrees with the parameter file; its publisher latches it.

The URDF is read with ``xml.etree`` (every check below) and, where ``check_urdf`` is installed
(urdfdom's own tool, the parser robot_state_publisher uses: the ``cmeel-urdfdom`` wheel of the
test extra, or Debian's ``liburdfdom-tools``), by urdfdom too.
"""

import os
import re
import shutil
import subprocess
import sys
import time
import xml.etree.ElementTree as ET

from exo_pneumatic.model.joints import JOINT_NAMES
from exo_pneumatic.ros.robot_description import default_urdf_file
from exo_pneumatic.ros.robot_description import ROBOT_DESCRIPTION
from exo_pneumatic.ros.robot_description import RobotDescriptionPublisher
from exo_pneumatic.runtime.qos import LATCHED_QOS
from exo_pneumatic.runtime.spinning import make_executor
import numpy as np
import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import String
import yaml

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
URDF = os.path.join(REPO, 'urdf', 'exo_pneumatic.urdf')
PARAMS = os.path.join(REPO, 'config', 'exo_pneumatic.yaml')
TOLERANCE = 1e-6


@pytest.fixture(scope='module')
def robot():
    """Return the URDF's root element."""
    return ET.parse(URDF).getroot()


@pytest.fixture(scope='module')
def params():
    """Return the shared (``/**``) ROS parameters of the package's parameter file."""
    with open(PARAMS, encoding='utf-8') as f:
        return yaml.safe_load(f)['/**']['ros__parameters']


def _joints(robot):
    return {joint.get('name'): joint for joint in robot.findall('joint')}


def _vector(element, attribute, default='0 0 0'):
    text = default if element is None else element.get(attribute, default)
    return np.array([float(x) for x in text.split()])


def test_urdf_is_one_tree_from_base_link_with_one_link_per_joint(robot):
    assert robot.tag == 'robot' and robot.get('name') == 'exo_pneumatic'
    links = [link.get('name') for link in robot.findall('link')]
    assert len(links) == len(set(links))
    assert sorted(links) == sorted(['base_link'] + [j + '_link' for j in JOINT_NAMES])
    children = {}
    for name, joint in _joints(robot).items():
        parent, child = joint.find('parent').get('link'), joint.find('child').get('link')
        assert parent in links and child == name + '_link', name
        assert child not in children, '{} has two parents'.format(child)
        children[child] = parent
    # Every link but base_link has exactly one parent, and walking up ends at base_link.
    assert set(links) - set(children) == {'base_link'}
    for link in children:
        seen = set()
        while link != 'base_link':
            assert link not in seen, 'cycle through {}'.format(link)
            seen.add(link)
            link = children[link]


def test_urdf_joints_are_exactly_the_twelve_revolute_joints(robot):
    joints = _joints(robot)
    assert len(robot.findall('joint')) == len(JOINT_NAMES) == 12
    assert sorted(joints) == sorted(JOINT_NAMES)
    for name, joint in joints.items():
        assert joint.get('type') == 'revolute', name
        axis = _vector(joint.find('axis'), 'xyz', '1 0 0')
        assert abs(np.linalg.norm(axis) - 1.0) < TOLERANCE, name


def test_urdf_limits_agree_with_the_parameter_file(robot, params):
    geometry = params['geometry']
    effort_nm = ((params['supply_ceiling_pa'] - params['vacuum_floor_pa'])
                 * (geometry['s1_m2'] + geometry['s2_m2']) * geometry['reel_radius_m'])
    for name, joint in _joints(robot).items():
        limit = joint.find('limit')
        assert abs(float(limit.get('lower')) - params[name]['lower_rad']) < TOLERANCE, name
        assert abs(float(limit.get('upper')) - params[name]['upper_rad']) < TOLERANCE, name
        assert abs(float(limit.get('velocity')) - params['robot_max_velocity_rad_s']) \
            < TOLERANCE, name
        # Written with three decimals: 29.112 N m.
        assert abs(float(limit.get('effort')) - effort_nm) < 1e-3, name
        dynamics = joint.find('dynamics')
        assert abs(float(dynamics.get('damping')) - params[name]['viscous_nms_per_rad']) \
            < TOLERANCE, name
        assert abs(float(dynamics.get('friction')) - params[name]['coulomb_nm']) \
            < TOLERANCE, name


def test_urdf_links_carry_the_gravity_model_mass_com_and_the_plant_inertia(robot, params):
    links = {link.get('name'): link for link in robot.findall('link')}
    for name, joint in _joints(robot).items():
        inertial = links[name + '_link'].find('inertial')
        assert inertial is not None, name
        origin = inertial.find('origin')
        assert np.allclose(_vector(origin, 'rpy'), 0.0), '{}: rotated inertial frame'.format(name)
        mass = float(inertial.find('mass').get('value'))
        assert abs(mass - params[name]['mass_kg']) < TOLERANCE, name
        # The link frame is the joint frame: the axis and the centre of mass are both in it.
        axis = _vector(joint.find('axis'), 'xyz', '1 0 0')
        com = _vector(origin, 'xyz')
        offset = com - np.dot(com, axis) * axis
        assert abs(np.linalg.norm(offset) - params[name]['com_m']) < TOLERANCE, name
        element = inertial.find('inertia')
        i = {key: float(element.get(key)) for key in
             ('ixx', 'ixy', 'ixz', 'iyy', 'iyz', 'izz')}
        tensor = np.array([[i['ixx'], i['ixy'], i['ixz']],
                           [i['ixy'], i['iyy'], i['iyz']],
                           [i['ixz'], i['iyz'], i['izz']]])
        principal = np.linalg.eigvalsh(tensor)
        assert principal.min() > 0.0, name
        assert 2.0 * principal.max() <= principal.sum() + TOLERANCE, '{}: not physical'.format(
            name)
        about_axis = axis @ tensor @ axis + mass * np.dot(offset, offset)
        assert abs(about_axis - params[name]['inertia_kgm2']) < TOLERANCE, name


def test_urdf_says_it_is_illustrative():
    with open(URDF, encoding='utf-8') as f:
        assert 'ILLUSTRATIVE, NOT MEASURED' in f.read()


def _check_urdf():
    local = os.path.join(sys.prefix, 'bin', 'check_urdf')
    return local if os.access(local, os.X_OK) else shutil.which('check_urdf')


@pytest.mark.slow
def test_urdfdom_parses_it():
    tool = _check_urdf()
    if tool is None:
        pytest.skip('check_urdf (urdfdom) is not installed')
    result = subprocess.run([tool, URDF], stdin=subprocess.DEVNULL, capture_output=True,
                            text=True, timeout=60)
    assert result.returncode == 0, result.stdout + result.stderr
    assert 'Successfully Parsed XML' in result.stdout
    assert re.search(r'root Link: base_link has 2 child', result.stdout), result.stdout
    for name in JOINT_NAMES:
        assert re.search(r'child\(\d+\):\s+{}_link\b'.format(name), result.stdout), name


def test_default_urdf_file_is_the_source_tree_one():
    assert os.path.samefile(default_urdf_file(), URDF)


def _spin_until(executor, predicate, timeout_s):
    deadline = time.monotonic() + timeout_s
    while not predicate() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.02)
    return predicate()


def test_late_subscriber_receives_the_whole_urdf_once(ros_context):
    publisher = RobotDescriptionPublisher(context=ros_context)
    executor = make_executor([publisher], context=ros_context)
    listener = None
    try:
        # Published in the constructor, before anyone listens.
        executor.spin_once(timeout_sec=0.1)
        received = []
        listener = Node('late_listener', context=ros_context)
        listener.create_subscription(String, ROBOT_DESCRIPTION, received.append, LATCHED_QOS)
        executor.add_node(listener)
        assert _spin_until(executor, lambda: received, 10.0), 'no latched /robot_description'
        _spin_until(executor, lambda: len(received) > 1, 0.5)
        with open(URDF, encoding='utf-8') as f:
            text = f.read()
        assert len(received) == 1
        assert received[0].data == text
        assert publisher.urdf_file == default_urdf_file()
    finally:
        executor.shutdown()
        if listener is not None:
            listener.destroy_node()
        publisher.destroy_node()


BAD_FILES = {
    'missing': None,
    'not xml': 'robot without angle brackets',
    'not a urdf': '<?xml version="1.0"?><sdf version="1.9"/>',
}


@pytest.mark.parametrize('case', sorted(BAD_FILES))
def test_a_bad_or_missing_file_is_a_value_error_naming_it(ros_context, tmp_path, case):
    path = tmp_path / 'robot.urdf'
    if BAD_FILES[case] is not None:
        path.write_text(BAD_FILES[case], encoding='utf-8')
    with pytest.raises(ValueError, match=re.escape(str(path))):
        RobotDescriptionPublisher(context=ros_context, parameter_overrides=[
            Parameter('urdf_file', value=str(path))])
