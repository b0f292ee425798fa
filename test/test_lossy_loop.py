"""
A lossy link without ROS: the closed loop of sim/loop.py over a LossyLink, many seeds.

Every message between the plant and the drives (``/joint_states``, each pressure, the echo,
each valve command) is lost independently; the drives take their inputs and send their
valves as the drive node does (control/drive_inputs.py, control/valve_sender.py), the plant
closes the valves of a drive it has not heard from.  One arm on the ``lab`` hardware profile
goes from patient_in_charge to robot_in_charge and back (the lines ramp up to the robot's
pressures and down again: valves at work) over a link that loses 10 % of the messages, for
many seeds: no false fault and no joint beyond 0.1 rad from where the brakes let go.  A link
gone for 0.5 s holds every drive; they resume by themselves; one that loses 30 % holds every
drive, no fault.  A patient moving a joint over the 10 % link keeps the torque servo and its
transparency.
"""

from __future__ import annotations

import dataclasses

from exo_pneumatic.control.drive_control import PATIENT_IN_CHARGE
from exo_pneumatic.control.drive_control import ROBOT_IN_CHARGE
from exo_pneumatic.control.drive_inputs import RESUME_SAMPLE_LOSS
from exo_pneumatic.model.joints import JOINT_NAMES
from exo_pneumatic.plant.hardware import LAB
from exo_pneumatic.sim.loop import ClosedLoop
from exo_pneumatic.sim.loop import LossyLink
import numpy as np
import pytest
from test_transparency import move
from test_transparency import TRANSPARENCY_RMS_NM

ARM = JOINT_NAMES[:6]
BOUND_RAD = 0.1
OUTAGE_BOUND_RAD = 0.25
"""Largest motion from a 0.5 s outage while the valves ramp the lines (trapped air), rad."""
SEEDS = range(4)
RATE_HZ = 200.0
BRAKE_S = 3.0
ROBOT_AT_S = 6.0
PATIENT_AT_S = 10.0
END_S = 14.0


def _switching(loop, seconds):
    """Run the scenario's cycles and mode switches for ``seconds``; yield each cycle's time."""
    for _ in range(int(round(seconds * RATE_HZ))):
        t = loop.plant.time_s
        if abs(t - ROBOT_AT_S) < 1e-6:
            loop.set_mode(ROBOT_IN_CHARGE)
        elif abs(t - PATIENT_AT_S) < 1e-6:
            loop.set_mode(PATIENT_IN_CHARGE)
        loop.cycle()
        yield t


def _run(link, settings=None, seed=0, hardware=LAB):
    """Run the scenario; return (largest excursion after the brakes, faults, the loop)."""
    loop = ClosedLoop(ARM, settings=settings, supervised=True, hardware=hardware,
                      plant_kwargs={'seed': seed}, link=link, startup_brake_s=BRAKE_S)
    reference = None
    worst = 0.0
    for _ in _switching(loop, END_S):
        if loop.plant.time_s >= BRAKE_S + 0.5:
            q = np.array(loop.plant.positions_rad)
            if reference is None:
                reference = q.copy()
            worst = max(worst, float(np.abs(q - reference).max()))
    faults = {ARM[i]: m.summary() for i, m in enumerate(loop.monitors) if m.faults}
    return worst, faults, loop


@pytest.mark.slow
def test_ten_percent_loss_is_no_fault_and_no_joint_beyond_the_bound_over_many_seeds():
    results = [_run(LossyLink(loss=0.1, seed=seed), seed=seed) for seed in SEEDS]
    excursions = [round(worst, 3) for worst, _, _ in results]
    print('10 % loss: largest excursion per seed (rad):', excursions)
    assert all(not faults for _, faults, _ in results), [f for _, f, _ in results]
    assert max(excursions) < BOUND_RAD, excursions
    for _, _, loop in results:
        assert 0.09 < loop.messages_lost / loop.messages < 0.11
        # about 27 % of the samples lost or without their pressures: 1 - 0.9 ** 3
        assert all(0.2 < inputs.sample_loss_share < 0.35 for inputs in loop.inputs)
        # lost commands that the echo showed were sent again
        assert sum(sender.resends for sender in loop.senders) > 0


@pytest.mark.slow
def test_ten_percent_loss_on_a_late_path_is_no_fault_and_no_joint_beyond_the_bound():
    # The path the drives measured between two processes on UDP (10-17 ms): the torque line
    # takes the lower line where its commands in flight will put it, or it chases the lower
    # line a path behind during the switch ramps (0.11-0.16 rad on two seeds of four).
    late = LAB.replace(command_delay_s=0.010, command_jitter_s=0.005)
    results = [_run(LossyLink(loss=0.1, seed=seed), seed=seed, hardware=late)
               for seed in SEEDS]
    excursions = [round(worst, 3) for worst, _, _ in results]
    print('10 % loss, 10 +- 5 ms late: largest excursion per seed (rad):', excursions)
    assert all(not faults for _, faults, _ in results), [f for _, f, _ in results]
    assert max(excursions) < BOUND_RAD, excursions


@pytest.mark.slow
def test_on_ten_percent_loss_a_moving_patient_keeps_the_torque_servo_and_its_transparency():
    joint = 'right_j3'
    loop = ClosedLoop([joint], supervised=True, hardware=LAB, link=LossyLink(loss=0.1),
                      startup_brake_s=1.0)
    loop.run(4.0)
    rms = move(loop, joint, 9.0)
    print('10 % loss: interaction RMS {:.3f} N m'.format(rms))
    assert not any(m.faults for m in loop.monitors)
    assert loop.controllers[0].servo_blocked is None
    assert rms <= TRANSPARENCY_RMS_NM


def test_a_whole_link_loses_nothing():
    worst, faults, loop = _run(LossyLink(loss=0.0))
    assert not faults and worst < BOUND_RAD
    assert loop.messages_lost == 0
    assert all(inputs.sample_loss_share == 0.0 for inputs in loop.inputs)


def test_a_link_gone_longer_than_the_stale_timeout_holds_and_the_drives_resume():
    outage = (8.0, 8.5)
    link = LossyLink(loss=0.0, outages=(outage,))
    loop = ClosedLoop(ARM, supervised=True, hardware=LAB, link=link, startup_brake_s=BRAKE_S)
    held_at = resumed_at = None
    for _ in range(int(round(10.0 * RATE_HZ))):
        t = loop.plant.time_s
        loop.cycle()
        holding = all(reason is not None for reason in loop.input_holds)
        running = all(reason is None for reason in loop.input_holds)
        if t >= outage[0] and held_at is None and holding:
            held_at = t
            assert set(loop.input_holds) == {'joint_states stale'}, loop.input_holds
        if held_at is not None and t >= outage[1] and resumed_at is None and running:
            resumed_at = t
    assert held_at is not None and held_at - outage[0] <= link.stale_timeout_s + 0.01
    assert resumed_at is not None and resumed_at - outage[1] <= 0.05, resumed_at
    assert not any(m.faults for m in loop.monitors)


def _outage_in_the_ramp(seed, open_valve_timeout_s):
    """Return the largest motion from a 0.5 s outage 1 s into the ramp to patient_in_charge."""
    outage_s = PATIENT_AT_S + 1.0 + 0.005 * seed
    link = LossyLink(loss=0.1, seed=seed, outages=((outage_s, outage_s + 0.5),),
                     open_valve_timeout_s=open_valve_timeout_s)
    late = LAB.replace(command_delay_s=0.010, command_jitter_s=0.005)
    loop = ClosedLoop(JOINT_NAMES, supervised=True, hardware=late, plant_kwargs={'seed': seed},
                      link=link, startup_brake_s=BRAKE_S)
    reference = None
    worst = 0.0
    for t in _switching(loop, outage_s + 2.0):
        if reference is None and t >= outage_s - 0.05:
            reference = np.array(loop.plant.positions_rad)
        if reference is not None:
            worst = max(worst, float(np.abs(np.array(loop.plant.positions_rad)
                                            - reference).max()))
    assert not any(m.faults for m in loop.monitors)
    return worst


@pytest.mark.slow
def test_a_link_lost_in_the_middle_of_the_valves_work_ends_the_pulses_within_four_cycles():
    # While the lines ramp down to patient_in_charge every drive has pulses at work; the link
    # goes for 0.5 s.  The plant closes a joint in a pulse once its command is older than
    # open_valve_timeout_s (the drives renew a pulse every cycle): the pulses end there, and
    # the arms move only as far as the trapped air lets them.  With the 0.1 s watchdog alone
    # the pulses ran on for 0.1 s.
    moved = [round(_outage_in_the_ramp(seed, LossyLink().open_valve_timeout_s), 3)
             for seed in range(3)]
    control = round(_outage_in_the_ramp(0, LossyLink().valve_timeout_s), 3)
    print('outage in the ramp: moved per seed (rad):', moved, 'with the 0.1 s watchdog alone:',
          control)
    assert max(moved) < OUTAGE_BOUND_RAD, moved
    assert control > OUTAGE_BOUND_RAD, control


def test_a_link_that_loses_most_samples_holds_every_drive_and_is_no_fault():
    # 30 % of the messages: 30 % of the samples missed, two thirds lost or incomplete.
    loop = ClosedLoop(ARM, supervised=True, hardware=LAB, link=LossyLink(loss=0.3),
                      startup_brake_s=BRAKE_S)
    loop.run(BRAKE_S + 2.0)
    reasons = [set() for _ in ARM]

    def record(loop):
        for seen, reason in zip(reasons, loop.input_holds):
            seen.add(reason)

    loop.run(1.0, record)
    assert not any(m.faults for m in loop.monitors)
    # held all along: for the link, or for a run of lost samples longer than the stale timeout
    link = 'the link loses more than 25 % of the samples'
    stale = {'joint_states stale', 'pressure_a stale', 'pressure_b stale'}
    assert all(link in seen and seen <= stale | {link} for seen in reasons), reasons
    # the running share of a link that loses 30 % (it wanders by a few percent about the
    # hold's bound, 25 %) stays above the bound the drives resume at
    assert all(inputs.missed_share > RESUME_SAMPLE_LOSS for inputs in loop.inputs)


def test_a_lossy_link_is_checked():
    with pytest.raises(ValueError, match='loss'):
        LossyLink(loss=1.0)
    with pytest.raises(ValueError, match='kinds'):
        LossyLink(kinds=frozenset(('pressure',)))
    with pytest.raises(ValueError, match='outage'):
        LossyLink(outages=((2.0, 1.0),))
    with pytest.raises(ValueError, match='supervised'):
        ClosedLoop(ARM, link=LossyLink())
    assert dataclasses.replace(LossyLink(), loss=0.3).loss == 0.3
