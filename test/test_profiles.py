"""Tests of exo_pneumatic.model.profiles: the paper's pressure profiles A, B, C (section 3)."""

import dataclasses

from exo_pneumatic.model import profiles
from exo_pneumatic.model.geometry import DriveGeometry
from exo_pneumatic.model.geometry import PAPER_GEOMETRY
import pytest

P_ATM = 100e3
C = (804e-6 + 725e-6) * 0.032  # 4.8928e-5 N m / Pa
K_PER_PA = C * 0.032 / 0.0625  # stiffness per Pa of a closed line at x = 0 (both columns)
Q5 = P_ATM * C
Q_MAX = 11.3


def reference_point(name, point):
    """Return (a_open, b_open, pa, pb, torque, stiffness) of a point by the profile rule."""
    if point <= 5:
        step = (point - 1) / 4
        a_open = name == 'A'
        b_open = False
        pa = {'A': P_ATM, 'B': P_ATM, 'C': 200e3}[name]
        pb = {'A': P_ATM * (1 - step), 'B': P_ATM * (1 - step),
              'C': 200e3 - 100e3 * step}[name]
        torque = Q5 * step
    else:
        torque = Q5 + (Q_MAX - Q5) * (point - 5) / 5
        a_open = False
        b_open = name == 'B'
        pb = {'A': 0.0, 'B': P_ATM, 'C': 200e3}[name]
        pa = pb + torque / C
    stiffness = K_PER_PA * ((0.0 if a_open else pa) + (0.0 if b_open else pb))
    return a_open, b_open, pa, pb, torque, stiffness


REFERENCE = [(name, point) for name in 'ABC' for point in range(1, 11)]


@pytest.mark.parametrize('name, point', REFERENCE)
def test_every_point_matches_the_closed_forms(name, point):
    a_open, b_open, pa, pb, torque, stiffness = reference_point(name, point)
    p = profiles.profile(name)[point - 1]
    assert p.point == point
    assert (p.a_open, p.b_open) == (a_open, b_open)
    assert p.pa_pa == pytest.approx(pa, rel=1e-12, abs=1e-9)
    assert p.pb_pa == pytest.approx(pb, rel=1e-12, abs=1e-9)
    assert p.torque_nm == pytest.approx(torque, rel=1e-12, abs=1e-12)
    assert p.stiffness_nm_per_rad == pytest.approx(stiffness, rel=1e-12, abs=1e-12)
    assert p.phase == (1 if point <= 5 else 2)


@pytest.mark.parametrize('name, point, attr, value', [
    ('A', 1, 'stiffness_nm_per_rad', 2.5051136),
    ('A', 1, 'torque_nm', 0.0),
    ('A', 5, 'stiffness_nm_per_rad', 0.0),
    ('A', 5, 'torque_nm', 4.8928),
    ('A', 6, 'pa_pa', 126190.32047),
    ('A', 9, 'torque_nm', 10.01856),
    ('A', 10, 'torque_nm', 11.3),
    ('B', 5, 'stiffness_nm_per_rad', 2.5051136),
    ('B', 6, 'pa_pa', 226190.32047),
    ('B', 10, 'torque_nm', 11.3),
    ('C', 1, 'stiffness_nm_per_rad', 10.0204544),
    ('C', 5, 'stiffness_nm_per_rad', 7.5153408),
    ('C', 10, 'torque_nm', 11.3),
    ('C', 10, 'pa_pa', 430951.60235),
])
def test_literal_values(name, point, attr, value):
    assert getattr(profiles.profile(name)[point - 1], attr) == pytest.approx(value, abs=1e-5)


def test_point_5_of_a_is_exactly_zero_stiffness():
    p5 = profiles.profile('A')[4]
    assert p5.stiffness_nm_per_rad == 0.0
    assert p5.pb_pa == 0.0


@pytest.mark.parametrize('name, k_min', [('A', 0.0), ('B', 2.5051136), ('C', 7.5153408)])
def test_minimum_stiffness_is_at_point_5(name, k_min):
    table = profiles.profile(name)
    least = profiles.min_stiffness_point(table)
    assert least.point == 5
    assert least.stiffness_nm_per_rad == pytest.approx(k_min, abs=1e-12)
    assert all(p.stiffness_nm_per_rad > least.stiffness_nm_per_rad for p in table
               if p.point != 5)


@pytest.mark.parametrize('name', profiles.PROFILE_NAMES)
def test_torque_and_pressures_linear_within_each_phase(name):
    table = profiles.profile(name)
    torques = [p.torque_nm for p in table]
    step1 = torques[1] - torques[0]
    step2 = torques[6] - torques[5]
    for i in range(1, 5):
        assert torques[i] - torques[i - 1] == pytest.approx(step1, abs=1e-12)
        assert table[i].pb_pa - table[i - 1].pb_pa == pytest.approx(
            table[1].pb_pa - table[0].pb_pa, abs=1e-9)
    assert torques[5] - torques[4] == pytest.approx(step2, abs=1e-12)
    for i in range(6, 10):
        assert torques[i] - torques[i - 1] == pytest.approx(step2, abs=1e-12)
        assert table[i].pa_pa - table[i - 1].pa_pa == pytest.approx(step2 / C, rel=1e-9)
    assert torques[0] == 0.0
    assert torques[-1] == pytest.approx(11.3, abs=1e-12)


def test_open_lines_report_atmospheric_pressure():
    for name, table in profiles.all_profiles().items():
        for p in table:
            if p.a_open:
                assert p.pa_pa == P_ATM
            if p.b_open:
                assert p.pb_pa == P_ATM


def test_all_profiles_and_names():
    tables = profiles.all_profiles()
    assert tuple(tables) == profiles.PROFILE_NAMES == ('A', 'B', 'C')
    assert all(len(t) == 10 for t in tables.values())
    assert profiles.profile('b') == tables['B']
    with pytest.raises(dataclasses.FrozenInstanceError):
        tables['A'][0].torque_nm = 1.0


def test_torque_max_and_geometry_options():
    table = profiles.profile('A', torque_max_nm=8.0)
    assert table[-1].torque_nm == pytest.approx(8.0)
    assert table[4].torque_nm == pytest.approx(Q5)
    geometry = DriveGeometry(dead_volume_b_m3=30e-6, polytropic_n=1.4)
    soft = profiles.profile('A', geometry)
    col_b = 0.0625 + 30e-6 / (804e-6 + 725e-6)
    assert soft[0].stiffness_nm_per_rad == pytest.approx(1.4 * C * 0.032 * P_ATM / col_b)
    assert profiles.min_stiffness_point(soft).point == 5
    assert profiles.min_stiffness_point(profiles.profile('C', geometry)).point == 5


def test_deviation_from_a_point():
    p9 = profiles.profile('C')[8]
    x = 0.01
    pa = p9.pa_pa * 0.0625 / (0.0625 - x)
    pb = p9.pb_pa * 0.0625 / (0.0625 + x)
    assert p9.torque_at_nm(x) == pytest.approx((pa - pb) * C, rel=1e-12)
    assert p9.stiffness_at_nm_per_rad(x, PAPER_GEOMETRY) == pytest.approx(
        (pa / (0.0625 - x) + pb / (0.0625 + x)) * C * 0.032, rel=1e-12)


@pytest.mark.parametrize('kwargs, match', [
    ({'name': 'D'}, 'name must be one of'),
    ({'name': 3}, 'name must be one of'),
    ({'name': 'A', 'torque_max_nm': float('nan')}, 'torque_max_nm must be a finite number'),
    ({'name': 'A', 'torque_max_nm': 2.0}, 'torque_max_nm must be >= the point-5 torque'),
])
def test_invalid_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        profiles.profile(**kwargs)
