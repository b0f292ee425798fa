"""Tests of exo_pneumatic.model.gravity: Q_g, eq. 19 and the transparency figure of merit."""

import dataclasses
import math

from exo_pneumatic.model import gravity
from exo_pneumatic.model.geometry import DriveGeometry
from hypothesis import given
from hypothesis import settings
from hypothesis import strategies as st
import numpy as np
import pytest

C = (804e-6 + 725e-6) * 0.032
MGL = 2.0 * 9.80665 * 0.25493


def test_default_is_the_papers_example():
    model = gravity.GravityModel()
    assert (model.mass_kg, model.com_m, model.horizontal_rad, model.g_m_s2) == (
        2.0, 0.25493, 0.0, 9.80665)
    assert model.torque_nm(0.0) == pytest.approx(-5.000, abs=5e-4)
    assert model.compensation_nm(0.0) == pytest.approx(5.000, abs=5e-4)
    assert model.stiffness_nm_per_rad(0.0) == 0.0


@pytest.mark.parametrize('theta, horizontal', [
    (0.0, 0.0), (0.3, 0.0), (-0.436, 0.0), (1.2, 0.5), (math.pi / 2, 0.0), (-2.0, -0.7),
])
def test_reference_values(theta, horizontal):
    model = gravity.GravityModel(horizontal_rad=horizontal)
    assert model.torque_nm(theta) == pytest.approx(-MGL * math.cos(theta - horizontal),
                                                   abs=1e-12)
    assert model.compensation_nm(theta) == pytest.approx(-model.torque_nm(theta), abs=1e-12)
    assert model.stiffness_nm_per_rad(theta) == pytest.approx(
        MGL * math.sin(theta - horizontal), abs=1e-12)


@settings(max_examples=60, deadline=None)
@given(theta=st.floats(-3.0, 3.0), mass=st.floats(0.0, 10.0), com=st.floats(0.0, 0.6),
       horizontal=st.floats(-1.5, 1.5))
def test_stiffness_is_the_derivative_of_the_gravity_torque(theta, mass, com, horizontal):
    model = gravity.GravityModel(mass_kg=mass, com_m=com, horizontal_rad=horizontal)
    h = 1e-6
    numeric = (model.torque_nm(theta + h) - model.torque_nm(theta - h)) / (2 * h)
    assert model.stiffness_nm_per_rad(theta) == pytest.approx(numeric, rel=1e-6, abs=1e-7)


def test_vectorised_and_scalar_types():
    model = gravity.GravityModel()
    theta = np.linspace(-1.0, 1.0, 7)
    np.testing.assert_allclose(model.torque_nm(theta), -MGL * np.cos(theta), atol=1e-12)
    np.testing.assert_allclose(model.stiffness_nm_per_rad(theta), MGL * np.sin(theta),
                               atol=1e-12)
    assert type(model.torque_nm(0.2)) is float
    assert type(model.torque_nm(np.float64(0.2))) is float
    assert type(model.compensation_nm(np.array(0.2))) is float


@pytest.mark.parametrize('kwargs, match', [
    ({'mass_kg': -1.0}, 'mass_kg must be >= 0'),
    ({'com_m': -0.1}, 'com_m must be >= 0'),
    ({'g_m_s2': 0.0}, 'g_m_s2 must be > 0'),
    ({'horizontal_rad': math.nan}, 'horizontal_rad must be a finite number'),
    ({'mass_kg': 'two'}, 'mass_kg must be a finite number'),
])
def test_invalid_model(kwargs, match):
    with pytest.raises(ValueError, match=match):
        gravity.GravityModel(**kwargs)


def test_model_is_frozen_and_angles_validated():
    model = gravity.GravityModel()
    with pytest.raises(dataclasses.FrozenInstanceError):
        model.mass_kg = 3.0
    with pytest.raises(ValueError, match='theta_rad must be finite'):
        model.torque_nm(math.nan)
    with pytest.raises(ValueError, match='theta_rad must be finite'):
        model.stiffness_nm_per_rad(np.array([0.0, math.inf]))
    with pytest.raises(ValueError, match='q_rad must be a number'):
        gravity.interaction_torque_nm(None, model, 1e5, 0.0)


def test_interaction_torque_profile_a_point_5():
    """Vacuum b against an open a: Q_p is constant, Q_h = c p_atm - m g l cos(q) (Figure 8)."""
    q = np.linspace(-0.436, 0.436, 11)
    q_h = gravity.interaction_torque_nm(q, gravity.GravityModel(), None, 0.0, a_open=True)
    np.testing.assert_allclose(q_h, C * 100e3 - MGL * np.cos(q), atol=1e-12)
    assert type(gravity.interaction_torque_nm(0.1, gravity.GravityModel(), None, 0.0,
                                              a_open=True)) is float


def test_interaction_torque_profile_c_point_5_and_set_angle():
    """Both closed (200, 100 kPa): Q_p from eq. 7, 10 with x = q r (Figure 9)."""
    q = np.linspace(-0.436, 0.436, 11)
    x = q * 0.032
    q_p = (200e3 * 0.0625 / (0.0625 - x) - 100e3 * 0.0625 / (0.0625 + x)) * C
    model = gravity.GravityModel(horizontal_rad=0.2)
    q_h = gravity.interaction_torque_nm(q, model, 200e3, 100e3, theta_set_rad=0.5)
    np.testing.assert_allclose(q_h, q_p - MGL * np.cos(0.5 + q - 0.2), atol=1e-12)


def test_transparency_profile_a_far_below_c():
    model = gravity.GravityModel()
    q = np.linspace(-0.436, 0.436, 201)
    x = q * 0.032
    q_h_a = C * 100e3 - MGL * np.cos(q)
    q_h_c = (200e3 * 0.0625 / (0.0625 - x) - 100e3 * 0.0625 / (0.0625 + x)) * C - \
        MGL * np.cos(q)
    a = gravity.transparency(model, None, 0.0, a_open=True)
    c = gravity.transparency(model, 200e3, 100e3)
    assert a['rms_nm'] == pytest.approx(math.sqrt(np.mean(q_h_a ** 2)), rel=1e-12)
    assert a['max_abs_nm'] == pytest.approx(np.max(np.abs(q_h_a)), rel=1e-12)
    assert c['rms_nm'] == pytest.approx(math.sqrt(np.mean(q_h_c ** 2)), rel=1e-12)
    assert c['max_abs_nm'] == pytest.approx(np.max(np.abs(q_h_c)), rel=1e-12)
    assert a['mean_nm'] == pytest.approx(np.mean(q_h_a), rel=1e-12)
    # Literal values: A's worst case at the range ends, C's at +0.436 rad.
    assert a['max_abs_nm'] == pytest.approx(4.8928 - MGL * math.cos(0.436), abs=1e-9)
    assert 0.35 < a['max_abs_nm'] < 0.37
    assert 4.0 < c['max_abs_nm'] < 4.1
    assert c['rms_nm'] > 10 * a['rms_nm']


def test_transparency_generalised_geometry_and_validation():
    model = gravity.GravityModel()
    soft = gravity.transparency(model, 200e3, 100e3,
                                geometry=DriveGeometry(dead_volume_a_m3=1e-4,
                                                       dead_volume_b_m3=1e-4))
    stiff = gravity.transparency(model, 200e3, 100e3)
    assert soft['rms_nm'] < stiff['rms_nm']
    with pytest.raises(ValueError, match='q_max_rad'):
        gravity.transparency(model, 1e5, 0.0, q_max_rad=0.0)
    with pytest.raises(ValueError, match='n_points'):
        gravity.transparency(model, 1e5, 0.0, n_points=1)
    with pytest.raises(ValueError, match='x_m must lie strictly inside'):
        gravity.transparency(model, 1e5, 0.0, q_max_rad=2.0)
