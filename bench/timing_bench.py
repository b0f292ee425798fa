"""
Real timing without ROS: the drives on late command paths and on lossy links.

The closed loop of ``exo_pneumatic.sim.loop`` (the drives' controllers, fault monitors, input
checks and valve sender against the plant) on the ``lab`` hardware profile, in two sweeps:

* **late paths**: every valve command 0, 10, 20, 30 and 40 ms late (+- 5 ms uniform jitter
  beyond 0), with the plant's echo: a 0.5 rad robot move on J3 and J5 (its final error), a
  patient moving J3 as in the default session (the interaction torque RMS), the servo's
  state, and after a switch from robot_in_charge the largest motion of twelve joints with no
  patient;
* **lossy links**: 0, 5, 10, 20 and 30 % of the messages lost (``LossyLink``): the twelve
  joints from patient_in_charge to robot_in_charge and back, the largest motion after the
  brakes, the drives held for the link at the end, and the patient's torque on J3.

* **soak**: twelve joints for ``--soak-s`` of simulated time, every second a random mode
  switch or a push (a constant torque of up to 1.5 N m on one joint, as ``bench/soak.py``
  gives through ``/exo/human_torque``): every fault, with the time, the joint's mode and angle.

Every case also counts the faults the monitors found (any is a false one: nothing is injected).
Run: ``python bench/timing_bench.py [--seeds N] [--parts late,lossy,soak] [--out FILE]``;
prints the tables and writes JSON.  The figures are in docs/benchmarks.md (Real timing).
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
import json
import math
import random
import sys
import time
from typing import Any

from exo_pneumatic.control.drive_control import PATIENT_IN_CHARGE
from exo_pneumatic.control.drive_control import ROBOT_IN_CHARGE
from exo_pneumatic.model.joints import JOINT_NAMES
from exo_pneumatic.plant.hardware import HardwareProfile
from exo_pneumatic.plant.hardware import LAB
from exo_pneumatic.sim.loop import ClosedLoop
from exo_pneumatic.sim.loop import LossyLink
import numpy as np

RATE_HZ = 200.0
DELAYS_S = (0.0, 0.01, 0.02, 0.03, 0.04)
JITTER_S = 0.005
LOSSES = (0.0, 0.05, 0.1, 0.2, 0.3)
MOVE_RAD = 0.5
PATIENT_JOINT = 'right_j3'
PATIENT_AMPLITUDE_RAD = 0.3
PATIENT_FREQUENCY_HZ = 0.25


def _late(delay_s: float) -> HardwareProfile:
    return LAB.replace(command_delay_s=delay_s, command_jitter_s=JITTER_S if delay_s else 0.0)


def _faults(loop: ClosedLoop) -> int:
    return sum(monitor.event_count for monitor in loop.monitors)


def robot_move(hardware: HardwareProfile, link: LossyLink | None, seed: int
               ) -> tuple[float, int]:
    """Return the largest final error of a 0.5 rad robot move on J3 and J5, and the faults."""
    joints = ['right_j3', 'right_j5']
    loop = ClosedLoop(joints, supervised=True, hardware=hardware, link=link,
                      plant_kwargs={'seed': seed}, startup_brake_s=1.0)
    loop.run(3.0)
    loop.set_mode(ROBOT_IN_CHARGE)
    loop.run(1.0)
    goals = []
    for controller in loop.controllers:
        goals.append(controller.set_command(controller.set_position_rad + MOVE_RAD))
    loop.run(4.0)
    errors = [abs(float(q) - goal) for q, goal in zip(loop.plant.positions_rad, goals)]
    return max(errors), _faults(loop)


def patient_torque(hardware: HardwareProfile, link: LossyLink | None, seed: int
                   ) -> tuple[float, str | None, int]:
    """Return the patient's torque RMS moving J3 for 9 s, the servo's state and the faults."""
    loop = ClosedLoop([PATIENT_JOINT], supervised=True, hardware=hardware, link=link,
                      plant_kwargs={'seed': seed}, startup_brake_s=1.0)
    loop.run(4.0)
    start = loop.plant.time_s
    centre = float(loop.plant.positions_rad[0])
    torques: list[float] = []

    def patient(lp: ClosedLoop) -> None:
        t = lp.plant.time_s - start
        lp.plant.set_patient_target(0, centre + min(1.0, t) * PATIENT_AMPLITUDE_RAD * math.sin(
            2.0 * math.pi * PATIENT_FREQUENCY_HZ * t))
        if t > 1.0:
            torques.append(float(lp.plant.human_torque_nm[0]))

    loop.run(9.0, patient)
    rms = float(np.sqrt(np.mean(np.square(torques))))
    return rms, loop.controllers[0].servo_blocked, _faults(loop)


def mode_round(hardware: HardwareProfile, link: LossyLink | None, seed: int
               ) -> tuple[float, float, int, int]:
    """
    Run twelve joints patient 3-10 s, robot 10-16 s, patient 16-22 s.

    :returns: the largest motion from 3.5 s (rad), the largest after the switch back from
        16 s (rad), the drives holding for the link at the end, the faults.
    """
    loop = ClosedLoop(JOINT_NAMES, supervised=True, hardware=hardware, link=link,
                      plant_kwargs={'seed': seed}, startup_brake_s=3.0)
    loop.run(3.5)
    reference = np.array(loop.plant.positions_rad)
    worst = 0.0
    trace = loop.trace(6.5)
    worst = max(worst, float(np.abs(trace['positions_rad'] - reference).max()))
    loop.set_mode(ROBOT_IN_CHARGE)
    trace = loop.trace(6.0)
    worst = max(worst, float(np.abs(trace['positions_rad'] - reference).max()))
    switched = np.array(loop.plant.positions_rad)
    loop.set_mode(PATIENT_IN_CHARGE)
    trace = loop.trace(6.0)
    after = float(np.abs(trace['positions_rad'] - switched).max())
    worst = max(worst, float(np.abs(trace['positions_rad'] - reference).max()))
    held = sum(1 for reason in loop.input_holds
               if reason is not None and reason.startswith('the link loses'))
    return worst, after, held, _faults(loop)


def soak(seconds: float, seed: int) -> dict[str, Any]:
    """Run the ROS-free soak of the module docstring; return its events and faults."""
    rng = random.Random(seed)
    loop = ClosedLoop(JOINT_NAMES, supervised=True, hardware=LAB, plant_kwargs={'seed': seed},
                      startup_brake_s=3.0)
    loop.run(3.0)
    events = {'mode': 0, 'push': 0}
    faults: list[dict[str, Any]] = []
    seen = [0] * len(JOINT_NAMES)
    while loop.plant.time_s < seconds:
        if rng.random() < 0.5:
            events['mode'] += 1
            loop.set_mode(rng.choice([PATIENT_IN_CHARGE, ROBOT_IN_CHARGE]))
        else:
            events['push'] += 1
            loop.plant.set_human_torque(rng.choice(JOINT_NAMES), rng.uniform(-1.5, 1.5))
        loop.run(1.0)
        for i, monitor in enumerate(loop.monitors):
            new = monitor.event_count - seen[i]
            for found in list(monitor.events)[-new:] if new else []:
                faults.append({'joint': JOINT_NAMES[i], 'time_s': found.time_s,
                               'message': found.message, 'mode': loop.controllers[i].mode,
                               'position_rad': float(loop.plant.positions_rad[i])})
            seen[i] = monitor.event_count
    return {'seconds': seconds, 'seed': seed, 'events': events, 'faults': faults}


def _print_table(columns: Sequence[str], rows: Sequence[Sequence[str]]) -> None:
    """Print a Markdown table (the form docs/benchmarks.md takes it in)."""
    print('| ' + ' | '.join(columns) + ' |')
    print('|' + '---|' * len(columns))
    for cells in rows:
        print('| ' + ' | '.join(cells) + ' |')


def _range(values: Sequence[float]) -> str:
    return '{:.3f}-{:.3f}'.format(min(values), max(values))


def late_paths(seeds: int) -> list[dict[str, Any]]:
    """Run the late-path sweep; return one row per delay."""
    rows = []
    for delay in DELAYS_S:
        hardware = _late(delay)
        moves = [robot_move(hardware, None, seed) for seed in range(seeds)]
        patients = [patient_torque(hardware, None, seed) for seed in range(seeds)]
        rounds = [mode_round(hardware, None, seed) for seed in range(seeds)]
        rows.append({
            'delay_ms': 1e3 * delay,
            'move_error_rad': [m[0] for m in moves],
            'patient_rms_nm': [p[0] for p in patients],
            'servo': patients[0][1] or 'on',
            'switch_motion_rad': [r[1] for r in rounds],
            'motion_rad': [r[0] for r in rounds],
            'faults': sum(m[1] for m in moves) + sum(p[2] for p in patients)
            + sum(r[3] for r in rounds)})
    return rows


def lossy_links(seeds: int) -> list[dict[str, Any]]:
    """Run the lossy-link sweep; return one row per share of lost messages."""
    rows = []
    for loss in LOSSES:
        rounds = [mode_round(LAB, LossyLink(loss=loss, seed=seed), seed)
                  for seed in range(seeds)]
        patients = [patient_torque(LAB, LossyLink(loss=loss, seed=seed), seed)
                    for seed in range(seeds)]
        rows.append({
            'loss_percent': 100.0 * loss,
            'motion_rad': [r[0] for r in rounds],
            'switch_motion_rad': [r[1] for r in rounds],
            'held_for_the_link': [r[2] for r in rounds],
            'patient_rms_nm': [p[0] for p in patients],
            'faults': sum(r[3] for r in rounds) + sum(p[2] for p in patients)})
    return rows


def main(argv: Sequence[str] | None = None) -> int:
    """Run both sweeps, print their tables and write the JSON."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    parser.add_argument('--seeds', type=int, default=2, help='seeds per case (default 2)')
    parser.add_argument('--out', default=None, help='write the results as JSON here')
    parser.add_argument('--parts', default='late,lossy',
                        help='of late, lossy and soak (default late,lossy)')
    parser.add_argument('--soak-s', type=float, default=400.0,
                        help='simulated time of the soak, s (default 400)')
    options = parser.parse_args(argv)
    if options.seeds < 1:
        parser.error('--seeds must be at least 1')
    parts = set(options.parts.split(','))
    if not parts <= {'late', 'lossy', 'soak'}:
        parser.error('--parts takes late, lossy and soak')
    began = time.monotonic()
    results: dict[str, Any] = {'seeds': options.seeds}
    if 'late' in parts:
        results['late_paths'] = late_paths(options.seeds)
        _print_table(['commands late', '0.5 rad move, final error', 'patient J3 RMS',
                      'torque servo', 'motion after a switch to patient', 'motion, whole round',
                      'faults'],
                     [['{:.0f} ms'.format(row['delay_ms']),
                       '{} rad'.format(_range(row['move_error_rad'])),
                       '{} N m'.format(_range(row['patient_rms_nm'])), row['servo'][:40],
                       '{} rad'.format(_range(row['switch_motion_rad'])),
                       '{} rad'.format(_range(row['motion_rad'])), str(row['faults'])]
                      for row in results['late_paths']])
    if 'lossy' in parts:
        results['lossy_links'] = lossy_links(options.seeds)
        _print_table(['messages lost', 'motion, whole round', 'motion after a switch to patient',
                      'drives held for the link', 'patient J3 RMS', 'faults'],
                     [['{:.0f} %'.format(row['loss_percent']),
                       '{} rad'.format(_range(row['motion_rad'])),
                       '{} rad'.format(_range(row['switch_motion_rad'])),
                       '{} of 12'.format('-'.join(
                           str(n) for n in sorted(set(row['held_for_the_link'])))),
                       '{} N m'.format(_range(row['patient_rms_nm'])), str(row['faults'])]
                      for row in results['lossy_links']])
    if 'soak' in parts:
        results['soak'] = [soak(options.soak_s, seed) for seed in range(options.seeds)]
        for run in results['soak']:
            print('soak seed {}: {:.0f} s simulated, events {}, faults {}'.format(
                run['seed'], run['seconds'], run['events'], len(run['faults'])))
            for found in run['faults']:
                print('  {time_s:.2f} s {joint} ({mode}, {position_rad:+.3f} rad): '
                      '{message}'.format(**found))
    results['wall_s'] = time.monotonic() - began
    if options.out:
        with open(options.out, 'w', encoding='utf-8') as stream:
            json.dump(results, stream, indent=1)
    print('took {:.0f} s'.format(results['wall_s']))
    return 0


if __name__ == '__main__':
    sys.exit(main())
