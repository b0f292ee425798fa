"""
Two PCs on a lossy link: the plant and the drives as two processes, datagrams dropped between.

The test makes a network namespace of its own (only its loopback), runs ``sim_plant`` and
``bringup --no-plant`` in it with Fast DDS on UDP only (``FASTDDS_BUILTIN_TRANSPORTS=UDPv4``:
shared memory would hide the network), and an nftables rule drops a share of the datagrams of
the test's ROS domain, as between a lab's two PCs on a poor link.  An independent observer in
the namespace (``test/netns_observer.py``) records the arm, the drive states and the command
path each drive measures.  With 10 % dropped the stack starts, goes to robot_in_charge and back
(the drives' pressures ramp: valves at work) with no false fault and no joint beyond 0.1 rad;
the link then goes for 0.5 s (longer than the stale timeout): the drives hold and resume by
themselves.  Needs root, ``ip`` and ``nft`` (the Debian package nftables; ``.ci/run`` installs
it); skipped with the reason otherwise.
"""

import json
import os
import queue
import re
import shutil
import signal
import subprocess
import sys
import threading
import time

from exo_pneumatic.model.joints import JOINT_NAMES
import pytest

pytestmark = pytest.mark.slow

BOUND_RAD = 0.1
LOSS_PERCENT = 10
OUTAGE_S = 0.5
HERE = os.path.dirname(os.path.abspath(__file__))


def _missing():
    if os.geteuid() != 0:
        return 'needs root for a network namespace'
    for tool in ('ip', 'nft'):
        if shutil.which(tool) is None:
            return 'needs {} (apt-get install iproute2 nftables)'.format(tool)
    return None


def _domain_ports(domain):
    # RTPS port mapping: 7400 + 250 d is the domain's first port, 250 ports each.
    first = 7400 + 250 * domain
    return first, first + 249


class Namespace:
    """A network namespace with loopback up and a drop rule on the domain's UDP ports."""

    def __init__(self, domain):
        self.name = 'exo_test_{}'.format(os.getpid())
        self.ports = _domain_ports(domain)
        subprocess.run(['ip', 'netns', 'add', self.name], check=True)
        self.run('ip', 'link', 'set', 'lo', 'up')
        # Discovery by multicast on the namespace's own loopback (its only interface).
        self.run('ip', 'link', 'set', 'lo', 'multicast', 'on')
        self.run('ip', 'route', 'add', '224.0.0.0/4', 'dev', 'lo')
        self.run('nft', 'add', 'table', 'inet', 'exo_loss')
        self.run('nft', 'add', 'chain', 'inet', 'exo_loss', 'output',
                 '{ type filter hook output priority 0 ; policy accept ; }')

    def run(self, *command):
        subprocess.run(['ip', 'netns', 'exec', self.name] + list(command), check=True,
                       capture_output=True, text=True)

    def drop(self, percent):
        """Drop ``percent`` of the domain's UDP datagrams from now on (0: none)."""
        self.run('nft', 'flush', 'chain', 'inet', 'exo_loss', 'output')
        ports = ['udp', 'dport', '{}-{}'.format(*self.ports)]
        if percent >= 100:
            self.run('nft', 'add', 'rule', 'inet', 'exo_loss', 'output', *ports, 'drop')
        elif percent > 0:
            self.run('nft', 'add', 'rule', 'inet', 'exo_loss', 'output', *ports, 'numgen',
                     'random', 'mod', '100', '<', str(percent), 'drop')

    def start(self, *command):
        # UDP only: with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST rmw_fastrtps adds its shared
        # memory transport whatever FASTDDS_BUILTIN_TRANSPORTS says, and the data would never
        # meet the drop rule.  The namespace's subnet is its loopback alone.
        env = dict(os.environ, AMENT_PREFIX_PATH=sys.prefix, PYTHONUNBUFFERED='1',
                   FASTDDS_BUILTIN_TRANSPORTS='UDPv4', ROS_AUTOMATIC_DISCOVERY_RANGE='SUBNET')
        return subprocess.Popen(['ip', 'netns', 'exec', self.name] + list(command), env=env,
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)

    def delete(self):
        subprocess.run(['ip', 'netns', 'del', self.name], check=False)


@pytest.fixture
def namespace():
    reason = _missing()
    if reason is not None:
        pytest.skip(reason)
    ns = Namespace(int(os.environ['ROS_DOMAIN_ID']))
    try:
        yield ns
    finally:
        ns.delete()


class Lines:
    """The stdout lines of a process, read by a thread (so that waits stay bounded)."""

    def __init__(self, proc):
        self.queue = queue.Queue()
        self.all = []
        threading.Thread(target=self._read, args=(proc,), daemon=True).start()

    def _read(self, proc):
        for line in proc.stdout:
            self.queue.put(line.rstrip('\n'))
        self.queue.put(None)

    def until(self, prefix, timeout_s):
        """Return the next line starting with ``prefix`` within ``timeout_s``, or None."""
        return self.until_true(lambda line: line.startswith(prefix), timeout_s)

    def until_true(self, predicate, timeout_s):
        """Return the next line ``predicate`` takes within ``timeout_s``, or None."""
        deadline = time.monotonic() + timeout_s
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0.0:
                return None
            try:
                line = self.queue.get(timeout=remaining)
            except queue.Empty:
                return None
            if line is None:
                return None
            self.all.append(line)
            if predicate(line):
                return line


def _all_ok(states_line):
    """Return whether an observer ``STATES <t> <json>`` line has every drive ``ok``."""
    states = json.loads(states_line.split(' ', 2)[2])
    return all(state is not None and state.startswith('ok') for state in states.values())


def _stop(proc):
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    try:
        output, _ = proc.communicate(timeout=20)
    except subprocess.TimeoutExpired:
        proc.kill()
        output, _ = proc.communicate(timeout=10)
    return proc.returncode, output


@pytest.mark.xfail(reason='known limit: with 10 % of the datagrams dropped no false fault and, '
                   'on an idle 2-core machine, 0.05-0.08 rad in 9 runs of 9; with a core busy '
                   'the drive process misses more than a quarter of its samples near the end '
                   'of the switch ramp, every drive holds for the link and the trapped air '
                   'moves the arm 0.13 rad (1 run of 4, bound 0.1); '
                   'docs/reliability.md#the-hot-paths-qos-on-a-lossy-link', strict=False)
def test_ten_percent_loss_between_plant_and_drives_is_no_fault_and_an_outage_is_a_hold(
        namespace, tmp_path):
    namespace.drop(LOSS_PERCENT)
    record = tmp_path / 'observer.json'
    python = sys.executable
    # Observer first, then the drives, then the plant: the lab start order.
    observer = namespace.start(
        python, os.path.join(HERE, 'netns_observer.py'), '--seconds', '90', '--out',
        str(record), '--mode-at', '10', 'robot_in_charge', '--mode-at', '16',
        'patient_in_charge')
    drives = namespace.start(python, '-m', 'exo_pneumatic', 'bringup', '--no-plant',
                             '--discovery-wait', '0')
    plant = namespace.start(python, '-m', 'exo_pneumatic', 'sim_plant')
    outputs = {}
    lines = Lines(observer)
    try:
        first = lines.until('FIRST_JS', 60.0)
        assert first is not None, 'no /joint_states through the lossy link'
        first_js = float(first.split()[1])
        assert lines.until('ALL_OK', 60.0) is not None, 'the drives never all ran'
        # The mode switches run (10 s, 16 s after the first sample); then the outage.
        outage_at = first_js + 22.0
        line = lines.until('STATES {:.0f}'.format(outage_at), 60.0)
        assert line is not None
        namespace.drop(100)
        time.sleep(OUTAGE_S)
        namespace.drop(LOSS_PERCENT)
        back = float(line.split()[1]) + 1.0 + OUTAGE_S
        # The observer is behind the same link: it may never see the short hold (the latched
        # state's depth-1 history holds only the newest, ok, when the link's repair comes),
        # so the resume is every drive ok on a report after the outage; the holds are in
        # the drives' own log.
        resumed = lines.until_true(lambda text: text.startswith('STATES ') and float(
            text.split()[1]) > back and _all_ok(text), 30.0)
        assert resumed is not None, ('the drives did not resume after the outage', [
            {j: state for j, state in json.loads(text.split(' ', 2)[2]).items()
             if not (state or '').startswith('ok')} for text in lines.all[-20:]
            if text.startswith('STATES ')])
        time.sleep(5.0)
    finally:
        observer.send_signal(signal.SIGINT)
        try:
            observer.wait(timeout=20)
        except subprocess.TimeoutExpired:
            observer.kill()
        for name, proc in (('plant', plant), ('drives', drives)):
            outputs[name] = _stop(proc)
    for name, (_, output) in outputs.items():
        (tmp_path / '{}.log'.format(name)).write_text(output)  # kept for a failure's reader
    data = json.loads(record.read_text())
    start = data['start']
    states = {j: [(t - start, s) for t, s in history] for j, history in data['states'].items()}
    latched = {j: s for j, h in states.items() for _, s in h
               if s.startswith('hold: fault') or s.startswith('degraded')}
    assert latched == {}, (latched, outputs['drives'][1][-3000:])
    ok_at = max(min(t for t, s in states[j] if s.startswith('ok')) for j in JOINT_NAMES)
    # Each drive held for the outage (its stale timeout is 25 ms) and logged how long.
    held = {j: [float(m.group(1)) for m in re.finditer(
        r'\[{}_drive\]: left the safe state after ([0-9.]+) s \((\S+) stale\)'.format(j),
        outputs['drives'][1])] for j in JOINT_NAMES}
    if not all(any(OUTAGE_S - 0.1 <= d <= OUTAGE_S + 2.0 for d in h) for h in held.values()):
        print('\n'.join(line for line in outputs['drives'][1].splitlines()
                        if 'safe state' in line or 'link' in line or 'hold' in line))
    assert all(any(OUTAGE_S - 0.1 <= d <= OUTAGE_S + 2.0 for d in h) for h in held.values()), held
    assert all(h[-1][1].startswith('ok') or any(
        s.startswith('ok') for t, s in h if t > h[-1][0] - 2.0) for h in states.values()), {
        j: h[-1] for j, h in states.items()}
    # The arm: from the brakes' release (4 s after every drive ran) to the end.
    reference = None
    worst = dict.fromkeys(JOINT_NAMES, 0.0)
    worst_at = dict.fromkeys(JOINT_NAMES, 0.0)
    for t, positions in data['samples']:
        if t - start < ok_at + 4.0:
            continue
        if reference is None:
            reference = positions
        for j, q in positions.items():
            if abs(q - reference[j]) > worst[j]:
                worst[j], worst_at[j] = abs(q - reference[j]), t - start - first_js
    joint = max(worst, key=worst.get)
    # When: the switches are 10 s and 16 s after the first sample, the outage at 22 s.
    print('largest excursion {:.3f} rad ({}, {:.1f} s after the first sample)'.format(
        worst[joint], joint, worst_at[joint]))
    # The link as each drive measured it, at its worst over the run.
    shares = [float(values['samples_missed'].split()[0]) for history in data['paths'].values()
              for _, values in history if values.get('samples_missed')]
    if shares:
        print('samples missed, worst report of a drive: {:.1f} %'.format(max(shares)))
    assert max(worst.values()) < BOUND_RAD, worst
    # The command path each drive measured through the lossy link: print the tail.
    highs = []
    for history in data['paths'].values():
        for _, values in history:
            bounds = values.get('command_latency_bounds', '')
            if '..' in bounds:
                highs.append(float(bounds.split('..')[1].split()[0]))
    if highs:
        highs.sort()
        print('command path upper bound over the run: median {:.1f} ms, 99 % {:.1f} ms, '
              'max {:.1f} ms'.format(1e3 * highs[len(highs) // 2],
                                     1e3 * highs[int(0.99 * (len(highs) - 1))],
                                     1e3 * highs[-1]))
