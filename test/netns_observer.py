"""
An independent observer of a stack, run as a process inside a test's network namespace.

Run as ``python test/netns_observer.py --seconds S --out FILE [--mode-at T MODE ...]``: it
records every ``/joint_states`` sample (wall receive time, positions), every drive's latched
``drive_state`` and the command path each drive reports on ``/diagnostics``, publishes the
mode requests it was given at their times (seconds after the first ``/joint_states``), prints
``ALL_OK <t>`` each time every drive has become ``ok`` and ``STATES <t> <json>`` every second,
and writes everything as JSON to ``FILE`` when it ends (after ``--seconds`` or on SIGINT).
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from exo_pneumatic.model.joints import JOINT_NAMES
from exo_pneumatic.runtime.qos import LATCHED_QOS
from exo_pneumatic.wire import topics
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState
from std_msgs.msg import String


class NetnsObserver(Node):
    """Record what the stack publishes (see the module docstring)."""

    def __init__(self, context: Context) -> None:
        super().__init__('netns_observer', context=context)
        self.first_js: float | None = None
        self.samples: list[tuple[float, dict[str, float]]] = []
        self.states: dict[str, list[tuple[float, str]]] = {j: [] for j in JOINT_NAMES}
        self.paths: dict[str, list[tuple[float, dict[str, str]]]] = {j: [] for j in JOINT_NAMES}
        self.create_subscription(JointState, topics.JOINT_STATES, self._on_js,
                                 QoSProfile(depth=50))
        self.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self._on_diagnostics,
                                 QoSProfile(depth=50))
        for joint in JOINT_NAMES:
            self.create_subscription(String, topics.joint_topic(joint, 'drive_state'),
                                     self._state_callback(joint), LATCHED_QOS)
        self.mode_request = self.create_publisher(String, topics.MODE_REQUEST, 10)

    def _state_callback(self, joint: str) -> Any:
        return lambda msg: self.states[joint].append((time.monotonic(), msg.data))

    def _on_js(self, msg: JointState) -> None:
        now = time.monotonic()
        if self.first_js is None:
            self.first_js = now
        names = list(msg.name)
        self.samples.append((now, {j: msg.position[names.index(j)] for j in JOINT_NAMES
                                   if j in names}))

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            joint = status.hardware_id
            if joint in self.paths:
                wanted = ('judged_cycles', 'patient_servo', 'samples_lost', 'samples_missed',
                          'valve_resends')
                values = {kv.key: kv.value for kv in status.values
                          if kv.key.startswith('command_') or kv.key in wanted}
                self.paths[joint].append((time.monotonic(), values))

    def all_ok(self) -> bool:
        """Return True when every drive's last state is ``ok``."""
        return all(h and h[-1][1].startswith('ok') for h in self.states.values())


def main(argv: list[str] | None = None) -> int:
    """Observe for ``--seconds`` and write the JSON record."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--seconds', type=float, required=True)
    parser.add_argument('--out', required=True)
    parser.add_argument('--mode-at', nargs=2, action='append', default=[],
                        metavar=('T', 'MODE'))
    options = parser.parse_args(argv)
    schedule = sorted((float(t), mode) for t, mode in options.mode_at)
    stop = []
    signal.signal(signal.SIGINT, lambda *_: stop.append(True))
    context = Context()
    rclpy.init(context=context)
    observer = NetnsObserver(context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(observer)
    start = time.monotonic()
    was_ok = False
    announced = False
    last_print = start
    try:
        while not stop and time.monotonic() - start < options.seconds:
            executor.spin_once(timeout_sec=0.02)
            now = time.monotonic()
            if observer.first_js is not None and not announced:
                announced = True
                print('FIRST_JS {:.3f}'.format(observer.first_js - start), flush=True)
            if observer.first_js is not None and schedule and \
                    now - observer.first_js >= schedule[0][0]:
                observer.mode_request.publish(String(data=schedule.pop(0)[1]))
            ok = observer.all_ok()
            if ok and not was_ok:
                print('ALL_OK {:.3f}'.format(now - start), flush=True)
            was_ok = ok
            if now - last_print >= 1.0:
                last_print = now
                print('STATES {:.3f} {}'.format(now - start, json.dumps(
                    {j: h[-1][1] if h else None for j, h in observer.states.items()})),
                    flush=True)
    finally:
        with open(options.out, 'w') as stream:
            json.dump({'start': start, 'first_js': observer.first_js,
                       'samples': observer.samples, 'states': observer.states,
                       'paths': observer.paths}, stream)
        executor.shutdown()
        observer.destroy_node()
        rclpy.try_shutdown(context=context)
    return 0


if __name__ == '__main__':
    sys.exit(main())
