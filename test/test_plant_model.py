"""Tests of the simulated plant's physics: ISO 6358 valves, chamber gas, arm, faults."""

import math

from exo_pneumatic.model.geometry import DriveGeometry
from exo_pneumatic.model.gravity import GravityModel
from exo_pneumatic.model.valve_codes import ATMOSPHERE
from exo_pneumatic.model.valve_codes import CLOSED
from exo_pneumatic.model.valve_codes import SUPPLY
from exo_pneumatic.model.valve_codes import VACUUM
from exo_pneumatic.model.valve_codes import validate_code
from exo_pneumatic.model.valve_codes import VALVE_NAMES
from exo_pneumatic.plant.integrator import PneumaticPlant
from exo_pneumatic.plant.physical_parameters import JointPlantParams
from exo_pneumatic.plant.physical_parameters import ValveSupply
from exo_pneumatic.plant.valves import Orifice
from exo_pneumatic.plant.valves import orifice_flow
from exo_pneumatic.plant.valves import orifice_flows
from exo_pneumatic.plant.valves import signed_flow_kg_s
import numpy as np
import pytest

# Paper drive, by hand: A = s1 + s2, r, chamber columns at X0 (no dead volume).
AREA = 804e-6 + 725e-6
R = 0.032
COL_A = 0.0625
COL_B = 0.125 - 0.0625
RT = 287.0 * 293.15
RHO0 = 1.185
NO_GRAVITY = GravityModel(mass_kg=0.0)


def joint(name='j', **kwargs):
    return JointPlantParams(name, **kwargs)


def plant(*joints, **kwargs):
    return PneumaticPlant(joints or (joint(),), **kwargs)


# ----------------------------------------------------------------------------- valves


def test_valve_codes():
    assert (CLOSED, SUPPLY, VACUUM, ATMOSPHERE) == (0, 1, 2, 3)
    assert VALVE_NAMES == {0: 'closed', 1: 'supply', 2: 'vacuum', 3: 'atmosphere'}
    for code in range(4):
        assert validate_code(code) == code
    assert validate_code(np.uint8(2)) == 2
    assert type(validate_code(np.uint8(2))) is int


@pytest.mark.parametrize('code', [-1, 4, 255, 1.0, True, '1', None])
def test_validate_code_rejects(code):
    with pytest.raises(ValueError, match='line_a'):
        validate_code(code, 'line_a')


C_TEST = 1.0e-9


@pytest.mark.parametrize('p_up, p_down, t_k, expected', [
    # choked (r <= 0.3): C p_up rho0 sqrt(T0/T)
    (600e3, 100e3, 293.15, C_TEST * 600e3 * RHO0),
    (600e3, 0.0, 293.15, C_TEST * 600e3 * RHO0),
    (100e3, 30e3, 293.15, C_TEST * 100e3 * RHO0),
    (600e3, 100e3, 350.0, C_TEST * 600e3 * RHO0 * math.sqrt(293.15 / 350.0)),
    # subsonic: times sqrt(1 - ((r - b) / (1 - b))^2)
    (200e3, 150e3, 293.15, C_TEST * 200e3 * RHO0 * math.sqrt(1 - ((0.75 - 0.3) / 0.7) ** 2)),
    (100e3, 50e3, 293.15, C_TEST * 100e3 * RHO0 * math.sqrt(1 - ((0.5 - 0.3) / 0.7) ** 2)),
    (600e3, 590e3, 293.15,
     C_TEST * 600e3 * RHO0 * math.sqrt(1 - ((590 / 600 - 0.3) / 0.7) ** 2)),
    # reversed: the flow goes from 2 to 1, negative
    (150e3, 200e3, 293.15, -C_TEST * 200e3 * RHO0 * math.sqrt(1 - ((0.75 - 0.3) / 0.7) ** 2)),
    (0.0, 600e3, 293.15, -C_TEST * 600e3 * RHO0),
    (100e3, 100e3, 293.15, 0.0),
    (0.0, 0.0, 293.15, 0.0),
])
def test_orifice_iso6358_closed_forms(p_up, p_down, t_k, expected):
    orifice = Orifice(C_TEST, 0.3)
    assert orifice.mass_flow_kg_s(p_up, p_down, t_k) == pytest.approx(expected, rel=1e-12,
                                                                      abs=1e-18)
    assert orifice.flow_kg_s(p_down, p_up, t_k) == pytest.approx(-expected, rel=1e-12,
                                                                 abs=1e-18)


@pytest.mark.parametrize('b', [0.0, 0.2, 0.3, 0.528])
def test_orifice_continuous_at_critical_ratio(b):
    orifice = Orifice(2e-9, b)
    p_up = 400e3
    below = orifice.mass_flow_kg_s(p_up, p_up * max(b - 1e-9, 0.0))
    above = orifice.mass_flow_kg_s(p_up, p_up * (b + 1e-9))
    assert below == pytest.approx(orifice.choked_flow_kg_s(p_up), rel=1e-12)
    assert above == pytest.approx(below, rel=1e-6)


def test_orifice_linearised_near_equal_pressures():
    orifice = Orifice(1e-9, 0.3)
    p_up = 500e3
    at_lin = C_TEST * p_up * RHO0 * math.sqrt(1 - ((0.999 - 0.3) / 0.7) ** 2)
    assert orifice.mass_flow_kg_s(p_up, 0.999 * p_up) == pytest.approx(at_lin, rel=1e-12)
    # linear in (1 - r) above 0.999: half-way gives half the flow, and it is continuous
    assert orifice.mass_flow_kg_s(p_up, 0.9995 * p_up) == pytest.approx(at_lin / 2, rel=1e-9)
    just_below = orifice.mass_flow_kg_s(p_up, (0.999 - 1e-12) * p_up)
    assert just_below == pytest.approx(at_lin, rel=1e-6)
    # finite slope: the unlinearised root would give 0.0535 * sqrt(0.5) = 0.707 of at_lin
    assert orifice.mass_flow_kg_s(p_up, 0.9995 * p_up) < 0.6 * at_lin


def test_orifice_vectorised_matches_scalar():
    orifice = Orifice(1.5e-9, 0.25)
    p1 = np.array([0.0, 50e3, 100e3, 300e3, 600e3, 599.9e3])
    p2 = np.array([600e3, 100e3, 100e3, 100e3, 5e3, 600e3])
    flows = orifice.flow_kg_s(p1, p2)
    assert flows.shape == (6,)
    for k in range(6):
        assert flows[k] == pytest.approx(orifice.flow_kg_s(float(p1[k]), float(p2[k])),
                                         rel=1e-14, abs=1e-20)
    kernel = signed_flow_kg_s(p1, p2, 1.5e-9 * RHO0, 0.25)
    np.testing.assert_allclose(kernel, flows, rtol=1e-14)
    assert np.all(np.sign(flows) == np.sign(p1 - p2))


def test_plant_volumes_are_the_geometrys():
    joints = [joint('a', stroke_centre_rad=0.2, lower_rad=-0.2, upper_rad=0.6,
                    geometry=DriveGeometry(dead_volume_a_m3=3e-6)),
              joint('b', stroke_centre_rad=-0.1)]
    pl = plant(*joints, initial_positions_rad=[0.45, -0.3])
    for i, j in enumerate(joints):
        expected = j.geometry.chamber_volumes_m3(pl.positions_rad[i], j.stroke_centre_rad)
        assert tuple(pl.chamber_volumes_m3[i].tolist()) == expected


def test_orifice_kernels_agree_to_the_bit():
    # The equation is written once for arrays (the plant's bank, Orifice, signed_flow_kg_s)
    # and once, operation for operation, for floats (the plant's step when few lines flow).
    rng = np.random.default_rng(7)
    p1 = rng.uniform(1.0, 700e3, 4000)
    p2 = rng.uniform(0.0, 700e3, 4000)
    p2[:500] = p1[:500] * rng.uniform(0.995, 1.0, 500)  # the laminar range
    p2[500:600] = p1[500:600]
    b = rng.choice([0.0, 0.2, 0.3, 0.528], 4000)
    k = rng.uniform(0.0, 3e-9, 4000)
    inv_span = 1.0 / (1.0 - b)
    flows = orifice_flows(p1, p2, k, b, inv_span)
    columns = (p1.tolist(), p2.tolist(), k.tolist(), b.tolist(), inv_span.tolist())
    scalar = [orifice_flow(*args) for args in zip(*columns)]
    assert flows.tolist() == scalar
    assert signed_flow_kg_s(p1, p2, k, b).tolist() == scalar
    assert signed_flow_kg_s(0.0, 0.0, 1e-9, 0.3) == 0.0


@pytest.mark.parametrize('kwargs, match', [
    ({'sonic_conductance_m3_s_pa': -1e-9}, 'sonic_conductance_m3_s_pa'),
    ({'sonic_conductance_m3_s_pa': math.nan}, 'sonic_conductance_m3_s_pa'),
    ({'sonic_conductance_m3_s_pa': 1e-9, 'critical_ratio': 1.0}, 'critical_ratio'),
    ({'sonic_conductance_m3_s_pa': 1e-9, 'critical_ratio': -0.1}, 'critical_ratio'),
    ({'sonic_conductance_m3_s_pa': 1e-9, 'linear_ratio': 0.2}, 'linear_ratio'),
])
def test_orifice_rejects(kwargs, match):
    with pytest.raises(ValueError, match=match):
        Orifice(**kwargs)


@pytest.mark.parametrize('args, match', [
    ((-1.0, 100e3), 'p_up_pa'), ((100e3, math.inf), 'p_down_pa'),
    ((100e3, 50e3, 0.0), 't_up_k'),
])
def test_orifice_flow_rejects(args, match):
    with pytest.raises(ValueError, match=match):
        Orifice(1e-9).mass_flow_kg_s(*args)


# ----------------------------------------------------------------------------- chambers


@pytest.mark.parametrize('geometry', [
    DriveGeometry(),
    DriveGeometry(polytropic_n=1.4),
    DriveGeometry(dead_volume_a_m3=20e-6, dead_volume_b_m3=5e-6),
])
def test_closed_chambers_follow_eq_6_and_9(geometry):
    pa0, pb0 = 150e3, 300e3
    pl = plant(joint(geometry=geometry, lower_rad=-0.6, upper_rad=0.6, gravity=NO_GRAVITY),
               initial_pressure_pa=[[pa0, pb0]])
    pl.set_patient_target(0, 0.4, 30.0, 2.0)
    col_a, col_b, n = geometry.column_a_m, geometry.column_b_m, geometry.polytropic_n
    xs = []
    for _ in range(300):
        pl.advance(0.002)
        x = pl.positions_rad[0] * R
        xs.append(x)
        assert pl.pressures_a_pa[0] == pytest.approx(pa0 * (col_a / (col_a - x)) ** n,
                                                     rel=1e-9)
        assert pl.pressures_b_pa[0] == pytest.approx(pb0 * (col_b / (col_b + x)) ** n,
                                                     rel=1e-9)
    assert max(xs) > 0.008  # the joint really moved: several mm of piston travel
    assert pl.air_used_kg[0] == 0.0 and pl.vacuum_used_kg[0] == 0.0


def test_closed_chambers_moved_to_a_position_match_paper_eq_7_10():
    # eq. 7, 10 at the paper's x = 0.014 m (q = 0.4375 rad), pa0 = pb0 = 200 kPa (profile C)
    pl = plant(joint(lower_rad=-0.6, upper_rad=0.6, gravity=NO_GRAVITY),
               initial_pressure_pa=200e3)
    pl.set_patient_target(0, 0.014 / R, 30.0, 3.0)
    pl.advance(4.0)
    x = pl.positions_rad[0] * R
    q_p = (200e3 * COL_A / (COL_A - x) - 200e3 * COL_B / (COL_B + x)) * AREA * R
    assert pl.pneumatic_torque_nm[0] == pytest.approx(q_p, rel=1e-9)
    # the patient holds it there: tau_h = Q_p (no gravity, at rest)
    assert pl.human_torque_nm[0] == pytest.approx(q_p, rel=1e-3)
    assert abs(pl.velocities_rad_s[0]) < 1e-4


def pinned(code_a, code_b, p0=100e3, **kwargs):
    """One joint held in a 0.02 rad range (gravity pushes it to the upper stop)."""
    pl = plant(joint(lower_rad=-0.01, upper_rad=0.01), initial_pressure_pa=p0,
               initial_positions_rad=0.01, **kwargs)
    pl.set_valves(0, code_a, code_b)
    return pl


def test_supply_fills_at_the_documented_rate_and_to_the_supply_pressure():
    pl = pinned(SUPPLY, SUPPLY)
    volume = pl.chamber_volumes_m3[0, 0]
    pl.advance(0.005)
    # choked (100/600 < 0.3): dp/dt = R T C p_s rho0 / V, about 3 kPa per 5 ms
    rate = RT * 1e-9 * 600e3 * RHO0 / volume
    assert rate == pytest.approx(0.63e6, rel=0.02)
    assert pl.pressures_a_pa[0] - 100e3 == pytest.approx(rate * 0.005, rel=0.01)
    pl.advance(2.5)
    np.testing.assert_allclose([pl.pressures_a_pa[0], pl.pressures_b_pa[0]], 600e3, rtol=1e-4)
    # mass balance: the air drawn is what the two chambers gained
    volumes = pl.chamber_volumes_m3[0]
    gained = (600e3 - 100e3) * volumes.sum() / RT
    assert pl.air_used_kg[0] == pytest.approx(gained, rel=1e-3)


@pytest.mark.parametrize('code, p0, reservoir, conductance', [
    (SUPPLY, 500e3, 600e3, 1e-9),        # subsonic fill
    (SUPPLY, 599.8e3, 600e3, 1e-9),      # linearised region
    (ATMOSPHERE, 130e3, 100e3, 2e-9),    # subsonic vent
    (VACUUM, 100e3, 0.0, 2e-9),          # choked
])
def test_one_step_of_line_flow_matches_the_orifice(code, p0, reservoir, conductance):
    pl = pinned(code, CLOSED, p0=p0)
    volume = pl.chamber_volumes_m3[0, 0]
    pl.step()
    flow = Orifice(conductance, 0.3).flow_kg_s(reservoir, p0)
    assert pl.pressures_a_pa[0] - p0 == pytest.approx(RT * flow * 1e-3 / volume, rel=1e-6)


def test_one_step_of_leak_flow_matches_the_orifice():
    pl = pinned(CLOSED, CLOSED, p0=200e3)
    pl.set_leak(0, 'b', 3e-10, critical_ratio=0.4)
    volume = pl.chamber_volumes_m3[0, 1]
    pl.step()
    flow = Orifice(3e-10, 0.4).flow_kg_s(100e3, 200e3)
    assert pl.pressures_b_pa[0] - 200e3 == pytest.approx(RT * flow * 1e-3 / volume, rel=1e-6)
    assert pl.pressures_a_pa[0] == pytest.approx(200e3, rel=1e-12)


def test_vacuum_empties_with_the_predicted_time_constant():
    pl = pinned(VACUUM, VACUUM)
    volumes = pl.chamber_volumes_m3[0]
    tau = volumes / (RT * 2e-9 * RHO0)  # vacuum 0 Pa: always choked, exponential
    assert tau[0] == pytest.approx(0.48, rel=0.05)
    pl.advance(0.5)
    measured = 0.5 / np.log(100e3 / np.array([pl.pressures_a_pa[0], pl.pressures_b_pa[0]]))
    np.testing.assert_allclose(measured, tau, rtol=0.10)
    np.testing.assert_allclose(measured, tau, rtol=0.01)  # explicit Euler at 1 ms: ~0.1 %
    lost = (100e3 * volumes.sum() - (pl.pressures_a_pa[0] * volumes[0] +
                                     pl.pressures_b_pa[0] * volumes[1])) / RT
    assert pl.vacuum_used_kg[0] == pytest.approx(lost, rel=1e-6)


@pytest.mark.parametrize('p0', [300e3, 20e3])
def test_atmosphere_equalises_without_chatter(p0):
    pl = pinned(ATMOSPHERE, ATMOSPHERE, p0=p0)
    trace = []
    for _ in range(2000):
        pl.step()
        trace.append(pl.pressures_a_pa[0])
    trace = np.array(trace)
    assert trace[-1] == pytest.approx(100e3, abs=10.0)
    steps = np.diff(trace)
    assert np.all(steps * np.sign(100e3 - p0) >= 0.0)  # monotonic: no overshoot, no chatter


def test_closed_line_holds_and_valve_codes_switch():
    pl = pinned(CLOSED, CLOSED, p0=250e3)
    pl.advance(0.5)
    assert pl.pressures_a_pa[0] == pytest.approx(250e3, rel=1e-12)
    pl.set_valves('j', VACUUM, CLOSED)
    assert pl.valves.tolist() == [[VACUUM, CLOSED]]
    pl.advance(0.1)
    assert pl.pressures_a_pa[0] < 240e3
    assert pl.pressures_b_pa[0] == pytest.approx(250e3, rel=1e-12)


# ----------------------------------------------------------------------------- arm


def q_p_closed(q, pa0, pb0):
    x = q * R
    return (pa0 * COL_A / (COL_A - x) - pb0 * COL_B / (COL_B + x)) * AREA * R


def bisect(f, lo, hi):
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if (f(lo) > 0) == (f(mid) > 0):
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


@pytest.mark.parametrize('pa0, pb0', [(150e3, 100e3), (100e3, 0.0), (200e3, 100e3)])
def test_static_equilibrium_under_gravity(pa0, pb0):
    gravity = GravityModel()
    # hand computation: Q_p(x) + Q_g(q) = 0 with Q_g = -m g l cos q
    q_star = bisect(lambda q: q_p_closed(q, pa0, pb0) - 2.0 * 9.80665 * 0.25493 * math.cos(q),
                    -0.5, 0.5)
    pl = plant(joint(lower_rad=-1.2, upper_rad=1.2, coulomb_nm=0.0, viscous_nms_per_rad=1.0,
                     gravity=gravity), initial_pressure_pa=[[pa0, pb0]])
    pl.advance(6.0)
    assert pl.positions_rad[0] == pytest.approx(q_star, abs=1e-4)
    assert pl.pneumatic_torque_nm[0] + pl.gravity_torque_nm[0] == pytest.approx(0.0, abs=1e-3)
    assert gravity.torque_nm(0.0) == pytest.approx(-5.0, abs=1e-3)


@pytest.mark.parametrize('pa0, pb0, gravity', [
    (300e3, 300e3, NO_GRAVITY),
    (150e3, 150e3, NO_GRAVITY),
    (5.0 / (AREA * R), 1e-6, GravityModel()),   # profile A's end point: holds 5 N m at q = 0
    (600e3, 600e3 - 5.0 / (AREA * R), GravityModel()),
])
def test_torque_step_deflection_matches_eq_14_stiffness(pa0, pb0, gravity):
    pl = plant(joint(coulomb_nm=0.0, viscous_nms_per_rad=1.0, gravity=gravity),
               initial_pressure_pa=[[pa0, pb0]])
    pl.advance(3.0)
    q1 = pl.positions_rad[0]
    assert abs(q1) < 1e-3  # the set pressures balance gravity at q = 0
    stiffness = (pa0 + pb0) * AREA * R ** 2 / COL_A
    torque_step = 0.02 * stiffness  # a 0.02 rad deflection
    pl.set_human_torque(0, torque_step)
    pl.advance(3.0)
    deflection = pl.positions_rad[0] - q1
    assert deflection == pytest.approx(torque_step / stiffness, rel=0.05)
    assert pl.human_torque_nm[0] == torque_step


def test_paper_stiffness_check_value():
    # brief: x = 0, p_b0 = 100 kPa closed, a open -> K = 2.505 N m/rad
    pl = plant(joint(gravity=NO_GRAVITY))
    pl.set_valves(0, ATMOSPHERE, CLOSED)
    assert pl.trapped_stiffness_nm_per_rad()[0] == pytest.approx(2.505, abs=1e-3)


@pytest.mark.parametrize('torque_nm, stop', [(20.0, 0.3), (-20.0, -0.2)])
def test_hard_stops_hold(torque_nm, stop):
    pl = plant(joint(lower_rad=-0.2, upper_rad=0.3, gravity=NO_GRAVITY))
    pl.set_human_torque('j', torque_nm)
    seen = []
    for _ in range(1000):
        pl.step()
        seen.append(pl.positions_rad[0])
    assert min(seen) >= -0.2 and max(seen) <= 0.3
    assert pl.positions_rad[0] == stop
    assert pl.velocities_rad_s[0] == 0.0
    pl.set_human_torque('j', -torque_nm)  # pulls away from the stop again
    pl.advance(0.05)
    assert abs(pl.positions_rad[0] - stop) > 0.01


def test_stable_at_stiffness_30_and_supply_ceiling():
    pl = plant(joint(lower_rad=-0.8, upper_rad=0.8), joint('k', lower_rad=-0.8, upper_rad=0.8))
    pl.set_valves(0, SUPPLY, SUPPLY)
    pl.set_valves(1, SUPPLY, VACUUM)
    pl.set_patient_target(0, 0.5, 30.0, 0.0)
    pl.set_patient_target(1, -0.5, 30.0, 2.0)
    pl.advance(2.0)
    pl.set_valves(0, CLOSED, CLOSED)  # 600 kPa trapped both sides: K = 30 N m/rad
    pl.set_valves(1, CLOSED, CLOSED)
    assert pl.trapped_stiffness_nm_per_rad()[0] == pytest.approx(30.0, rel=0.2)
    for target in (0.3, -0.3, 0.0):
        pl.set_patient_target(0, target, 30.0, 2.0)
        pl.advance(1.5)
    assert np.all(np.isfinite(pl.positions_rad)) and np.all(np.isfinite(pl.pressures_a_pa))
    assert np.all(np.abs(pl.velocities_rad_s) < 1e-2)
    assert np.all(pl.pressures_a_pa < 1e6) and np.all(pl.pressures_b_pa >= 0.0)


def test_patient_target_is_an_impedance_and_clears():
    pl = plant(joint(gravity=NO_GRAVITY, coulomb_nm=0.0))
    pl.set_valves(0, ATMOSPHERE, ATMOSPHERE)
    pl.set_patient_target('j', 0.2, stiffness_nm_per_rad=30.0, damping_nms_per_rad=2.0)
    pl.step()
    # the spring acts at the start of the step, the damper on the new velocity (implicit)
    v = pl.velocities_rad_s[0]
    assert v > 0.0
    assert pl.human_torque_nm[0] == pytest.approx(30.0 * 0.2 - 2.0 * v, rel=1e-12)
    pl.advance(3.0)
    assert pl.positions_rad[0] == pytest.approx(0.2, abs=1e-4)  # vented: no pneumatic force
    pl.set_patient_target('j', math.nan)
    pl.step()
    assert pl.human_torque_nm[0] == 0.0
    pl.set_patient_target('j', 0.1)
    pl.set_patient_target('j', None)
    pl.step()
    assert pl.human_torque_nm[0] == 0.0


def test_high_damping_is_stable():
    # damping is integrated implicitly: D dt / J = 4, far beyond explicit Euler's limit of 2
    pl = plant(joint(gravity=NO_GRAVITY, coulomb_nm=0.0, inertia_kgm2=0.05))
    pl.set_valves(0, ATMOSPHERE, ATMOSPHERE)
    pl.set_patient_target(0, 0.2, 30.0, 200.0)
    pl.advance(1.0)
    # over-damped first order: q = 0.2 (1 - exp(-K t / D)), K / D = 0.15 1/s
    assert pl.positions_rad[0] == pytest.approx(0.2 * (1 - math.exp(-0.15)), rel=0.02)
    assert 0.0 < pl.velocities_rad_s[0] < 0.2 * 0.15


def test_state_torques_and_index():
    pl = plant(joint('left_j1'), joint('left_j2'), initial_pressure_pa=[200e3, 150e3])
    assert pl.names == ('left_j1', 'left_j2')
    assert pl.index('left_j2') == 1 and pl.index(0) == 0
    np.testing.assert_allclose(pl.pneumatic_torque_nm, 0.0, atol=1e-12)
    np.testing.assert_allclose(pl.gravity_torque_nm, -5.0, atol=1e-3)
    pl.set_state('left_j1', pressure_a_pa=300e3, pressure_b_pa=100e3)
    assert pl.pneumatic_torque_nm[0] == pytest.approx(200e3 * AREA * R)
    assert pl.advance(0.0105) == 10 and pl.time_s == pytest.approx(0.010)
    positions = pl.positions_rad
    positions[0] = 99.0  # a copy
    assert pl.positions_rad[0] != 99.0


# ----------------------------------------------------------------------------- noise


def run_noisy(seed):
    pl = plant(joint(), joint('k'), noise_std_pa=500.0, position_noise_std_rad=1e-3, seed=seed)
    pl.set_valves(0, SUPPLY, VACUUM)
    trace = []
    for _ in range(50):
        pl.advance(0.005)
        pa, pb = pl.measured_pressures_pa()
        trace.append(np.concatenate([pa, pb, pl.measured_positions_rad(), pl.positions_rad,
                                     pl.pressures_a_pa]))
    return np.array(trace)


def test_deterministic_and_seeded():
    first, second = run_noisy(7), run_noisy(7)
    np.testing.assert_array_equal(first, second)
    other = run_noisy(8)
    assert not np.array_equal(first[:, :6], other[:, :6])       # noise differs
    np.testing.assert_array_equal(first[:, 6:], other[:, 6:])    # physics does not


def test_noise_statistics():
    pl = plant(noise_std_pa=800.0, position_noise_std_rad=2e-3, seed=3)
    samples = np.array([pl.measured_pressures_pa() for _ in range(4000)])[:, :, 0]
    errors = samples - 100e3
    assert np.std(errors) == pytest.approx(800.0, rel=0.05)
    assert abs(np.mean(errors)) < 50.0
    q = np.array([pl.measured_positions_rad()[0] for _ in range(4000)])
    assert np.std(q) == pytest.approx(2e-3, rel=0.05)
    quiet = plant()
    assert quiet.measured_pressures_pa()[0][0] == 100e3


# ----------------------------------------------------------------------------- faults


def test_leak_drains_a_closed_line_towards_atmosphere():
    pl = plant(joint(gravity=NO_GRAVITY), joint('k', gravity=NO_GRAVITY),
               initial_pressure_pa=300e3)
    pl.set_leak(0, 'a', 2e-10)
    pl.advance(1.0)
    assert pl.pressures_a_pa[0] < 280e3           # the leaking line drains
    assert pl.pressures_a_pa[1] == pytest.approx(300e3, rel=1e-12)  # the intact one holds
    pl.advance(8.0)
    # towards, not past, the atmosphere (the arm moves as the torque changes)
    assert 100e3 - 1.0 < pl.pressures_a_pa[0] < 130e3
    pl.set_leak(0, 'a', 0.0)                      # cleared: the line holds again
    pl.set_state(0, velocity_rad_s=0.0)
    pl.set_human_torque(0, -pl.pneumatic_torque_nm[0])
    pa_before = pl.pressures_a_pa[0]
    pl.advance(0.5)
    assert pl.pressures_a_pa[0] == pytest.approx(pa_before, rel=1e-3)
    # a line below the atmosphere rises through a leak
    low = plant(initial_pressure_pa=[[20e3, 100e3]])
    low.set_leak('j', 'a', 5e-10)
    low.advance(1.0)
    assert low.pressures_a_pa[0] > 40e3


def test_stuck_valve_ignores_commands():
    pl = pinned(CLOSED, CLOSED, p0=200e3)
    pl.set_stuck_valve(0, 'a', SUPPLY)        # stuck open to supply
    pl.advance(0.2)
    assert pl.pressures_a_pa[0] > 250e3
    assert pl.valves.tolist() == [[CLOSED, CLOSED]]
    assert pl.effective_valves.tolist() == [[SUPPLY, CLOSED]]
    pl.set_valves(0, ATMOSPHERE, CLOSED)      # commanded to vent: still filling
    pa = pl.pressures_a_pa[0]
    pl.advance(0.2)
    assert pl.pressures_a_pa[0] > pa
    pl.set_stuck_valve(0, 'b', CLOSED)        # stuck closed
    pl.set_valves(0, ATMOSPHERE, SUPPLY)
    pb = pl.pressures_b_pa[0]
    pl.advance(0.2)
    assert pl.pressures_b_pa[0] == pytest.approx(pb, rel=1e-9)
    pl.set_stuck_valve(0, 'a', None)          # cleared: the vent command takes effect
    pl.set_stuck_valve(0, 'b', None)
    pl.advance(2.0)
    assert pl.pressures_a_pa[0] == pytest.approx(100e3, abs=50.0)
    assert pl.pressures_b_pa[0] > pb + 100e3


def test_sensor_faults():
    pl = pinned(SUPPLY, CLOSED, p0=150e3)
    pl.set_sensor_fault(0, 'a', 'freeze')
    pl.advance(0.1)
    pa, pb = pl.measured_pressures_pa()
    assert pa[0] == 150e3 and pl.pressures_a_pa[0] > 150e3 + 10e3
    assert pb[0] == pl.pressures_b_pa[0]      # the other line is unaffected
    pl.set_sensor_fault(0, 'a', 'dropout')
    assert math.isnan(pl.measured_pressures_pa()[0][0])
    pl.set_sensor_fault(0, 'a', 'offset', 25e3)
    pa, _ = pl.measured_pressures_pa()
    assert pa[0] - pl.pressures_a_pa[0] == pytest.approx(25e3)
    pl.set_sensor_fault(0, 'b', 'out_of_range', -5e4)
    pl.set_sensor_fault(0, 'a', 'out_of_range', 2e6)
    pa, pb = pl.measured_pressures_pa()
    assert (pa[0], pb[0]) == (2e6, -5e4)
    assert pl.sensor_faults == {('j', 'a'): ('out_of_range', 2e6),
                                ('j', 'b'): ('out_of_range', -5e4)}
    pl.set_sensor_fault(0, 'a', None)
    pl.set_sensor_fault(0, 'b', None)
    pa, pb = pl.measured_pressures_pa()
    assert (pa[0], pb[0]) == (pl.pressures_a_pa[0], pl.pressures_b_pa[0])
    pl.set_sensor_fault(0, 'a', 'freeze', 123e3)
    assert pl.measured_pressures_pa()[0][0] == 123e3


def test_supply_and_vacuum_loss():
    pl = pinned(SUPPLY, VACUUM, p0=100e3)
    pl.advance(0.3)
    assert pl.pressures_a_pa[0] > 250e3 and pl.pressures_b_pa[0] < 60e3
    pl.set_supply_pressure_pa(100e3)          # supply lost: the open line vents back
    pl.set_vacuum_pressure_pa(100e3)          # vacuum lost
    assert (pl.supply_pa, pl.vacuum_pa) == (100e3, 100e3)
    pl.advance(3.0)
    assert pl.pressures_a_pa[0] == pytest.approx(100e3, abs=100.0)
    assert pl.pressures_b_pa[0] == pytest.approx(100e3, abs=100.0)
    pl.set_supply_pressure_pa(600e3)
    pl.advance(0.3)
    assert pl.pressures_a_pa[0] > 250e3


# ----------------------------------------------------------------------------- bad input


BAD_INPUTS = [
    (lambda pl: pl.set_valves('left_j1', 4, 0), 'code_a'),
    (lambda pl: pl.set_valves('left_j1', 0, -1), 'code_b'),
    (lambda pl: pl.set_valves('right_j9', 0, 0), 'right_j9'),
    (lambda pl: pl.set_valves(3, 0, 0), 'index'),
    (lambda pl: pl.set_human_torque(0, math.nan), 'torque_nm'),
    (lambda pl: pl.set_human_torque(0, math.inf), 'torque_nm'),
    (lambda pl: pl.set_patient_target(0, 0.1, -1.0), 'stiffness_nm_per_rad'),
    (lambda pl: pl.set_patient_target(0, math.inf), 'position_rad'),
    (lambda pl: pl.set_patient_target(0, 0.1, 30.0, math.nan), 'damping_nms_per_rad'),
    (lambda pl: pl.set_leak(0, 'c', 1e-10), 'line'),
    (lambda pl: pl.set_leak(0, 'a', -1e-10), 'sonic_conductance_m3_s_pa'),
    (lambda pl: pl.set_stuck_valve(0, 'a', 7), 'code'),
    (lambda pl: pl.set_sensor_fault(0, 'a', 'melted'), 'kind'),
    (lambda pl: pl.set_sensor_fault(0, 'a', 'offset'), 'value'),
    (lambda pl: pl.set_sensor_fault(0, 'b', 'out_of_range', math.nan), 'value'),
    (lambda pl: pl.set_supply_pressure_pa(-1.0), 'pressure_pa'),
    (lambda pl: pl.set_vacuum_pressure_pa(math.nan), 'pressure_pa'),
    (lambda pl: pl.advance(-1.0), 'duration_s'),
    (lambda pl: pl.set_patient_target(0, 0.1, 1e6), 'stiffness_nm_per_rad'),
    (lambda pl: plant(joint(inertia_kgm2=1e-4)), 'step_s'),
    (lambda pl: plant(joint(coulomb_nm=5.0)), 'step_s'),
    (lambda pl: pl.set_state(0, position_rad=2.0), 'position_rad'),
    (lambda pl: pl.index('nope'), 'nope'),
    (lambda pl: plant(joint(), step_s=0.0), 'step_s'),
    (lambda pl: plant(joint(), noise_std_pa=-1.0), 'noise_std_pa'),
    (lambda pl: plant(joint(), position_noise_std_rad=math.nan), 'position_noise_std_rad'),
    (lambda pl: plant(joint(), seed=-3), 'seed'),
    (lambda pl: plant(joint(), initial_pressure_pa=-5.0), 'initial_pressure_pa'),
    (lambda pl: plant(joint(), initial_pressure_pa=[1.0, 2.0, 3.0]), 'initial_pressure_pa'),
    (lambda pl: plant(joint(), initial_positions_rad=0.9), 'initial_positions_rad'),
    (lambda pl: PneumaticPlant([joint(), joint()]), 'unique'),
    (lambda pl: PneumaticPlant([]), 'joints'),
    (lambda pl: joint(lower_rad=0.5, upper_rad=0.1), 'lower_rad'),
    (lambda pl: joint(upper_rad=2.0), 'upper_rad'),
    (lambda pl: joint(lower_rad=-2.0), 'lower_rad'),
    (lambda pl: joint(stroke_centre_rad=1.0, lower_rad=0.0, upper_rad=3.0), 'upper_rad'),
    (lambda pl: joint(inertia_kgm2=0.0), 'inertia_kgm2'),
    (lambda pl: joint(coulomb_velocity_rad_s=0.0), 'coulomb_velocity_rad_s'),
    (lambda pl: joint(viscous_nms_per_rad=-0.1), 'viscous_nms_per_rad'),
    (lambda pl: joint(''), 'name'),
    (lambda pl: joint(geometry='paper'), 'geometry'),
    (lambda pl: ValveSupply(supply_pa=-1.0), 'supply_pa'),
    (lambda pl: ValveSupply(temperature_k=0.0), 'temperature_k'),
    (lambda pl: ValveSupply(vacuum_conductance_m3_s_pa=-1e-9), 'vacuum_conductance_m3_s_pa'),
    (lambda pl: ValveSupply(atmosphere_critical_ratio=1.0), 'atmosphere_critical_ratio'),
]


@pytest.mark.parametrize('call, match', BAD_INPUTS, ids=[m for _, m in BAD_INPUTS])
def test_invalid_inputs_are_rejected_by_name(call, match):
    pl = plant(joint('left_j1'))
    with pytest.raises(ValueError, match=match):
        call(pl)
    # nothing was changed by the rejected call
    assert pl.valves.tolist() == [[0, 0]] and pl.human_torque_nm[0] == 0.0
    assert pl.sensor_faults == {} and pl.supply_pa == 600e3


# ----------------------------------------------------------------------------- fast paths


def run_commanded(seed, rebuild=False):
    """
    Drive three joints with random valve commands, a leak and a stuck valve; return the trace.

    Non-isothermal, with dead volumes, a patient and an external torque: every branch of a
    step.  With ``rebuild`` the whole orifice bank is rebuilt after every command (a supply
    change to the same pressure), as it was before set_valves updated one joint's lines.
    """
    geometry = DriveGeometry(polytropic_n=1.3, dead_volume_a_m3=15e-6, dead_volume_b_m3=5e-6)
    pl = plant(joint('a', geometry=geometry), joint('b', geometry=geometry, stroke_centre_rad=0.1),
               joint('c', geometry=geometry), initial_pressure_pa=[[150e3, 120e3]] * 3)
    rng = np.random.default_rng(seed)
    pl.set_leak('b', 'a', 3e-10)
    pl.set_stuck_valve('c', 'b', VACUUM)
    pl.set_patient_target('a', 0.2)
    pl.set_human_torque('c', 0.7)
    trace = []
    for cycle in range(300):
        if cycle % 3 == 0:
            i = int(rng.integers(3))
            pl.set_valves(i, int(rng.integers(4)), int(rng.integers(4)))
            if rebuild:
                pl.set_supply_pressure_pa(pl.supply_pa)
        if cycle == 150:
            pl.set_leak('b', 'a', 0.0)
            pl.set_patient_target('a', None)
        pl.advance(0.005)
        trace.append(np.concatenate([pl.positions_rad, pl.velocities_rad_s, pl.pressures_a_pa,
                                     pl.pressures_b_pa]))
    return np.array(trace), pl


def test_single_joint_valve_updates_match_a_full_rebuild():
    trace, pl = run_commanded(11)
    rebuilt_trace, rebuilt = run_commanded(11, rebuild=True)
    np.testing.assert_array_equal(trace, rebuilt_trace)
    np.testing.assert_array_equal(pl.effective_valves, rebuilt.effective_valves)
    # flushed at other moments: the usage sums may differ by rounding only
    np.testing.assert_allclose(pl.air_used_kg, rebuilt.air_used_kg, rtol=1e-12)
    np.testing.assert_allclose(pl.vacuum_used_kg, rebuilt.vacuum_used_kg, rtol=1e-12)


def test_per_line_flows_match_the_vectorised_flows(monkeypatch):
    """The few flowing lines are computed one by one: to the bit what the arrays give."""
    from exo_pneumatic.plant import orifice_bank
    trace, pl = run_commanded(5)
    monkeypatch.setattr(orifice_bank, 'SCALAR_LINES', -1)
    vector_trace, vector = run_commanded(5)
    np.testing.assert_array_equal(trace, vector_trace)
    np.testing.assert_array_equal(pl.air_used_kg, vector.air_used_kg)
    np.testing.assert_array_equal(pl.vacuum_used_kg, vector.vacuum_used_kg)
