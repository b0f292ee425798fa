"""
The plant's hardware model, measured on the plant: valve timing, command transport, sensors.

Every timing is read off the simulated pressures or the plant's public state, every noise
figure off many samples; the ideal profile is checked against a recording of the plant from
before the hardware model (``test/data/ideal_plant_scenario.npz``, see :func:`ideal_scenario`).
"""

import math
import os

from exo_pneumatic.model.geometry import DriveGeometry
from exo_pneumatic.model.gravity import GravityModel
from exo_pneumatic.model.valve_codes import ATMOSPHERE
from exo_pneumatic.model.valve_codes import CLOSED
from exo_pneumatic.model.valve_codes import SUPPLY
from exo_pneumatic.model.valve_codes import VACUUM
from exo_pneumatic.plant import hardware
from exo_pneumatic.plant.hardware import CommandTransport
from exo_pneumatic.plant.hardware import Encoder
from exo_pneumatic.plant.hardware import HardwareProfile
from exo_pneumatic.plant.hardware import IDEAL
from exo_pneumatic.plant.hardware import LAB
from exo_pneumatic.plant.hardware import PressureSensor
from exo_pneumatic.plant.hardware import ValveTiming
from exo_pneumatic.plant.integrator import PneumaticPlant
from exo_pneumatic.plant.physical_parameters import JointPlantParams
from exo_pneumatic.plant.physical_parameters import ValveSupply
from exo_pneumatic.plant.sensors import HISTORY_STEPS
from exo_pneumatic.plant.sensors import lag_gain
from exo_pneumatic.plant.sensors import PressureSensors
from exo_pneumatic.sim.loop import ClosedLoop
import numpy as np
import pytest

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RECORDING = os.path.join(REPO, 'test', 'data', 'ideal_plant_scenario.npz')
DT = 1e-3
RT = 287.0 * 293.15
NO_GRAVITY = GravityModel(mass_kg=0.0)


def held(profile, p0=100e3, joints=1, **kwargs):
    """Return a plant whose joints are braked: fixed chamber volumes, only the air moves."""
    plant = PneumaticPlant([JointPlantParams('j{}'.format(i)) for i in range(joints)],
                           initial_pressure_pa=p0, hardware=profile, **kwargs)
    for i in range(joints):
        plant.set_brake(i, True)
    return plant


def increments(plant, steps, line=0):
    """Step ``steps`` times; return the true pressure change of joint 0's ``line`` per step."""
    out = []
    for _ in range(steps):
        before = plant.pressures_a_pa[0] if line == 0 else plant.pressures_b_pa[0]
        plant.step()
        after = plant.pressures_a_pa[0] if line == 0 else plant.pressures_b_pa[0]
        out.append(after - before)
    return np.array(out)


# ----------------------------------------------------------------------------- figures


@pytest.mark.parametrize('make, field', [
    (lambda: ValveTiming(open_dead_time_s=-1e-3), 'open_dead_time_s'),
    (lambda: ValveTiming(close_switch_time_s=math.nan), 'close_switch_time_s'),
    (lambda: PressureSensor(noise_std_pa=-1.0), 'noise_std_pa'),
    (lambda: PressureSensor(lag_s=math.inf), 'lag_s'),
    (lambda: PressureSensor(resolution_pa='76'), 'resolution_pa'),
    (lambda: Encoder(resolution_rad=-1e-4), 'resolution_rad'),
    (lambda: Encoder(noise_std_rad=True), 'noise_std_rad'),
    (lambda: Encoder(velocity_filter_s=-0.02), 'velocity_filter_s'),
    (lambda: CommandTransport(delay_s=-0.003), 'delay_s'),
    (lambda: CommandTransport(delay_s=0.002, jitter_s=0.003), 'jitter_s'),
    (lambda: HardwareProfile(valves=PressureSensor()), 'valves'),
    (lambda: LAB.replace(command_delay_ms=3.0), 'command_delay_ms'),
    (lambda: hardware.profile_from_parameters({'valve_lag_s': 0.0}), 'valve_lag_s'),
    (lambda: PneumaticPlant([JointPlantParams('j')], hardware='lab'), 'hardware'),
    (lambda: PneumaticPlant([JointPlantParams('j')], noise_std_pa=50.0, hardware=LAB),
     'noise_std_pa'),
    (lambda: PneumaticPlant([JointPlantParams('j')], position_noise_std_rad=1e-4,
                            hardware=LAB), 'position_noise_std_rad'),
])
def test_invalid_figures_are_refused_by_name(make, field):
    with pytest.raises(ValueError, match=field):
        make()


def test_profiles_and_their_parameter_names():
    assert IDEAL.ideal and not LAB.ideal and not hardware.SLOW_LAB.ideal
    assert set(LAB.parameters()) == set(hardware.PARAMETERS)
    assert hardware.profile_from_parameters(LAB.parameters(), base=IDEAL) == LAB
    assert hardware.profile_from_parameters({}, base=LAB) == LAB
    slow = hardware.SLOW_LAB
    assert (slow.command.delay_s, slow.command.jitter_s) == (0.030, 0.005)
    assert slow.pressure.noise_std_pa == 2 * LAB.pressure.noise_std_pa
    assert slow.encoder.noise_std_rad == 2 * LAB.encoder.noise_std_rad
    assert slow.valves == LAB.valves
    assert slow.replace(
        command_delay_s=LAB.command.delay_s, command_jitter_s=LAB.command.jitter_s,
        pressure_noise_std_pa=100.0, encoder_noise_std_rad=LAB.encoder.noise_std_rad) == LAB
    for name, (_, _, text, low, high) in hardware.PARAMETERS.items():
        assert low <= LAB.parameters()[name] <= high, name
        assert name.endswith(('_s', '_pa', '_rad')) and text, name


@pytest.mark.parametrize('name', sorted(hardware.PROFILES))
def test_profile_files_load_as_the_named_profiles(name):
    path = os.path.join(REPO, 'config', 'hardware', name + '.yaml')
    values = hardware.file_parameters(path)
    assert set(values) == set(hardware.PARAMETERS)  # every figure set: no node default left
    assert hardware.load_profile(path, base=IDEAL) == hardware.PROFILES[name]
    assert hardware.load_profile(path, base=hardware.SLOW_LAB) == hardware.PROFILES[name]


def test_a_malformed_profile_file_is_refused(tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('joint_drive:\n  ros__parameters: {}\n')
    with pytest.raises(ValueError, match='sim_plant'):
        hardware.load_profile(bad)
    bad.write_text('sim_plant:\n  ros__parameters:\n    hardware.command_delay_s: -1.0\n')
    with pytest.raises(ValueError, match='delay_s'):
        hardware.load_profile(bad)


# ----------------------------------------------------------------------------- ideal


def ideal_scenario(**plant_kwargs):
    """
    Eight joints under random valve commands, faults, a patient and noise; sampled arrays.

    ``test/data/ideal_plant_scenario.npz`` is this function's output on the plant before the
    hardware model existed (commit 4cca917, ``python -c`` with ``numpy.savez_compressed``);
    regenerate it only from such a reference, never from the code under test.
    """
    geometry = DriveGeometry(polytropic_n=1.3, dead_volume_a_m3=12e-6, dead_volume_b_m3=4e-6)
    joints = [JointPlantParams('a'), JointPlantParams('b', geometry=geometry),
              JointPlantParams('c', stroke_centre_rad=0.1, gravity=GravityModel(mass_kg=1.0)),
              JointPlantParams('d', lower_rad=-0.3, upper_rad=0.3)]
    joints += [JointPlantParams(name, coulomb_nm=0.1) for name in 'efgh']
    plant = PneumaticPlant(joints, initial_pressure_pa=[[150e3, 120e3]] * 8,
                           noise_std_pa=150.0, position_noise_std_rad=2e-4, seed=11,
                           **plant_kwargs)
    fields = ('positions_rad', 'velocities_rad_s', 'pressures_a_pa', 'pressures_b_pa',
              'air_used_kg', 'vacuum_used_kg', 'human_torque_nm', 'pneumatic_torque_nm',
              'effective_valves')
    rng = np.random.default_rng(2024)
    measured = ('measured_a_pa', 'measured_b_pa', 'measured_positions_rad', 'time_s')
    rows = {name: [] for name in fields + measured}
    plant.set_brake('d', True)
    for i in range(8):
        plant.set_valves(i, 1 + i % 3, 1 + (i + 1) % 3)
    events = {
        20: lambda: plant.set_patient_target('a', 0.25),
        40: lambda: plant.set_leak('b', 'a', 3e-10),
        60: lambda: plant.set_stuck_valve('c', 'b', 2),
        80: lambda: plant.set_sensor_fault('a', 'b', 'offset', 4e3),
        100: lambda: plant.set_human_torque('c', 0.8),
        120: lambda: plant.set_brake('d', False),
        140: lambda: plant.set_sensor_fault('b', 'a', 'freeze'),
        160: lambda: plant.set_supply_pressure_pa(100e3),
        200: lambda: plant.set_supply_pressure_pa(600e3),
        220: lambda: plant.set_state('d', position_rad=0.1, velocity_rad_s=0.2),
        240: lambda: plant.set_stuck_valve('c', 'b', None),
        260: lambda: plant.set_leak('b', 'a', 0.0),
        280: lambda: plant.set_patient_target('a', None),
        300: lambda: plant.set_vacuum_pressure_pa(20e3),
    }
    for cycle in range(360):
        if cycle % 2 == 0 or cycle > 180:
            i = int(rng.integers(8))
            plant.set_valves(i, int(rng.integers(4)), int(rng.integers(4)))
        if cycle in events:
            events[cycle]()
        plant.advance(0.005)
        pa, pb = plant.measured_pressures_pa()
        q = plant.measured_positions_rad()
        if cycle % 3 == 0:
            for name in fields:
                rows[name].append(np.asarray(getattr(plant, name), dtype=float))
            rows['measured_a_pa'].append(pa)
            rows['measured_b_pa'].append(pb)
            rows['measured_positions_rad'].append(q)
            rows['time_s'].append(np.array([plant.time_s]))
    return {name: np.array(values) for name, values in rows.items()}


@pytest.mark.parametrize('kwargs', [{}, {'hardware': IDEAL}])
def test_the_ideal_profile_is_the_plant_of_before_to_the_bit(kwargs):
    recorded = np.load(RECORDING)
    now = ideal_scenario(**kwargs)
    assert set(now) == set(recorded.files)
    for name in recorded.files:
        np.testing.assert_array_equal(now[name], recorded[name], err_msg=name)
    # the recording crosses the per-line / array flow threshold and uses every fault
    open_lines = (recorded['effective_valves'] > 0).sum(axis=(1, 2))
    assert open_lines.min() <= 12 < open_lines.max()


def test_ideal_readings_are_the_truth():
    plant = PneumaticPlant([JointPlantParams('j'), JointPlantParams('k')],
                           initial_pressure_pa=[[200e3, 150e3], [120e3, 300e3]])
    plant.set_valves(0, SUPPLY, VACUUM)
    for _ in range(50):
        plant.advance(0.005)
        np.testing.assert_array_equal(plant.measured_velocities_rad_s(), plant.velocities_rad_s)
        np.testing.assert_array_equal(plant.measured_positions_rad(), plant.positions_rad)
        pa, pb = plant.measured_pressures_pa()
        np.testing.assert_array_equal(pa, plant.pressures_a_pa)
        np.testing.assert_array_equal(plant.applied_valves, plant.valves)


# ----------------------------------------------------------------------------- valves


@pytest.mark.parametrize('delay_s, jitter_s, dead_s', [
    (0.0, 0.0, 0.003), (0.004, 0.0, 0.0), (0.003, 0.0, 0.003), (0.030, 0.0, 0.005),
    (0.0034, 0.0, 0.0027), (0.010, 0.004, 0.003)])
def test_a_valve_first_responds_after_the_delay_and_the_dead_time(delay_s, jitter_s, dead_s):
    profile = HardwareProfile(valves=ValveTiming(open_dead_time_s=dead_s),
                              command=CommandTransport(delay_s=delay_s, jitter_s=jitter_s))
    responses = []
    for seed in range(8 if jitter_s else 1):
        plant = held(profile, seed=seed)
        plant.advance(0.0104)  # the command is given at a step boundary, t0 = 10 ms
        t0 = plant.time_s
        plant.set_valves(0, SUPPLY, CLOSED)
        p0 = plant.pressures_a_pa[0]
        while plant.pressures_a_pa[0] == p0:
            assert plant.time_s < t0 + 0.1, 'no response'
            if plant.time_s - t0 < delay_s - jitter_s - 1e-9:
                assert plant.applied_valves[0].tolist() == [CLOSED, CLOSED]
            plant.step()
        applied_s = float(plant.applied_since_s[0, 0]) - t0
        assert delay_s - jitter_s - 1e-9 <= applied_s < delay_s + jitter_s + DT
        assert applied_s == pytest.approx(round(applied_s / DT) * DT, abs=1e-9)  # a boundary
        # the first step with flow starts within half a step of the drivers' time + dead time
        first_flow_s = plant.time_s - DT - t0
        assert abs(first_flow_s - (applied_s + dead_s)) <= DT / 2 + 1e-9
        responses.append(applied_s)
    if jitter_s:
        assert max(responses) - min(responses) >= 2 * DT  # the jitter is there


def test_the_opening_and_closing_ramps():
    profile = HardwareProfile(valves=ValveTiming(open_dead_time_s=0.002, open_switch_time_s=0.004,
                                                 close_dead_time_s=0.001,
                                                 close_switch_time_s=0.002))
    plant = held(profile)
    plant.set_valves(0, SUPPLY, CLOSED)
    opening = increments(plant, 8)
    full = opening[-1]
    assert full > 500.0  # about 630 Pa per ms: choked from the supply, the rate is constant
    # openings at the steps' midpoints: 2 ms dead, then 1/8, 3/8, 5/8, 7/8 of the ramp, open
    np.testing.assert_allclose(opening / full, [0, 0, 0.125, 0.375, 0.625, 0.875, 1, 1],
                               rtol=1e-9, atol=1e-12)
    assert plant.valve_openings[0, 0].tolist() == [1.0, 0.0, 0.0]
    plant.set_valves(0, CLOSED, CLOSED)
    assert plant.effective_valves[0].tolist() == [CLOSED, CLOSED]
    closing = increments(plant, 5)
    np.testing.assert_allclose(closing / full, [1, 0.75, 0.25, 0, 0], rtol=1e-6, atol=1e-12)
    assert plant.valve_openings[0, 0].tolist() == [0.0, 0.0, 0.0]


def test_two_valves_are_partly_open_while_a_line_switches():
    profile = HardwareProfile(valves=ValveTiming(open_dead_time_s=0.001, open_switch_time_s=0.002,
                                                 close_dead_time_s=0.001,
                                                 close_switch_time_s=0.002))
    supply = ValveSupply()
    plant = held(profile, p0=300e3)
    plant.set_valves(0, SUPPLY, CLOSED)
    plant.advance(0.01)
    plant.set_valves(0, CLOSED, CLOSED)
    plant.set_valves(0, ATMOSPHERE, CLOSED)  # the supply closes while the vent opens
    volume = plant.chamber_volumes_m3[0, 0]
    seen_both = []
    for k in range(5):
        p = plant.pressures_a_pa[0]
        openings = plant.valve_openings[0, 0]
        plant.step()
        # at the step's midpoint: supply 1 - ramp, vent ramp, ramp = (k + 0.5 - 1) / 2
        ramp = min(max((k + 0.5 - 1.0) / 2.0, 0.0), 1.0)
        flow = ((1.0 - ramp) * supply.supply_orifice.flow_kg_s(supply.supply_pa, p)
                + ramp * supply.atmosphere_orifice.flow_kg_s(supply.atmosphere_pa, p))
        assert plant.pressures_a_pa[0] - p == pytest.approx(RT * flow * DT / volume, rel=1e-9)
        seen_both.append(bool(openings[0] > 0.0 and openings[2] > 0.0))
    assert seen_both == [False, False, True, False, False]  # at t = 2 ms: 0.5 and 0.5
    assert plant.valve_openings[0, 0].tolist() == [0.0, 0.0, 1.0]
    assert plant.air_used_kg[0] > 0.0


def test_a_stuck_valve_acts_at_once_over_the_valve_timing():
    plant = held(LAB.replace(command_jitter_s=0.0))
    plant.set_stuck_valve(0, 'a', SUPPLY)
    assert increments(plant, 1)[0] > 500.0  # open in the first step: no dead time
    plant.set_valves(0, VACUUM, CLOSED)
    plant.advance(0.05)
    assert plant.applied_valves[0].tolist() == [VACUUM, CLOSED]
    assert plant.effective_valves[0].tolist() == [SUPPLY, CLOSED]
    assert increments(plant, 1)[0] > 0.0  # still filling
    plant.set_stuck_valve(0, 'a', None)  # the applied vacuum takes over at once
    assert plant.valve_openings[0, 0].tolist() == [0.0, 1.0, 0.0]
    assert increments(plant, 1)[0] < 0.0


@pytest.mark.parametrize('seed', range(40))
def test_a_valve_switched_while_another_closes_opens_after_its_dead_time(seed):
    # Vent for 20 ms, close, vacuum: with 3 +- 3 ms of transport the vacuum's switch may come
    # while the atmosphere valve still closes, and its opening must wake the line once that
    # valve has closed (a plant that dropped it kept the vacuum closed for good; the drive's
    # fault monitor found that as no_response with the vacuum valve open).
    plant = held(LAB.replace(command_delay_s=0.003, command_jitter_s=0.003), p0=48e3, seed=seed)
    pressures = []
    for codes in [(ATMOSPHERE, CLOSED)] * 4 + [(CLOSED, ATMOSPHERE)] + [(VACUUM, CLOSED)] * 12:
        plant.set_valves(0, *codes)
        plant.advance(0.005)
        pressures.append(float(plant.pressures_a_pa[0]))
    assert plant.valve_openings[0, 0].tolist() == [0.0, 1.0, 0.0]
    assert pressures[-1] < pressures[5] - 3000.0


def test_commands_keep_their_order_through_the_jitter():
    delay_s, jitter_s = 0.010, 0.010  # commands 5 ms apart, each 0-20 ms late
    profile = HardwareProfile(command=CommandTransport(delay_s=delay_s, jitter_s=jitter_s))
    rng = np.random.default_rng(3)
    plant = held(profile, joints=3, seed=9)
    sent = {i: [] for i in range(3)}  # (time, codes)
    seen = {i: [] for i in range(3)}  # (time, codes) of each change the drivers apply
    for cycle in range(600):
        for i in range(3):
            if rng.random() < 0.7:
                codes = (int(rng.integers(4)), int(rng.integers(4)))
                if not sent[i] or codes != sent[i][-1][1]:
                    sent[i].append((plant.time_s, codes))
                plant.set_valves(i, *codes)
        for _ in range(5):
            plant.step()
            applied = plant.applied_valves
            for i in range(3):
                codes = tuple(applied[i].tolist())
                if codes != (seen[i][-1][1] if seen[i] else (CLOSED, CLOSED)):
                    seen[i].append((plant.time_s - DT, codes))  # applied at the step's start
    plant.advance(0.05)
    delays = []
    for i in range(3):
        assert tuple(plant.applied_valves[i].tolist()) == sent[i][-1][1]
        position = -1
        for time_s, codes in seen[i]:
            # each change is a later command than the last one applied (order kept), no
            # earlier than its own transport allows, no later than the latest due time of
            # its own and every earlier command
            later = [k for k in range(position + 1, len(sent[i])) if sent[i][k][1] == codes
                     and sent[i][k][0] + delay_s - jitter_s - 1e-9 <= time_s
                     < max(t for t, _ in sent[i][:k + 1]) + delay_s + jitter_s + DT]
            assert later, 'applied {} out of order or time at {}'.format(codes, time_s)
            position = later[0]
            delays.append(time_s - sent[i][position][0])
        assert len(seen[i]) > 0.25 * len(sent[i])  # many are not overtaken
    assert min(delays) < 0.004 and max(delays) > 0.016  # spread over the jitter's range


# ----------------------------------------------------------------------------- pressure


@pytest.mark.parametrize('batch', [1, 4, 10, HISTORY_STEPS])
def test_a_pressure_sensor_lag_is_63_percent_at_its_time_constant(batch):
    pressures = np.full((1, 2), 100e3)
    sensor = PressureSensors(PressureSensor(lag_s=0.020), pressures, DT,
                             np.random.default_rng(0))
    pressures[...] = 200e3  # a step of the true pressure
    readings = []
    for k in range(0, 100, batch):
        sensor.catch_up(np.tile(pressures.reshape(1, -1), (min(batch, 100 - k), 1)))
        readings.append((k + min(batch, 100 - k), sensor.read()[0, 0]))
    at = dict(readings)
    if 20 in at:
        assert (at[20] - 100e3) / 100e3 == pytest.approx(1.0 - math.exp(-1.0), rel=1e-9)
    assert (at[100] - 100e3) / 100e3 == pytest.approx(1.0 - math.exp(-5.0), rel=1e-9)


def test_a_pressure_reading_lags_a_fill_by_its_time_constant():
    lag_s = 0.010
    plant = held(HardwareProfile(pressure=PressureSensor(lag_s=lag_s)), p0=20e3)
    plant.set_valves(0, SUPPLY, CLOSED)
    for k in range(150):
        plant.step()
        if k % 3 == 0:  # read now and then: the sensors catch up in batches of any length
            plant.measured_pressures_pa()
    assert plant.pressures_a_pa[0] < 0.3 * 600e3  # still choked: a constant rate
    rate = (plant.pressures_a_pa[0] - 20e3) / plant.time_s
    keep = math.exp(-DT / lag_s)
    lag_pa = rate * DT * keep / (1.0 - keep)  # the exact first-order lag of a ramp per step
    assert lag_pa == pytest.approx(rate * (lag_s - DT / 2), rel=1e-3)
    assert plant.measured_pressures_pa()[0][0] == pytest.approx(
        plant.pressures_a_pa[0] - lag_pa, rel=1e-6)


def test_adc_steps():
    step_pa = 500.0
    plant = held(HardwareProfile(pressure=PressureSensor(resolution_pa=step_pa)))
    plant.set_valves(0, SUPPLY, CLOSED)
    readings = []
    for _ in range(100):
        plant.step()
        reading = plant.measured_pressures_pa()[0][0]
        assert reading / step_pa == round(reading / step_pa)
        assert abs(reading - plant.pressures_a_pa[0]) <= step_pa / 2 + 1e-9
        readings.append(reading)
    changes = np.diff(readings)
    assert set(changes.tolist()) <= {0.0, 500.0, 1000.0} and (changes > 0).sum() > 50


@pytest.mark.parametrize('resolution_pa', [0.0, LAB.pressure.resolution_pa])
def test_pressure_noise_has_its_standard_deviation(resolution_pa):
    noise = 100.0
    plant = held(HardwareProfile(pressure=PressureSensor(noise_std_pa=noise,
                                                         resolution_pa=resolution_pa)),
                 p0=250e3, joints=12)
    samples = np.array([np.concatenate(plant.measured_pressures_pa()) for _ in range(2000)])
    errors = samples - 250e3
    expected = math.sqrt(noise ** 2 + resolution_pa ** 2 / 12.0)
    assert np.std(errors) == pytest.approx(expected, rel=0.015)
    assert abs(np.mean(errors)) < 3.0
    # white: successive readings are uncorrelated
    lag_one = np.corrcoef(errors[1:].ravel(), errors[:-1].ravel())[0, 1]
    assert abs(lag_one) < 0.02


def test_sensor_faults_act_on_top_of_the_sensor_model():
    plant = held(LAB, p0=200e3)
    plant.set_sensor_fault(0, 'a', 'offset', 10e3)
    plant.set_sensor_fault(0, 'b', 'freeze', 123e3)
    pa, pb = plant.measured_pressures_pa()
    assert pa[0] == pytest.approx(210e3, abs=600.0) and pb[0] == 123e3


# ----------------------------------------------------------------------------- encoder


def gliding(profile, speed_rad_s=0.3):
    """Return a heavy frictionless vented joint without gravity, gliding at a constant speed."""
    plant = PneumaticPlant([JointPlantParams('j', inertia_kgm2=50.0, viscous_nms_per_rad=0.0,
                                             coulomb_nm=0.0, gravity=NO_GRAVITY)],
                           initial_positions_rad=-0.45, hardware=profile)
    plant.set_valves(0, ATMOSPHERE, ATMOSPHERE)
    plant.set_state(0, velocity_rad_s=speed_rad_s)
    return plant


@pytest.mark.parametrize('filter_s', [0.0, 0.005, 0.020])
def test_encoder_velocity_of_a_constant_speed_is_within_the_quantisation_bound(filter_s):
    resolution = LAB.encoder.resolution_rad
    plant = gliding(HardwareProfile(encoder=Encoder(resolution_rad=resolution,
                                                    velocity_filter_s=filter_s)))
    gain = lag_gain(DT, filter_s)
    reference = plant.velocities_rad_s[0]  # the same filter on the exact positions
    q_last = plant.positions_rad[0]
    errors = []
    for k in range(800):
        plant.step()
        q = plant.positions_rad[0]
        reference += gain * ((q - q_last) / DT - reference)
        q_last = q
        position = plant.measured_positions_rad()[0]
        assert position / resolution == pytest.approx(round(position / resolution), abs=1e-9)
        assert abs(position - q) <= resolution / 2 + 1e-12
        if k > 200:
            errors.append(plant.measured_velocities_rad_s()[0] - reference)
    assert abs(plant.velocities_rad_s[0] - 0.3) < 1e-3  # the speed held
    assert abs(reference - plant.velocities_rad_s[0]) < 1e-3
    # quantisation errors |e| <= res / 2 on each sample: the filtered difference is off by
    # at most gain * res / dt, and it is off (the quantisation shows)
    bound = gain * resolution / DT
    assert np.max(np.abs(errors)) <= bound * (1.0 + 1e-9)
    assert np.max(np.abs(errors)) > 0.3 * bound


def test_encoder_noise_and_the_velocity_noise_it_makes():
    noise = LAB.encoder.noise_std_rad
    filter_s = LAB.encoder.velocity_filter_s
    plant = held(HardwareProfile(encoder=Encoder(noise_std_rad=noise,
                                                 velocity_filter_s=filter_s)), joints=12)
    plant.advance(0.2)
    positions, velocities = [], []
    for _ in range(6000):
        plant.step()
        positions.append(plant.measured_positions_rad() - plant.positions_rad)
        velocities.append(plant.measured_velocities_rad_s())
    assert np.std(positions) == pytest.approx(noise, rel=0.03)
    # a first-order filter of differenced white noise: sigma gain sqrt(2 / (2 - gain)) / dt
    gain = lag_gain(DT, filter_s)
    expected = noise * gain * math.sqrt(2.0 / (2.0 - gain)) / DT
    assert np.std(velocities) == pytest.approx(expected, rel=0.05)
    assert abs(np.mean(velocities)) < 0.1 * expected


def test_a_state_reset_restarts_the_sensors_without_a_spike():
    plant = gliding(LAB)
    plant.advance(0.2)
    plant.set_state(0, position_rad=0.2, velocity_rad_s=0.0, pressure_a_pa=150e3)
    assert abs(plant.measured_velocities_rad_s()[0]) < 0.2
    assert abs(plant.measured_positions_rad()[0] - 0.2) < 0.01
    assert plant.measured_pressures_pa()[0][0] == pytest.approx(150e3, abs=1000.0)


# ----------------------------------------------------------------------------- loop


def test_the_closed_loop_feeds_the_drives_the_encoder_velocity():
    loop = ClosedLoop(['right_j5'], hardware=LAB, startup_brake_s=0.0)
    assert loop.plant.hardware == LAB
    controller = loop.controllers[0]
    step = controller.step
    fed = []

    def spy(time_s, position_rad, velocity_rad_s, pa_pa, pb_pa):
        fed.append((velocity_rad_s, float(loop.plant.measured_velocities_rad_s()[0]),
                    float(loop.plant.velocities_rad_s[0])))
        return step(time_s, position_rad, velocity_rad_s, pa_pa, pb_pa)
    controller.step = spy
    loop.run(0.5)
    assert len(fed) == 100
    assert all(given == measured for given, measured, _ in fed)
    assert any(given != true for given, _, true in fed)  # the encoder's, not the truth
    assert ClosedLoop(['right_j5']).plant.hardware == IDEAL
    with pytest.raises(ValueError, match='hardware'):
        ClosedLoop(['right_j5'], hardware=LAB, plant_kwargs={'hardware': IDEAL})
