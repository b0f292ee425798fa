"""``sim_plant``: run-time parameters (validated, then applied), hardware profile, valve echo."""

import math
import os
import time

from exo_pneumatic.model.joints import default_spec
from exo_pneumatic.plant import hardware
from exo_pneumatic.ros.bringup import Stack
from exo_pneumatic.ros.plant_node import SimPlant
from exo_pneumatic.ros.stack_options import default_params_file
from exo_pneumatic.wire import topics
from probe import Probe
import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import UInt8MultiArray
import yaml

PROFILE_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                           'config', 'hardware')


def test_run_time_parameters_are_applied_and_bad_faults_refused(ros_context):
    plant = SimPlant(context=ros_context, parameter_overrides=[
        Parameter('joint_names', value=['right_j5'])])
    try:
        results = plant.set_parameters([
            Parameter('lockstep_timeout_s', value=0.2), Parameter('valve_timeout_s', value=0.3),
            Parameter('human_stiffness_nm_per_rad', value=12.0),
            Parameter('human_damping_nms_per_rad', value=1.5)])
        assert all(r.successful for r in results)
        assert plant.lockstep_timeout_s == 0.2 and plant.valve_timeout_s == 0.3
        assert plant.patient_stiffness == 12.0 and plant.patient_damping == 1.5
        # A malformed sensor fault is refused before anything changes.
        result = plant.set_parameters([Parameter('fault.right_j5.sensor_a', value='bogus')])
        assert not result[0].successful and 'sensor fault' in result[0].reason
        assert plant.get_parameter('fault.right_j5.sensor_a').value == ''
    finally:
        plant.destroy_node()


def test_the_plants_segment_can_differ_from_the_drives(tmp_path):
    # A sim_plant section loaded after the package file gives the plant its own segment (a
    # model error the drives do not know, docs/plant.md); the drives keep the /** values.
    plant_file = tmp_path / 'plant.yaml'
    plant_file.write_text(yaml.safe_dump({'sim_plant': {'ros__parameters': {
        'right_j3': {'mass_kg': 2.5, 'horizontal_rad': 0.1}}}}))
    context = Context()
    rclpy.init(context=context, args=['--ros-args', '--params-file', default_params_file(),
                                      '--params-file', str(plant_file)])
    try:
        stack = Stack(context=context, joints=['right_j3'], realtime=False)
        try:
            plant = stack.plant.plant
            assert stack.plant.specs[0].mass_kg == 2.5
            gravity = stack.drives['right_j3'].controller.gravity
            assert gravity.mass_kg == pytest.approx(default_spec('right_j3').mass_kg, rel=1e-6)
            assert gravity.horizontal_rad == 0.0
            # The plant simulates its own: Q_g = -m g l cos(q - 0.1) at q = 0.
            assert float(plant.gravity_torque_nm[0]) == pytest.approx(
                -2.5 * 9.80665 * 0.25 * math.cos(0.1))
        finally:
            stack.shutdown()
    finally:
        rclpy.try_shutdown(context=context)


def test_the_hardware_figures_are_read_only_parameters_with_the_lab_defaults(ros_context):
    plant = SimPlant(context=ros_context, parameter_overrides=[
        Parameter('joint_names', value=['right_j5'])])
    try:
        assert plant.plant.hardware == hardware.LAB
        for name, (_, _, text, low, high) in hardware.PARAMETERS.items():
            full = 'hardware.' + name
            assert plant.get_parameter(full).value == hardware.LAB.parameters()[name], name
            desc = plant.describe_parameters([full])[0]
            assert desc.read_only and desc.description == text, name
            assert text.rstrip(')').split(', ')[-1].split(' ')[0] in ('s', 'Pa', 'rad'), text
            ranges = desc.floating_point_range
            assert (ranges[0].from_value, ranges[0].to_value) == (low, high), name
        # the old noise names are gone (hardware.pressure_noise_std_pa, encoder_noise_std_rad)
        assert not plant.has_parameter('pressure_noise_std_pa')
        assert not plant.has_parameter('position_noise_std_rad')
    finally:
        plant.destroy_node()


def test_an_inconsistent_hardware_profile_is_refused(ros_context):
    with pytest.raises(ValueError, match='jitter_s'):
        SimPlant(context=ros_context, parameter_overrides=[
            Parameter('joint_names', value=['right_j5']),
            Parameter('hardware.command_delay_s', value=0.001),
            Parameter('hardware.command_jitter_s', value=0.002)])


@pytest.mark.parametrize('name', sorted(hardware.PROFILES))
def test_each_hardware_profile_file_sets_the_plant(name):
    path = os.path.join(PROFILE_DIR, name + '.yaml')
    with open(path) as stream:
        document = yaml.safe_load(stream)
    # every node's section, so that a later -p hardware.<figure>:=value wins (docs/plant.md)
    assert set(document) == {hardware.ALL_NODES}
    section = document[hardware.ALL_NODES]['ros__parameters']
    assert set(section) == {'hardware'}
    context = Context()
    rclpy.init(context=context, args=['--ros-args', '--params-file', default_params_file(),
                                      '--params-file', path])
    try:
        plant = SimPlant(context=context, parameter_overrides=[
            Parameter('joint_names', value=['right_j5'])])
        try:
            for key in section['hardware']:
                assert plant.has_parameter('hardware.' + key), key
            assert plant.plant.hardware == hardware.PROFILES[name]
            assert plant.plant.hardware == hardware.load_profile(path)
            if name == 'lab':  # the file is the node's defaults
                assert section['hardware'] == hardware.LAB.parameters()
        finally:
            plant.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


def _spin_until(executor, predicate, timeout_s=10.0):
    deadline = time.monotonic() + timeout_s
    while not predicate() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.01)
    return predicate()


@pytest.mark.parametrize('jitter_s', [0.0, 0.001])
def test_the_valve_echo_shows_the_applied_codes_and_their_dwell(ros_context, jitter_s):
    # Lockstep, one joint: each valve command the probe sends steps the plant one cycle.
    joint = 'right_j5'
    delay_s = 0.003
    plant = SimPlant(context=ros_context, parameter_overrides=[
        Parameter('joint_names', value=[joint]), Parameter('realtime', value=False),
        Parameter('startup_brake_s', value=0.0), Parameter('lockstep_timeout_s', value=60.0),
        Parameter('hardware.command_delay_s', value=delay_s),
        Parameter('hardware.command_jitter_s', value=jitter_s)])
    probe = Probe(ros_context, {topics.VALVE_STATES: JointState})
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(plant)
    executor.add_node(probe)
    try:
        valves = probe.publisher(UInt8MultiArray, topics.joint_topic(joint, 'valves'))
        assert _spin_until(executor, lambda: probe.messages[topics.VALVE_STATES])
        commands = [(0, 0)] * 3 + [(1, 2)] * 3 + [(3, 0)] * 2 + [(3, 0), (0, 0)]
        sent = []  # (plant time the command was given at, codes)
        for codes in commands:
            cycles = plant.cycles
            sent.append((plant.plant.time_s, codes))
            valves.publish(UInt8MultiArray(data=list(codes)))
            assert _spin_until(executor, lambda: plant.cycles > cycles
                               and len(probe.messages[topics.VALVE_STATES]) >= plant.cycles)
        assert _spin_until(executor, lambda: len(probe.messages[topics.JOINT_STATES])
                           >= plant.cycles)
        states = [msg for _, msg in probe.messages[topics.VALVE_STATES]]
        joint_stamps = [(m.header.stamp.sec, m.header.stamp.nanosec)
                        for _, m in probe.messages[topics.JOINT_STATES]]
        stamps = [(m.header.stamp.sec, m.header.stamp.nanosec) for m in states]
        assert stamps == joint_stamps  # the same samples, stamped alike
        assert all(list(m.name) == [joint + '/line_a', joint + '/line_b'] for m in states)
        assert all(len(m.effort) == 0 for m in states)
        first = states[0]
        assert tuple(first.position) == (0.0, 0.0) and tuple(first.velocity) == (0.0, 0.0)
        changes = 0
        for previous, msg in zip(states, states[1:]):
            stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
            last = previous.header.stamp.sec + 1e-9 * previous.header.stamp.nanosec
            # the command given at the previous sample, applied delay +- jitter later
            given, codes = [(t, c) for t, c in sent if t < stamp - 1e-9][-1]
            assert given == pytest.approx(last)
            assert tuple(msg.position) == tuple(float(c) for c in codes), stamp
            for line in range(2):
                dwell = msg.velocity[line]
                if msg.position[line] != previous.position[line]:
                    applied = stamp - dwell - given
                    assert delay_s - jitter_s - 1e-9 <= applied < delay_s + jitter_s + 1e-3
                    assert applied == pytest.approx(round(applied * 1e3) * 1e-3, abs=1e-9)
                    changes += 1
                else:
                    assert dwell == pytest.approx(previous.velocity[line] + stamp - last,
                                                  abs=1e-9)
        assert changes == 5  # (0, 0) -> (1, 2) -> (3, 0) -> (0, 0): 2 + 2 + 1 lines
    finally:
        executor.shutdown()
        probe.destroy_node()
        plant.destroy_node()
