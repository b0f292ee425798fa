"""Tests of exo_pneumatic.model.chamber against the paper's closed forms (eq. 2-18)."""

import dataclasses
import math

from exo_pneumatic.model import chamber
from exo_pneumatic.model.geometry import DriveGeometry
from exo_pneumatic.model.geometry import PAPER_GEOMETRY
from hypothesis import given
from hypothesis import settings
from hypothesis import strategies as st
import numpy as np
import pytest

# The paper's drive, written out by hand (not read from the code under test).
S1, S2, R, L, X0, P_ATM = 804e-6, 725e-6, 0.032, 0.125, 0.0625, 100e3
AREA = S1 + S2
C = AREA * R  # 4.8928e-5 N m / Pa


def paper_pa(pa0, x):
    """Eq. 6."""
    return pa0 * X0 / (X0 - x)


def paper_pb(pb0, x):
    """Eq. 9."""
    return pb0 * (L - X0) / (L - X0 + x)


def paper_torque(pa0, pb0, x, a_open=False, b_open=False):
    """Eq. 2 with eq. 7, 10 (closed) or 11, 12 (open)."""
    q_pa = P_ATM * C if a_open else pa0 * X0 / (X0 - x) * C
    q_pb = P_ATM * C if b_open else pb0 * (L - X0) / (L - X0 + x) * C
    return q_pa - q_pb


def paper_stiffness(pa0, pb0, x, a_open=False, b_open=False):
    """Magnitudes of eq. 15 and 16 (17, 18 for an open line), added."""
    k_a = 0.0 if a_open else pa0 * X0 / (X0 - x) ** 2 * AREA * R ** 2
    k_b = 0.0 if b_open else pb0 * (L - X0) / (L - X0 + x) ** 2 * AREA * R ** 2
    return k_a + k_b


REFERENCE = [
    # (pa0, pb0, x, a_open, b_open)
    (100e3, 100e3, 0.0, True, False),
    (100e3, 0.0, 0.0, True, False),
    (100e3, 100e3, 0.0, False, False),
    (200e3, 100e3, 0.0, False, False),
    (200e3, 100e3, 0.014, False, False),
    (200e3, 100e3, -0.014, False, False),
    (126190.32, 0.0, 0.01, False, False),
    (330951.6, 100e3, -0.007, False, True),
    (0.0, 250e3, 0.03, False, False),
    (600e3, 0.0, -0.05, False, False),
    (50e3, 50e3, 0.002, True, True),
]


@pytest.mark.parametrize('pa0, pb0, x, a_open, b_open', REFERENCE)
def test_reference_values_match_closed_forms(pa0, pb0, x, a_open, b_open):
    assert chamber.torque_nm(pa0, pb0, x, a_open=a_open, b_open=b_open) == pytest.approx(
        paper_torque(pa0, pb0, x, a_open, b_open), rel=1e-12, abs=1e-12)
    assert chamber.stiffness_nm_per_rad(pa0, pb0, x, a_open=a_open, b_open=b_open) == \
        pytest.approx(paper_stiffness(pa0, pb0, x, a_open, b_open), rel=1e-12, abs=1e-12)


@pytest.mark.parametrize('pa0, pb0, x, a_open, b_open, torque, stiffness', [
    # Literal numbers worked out by hand for the paper's drive.
    (100e3, 100e3, 0.0, True, False, 0.0, 2.5051136),   # profile A point 1
    (100e3, 0.0, 0.0, True, False, 4.8928, 0.0),        # profile A point 5
    (100e3, 0.0, 0.0, False, False, 4.8928, 2.5051136),  # profile B point 5
    (200e3, 100e3, 0.0, False, False, 4.8928, 7.5153408),  # profile C point 5
    (0.0, 0.0, 0.0, False, False, 0.0, 0.0),
    (600e3, 0.0, 0.0, False, False, 29.3568, 15.0306816),
])
def test_literal_reference_values(pa0, pb0, x, a_open, b_open, torque, stiffness):
    assert chamber.torque_nm(pa0, pb0, x, a_open=a_open, b_open=b_open) == pytest.approx(
        torque, abs=1e-12)
    assert chamber.stiffness_nm_per_rad(pa0, pb0, x, a_open=a_open, b_open=b_open) == \
        pytest.approx(stiffness, abs=1e-12)


def test_profile_c_point_5_at_full_deviation():
    # p_a = 200 kPa * 62.5 / 48.5, p_b = 100 kPa * 62.5 / 76.5.
    expected = (200e3 * 62.5 / 48.5 - 100e3 * 62.5 / 76.5) * C
    assert expected == pytest.approx(8.6129, abs=1e-4)
    assert chamber.torque_nm(200e3, 100e3, 0.014) == pytest.approx(expected, rel=1e-13)


def test_closed_pressures_reduce_to_eq_6_and_9():
    x = np.linspace(-0.06, 0.06, 41)
    for p0 in (0.0, 5e3, 100e3, 600e3):
        np.testing.assert_allclose(chamber.closed_pressure_a_pa(p0, x), paper_pa(p0, x),
                                   rtol=1e-14, atol=0.0)
        np.testing.assert_allclose(chamber.closed_pressure_b_pa(p0, x), paper_pb(p0, x),
                                   rtol=1e-14, atol=0.0)


def test_default_geometry_reduces_to_eq_7_10_15_16():
    x = np.linspace(-0.06, 0.06, 41)
    pa0, pb0 = 230e3, 40e3
    np.testing.assert_allclose(chamber.torque_nm(pa0, pb0, x), paper_torque(pa0, pb0, x),
                               rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(chamber.stiffness_nm_per_rad(pa0, pb0, x),
                               paper_stiffness(pa0, pb0, x), rtol=1e-13)
    explicit = DriveGeometry(polytropic_n=1.0, dead_volume_a_m3=0.0, dead_volume_b_m3=0.0)
    np.testing.assert_array_equal(chamber.torque_nm(pa0, pb0, x, explicit),
                                  chamber.torque_nm(pa0, pb0, x))


def test_open_line_is_atmospheric_and_ignores_its_p0():
    for x in (-0.02, 0.0, 0.013):
        assert chamber.torque_nm(None, 0.0, x, a_open=True) == pytest.approx(P_ATM * C)
        assert chamber.torque_nm(123.0, 0.0, x, a_open=True) == pytest.approx(P_ATM * C)
        assert chamber.stiffness_nm_per_rad(None, 0.0, x, a_open=True) == 0.0
        assert chamber.stiffness_nm_per_rad(200e3, None, x, b_open=True) == pytest.approx(
            paper_stiffness(200e3, 0.0, x, b_open=True))
        assert chamber.torque_nm(None, None, x, a_open=True, b_open=True) == 0.0


def generalised_pressures(pa0, pb0, x, n, va, vb):
    """Eq. 3 with ``p V^n`` and a dead volume per chamber, written from the volumes."""
    pa = pa0 * ((X0 * AREA + va) / ((X0 - x) * AREA + va)) ** n
    pb = pb0 * (((L - X0) * AREA + vb) / ((L - X0 + x) * AREA + vb)) ** n
    return pa, pb


@pytest.mark.parametrize('n, va, vb', [(1.4, 0.0, 0.0), (1.0, 20e-6, 0.0), (1.2, 5e-6, 40e-6)])
def test_generalised_model_matches_volume_form(n, va, vb):
    geometry = DriveGeometry(polytropic_n=n, dead_volume_a_m3=va, dead_volume_b_m3=vb)
    x = np.linspace(-0.06, 0.06, 25)
    pa, pb = generalised_pressures(300e3, 60e3, x, n, va, vb)
    np.testing.assert_allclose(chamber.closed_pressure_a_pa(300e3, x, geometry), pa, rtol=1e-13)
    np.testing.assert_allclose(chamber.closed_pressure_b_pa(60e3, x, geometry), pb, rtol=1e-13)
    np.testing.assert_allclose(chamber.torque_nm(300e3, 60e3, x, geometry), (pa - pb) * C,
                               rtol=1e-12, atol=1e-12)
    # Dead volume softens, the adiabatic exponent stiffens (at x = 0: K ~ n / column).
    k = chamber.stiffness_nm_per_rad(300e3, 60e3, 0.0, geometry)
    expected = n * C * R * (300e3 / (X0 + va / AREA) + 60e3 / (L - X0 + vb / AREA))
    assert k == pytest.approx(expected, rel=1e-13)


geometries = st.builds(
    DriveGeometry,
    polytropic_n=st.floats(1.0, 1.67),
    dead_volume_a_m3=st.one_of(st.just(0.0), st.floats(0.0, 5e-5)),
    dead_volume_b_m3=st.one_of(st.just(0.0), st.floats(0.0, 5e-5)),
)
pressures = st.floats(0.0, 600e3)


@settings(max_examples=150, deadline=None)
@given(pa0=pressures, pb0=pressures, x=st.floats(-0.05, 0.05), geometry=geometries,
       a_open=st.booleans(), b_open=st.booleans())
def test_stiffness_is_the_derivative_of_torque(pa0, pb0, x, geometry, a_open, b_open):
    h = 1e-5  # rad
    r = geometry.reel_radius_m

    def torque(q):
        return chamber.torque_nm(pa0, pb0, q * r, geometry, a_open, b_open)

    q = x / r
    numeric = (torque(q + h) - torque(q - h)) / (2 * h)
    k = chamber.stiffness_nm_per_rad(pa0, pb0, x, geometry, a_open, b_open)
    assert k >= 0.0
    assert k == pytest.approx(numeric, rel=1e-6, abs=1e-6)
    pa, pb = chamber.line_pressures_pa(pa0, pb0, x, geometry, a_open, b_open)
    assert chamber.stiffness_at_pressures_nm_per_rad(pa, pb, x, geometry, a_open, b_open) == \
        pytest.approx(k, rel=1e-12, abs=1e-12)
    assert chamber.torque_at_pressures_nm(pa, pb, geometry) == pytest.approx(
        torque(q), rel=1e-12, abs=1e-12)


@settings(max_examples=100, deadline=None)
@given(pa0=pressures, pb0=pressures, x=st.floats(-0.062, 0.062), geometry=geometries)
def test_trapped_pressures_invert_eq_6_and_9(pa0, pb0, x, geometry):
    pa = chamber.closed_pressure_a_pa(pa0, x, geometry)
    pb = chamber.closed_pressure_b_pa(pb0, x, geometry)
    back_a, back_b = chamber.trapped_pressures_pa(pa, pb, x, geometry)
    assert back_a == pytest.approx(pa0, rel=1e-12, abs=1e-9)
    assert back_b == pytest.approx(pb0, rel=1e-12, abs=1e-9)


def test_figure_7_ranges():
    """Q_p over x in [-0.014, 0.014] m from points 1, 5, 9: profile A varies least."""
    x = np.linspace(-0.014, 0.014, 57)
    p5 = P_ATM * C
    p9 = p5 + 4 * (11.3 - p5) / 5
    # (a_open, pa0, pb0, b_open) of points 1, 5, 9 by the profiles' rule.
    points = {
        'A': [(True, P_ATM, P_ATM, False), (True, P_ATM, 0.0, False),
              (False, p9 / C, 0.0, False)],
        'B': [(False, P_ATM, P_ATM, False), (False, P_ATM, 0.0, False),
              (False, P_ATM + p9 / C, P_ATM, True)],
        'C': [(False, 200e3, 200e3, False), (False, 200e3, P_ATM, False),
              (False, 200e3 + p9 / C, 200e3, False)],
    }
    spans = {}
    for name, cases in points.items():
        for i, (a_open, pa0, pb0, b_open) in enumerate(cases):
            q = chamber.torque_nm(pa0, pb0, x, a_open=a_open, b_open=b_open)
            assert q[28] == pytest.approx([0.0, p5, p9][i], abs=1e-12)
            assert np.all(np.diff(q) >= 0.0)
            spans[name, i] = q[-1] - q[0]
    for i in range(3):
        assert spans['A', i] < spans['B', i] < spans['C', i]
    assert spans['A', 1] == 0.0  # point 5 of A: vacuum against an open line, no stiffness
    assert spans['C', 2] == pytest.approx(
        paper_torque(200e3 + p9 / C, 200e3, 0.014) - paper_torque(200e3 + p9 / C, 200e3, -0.014))
    assert 13.9 < spans['C', 2] < 14.1


@settings(max_examples=150, deadline=None)
@given(pa=pressures, pb=pressures, x=st.floats(-0.062, 0.062), geometry=geometries,
       a_open=st.booleans(), b_open=st.booleans())
def test_float_inputs_give_the_results_of_other_scalars(pa, pb, x, geometry, a_open, b_open):
    """Python floats take an inline path; numpy scalars the general one: the same bits."""
    calls = [
        (chamber.closed_pressure_a_pa, (pa, x, geometry)),
        (chamber.closed_pressure_b_pa, (pb, x, geometry)),
        (chamber.torque_at_pressures_nm, (pa, pb, geometry)),
        (chamber.torque_nm, (pa, pb, x, geometry, a_open, b_open)),
        (chamber.stiffness_nm_per_rad, (pa, pb, x, geometry, a_open, b_open)),
        (chamber.stiffness_at_pressures_nm_per_rad, (pa, pb, x, geometry, a_open, b_open)),
    ]
    for function, args in calls:
        fast = function(*args)
        general = function(*[np.float64(a) if type(a) is float else a for a in args])
        assert type(fast) is float and type(general) is float
        assert fast == general, function.__name__


@pytest.mark.parametrize('centre', [0.0, 0.3, -0.2])
def test_chamber_volumes_are_eq_5_and_8_with_the_dead_volumes(centre):
    geometry = DriveGeometry(dead_volume_a_m3=2e-5, dead_volume_b_m3=1e-5)
    r = geometry.reel_radius_m
    for q in (centre - 0.4, centre, centre + 0.25):
        x = (q - centre) * r
        v_a, v_b = geometry.chamber_volumes_m3(q, centre)
        assert v_a == pytest.approx(AREA * (X0 - x) + 2e-5, rel=1e-12)
        assert v_b == pytest.approx(AREA * (L - X0 + x) + 1e-5, rel=1e-12)
    slope_a, base_a, slope_b, base_b = geometry.volume_coefficients(centre)
    assert (slope_a, slope_b) == (-AREA * r, AREA * r)
    assert geometry.chamber_volumes_m3(0.1, centre) == (slope_a * 0.1 + base_a,
                                                        slope_b * 0.1 + base_b)


def test_derived_geometry_is_computed_once_and_read_only():
    geometry = DriveGeometry(polytropic_n=1.3, dead_volume_a_m3=2e-5, dead_volume_b_m3=1e-5)
    assert geometry.area_m2 == AREA and geometry.torque_per_pa == C
    assert geometry.column_a_m == X0 + 2e-5 / AREA
    assert geometry.column_b_m == L - X0 + 1e-5 / AREA
    assert (geometry.x_min_m, geometry.x_max_m) == (-(L - X0), X0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        geometry.column_a_m = 1.0
    for x_set in (0.001, -0.03, 0.0624, -0.0624, 1e-18):
        shifted = geometry.shifted(x_set)
        expected = dataclasses.replace(geometry, x0_m=geometry.x0_m - x_set)
        assert shifted == expected
        assert vars(shifted) == vars(expected)  # the fields and every derived value
    assert geometry.shifted(0.0) is geometry
    for x_set in (0.0625, -0.0625, math.nan):
        with pytest.raises(ValueError, match='x_set_m must lie inside the stroke'):
            geometry.shifted(x_set)


def test_scalar_and_array_types():
    assert type(chamber.torque_nm(200e3, 100e3, 0.01)) is float
    assert type(chamber.torque_nm(200000, 100000, 0)) is float
    assert type(chamber.torque_nm(np.float64(2e5), 1e5, np.float64(0.0))) is float
    assert type(chamber.stiffness_nm_per_rad(np.array(2e5), 1e5)) is float
    assert type(chamber.closed_pressure_a_pa(1e5, 0.0)) is float
    pa, pb = chamber.trapped_pressures_pa(1e5, 1e5, 0.01)
    assert type(pa) is float and type(pb) is float
    out = chamber.torque_nm(np.array([[1e5], [2e5]]), np.array([0.0, 5e4, 1e5]), 0.0)
    assert out.shape == (2, 3)
    np.testing.assert_allclose(out, (np.array([[1e5], [2e5]]) - [0.0, 5e4, 1e5]) * C)
    k = chamber.stiffness_nm_per_rad(1e5, 1e5, np.array([0.0, 0.01]), a_open=True)
    assert k.shape == (2,)
    assert chamber.stiffness_at_pressures_nm_per_rad(1e5, 1e5, np.zeros(3)).shape == (3,)


@pytest.mark.parametrize('call, match', [
    (lambda: chamber.closed_pressure_a_pa(-1.0, 0.0), 'p0_pa must be >= 0'),
    (lambda: chamber.closed_pressure_b_pa(math.nan, 0.0), 'p0_pa must be finite'),
    (lambda: chamber.closed_pressure_a_pa(math.inf, 0.0), 'p0_pa must be finite'),
    (lambda: chamber.closed_pressure_a_pa(1e5, 0.0625), 'x_m must lie strictly inside'),
    (lambda: chamber.closed_pressure_b_pa(1e5, -0.0625), 'x_m must lie strictly inside'),
    (lambda: chamber.torque_nm(1e5, 1e5, math.nan), 'x_m must be finite'),
    (lambda: chamber.torque_nm(-5.0, 1e5), 'pa0_pa must be >= 0'),
    (lambda: chamber.torque_nm(1e5, np.array([1e5, -1.0])), 'pb0_pa must be >= 0'),
    (lambda: chamber.torque_nm(1e5, 1e5, np.array([0.0, 0.07])), 'x_m must lie strictly'),
    (lambda: chamber.stiffness_nm_per_rad(None, 1e5), 'pa0_pa must be a number'),
    (lambda: chamber.stiffness_nm_per_rad(1e5, 'abc'), 'pb0_pa must be a number'),
    (lambda: chamber.torque_at_pressures_nm(1e5, -2.0), 'pb_pa must be >= 0'),
    (lambda: chamber.torque_at_pressures_nm(np.array([np.nan]), 0.0), 'pa_pa must be finite'),
    (lambda: chamber.stiffness_at_pressures_nm_per_rad(-1.0, 0.0), 'pa_pa must be >= 0'),
    (lambda: chamber.trapped_pressures_pa(1e5, 1e5, 0.1), 'x_m must lie strictly inside'),
])
def test_invalid_inputs_raise_value_error(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def test_stroke_limit_uses_the_geometric_stroke_even_with_dead_volume():
    geometry = dataclasses.replace(PAPER_GEOMETRY, dead_volume_a_m3=1e-4)
    assert geometry.column_a_m > geometry.x_max_m
    assert chamber.torque_nm(1e5, 1e5, 0.0624, geometry) > 0.0
    with pytest.raises(ValueError, match='x_m must lie strictly inside'):
        chamber.torque_nm(1e5, 1e5, 0.0625, geometry)
