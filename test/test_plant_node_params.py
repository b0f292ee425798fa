"""Run-time parameters of ``sim_plant``: validated first, applied once accepted."""

from exo_pneumatic.ros.plant_node import SimPlant
from rclpy.parameter import Parameter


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
