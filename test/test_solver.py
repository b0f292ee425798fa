"""Tests of exo_pneumatic.model.solver: the inverse drive model and the (Q, K) envelope."""

import math
import time

from exo_pneumatic.model import chamber
from exo_pneumatic.model import solver
from exo_pneumatic.model.geometry import DriveGeometry
from exo_pneumatic.model.geometry import PAPER_GEOMETRY
from hypothesis import given
from hypothesis import settings
from hypothesis import strategies as st
import numpy as np
import pytest

P_ATM = 100e3
C = (804e-6 + 725e-6) * 0.032  # 4.8928e-5 N m / Pa
K_PER_PA = C * 0.032 / 0.0625  # 2.5051136e-5 N m/rad per Pa of a closed line at x = 0
Q_MAX = 600e3 * C  # 29.3568 N m


def brute_force_stiffnesses(torque, floor, ceil, geometry=PAPER_GEOMETRY, n=2001):
    """Sample every feasible configuration's stiffness for ``torque`` (closed forms)."""
    d = torque / geometry.torque_per_pa
    k = geometry.polytropic_n * geometry.torque_per_pa * geometry.reel_radius_m
    col_a, col_b = geometry.column_a_m, geometry.column_b_m
    out = []
    if torque == 0.0:
        out.append(0.0)
    if floor <= P_ATM - d <= ceil:
        out.append(k * (P_ATM - d) / col_b)
    if floor <= P_ATM + d <= ceil:
        out.append(k * (P_ATM + d) / col_a)
    lo, hi = max(floor, floor - d), min(ceil, ceil - d)
    if lo <= hi:
        for pb in np.linspace(lo, hi, n):
            out.append(k * ((pb + d) / col_a + pb / col_b))
    return out


def check_config(config, torque, floor, ceil, geometry=PAPER_GEOMETRY):
    """Check that the configuration is feasible and gives what it reports."""
    assert chamber.torque_nm(config.pa0_pa, config.pb0_pa, 0.0, geometry, config.a_open,
                             config.b_open) == pytest.approx(torque, rel=1e-12, abs=1e-12)
    assert config.torque_nm == pytest.approx(torque, rel=1e-12, abs=1e-12)
    assert chamber.stiffness_nm_per_rad(config.pa0_pa, config.pb0_pa, 0.0, geometry,
                                        config.a_open, config.b_open) == \
        config.stiffness_nm_per_rad
    for is_open, p in ((config.a_open, config.pa0_pa), (config.b_open, config.pb0_pa)):
        if is_open:
            assert p == geometry.p_atm_pa
        else:
            assert floor <= p <= ceil


@pytest.mark.parametrize('torque, k_star, a_open, b_open, pa, pb, k', [
    # Hand-worked optima for the paper's drive, floor 0, ceiling 600 kPa.
    (0.0, 0.0, True, True, P_ATM, P_ATM, 0.0),
    (4.8928, 0.0, True, False, P_ATM, 0.0, 0.0),  # profile A point 5
    (-4.8928, 0.0, False, True, 0.0, P_ATM, 0.0),
    (5.0, 0.0, False, False, 5.0 / C, 0.0, 0.512 * 5.0),
    (-5.0, 0.0, False, False, 0.0, 5.0 / C, 0.512 * 5.0),
    (2.0, 0.0, False, False, 2.0 / C, 0.0, 0.512 * 2.0),
    (Q_MAX, 0.0, False, False, 600e3, 0.0, K_PER_PA * 600e3),
    (Q_MAX, 100.0, False, False, 600e3, 0.0, K_PER_PA * 600e3),
    (-Q_MAX, 0.0, False, False, 0.0, 600e3, K_PER_PA * 600e3),
    (0.0, 2.5051136, True, False, P_ATM, P_ATM, 2.5051136),  # one closed line beats two
    (0.0, 100.0, False, False, 600e3, 600e3, K_PER_PA * 1.2e6),
    # Both closed, p_b solving K* = K_PER_PA (2 p_b + Q / C).
    (5.0, 8.0, False, False, (8.0 / K_PER_PA + 5.0 / C) / 2, (8.0 / K_PER_PA - 5.0 / C) / 2,
     8.0),
])
def test_reference_solutions(torque, k_star, a_open, b_open, pa, pb, k):
    config = solver.solve(torque, k_star)
    assert (config.a_open, config.b_open) == (a_open, b_open)
    assert config.pa0_pa == pytest.approx(pa, rel=1e-9, abs=1e-6)
    assert config.pb0_pa == pytest.approx(pb, rel=1e-9, abs=1e-6)
    assert config.stiffness_nm_per_rad == pytest.approx(k, rel=1e-9, abs=1e-9)
    check_config(config, torque, 0.0, 600e3)


def test_lab_floor_least_stiffness_near_point_5():
    # With a 5 kPa floor, A's point 5 (b at full vacuum) is out of reach: b closes at the
    # floor and a closes too (K = K_PER_PA (p_a + p_b), p_a = p_b + Q / C).
    config = solver.solve(4.8928, 0.0, p_floor_pa=5e3)
    assert (config.a_open, config.b_open) == (False, False)
    assert config.pb0_pa == pytest.approx(5e3)
    assert config.stiffness_nm_per_rad == pytest.approx(K_PER_PA * (2 * 5e3 + 100e3))
    # ... unless the torque leaves room for b above the floor with a open.
    config = solver.solve(4.5, 0.0, p_floor_pa=5e3)
    assert (config.a_open, config.b_open) == (True, False)
    assert config.pb0_pa == pytest.approx(P_ATM - 4.5 / C)


def test_torque_range():
    assert solver.torque_range_nm() == pytest.approx((-Q_MAX, Q_MAX), rel=1e-15)
    assert solver.torque_range_nm(p_floor_pa=5e3, p_ceil_pa=400e3) == pytest.approx(
        (-395e3 * C, 395e3 * C))


@pytest.mark.parametrize('torque', [29.4, -30.0, 1e6])
def test_infeasible_torque_names_the_range(torque):
    with pytest.raises(solver.InfeasibleTorqueError, match=r'\[-29\.3568, 29\.3568\] N m'):
        solver.solve(torque)
    with pytest.raises(ValueError, match='infeasible'):
        solver.stiffness_range_nm_per_rad(torque)
    try:
        solver.solve(torque)
    except solver.InfeasibleTorqueError as exc:
        assert exc.q_max_nm == pytest.approx(Q_MAX)
        assert exc.torque_nm == torque


@pytest.mark.parametrize('kwargs, match', [
    ({'torque_nm': math.nan}, 'torque_nm must be finite'),
    ({'torque_nm': '5'}, 'torque_nm must be a number'),
    ({'torque_nm': 1.0, 'stiffness_nm_per_rad': -0.1}, 'stiffness_nm_per_rad must be >= 0'),
    ({'torque_nm': 1.0, 'stiffness_nm_per_rad': math.inf}, 'stiffness_nm_per_rad must be fin'),
    ({'torque_nm': 1.0, 'p_floor_pa': -1.0}, 'p_floor_pa must be >= 0'),
    ({'torque_nm': 1.0, 'p_ceil_pa': 0.0}, 'p_ceil_pa must be > p_floor_pa'),
    ({'torque_nm': 1.0, 'p_floor_pa': 150e3}, 'p_floor_pa must be <= p_atm'),
    ({'torque_nm': 1.0, 'p_ceil_pa': 90e3}, 'p_ceil_pa must be >= p_atm'),
    ({'torque_nm': 1.0, 'p_floor_pa': math.nan}, 'p_floor_pa must be finite'),
])
def test_invalid_requests(kwargs, match):
    with pytest.raises(ValueError, match=match):
        solver.solve(**kwargs)


geometries = st.one_of(
    st.just(PAPER_GEOMETRY),
    st.builds(DriveGeometry, polytropic_n=st.floats(1.0, 1.4),
              dead_volume_a_m3=st.floats(0.0, 4e-5), dead_volume_b_m3=st.floats(0.0, 4e-5)))


@settings(max_examples=120, deadline=None)
@given(fraction=st.floats(-1.0, 1.0), k_star=st.floats(0.0, 40.0),
       floor=st.sampled_from([0.0, 5e3, 30e3]), ceil=st.sampled_from([600e3, 300e3]),
       geometry=geometries)
def test_round_trip_and_optimality(fraction, k_star, floor, ceil, geometry):
    q_min, q_max = solver.torque_range_nm(geometry, floor, ceil)
    torque = fraction * q_max
    config = solver.solve(torque, k_star, geometry, floor, ceil)
    check_config(config, torque, floor, ceil, geometry)
    k_lo, k_hi = solver.stiffness_range_nm_per_rad(torque, geometry, floor, ceil)
    assert k_lo - 1e-9 <= config.stiffness_nm_per_rad <= k_hi + 1e-9
    samples = brute_force_stiffnesses(torque, floor, ceil, geometry)
    best = min(abs(k - k_star) for k in samples)
    assert abs(config.stiffness_nm_per_rad - k_star) <= best + 1e-9
    assert min(samples) == pytest.approx(k_lo, rel=1e-9, abs=1e-9)
    assert max(samples) == pytest.approx(k_hi, rel=1e-9, abs=1e-9)


@settings(max_examples=60, deadline=None)
@given(fraction=st.floats(-1.0, 1.0))
def test_least_stiffness_request(fraction):
    torque = fraction * Q_MAX
    config = solver.solve(torque)
    k_min, _ = solver.stiffness_range_nm_per_rad(torque)
    assert config.stiffness_nm_per_rad == pytest.approx(k_min, abs=1e-9)
    # Closed form of the least stiffness for the paper's drive (floor 0): below p_atm c a
    # vacuum line against an open one or two closed lines with one at 0 Pa, above that only
    # the latter.
    q = abs(torque)
    expected = min(0.512 * q, 0.512 * (Q_MAX / 6 - q)) if q <= Q_MAX / 6 else 0.512 * q
    assert config.stiffness_nm_per_rad == pytest.approx(expected, abs=1e-9)


def test_envelope_shape_and_monotonicity():
    env = solver.envelope(n_points=121)
    torque = env['torque_nm']
    k_min = env['stiffness_min_nm_per_rad']
    k_max = env['stiffness_max_nm_per_rad']
    assert set(env) == {'torque_nm', 'stiffness_min_nm_per_rad', 'stiffness_max_nm_per_rad'}
    assert all(isinstance(v, np.ndarray) and v.shape == (121,) for v in env.values())
    assert torque[0] == pytest.approx(-Q_MAX) and torque[-1] == pytest.approx(Q_MAX)
    assert np.all(np.diff(torque) > 0.0)
    assert torque[60] == 0.0 and k_min[60] == 0.0
    assert k_max[60] == pytest.approx(K_PER_PA * 1.2e6)
    assert np.all(k_min <= k_max + 1e-12)
    # Equal at the torque limits (a single configuration), symmetric for equal columns.
    assert k_min[0] == pytest.approx(k_max[0]) and k_min[-1] == pytest.approx(k_max[-1])
    np.testing.assert_allclose(k_min, k_min[::-1], atol=1e-9)
    np.testing.assert_allclose(k_max, k_max[::-1], atol=1e-9)
    # K max falls as |Q| grows; K min rises with |Q| once a vacuum line against an open one
    # can no longer give the torque (|Q| > p_atm c).
    pos = torque >= 0.0
    assert np.all(np.diff(k_max[pos]) <= 1e-12)
    beyond = torque > P_ATM * C
    assert np.all(np.diff(k_min[beyond]) >= -1e-12)
    for q, lo, hi in zip(torque[::10], k_min[::10], k_max[::10]):
        assert (lo, hi) == pytest.approx(solver.stiffness_range_nm_per_rad(float(q)))


def test_envelope_limits_and_validation():
    env = solver.envelope(p_floor_pa=5e3, p_ceil_pa=400e3, n_points=11)
    assert env['torque_nm'][-1] == pytest.approx(395e3 * C)
    assert env['stiffness_min_nm_per_rad'][5] == 0.0
    with pytest.raises(ValueError, match='n_points'):
        solver.envelope(n_points=1)


def test_config_dataclass():
    config = solver.solve(5.0, 3.0)
    assert config.closed_lines == 2
    assert solver.solve(0.0).closed_lines == 0
    assert solver.solve(4.8928).closed_lines == 1


def test_solve_is_fast_enough_for_a_control_loop():
    start = time.perf_counter()
    for i in range(2000):
        solver.solve(-20.0 + 0.02 * i, 0.005 * i)
    assert time.perf_counter() - start < 2.0  # >= 1000 solves per second
