"""Tests of exo_pneumatic.model.checks: the finite-number check of every settings dataclass."""

import dataclasses
import math

from exo_pneumatic.control import drive_control
from exo_pneumatic.model import checks
from exo_pneumatic.model.geometry import DriveGeometry
from exo_pneumatic.model.gravity import GravityModel
from exo_pneumatic.model.joints import default_spec
from exo_pneumatic.model.joints import JointSpec
from exo_pneumatic.plant import JointPlantParams
from exo_pneumatic.plant import Orifice
from exo_pneumatic.plant import ValveSupply
import numpy as np
import pytest


@pytest.mark.parametrize('value', [0, 1.5, -2, np.float64(0.25), np.int64(3), np.float32(1.0)])
def test_finite_returns_a_float(value):
    result = checks.finite('x', value)
    assert type(result) is float and result == float(value)


@pytest.mark.parametrize('value', [math.nan, math.inf, -math.inf, True, None, '1', [1.0]])
def test_finite_rejects_what_is_not_a_finite_number(value):
    with pytest.raises(ValueError, match=r'^x_pa must be a finite number, got '):
        checks.finite('x_pa', value)


@pytest.mark.parametrize('value, bounds, text', [
    (-1.0, {'minimum': 0.0}, 'x must be >= 0.0, got -1.0'),
    (0.0, {'minimum': 0.0, 'open_min': True}, 'x must be > 0.0, got 0.0'),
    (2.0, {'maximum': 1.0}, 'x must be <= 1.0, got 2.0'),
    (1.0, {'maximum': 1.0, 'open_max': True}, 'x must be < 1.0, got 1.0'),
])
def test_finite_bounds(value, bounds, text):
    with pytest.raises(ValueError) as error:
        checks.finite('x', value, **bounds)
    assert str(error.value) == text
    edge = bounds.get('minimum', bounds.get('maximum'))
    if not bounds.get('open_min') and not bounds.get('open_max'):
        assert checks.finite('x', edge, **bounds) == edge


def test_finite_fields_names_the_field_with_its_prefix():
    spec = default_spec('right_j5')
    with pytest.raises(ValueError, match=r'^right_j5\.mass_kg must be >= 0\.0'):
        dataclasses.replace(spec, mass_kg=-1.0)


@pytest.mark.parametrize('make, name', [
    (lambda: DriveGeometry(s1_m2=math.nan), 's1_m2'),
    (lambda: GravityModel(com_m=math.inf), 'com_m'),
    (lambda: JointSpec('left_j1', -0.1, 0.1, inertia_kgm2=True),
     r'left_j1\.inertia_kgm2'),
    (lambda: drive_control.DriveSettings(tolerance_pa=math.nan), 'tolerance_pa'),
    (lambda: ValveSupply(supply_pa=math.nan), 'supply_pa'),
    (lambda: JointPlantParams('j', coulomb_nm=math.nan), 'coulomb_nm'),
    (lambda: Orifice(math.nan), 'sonic_conductance_m3_s_pa'),
])
def test_every_settings_dataclass_uses_the_same_text(make, name):
    with pytest.raises(ValueError, match='^{} must be a finite number, got '.format(name)):
        make()
