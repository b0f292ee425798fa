"""Run-time parameters of ``sim_plant``: validated first, applied once accepted."""

import math

from exo_pneumatic.model.joints import default_spec
from exo_pneumatic.ros.bringup import default_params_file
from exo_pneumatic.ros.bringup import Stack
from exo_pneumatic.ros.plant_node import SimPlant
import pytest
import rclpy
from rclpy.context import Context
from rclpy.parameter import Parameter
import yaml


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
