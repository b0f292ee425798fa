"""
``calibrate`` in closed loop against the simulated plant (in-process, lockstep).

The requirement of docs/calibration.md: the plant's segment is 30 % heavier than the drives
believe and 0.1 rad off their horizontal (the plant node's own ``<joint>.mass_kg`` and
``<joint>.horizontal_rad``, set apart from the drives'); the calibration, run through the
stack's own interfaces, must give ``m g l`` within 5 % of the plant's, and with the written
file loaded by the drives (``--params-file``, after the package file) the torque a patient
must supply to hold the arm at rest in patient_in_charge must be at most 0.1 N m over the
range.  The same measure on the uncalibrated drives is the control (it must be large).

Also: a joint that cannot settle (a tremor pushes it), or a fit above its residual bound, is an
error and no file is written, the arm goes back to patient_in_charge; the command's own errors
(bad options, no stack) exit non-zero without a file (subprocesses: marked slow).
"""

import dataclasses
import math
import os
import subprocess
import sys
import time

from exo_pneumatic.calibration import cli as calibrate_cli
from exo_pneumatic.calibration.calibrator import CalibrationPlan
from exo_pneumatic.calibration.calibrator import Calibrator
from exo_pneumatic.calibration.calibrator import JointResult
from exo_pneumatic.control.gravity_calibration import CalibrationError
from exo_pneumatic.control.gravity_calibration import GravityFit
from exo_pneumatic.control.gravity_calibration import SettleConfig
from exo_pneumatic.model.gravity import GravityModel
from exo_pneumatic.model.joints import default_spec
from exo_pneumatic.ros.bringup import Stack
from exo_pneumatic.ros.stack_options import default_params_file
from exo_pneumatic.wire import topics
from lab_graph import ros_env
import numpy as np
import pytest
import rclpy
from rclpy.context import Context
from rclpy.node import Node
from sensor_msgs.msg import JointState
import yaml

JOINT = 'right_j3'
HEAVIER = 1.3
"""The plant's segment mass over the drives' (the requirement's 30 %)."""
OFFSET_RAD = 0.1
"""The plant's horizontal angle minus the drives' (0), rad."""
ML_TOLERANCE = 0.05
"""Calibrated m l within this fraction of the plant's (the requirement; measured 0.01-0.03 %)."""
RESIDUAL_BOUND_NM = 0.1
"""
Largest torque the simulated patient supplies to hold the arm at rest in patient_in_charge
with the calibrated drives, N m (the requirement; measured 0.002-0.035 N m, right_j3).
"""
CONTROL_MIN_NM = 0.8
"""The same torque with the uncalibrated drives, at 0 rad, must exceed this (1.17 N m)."""
HOLD_POSITIONS_RAD = (-0.8, 0.0, 0.8)
"""Where the residual is measured, rad (right_j3 spans +-1.047 rad)."""
REST_S = 6.0
"""After the switch to patient_in_charge the arm rests this long, simulated s (the patient's
pull engages the drive's torque servo; after it lets go, the lines ramp to the least stiffness
at the new set position, which takes up to about 4 s)."""
AVERAGE_S = 1.0
"""The last this much of the rest is averaged, simulated s."""
PATIENT_STIFFNESS_NM_PER_RAD = 30.0
PATIENT_DAMPING_NMS_PER_RAD = 2.0


def heavy_plant():
    """Return the plant overrides of the requirement and the plant's true gravity model."""
    spec = default_spec(JOINT)
    true = GravityModel(mass_kg=HEAVIER * spec.mass_kg, com_m=spec.com_m,
                        horizontal_rad=OFFSET_RAD)
    return {JOINT + '.mass_kg': true.mass_kg, JOINT + '.horizontal_rad': true.horizontal_rad}, true


def options(out, *extra):
    return calibrate_cli.build_parser().parse_args(['--out', str(out)] + list(extra))


def start(params_files, joints=(JOINT,)):
    """Return (context, stack): the requirement's heavy plant, the drives, a mode manager."""
    context = Context()
    args = ['--ros-args']
    for path in params_files:
        args += ['--params-file', str(path)]
    rclpy.init(context=context, args=args)
    plant, _ = heavy_plant()
    try:
        stack = Stack(context=context, joints=joints, realtime=False, manager_params={},
                      plant_params=plant)
    except Exception:
        rclpy.try_shutdown(context=context)
        raise
    return context, stack


def stop(context, stack):
    try:
        stack.shutdown()
    finally:
        rclpy.try_shutdown(context=context)


def arm(context, stack, params_files):
    """Return a Calibrator on the stack's executor, to move the arm with (it calibrates not)."""
    spec, geometry = calibrate_cli.drive_model(params_files, JOINT)
    node = Calibrator({JOINT: spec}, {JOINT: geometry}, CalibrationPlan(),
                      log=lambda line: None, context=context)
    stack.add_node(node)
    node.executor = stack.executor
    node.wait_for_graph()
    return node


def resting_patient_torque(stack, mover, position_rad):
    """
    Return the mean torque the simulated patient supplies to hold the arm at rest, N m.

    The robot puts the arm at ``position_rad`` (so the drive's set position is there), the
    patient takes it there (an impedance towards ``position_rad``), the mode manager switches
    to patient_in_charge; after :data:`REST_S` the last :data:`AVERAGE_S` of the plant's
    interaction torque is averaged.  What the patient supplies at rest is what the drive's
    gravity compensation leaves to him.
    """
    plant = stack.plant.plant
    i = plant.index(JOINT)
    mover.switch_mode('robot_in_charge')
    mover.hold_at(JOINT, position_rad)
    plant.set_patient_target(i, position_rad, PATIENT_STIFFNESS_NM_PER_RAD,
                             PATIENT_DAMPING_NMS_PER_RAD)
    mover.switch_mode('patient_in_charge')
    end = plant.time_s + REST_S
    torque = []
    speed = []

    def sample():
        if plant.time_s >= end - AVERAGE_S:
            torque.append(float(plant.human_torque_nm[i]))
            speed.append(abs(float(plant.velocities_rad_s[i])))
        return plant.time_s >= end - 1e-9

    assert stack.spin_until(sample, 120.0)
    plant.set_patient_target(i, None)
    assert max(speed) < 0.01, 'the arm is not at rest: {:.4f} rad/s'.format(max(speed))
    return float(np.mean(torque))


@pytest.mark.slow
def test_calibration_finds_the_heavier_plant_and_the_drives_then_carry_it(tmp_path):
    config = default_params_file()
    out = tmp_path / 'gravity.yaml'
    _, true = heavy_plant()
    context, stack = start([config])
    try:
        assert stack.plant.specs[0].mass_kg == pytest.approx(true.mass_kg)
        drive = stack.drives[JOINT]
        assert drive.controller.gravity.mass_kg == pytest.approx(default_spec(JOINT).mass_kg)
        mover = arm(context, stack, [config])
        control = resting_patient_torque(stack, mover, 0.0)
        stack.executor.remove_node(mover)
        mover.destroy_node()
        print('uncalibrated: the patient holds {:+.3f} N m at 0 rad'.format(control))
        assert abs(control) > CONTROL_MIN_NM

        wall = time.monotonic()
        lines = []
        results = calibrate_cli.calibrate(context, stack.executor, [JOINT], [config],
                                          options(out), log=lines.append)
        wall = time.monotonic() - wall
        result = results[JOINT]
        # Put back as found: at its start position (no error on the way), patient_in_charge.
        assert not any('putting' in line for line in lines), lines
        assert 'back at the start position, mode patient_in_charge' in lines[-3], lines
        assert stack.spin_until(lambda: stack.mode_manager.mode == 'patient_in_charge', 10.0)
        assert drive.controller.mode == 'patient_in_charge'
    finally:
        stop(context, stack)
    fit = result.fit
    spec = default_spec(JOINT)
    ml = fit.mass_kg(spec.com_m) * spec.com_m
    ml_error = ml / (true.mass_kg * true.com_m) - 1.0
    print('calibrated m l error {:+.3%}, horizontal {:+.4f} rad, RMS residual {:.4f} N m, '
          '{} points, {:.1f} s simulated, {:.1f} s wall'.format(
              ml_error, fit.horizontal_rad, fit.residual_rms_nm, fit.points, result.sim_s,
              wall))
    assert abs(ml_error) < ML_TOLERANCE
    assert fit.horizontal_rad == pytest.approx(OFFSET_RAD, abs=0.02)
    assert fit.points == 10
    text = out.read_text()
    params = yaml.safe_load(text)['/**']['ros__parameters'][JOINT]
    assert set(params) == {'mass_kg', 'horizontal_rad'}
    assert '# right_j3: m g l' in text

    # The drives load the file after the package's; the plant keeps its own (heavier) segment.
    context, stack = start([config, out])
    try:
        drive = stack.drives[JOINT]
        gravity = drive.controller.gravity
        assert gravity.mass_kg == pytest.approx(params['mass_kg'])
        assert gravity.horizontal_rad == pytest.approx(params['horizontal_rad'])
        assert drive.get_parameter(JOINT + '.mass_kg').value == pytest.approx(params['mass_kg'])
        assert stack.plant.specs[0].mass_kg == pytest.approx(true.mass_kg)
        theta = np.linspace(spec.lower_rad, spec.upper_rad, 101)
        model_error = np.max(np.abs(gravity.torque_nm(theta) - true.torque_nm(theta)))
        mover = arm(context, stack, [config, out])
        residual = [resting_patient_torque(stack, mover, p) for p in HOLD_POSITIONS_RAD]
    finally:
        stop(context, stack)
    print('calibrated: the patient holds {} N m at {} rad; the models differ by at most '
          '{:.4f} N m over the range'.format(', '.join('{:+.4f}'.format(r) for r in residual),
                                             HOLD_POSITIONS_RAD, model_error))
    assert max(abs(r) for r in residual) <= RESIDUAL_BOUND_NM
    assert model_error <= RESIDUAL_BOUND_NM


class Tremor(Node):
    """Pushes the joint with a 1 N m, 1 Hz torque (the plant's external torque), every cycle."""

    def __init__(self, context, plant):
        super().__init__('tremor', context=context)
        self.plant = plant
        self.create_subscription(JointState, topics.JOINT_STATES, self._on_joint_states, 10)

    def _on_joint_states(self, msg):
        t = self.plant.time_s
        self.plant.set_human_torque(JOINT, math.sin(2.0 * math.pi * t))


def test_a_joint_that_does_not_settle_is_an_error_and_no_file_is_written(tmp_path):
    config = default_params_file()
    out = tmp_path / 'gravity.yaml'
    context, stack = start([config])
    lines = []
    try:
        # The arm is let go first, as a therapist lets go of it once the drives run (the
        # plant's start-up brake): held, its set position waits for it (the drive's
        # robot_max_lead_rad), and the timeout, short to keep the test short, must cover the
        # move to the range end with the tremor pushing as well as the settling.
        assert stack.spin_until(lambda: not stack.plant.plant.braked.any(), 30.0)
        stack.add_node(Tremor(context, stack.plant.plant))
        with pytest.raises(CalibrationError, match='did not settle') as error:
            calibrate_cli.calibrate(context, stack.executor, [JOINT], [config],
                                    options(out, '--settle-timeout', '5'), log=lines.append)
        assert 'position band' in str(error.value)
        assert stack.mode_manager.mode == 'patient_in_charge'
    finally:
        stop(context, stack)
    assert not out.exists() and os.listdir(tmp_path) == []
    assert any('back at the start position' in line for line in lines), lines


@pytest.mark.slow
def test_a_fit_above_its_residual_bound_is_an_error_and_no_file_is_written(tmp_path):
    # The fit residual on this plant is about 4 mN m: a bound of 0.5 mN m refuses it.
    config = default_params_file()
    out = tmp_path / 'gravity.yaml'
    context, stack = start([config])
    try:
        with pytest.raises(CalibrationError, match='does not explain the data'):
            calibrate_cli.calibrate(context, stack.executor, [JOINT], [config],
                                    options(out, '--positions', '3', '--max-residual',
                                            '0.0005'), log=lambda line: None)
        assert stack.mode_manager.mode == 'patient_in_charge'
    finally:
        stop(context, stack)
    assert os.listdir(tmp_path) == []


def run_calibrate(tmp_path, *args):
    out = tmp_path / 'gravity.yaml'
    child = subprocess.run(
        [sys.executable, '-m', 'exo_pneumatic', 'calibrate', '--out', str(out)] + list(args),
        cwd=str(tmp_path), env=ros_env(),
        capture_output=True, text=True, timeout=120)
    return child, out


@pytest.mark.slow
@pytest.mark.parametrize('args, status, message', [
    (['--joints', 'right_j9'], 2, 'unknown joint'),
    (['--positions', '2'], 2, 'at least 3'),
    (['--settle-window', '20'], 2, 'timeout_s'),
    (['--joints', 'right_j3', '--wait', '1'], 1, 'timed out'),
    (['--wait', '1'], 1, 'no drive'),
])
def test_the_command_exits_non_zero_without_a_file(tmp_path, args, status, message):
    child, out = run_calibrate(tmp_path, *args)
    assert child.returncode == status, child.stderr
    assert message in child.stderr, child.stderr
    assert not out.exists()


def test_the_drive_model_follows_the_parameter_files_in_order(tmp_path):
    override = tmp_path / 'lab.yaml'
    override.write_text(yaml.safe_dump({
        '/**': {'ros__parameters': {'geometry': {'reel_radius_m': 0.03},
                                    JOINT: {'com_m': 0.3}}},
        JOINT + '_drive': {'ros__parameters': {JOINT: {'upper_rad': 0.9}}}}))
    spec, geometry = calibrate_cli.drive_model([default_params_file(), override], JOINT)
    assert spec.com_m == 0.3 and spec.upper_rad == 0.9 and geometry.reel_radius_m == 0.03
    assert spec.lower_rad == pytest.approx(-1.047198)
    settle = SettleConfig()
    assert settle.timeout_s > settle.window_s


def test_a_fit_outside_the_drives_parameter_ranges_is_refused():
    fit = GravityFit(peak_torque_nm=200.0, horizontal_rad=0.0, residual_rms_nm=0.0,
                     residual_max_nm=0.0, points=10, span_rad=1.0)
    result = JointResult(JOINT, fit=fit)
    with pytest.raises(CalibrationError, match='mass_kg 81.58 is outside'):
        calibrate_cli.parameter_file_text({JOINT: result}, {JOINT: default_spec(JOINT)})
    fit = dataclasses.replace(fit, peak_torque_nm=4.0)
    text = calibrate_cli.parameter_file_text({JOINT: JointResult(JOINT, fit=fit)},
                                             {JOINT: default_spec(JOINT)})
    assert yaml.safe_load(text) == {'/**': {'ros__parameters': {JOINT: {
        'mass_kg': round(4.0 / (9.80665 * 0.25), 6), 'horizontal_rad': 0.0}}}}


def test_the_default_joints_are_those_whose_drive_runs(ros_context):
    stack = Stack(context=ros_context, joints=['right_j3', 'right_j5'], realtime=False,
                  manager_params=None, with_description=False)
    observer = Node('observer', context=ros_context)
    try:
        assert calibrate_cli.running_drive_joints(observer, 5.0) == ('right_j3', 'right_j5')
    finally:
        observer.destroy_node()
        stack.shutdown()
