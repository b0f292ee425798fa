"""
A bounded soak: the session repeated with random mode switches, pushes and injected faults.

In-process lockstep stack (plant, drives, mode manager) plus a counting probe.  Every
``--period-s`` of simulated time one random event: a mode request, a push on
``/exo/human_torque``, or a fault injected through the plant's ``fault.*`` / ``supply_pa``
parameters, held for one period, cleared, and the drive reset through its
``reset_faults`` service.  Reported: cycles missed (plant cycles a drive did not receive),
faults detected against injected, and messages counted by the probe against published.
Messages are counted with a probe, not the bag recorder (this soak does not depend on it).

Run: ``python bench/soak.py [--minutes 3] [--joints right_j5 left_j3] [--json out.json]``.
"""

import argparse
from collections.abc import Sequence
import functools
import json
import os
import random
import sys
import time
from typing import Any

BENCH_DIR = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, BENCH_DIR)
import common  # noqa: E402, I100

common.setup_environment(int(os.environ.get('EXO_BENCH_DOMAIN_ID', 82)))

from exo_pneumatic.ros.bringup import Stack  # noqa: E402
from exo_pneumatic.wire import topics  # noqa: E402, I100
import rclpy  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.publisher import Publisher  # noqa: E402
from rclpy.qos import QoSProfile  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import String  # noqa: E402
from std_msgs.msg import UInt8MultiArray  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

# name -> (parameters to inject {suffix: value}, parameters to clear), per joint.
FAULTS: dict[str, tuple[dict[str, float | int | str], dict[str, float | int | str]]] = {
    'leak': ({'leak_a_m3_s_pa': 1e-10}, {'leak_a_m3_s_pa': 0.0}),
    'vent': ({'stuck_valve_a': 3}, {'stuck_valve_a': -1}),
    'jump': ({'sensor_b': 'offset:30000'}, {'sensor_b': ''}),
    'out_of_limits': ({'sensor_a': 'out_of_range:700000'}, {'sensor_a': ''}),
}


class Counter(Node):
    """Count /joint_states and every drive's valve commands."""

    def __init__(self, context: Context, joints: Sequence[str]) -> None:
        super().__init__('soak_counter', context=context)
        self.counts = {topics.JOINT_STATES: 0}
        deep = QoSProfile(depth=1000)
        self.create_subscription(JointState, topics.JOINT_STATES,
                                 functools.partial(self._count, topics.JOINT_STATES), deep)
        for joint in joints:
            topic = topics.joint_topic(joint, 'valves')
            self.counts[topic] = 0
            self.create_subscription(UInt8MultiArray, topic,
                                     functools.partial(self._count, topic), deep)
        self.request = self.create_publisher(String, topics.MODE_REQUEST, deep)
        self.push = self.create_publisher(JointState, topics.HUMAN_TORQUE, deep)
        self.clients_ = {j: self.create_client(Trigger, topics.joint_topic(j, 'reset_faults'))
                         for j in joints}

    def _count(self, topic: str, msg: Any = None) -> None:
        self.counts[topic] += 1


class CountingPublisher:
    """Wrap a publisher and count what goes through it."""

    def __init__(self, publisher: Publisher) -> None:
        self.publisher = publisher
        self.count = 0

    def publish(self, msg: Any) -> None:
        self.count += 1
        self.publisher.publish(msg)

    def __getattr__(self, name: str) -> Any:
        """Delegate the rest (``wait_for_all_acked``, ...) to the publisher."""
        return getattr(self.__dict__['publisher'], name)


def run(minutes: float, joints: Sequence[str], period_s: float, seed: int,
        with_faults: bool = True) -> common.Result:
    """
    Run the soak for ``minutes`` of wall time and return the report (dict).

    :param with_faults: inject faults among the events; without, every fault found is a false
        one.
    """
    rng = random.Random(seed)
    context = Context()
    rclpy.init(context=context)
    stack = Stack(context=context, joints=joints, realtime=False, manager_params={})
    counter = Counter(context, joints)
    stack.add_node(counter)
    valves_out: dict[str, CountingPublisher] = {}
    # The counting stand-ins replace the nodes' publishers (setattr: they are no Publisher).
    for joint, drive in stack.drives.items():
        valves_out[joint] = CountingPublisher(drive.valves_publisher)
        setattr(drive, 'valves_publisher', valves_out[joint])
    plant = stack.plant
    assert plant is not None  # the stack runs its simulated plant
    js_out = CountingPublisher(plant.joint_states_publisher)
    setattr(plant, 'joint_states_publisher', js_out)
    injected = dict.fromkeys(FAULTS, 0)
    detected = dict.fromkeys(FAULTS, 0)
    events = {'mode': 0, 'push': 0, 'fault': 0}
    missed: list[dict[str, Any]] = []
    try:
        stack.run_for(3.0)
        end = time.monotonic() + 60.0 * minutes
        while time.monotonic() < end:
            kind = rng.choice(['mode', 'push', 'fault'] if with_faults else ['mode', 'push'])
            events[kind] += 1
            if kind == 'mode':
                mode = rng.choice(['patient_in_charge', 'robot_in_charge'])
                counter.request.publish(String(data=mode))
                stack.run_for(period_s)
            elif kind == 'push':
                joint = rng.choice(joints)
                counter.push.publish(JointState(name=[joint],
                                                effort=[rng.uniform(-1.5, 1.5)]))
                stack.run_for(period_s)
            else:
                joint, name = rng.choice(joints), rng.choice(sorted(FAULTS))
                inject, clear = FAULTS[name]
                drive = stack.drives[joint]
                before = drive.monitor.event_count
                plant.set_parameters([Parameter('fault.{}.{}'.format(joint, k), value=v)
                                      for k, v in inject.items()])
                injected[name] += 1
                stack.run_for(period_s)
                if drive.monitor.event_count > before:
                    detected[name] += 1
                else:
                    missed.append({'joint': joint, 'fault': name, 'mode': drive.controller.mode,
                                   'last_valves': list(drive.last_valves or ())})
                plant.set_parameters([Parameter('fault.{}.{}'.format(joint, k), value=v)
                                      for k, v in clear.items()])
                future = counter.clients_[joint].call_async(Trigger.Request())
                stack.spin_until(future.done, 10.0)
                stack.run_for(period_s)
        stack.run_for(0.1)
        # Stop the lockstep plant, then let the last messages arrive.
        stack.executor.remove_node(plant)
        deadline = time.monotonic() + 0.5
        while time.monotonic() < deadline:
            stack.executor.spin_once(timeout_sec=0.01)
        plant_cycles = plant.cycles
        report = {
            'minutes': minutes, 'joints': list(joints), 'sim_time_s': plant.plant.time_s,
            'plant_cycles': plant_cycles, 'events': events,
            'cycles_missed': {j: plant_cycles - d.joint_states_received
                              for j, d in stack.drives.items()},
            'faults_injected': injected, 'faults_detected': detected, 'faults_missed': missed,
            # with nothing injected, every fault a monitor found is a false one
            'false_faults': ({} if with_faults else {
                j: d.monitor.summary() or 'latched and reset'
                for j, d in stack.drives.items() if d.monitor.event_count}),
            'messages': {
                topics.JOINT_STATES: {'published': js_out.count,
                                      'counted': counter.counts[topics.JOINT_STATES]},
                **{topics.joint_topic(j, 'valves'): {
                    'published': valves_out[j].count,
                    'counted': counter.counts[topics.joint_topic(j, 'valves')]}
                   for j in joints}},
            'recorder': 'not used: messages counted by a probe subscription',
        }
    finally:
        stack.shutdown()
        rclpy.try_shutdown(context=context)
    return report


def print_table(report: common.Result) -> None:
    """Print the report as a table."""
    print('soak: {:.2f} min wall, {:.1f} s simulated, {} plant cycles, events {}'.format(
        report['minutes'], report['sim_time_s'], report['plant_cycles'], report['events']))
    print('{:<28} {:>10}'.format('joint', 'missed'))
    for joint, missed in report['cycles_missed'].items():
        print('{:<28} {:>10}'.format(joint, missed))
    print('{:<28} {:>10} {:>10}'.format('fault', 'injected', 'detected'))
    for name in report['faults_injected']:
        print('{:<28} {:>10} {:>10}'.format(name, report['faults_injected'][name],
                                            report['faults_detected'][name]))
    print('{:<28} {:>10} {:>10}'.format('topic', 'published', 'counted'))
    for topic, row in report['messages'].items():
        print('{:<28} {:>10} {:>10}'.format(topic, row['published'], row['counted']))


def main(argv: Sequence[str] | None = None) -> int:
    """Run the soak; print the table, write the JSON; exit 1 on a missed cycle or message."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--minutes', type=float, default=3.0, help='wall time (default 3)')
    parser.add_argument('--joints', nargs='+', default=['right_j5', 'left_j3'])
    parser.add_argument('--period-s', type=float, default=1.0,
                        help='simulated time between events (default 1)')
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--json', default='soak.json', help='output file (default soak.json)')
    parser.add_argument('--no-faults', action='store_true',
                        help='mode switches and pushes only: any fault found is a false one '
                        '(exit 1)')
    options = parser.parse_args(argv)
    report = run(options.minutes, options.joints, options.period_s, options.seed,
                 with_faults=not options.no_faults)
    print_table(report)
    if options.no_faults:
        print('false faults: {}'.format(report['false_faults'] or 'none'))
    with open(options.json, 'w', encoding='utf-8') as stream:
        json.dump(report, stream, indent=2)
    ok = (not any(report['cycles_missed'].values()) and not report['false_faults']
          and all(r['published'] == r['counted'] for r in report['messages'].values()))
    return 0 if ok else 1


if __name__ == '__main__':
    sys.exit(main())
