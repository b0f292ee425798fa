"""
The gravity calibration's pure logic: the fit, the set points, the settle detection (no ROS).

The fit must recover the amplitude and the offset of ``m g l cos(theta - horizontal)`` from
noisy samples (also with a Coulomb friction torque of either sign, which approaching from
both sides cancels), and refuse what it cannot trust: too few points, angles too close
together, a residual above its bound (data that is no cosine), non-finite values.
"""

import math

from exo_pneumatic.control.gravity_calibration import approach_sequence
from exo_pneumatic.control.gravity_calibration import CalibrationError
from exo_pneumatic.control.gravity_calibration import fit_gravity
from exo_pneumatic.control.gravity_calibration import set_points
from exo_pneumatic.control.gravity_calibration import SettleConfig
from exo_pneumatic.control.gravity_calibration import SettleDetector
from exo_pneumatic.model.gravity import GravityModel
from exo_pneumatic.model.joints import default_spec
import numpy as np
import pytest


# J1 spans 0.26 rad: the offset shows only as the slope of a nearly constant torque, so
# 10 mN m of noise moves it by a few hundredths of a radian (the torque stays within 0.03 N m).
@pytest.mark.parametrize('joint, horizontal_rad, offset_tolerance_rad', [
    ('right_j3', 0.0, 0.01), ('right_j3', 0.15, 0.01), ('left_j5', -0.3, 0.01),
    ('right_j1', 0.05, 0.05)])
def test_the_fit_recovers_amplitude_and_offset_from_noisy_samples(joint, horizontal_rad,
                                                                  offset_tolerance_rad):
    spec = default_spec(joint)
    true = GravityModel(mass_kg=1.3 * spec.mass_kg, com_m=spec.com_m,
                        horizontal_rad=horizontal_rad)
    points = set_points(spec.lower_rad, spec.upper_rad, 5, 0.02)
    theta = np.repeat(points, 2)
    rng = np.random.default_rng(3)
    friction = np.tile([0.05, -0.05], len(points))  # from below, from above
    torque = true.compensation_nm(theta) + friction + rng.normal(0.0, 0.01, theta.size)
    fit = fit_gravity(theta, torque)
    assert fit.peak_torque_nm == pytest.approx(true.peak_torque_nm, rel=0.02)
    assert fit.horizontal_rad == pytest.approx(horizontal_rad, abs=offset_tolerance_rad)
    assert fit.mass_kg(spec.com_m) == pytest.approx(true.mass_kg, rel=0.02)
    assert fit.points == 10 and 0.04 < fit.residual_rms_nm < 0.07
    assert fit.residual_max_nm >= fit.residual_rms_nm
    assert np.allclose(fit.compensation_nm(theta), true.compensation_nm(theta), atol=0.03)


def test_the_fit_is_exact_on_exact_data():
    theta = np.linspace(-1.0, 1.0, 6)
    fit = fit_gravity(theta, 4.0 * np.cos(theta + 0.2))
    assert fit.peak_torque_nm == pytest.approx(4.0, abs=1e-12)
    assert fit.horizontal_rad == pytest.approx(-0.2, abs=1e-12)
    assert fit.residual_rms_nm < 1e-12


@pytest.mark.parametrize('theta, torque, match', [
    ([0.0, 0.5, 1.0], [1.0, 0.9, 0.5], 'too few points'),
    ([0.0, 0.01, 0.02, 0.03, 0.04], [1.0] * 5, 'span'),
    (np.linspace(-1, 1, 8), [4.0, -4.0] * 4, 'does not explain'),
    (np.linspace(-1, 1, 8), 4.0 * np.cos(np.linspace(-1, 1, 8)) + np.linspace(0, 1, 8),
     'does not explain'),
    ([0.0, 0.5, 1.0, math.nan], [1.0] * 4, 'non-finite'),
    ([0.0, 0.5, 1.0, 1.5], [1.0] * 3, '4 angles but 3 torques'),
])
def test_the_fit_rejects_bad_data(theta, torque, match):
    with pytest.raises(CalibrationError, match=match):
        fit_gravity(theta, torque)


def test_the_residual_bound_is_the_callers():
    theta = np.linspace(-1.0, 1.0, 8)
    torque = 4.0 * np.cos(theta) + np.tile([0.08, -0.08], 4)
    assert fit_gravity(theta, torque, max_residual_nm=0.1).residual_rms_nm == pytest.approx(
        0.08, abs=0.01)
    with pytest.raises(CalibrationError, match='above 0.050 N m'):
        fit_gravity(theta, torque, max_residual_nm=0.05)
    with pytest.raises(ValueError):
        fit_gravity(theta, torque, max_residual_nm=0.0)


def test_set_points_and_approaches_stay_in_the_range():
    points = set_points(-1.0, 1.0, 5, 0.1)
    assert points == pytest.approx([-0.9, -0.45, 0.0, 0.45, 0.9])
    moves = approach_sequence(points, 0.2, -1.0, 1.0)
    assert len(moves) == 10
    assert moves[0] == pytest.approx((-1.0, -0.9))  # clamped to the range
    assert moves[1] == pytest.approx((-0.7, -0.9))
    assert all(-1.0 <= via <= 1.0 for via, _ in moves)
    assert [point for _, point in moves] == pytest.approx(np.repeat(points, 2))
    for bad in ((-1.0, 1.0, 1, 0.1), (1.0, -1.0, 5, 0.1), (-1.0, 1.0, 5, 1.0)):
        with pytest.raises(ValueError):
            set_points(*bad)
    with pytest.raises(ValueError):
        approach_sequence(points, 0.0, -1.0, 1.0)


def test_the_settle_detector_waits_for_a_steady_window():
    detector = SettleDetector(SettleConfig(tolerance_rad=0.002, window_s=1.0, timeout_s=5.0))
    dt = 0.005
    rest = None
    t = 0.0
    while rest is None and t < 5.0:
        position = 0.5 * math.exp(-t / 0.3)  # a decaying approach to 0
        rest = detector.add(t, position, 2.0 + position)
        t += dt
    assert rest is not None
    # 0.5 exp(-t/0.3) moves less than 2 mrad in a second from t = 0.3 ln(0.5 (1 - e^-3.3)
    # / 0.002) = 1.65 s on; the window ends a second later.
    assert 2.6 < rest.settle_time_s < 2.75
    assert abs(rest.position_rad) < 0.002 and rest.torque_nm == pytest.approx(2.0, abs=0.002)
    assert not detector.timed_out(100.0)


def test_the_settle_detector_times_out_on_a_joint_that_keeps_moving():
    detector = SettleDetector(SettleConfig(tolerance_rad=0.002, window_s=1.0, timeout_s=3.0))
    t = 0.0
    while t < 3.5:
        assert detector.add(t, 0.01 * math.sin(2.0 * math.pi * t), 1.0) is None
        t += 0.005
    assert detector.timed_out(t)
    assert detector.band_rad == pytest.approx(0.02, abs=1e-3)


@pytest.mark.parametrize('values', [(0.0, 1.0, 5.0), (0.002, 1.0, 1.0), (0.002, math.nan, 5.0)])
def test_settle_config_rejects_bad_values(values):
    with pytest.raises(ValueError):
        SettleConfig(*values)
