"""
Run the benchmarks of the twelve-joint stack, print a table and write JSON.

``./exo.sh bench`` (= ``python bench/run.py`` from the repository root in the venv)::

    python bench/run.py                      # every part, 3 runs each
    python bench/run.py --quick              # a quick pass, one short run per case
    python bench/run.py --smoke              # the smoke pass of CI
    python bench/run.py --parts a,b --runs 5 --out /tmp/bench.json

How long each takes, measured with its conditions, is in docs/benchmarks.md ("Running them").

Parts: a the stack in one process, b the bare rclpy floor, c distributed over processes,
d the model without ROS, e recording, f the live view (Foxglove WebSocket server, one client
subscribed to everything) against the same stack without it.  Every ROS measurement runs in a
fresh child process (``bench/*_bench.py``) on ``ROS_DOMAIN_ID`` ``--domain`` (default 81, or
``EXO_BENCH_DOMAIN_ID``) with loopback-only discovery.  Each figure is the median over
``--runs`` runs with the spread (min - max); docs/benchmarks.md explains the methods.
``--smoke`` only checks that every part runs (test/test_bench_smoke.py): its figures mean
nothing.
"""

import argparse
from collections.abc import Callable
from collections.abc import Iterator
from collections.abc import Sequence
import copy
import datetime
import importlib.metadata
import json
import os
import platform
import sys
import time
from typing import Any

import common
from common import Result

PARTS = ('a', 'b', 'c', 'd', 'e', 'f')
VARIANT_SETS = ('', 'no_clock', 'aggregate_pressures', 'stiffness_aux',
                'no_clock,aggregate_pressures,stiffness_aux')
"""Experiments of part a ('' = the baseline), run interleaved round by round."""
SWEEP_RATES_HZ = (200.0, 300.0, 500.0, 700.0, 1000.0, 1400.0, 2000.0)


class Plan:
    """
    Durations and counts of one invocation (full, quick or smoke).

    :param quick: the quick pass: short windows, no sweeps, no experiments.
    :param runs: runs per measured case.
    :param smoke: the smoke pass: the quick pass with half-second windows, and a case that
        two parts measure with the same arguments run once, its runs given to both (the
        paired rounds reuse the runs of parts a and b, part f's baseline part a's 200 Hz).
    """

    def __init__(self, quick: bool, runs: int, smoke: bool = False) -> None:
        quick = quick or smoke
        self.quick = quick
        self.smoke = smoke
        self.runs = runs
        self.window_s = 0.5 if smoke else 1.0 if quick else 5.0
        self.brake_s = 0.3 if quick else 1.0
        self.variant_window_s = 2.5
        self.sweep_window_s = 2.5
        self.variant_sets: tuple[str, ...] = () if quick else VARIANT_SETS
        self.sweep: tuple[float, ...] = () if quick else SWEEP_RATES_HZ
        self.layouts: tuple[str, ...] = ('two',) if quick else ('two', 'per_node')
        self.startup_timeout_s = 15.0 if quick else 30.0
        self.model_scale = 0.05 if quick else 1.0
        self.record_messages = 5000 if quick else 50000


def machine_info() -> Result:
    """Return what the numbers ran on: cores, CPU model, Python, rclpy, load."""
    model = ''
    try:
        with open('/proc/cpuinfo') as cpuinfo:
            for line in cpuinfo:
                if line.startswith('model name'):
                    model = line.split(':', 1)[1].strip()
                    break
    except OSError:
        pass
    versions: dict[str, str | None] = {}
    for package in ('rclpy', 'numpy', 'rosbags', 'mcap'):
        try:
            versions[package] = importlib.metadata.version(package)
        except importlib.metadata.PackageNotFoundError:
            versions[package] = None
    return {'nproc': os.cpu_count(), 'cpu_model': model, 'python': platform.python_version(),
            'platform': platform.platform(), 'versions': versions,
            'rmw': os.environ.get('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp (default)'),
            'loadavg_start': os.getloadavg(), 'code': code_info()}


def code_info() -> Result:
    """Return the git commit measured and the package files modified in the work tree."""
    import subprocess
    info: Result = {'commit': None, 'modified': []}
    try:
        info['commit'] = subprocess.run(
            ['git', 'rev-parse', 'HEAD'], capture_output=True, text=True, timeout=10,
            cwd=common.REPO_DIR).stdout.strip() or None
        status = subprocess.run(
            ['git', 'status', '--porcelain', '--', 'exo_pneumatic'], capture_output=True,
            text=True, timeout=10, cwd=common.REPO_DIR).stdout
        info['modified'] = [line[3:] for line in status.splitlines()]
    except (OSError, subprocess.SubprocessError):
        pass
    return info


class Runner:
    """
    Runs child cases and collects their results.

    :param plan: the :class:`Plan`.
    :param domain: ROS_DOMAIN_ID of the children.
    :param log: callable printing progress.
    """

    def __init__(self, plan: Plan, domain: int, log: Callable[[str], None]) -> None:
        self.plan = plan
        self.domain = domain
        self.log = log
        self.count = -1
        # smoke pass: (module, args, runs, ros) -> the case's entry
        self.measured: dict[tuple[str, tuple[str, ...], int, bool], Result] = {}

    def run_domain(self) -> int:
        """
        Return the domain of the next run: rotating over 81-85 when the base is in that range.

        A process killed at the end of a run (a hung stop) can leave Fast DDS state behind
        on its domain; the next run then starts on another one.
        """
        self.count += 1
        if 81 <= self.domain <= 85:
            return 81 + (self.domain - 81 + self.count) % 5
        return self.domain

    def case(self, module: str, base_args: Sequence[object], runs: int | None = None,
             timeout_s: float = 120.0, ros: bool = True) -> Result:
        """
        Run ``bench/<module>.py args`` ``runs`` times.

        :returns: ``{'args', 'runs': [...], 'summary': {...}, 'errors': [...]}``.
        """
        runs = self.plan.runs if runs is None else runs
        key = (module, tuple(str(a) for a in base_args), runs, ros)
        if self.plan.smoke and key in self.measured:
            self.log('  {} {}: measured already, its runs reused'.format(
                module, ' '.join(key[1])))
            reused: Result = copy.deepcopy(self.measured[key])
            return reused
        results: list[Result] = []
        errors: list[str] = []
        for i in range(runs):
            args: list[object] = list(base_args)
            args += ['--domain', str(self.run_domain())] if ros else []
            t0 = time.monotonic()
            result = common.run_child(module, args, timeout_s)
            if 'error' in result:
                errors.append(result['error'])
            else:
                results.append(result)
            label = ' '.join(str(a) for a in (args[:-2] if ros else args))
            self.log('  {} {} run {}/{}: {:.1f} s{}'.format(
                module, label, i + 1, runs, time.monotonic() - t0,
                ' ERROR ' + result['error'] if 'error' in result else ''))
        entry = {'args': list(base_args), 'runs': results,
                 'summary': common.summarise_runs(results),
                 'errors': errors}
        if self.plan.smoke:
            self.measured[key] = copy.deepcopy(entry)
        return entry


def median(entry: Result | None, key: str) -> Any:
    """Return the median of ``key`` in a case entry, or None."""
    if not entry:
        return None
    return entry['summary'].get(key, {}).get('median')


def sustained(result: Result) -> bool:
    """Return whether a real-time run delivered every cycle (none missed or incomplete)."""
    return bool(result.get('cycles_missed', 1) == 0 and result.get('cycles_incomplete', 1) == 0)


def delivered(result: Result) -> float:
    """Return the fraction of a real-time run's nominal cycles that every drive answered."""
    lost = result.get('cycles_missed', 0) + result.get('cycles_incomplete', 0)
    nominal = result.get('cycles', 0) + result.get('cycles_missed', 0)
    fraction: float = 1.0 - lost / nominal if nominal else 0.0
    return fraction


def sweep(runner: Runner, module: str, extra: list[object]) -> Result:
    """Run real-time cases at rising rates until one misses cycles; return the points."""
    points: list[Result] = []
    for rate in runner.plan.sweep:
        entry = runner.case(module, ['--case', 'realtime', '--rate', rate,
                                     '--duration', runner.plan.sweep_window_s] + extra, runs=1)
        if not entry['runs']:
            break
        result = entry['runs'][0]
        points.append({'rate_hz': rate, 'achieved_hz': result['source_rate_hz'],
                       'cycles_missed': result['cycles_missed'],
                       'cycles_incomplete': result['cycles_incomplete'],
                       'latency_p99_ms': result['latency_p99_ms'],
                       'cpu_percent': result['cpu_percent'], 'sustained': sustained(result)})
        if result['source_rate_hz'] < 0.9 * rate:
            break
    best = max([p['rate_hz'] for p in points if p['sustained']], default=None)
    best99 = max([p['rate_hz'] for p in points if p['achieved_hz'] >= 0.99 * p['rate_hz']
                  and p['cycles_incomplete'] == 0], default=None)
    return {'points': points, 'max_rate_no_missed_hz': best, 'max_rate_99pct_hz': best99}


def part_a(runner: Runner) -> Result:
    """Measure the stack in one process: 200 and 500 Hz, lockstep, rate sweep, experiments."""
    plan = runner.plan
    out: Result = {}
    for rate in (200.0, 500.0):
        out['realtime_{:.0f}'.format(rate)] = runner.case(
            'stack_bench', ['--case', 'realtime', '--rate', rate, '--duration', plan.window_s,
                            '--brake', plan.brake_s])
    out['lockstep'] = runner.case('stack_bench', ['--case', 'lockstep', '--brake', plan.brake_s,
                                                  '--duration', plan.window_s])
    if plan.sweep:
        out['sweep'] = sweep(runner, 'stack_bench', [])
    out['variants'] = variant_experiments(runner) if plan.variant_sets else {}
    return out


def variant_experiments(runner: Runner) -> Result:
    """
    Run the optimisation experiments interleaved: each round runs every set once.

    Interleaving spreads the load of other jobs on the machine evenly over the sets; the
    gain of a set is the median over rounds of its CPU per cycle over the baseline's of the
    same round.
    """
    plan = runner.plan
    entries: Result = {name or 'baseline': {'runs': [], 'errors': []}
                       for name in plan.variant_sets}
    for _ in range(plan.runs):
        for name in plan.variant_sets:
            entry = runner.case('stack_bench', ['--case', 'realtime', '--rate', 200.0,
                                                '--variants', name,
                                                '--duration', plan.variant_window_s], runs=1)
            entries[name or 'baseline']['runs'] += entry['runs']
            entries[name or 'baseline']['errors'] += entry['errors']
    base = entries['baseline']['runs']
    for entry in entries.values():
        entry['summary'] = common.summarise_runs(entry['runs'])
        ratios = [run['cpu_ms_per_cycle'] / ref['cpu_ms_per_cycle']
                  for run, ref in zip(entry['runs'], base)]
        entry['summary']['cpu_vs_baseline'] = common.summarise(ratios)
    return entries


def part_b(runner: Runner) -> Result:
    """Measure the floor: a source and twelve relays, same rates, ping-pong, rate sweep."""
    plan = runner.plan
    out: Result = {}
    for rate in (200.0, 500.0):
        out['realtime_{:.0f}'.format(rate)] = runner.case(
            'floor_bench', ['--case', 'realtime', '--rate', rate, '--duration', plan.window_s])
    out['pingpong'] = runner.case('floor_bench', ['--case', 'pingpong',
                                                  '--duration', plan.window_s])
    # The same floor with serialised messages, as the stack's per-cycle topics travel.
    out['pingpong_raw'] = runner.case('floor_bench', ['--case', 'pingpong', '--raw',
                                                      '--duration', plan.window_s])
    if plan.sweep:
        out['sweep'] = sweep(runner, 'floor_bench', [])
    return out


def paired(runner: Runner) -> Result:
    """
    Run the stack's lockstep and the floor's ping-pong (typed and serialised) round by round.

    This machine's speed drifts by tens of percent over minutes (a VM), so the stack/floor
    ratios of the targets are taken within each round, a few seconds apart, and the median
    over rounds is reported.
    """
    plan = runner.plan
    cases: dict[str, tuple[str, list[object]]]
    cases = {'stack': ('stack_bench', ['--case', 'lockstep', '--brake', plan.brake_s]),
             'floor': ('floor_bench', ['--case', 'pingpong']),
             'floor_raw': ('floor_bench', ['--case', 'pingpong', '--raw'])}
    entries: Result = {name: {'runs': [], 'errors': []} for name in cases}
    for _ in range(plan.runs):
        for name, (module, args) in cases.items():
            entry = runner.case(module, args + ['--duration', plan.window_s], runs=1)
            entries[name]['runs'] += entry['runs']
            entries[name]['errors'] += entry['errors']
    out: Result = {}
    for name, entry in entries.items():
        entry['summary'] = common.summarise_runs(entry['runs'])
        out[name] = entry
    rounds = list(zip(entries['stack']['runs'], entries['floor']['runs'],
                      entries['floor_raw']['runs']))
    out['ratios'] = {
        'max_cycle_rate_stack_over_floor': common.summarise(
            [s['max_cycle_rate_hz'] / f['max_cycle_rate_hz'] for s, f, _ in rounds]),
        'cpu_bound_rate_stack_over_floor': common.summarise(
            [f['cpu_ms_per_cycle'] / s['cpu_ms_per_cycle'] for s, f, _ in rounds]),
        'max_cycle_rate_stack_over_raw_floor': common.summarise(
            [s['max_cycle_rate_hz'] / r['max_cycle_rate_hz'] for s, _, r in rounds]),
        'cpu_bound_rate_stack_over_raw_floor': common.summarise(
            [r['cpu_ms_per_cycle'] / s['cpu_ms_per_cycle'] for s, _, r in rounds]),
    }
    return out


def part_c(runner: Runner) -> Result:
    """Measure plant and drives in two processes, and one node per process."""
    plan = runner.plan
    return {layout: runner.case(
        'dist_bench', ['--layout', layout, '--rate', 200.0, '--duration', plan.window_s,
                       '--brake', plan.brake_s, '--startup-timeout', plan.startup_timeout_s],
        timeout_s=plan.startup_timeout_s + 60.0) for layout in plan.layouts}


def part_d(runner: Runner) -> Result:
    """Measure the model without ROS."""
    return {'model': runner.case('model_bench', ['--scale', runner.plan.model_scale],
                                 ros=False)}


def part_e(runner: Runner) -> Result:
    """Measure the writers' throughput, and the recorder on the 200 Hz stack."""
    plan = runner.plan
    try:
        import exo_pneumatic.bag.record_node  # noqa: F401
        import exo_pneumatic.bag.writer  # noqa: F401
    except ImportError as error:
        return {'skipped': 'the recorder is not available: {}'.format(error)}
    return {
        'throughput': runner.case('record_bench', ['--case', 'throughput', '--messages',
                                                   plan.record_messages], ros=False),
        'stack_200': runner.case('record_bench', ['--case', 'stack', '--rate', 200.0,
                                                  '--duration', plan.window_s,
                                                  '--brake', plan.brake_s]),
    }


def part_f(runner: Runner) -> Result:
    """
    Measure the live view's cost: the 200 Hz stack with and without it, interleaved.

    Each round runs the stack without the view, then with the view and one client (another
    process) subscribed to every channel; the cost is the median over rounds of the
    difference of the stack process's CPU, in percent of one core.
    """
    try:
        import foxglove  # noqa: F401
    except ImportError as error:
        return {'skipped': 'the live view is not available: {}'.format(error)}
    plan = runner.plan
    base: list[object] = ['--case', 'realtime', '--rate', 200.0, '--duration', plan.window_s,
                          '--brake', plan.brake_s]
    entries: Result
    entries = {'baseline': {'runs': [], 'errors': []}, 'live_view': {'runs': [], 'errors': []}}
    for _ in range(plan.runs):
        extras: tuple[tuple[str, list[object]], ...] = (('baseline', []),
                                                        ('live_view', ['--live-view']))
        for name, extra in extras:
            entry = runner.case('stack_bench', base + extra, runs=1)
            entries[name]['runs'] += entry['runs']
            entries[name]['errors'] += entry['errors']
    for entry in entries.values():
        entry['summary'] = common.summarise_runs(entry['runs'])
    extra_cpu = [live['cpu_percent'] - ref['cpu_percent'] for live, ref in
                 zip(entries['live_view']['runs'], entries['baseline']['runs'])]
    entries['extra_cpu_percent'] = common.summarise(extra_cpu)
    return entries


def ratios(parts: Result) -> dict[str, float]:
    """Return the stack-over-floor ratios of the maximum cycle rate and CPU per cycle."""
    a, b = parts.get('a'), parts.get('b')
    if not a or not b:
        return {}
    out: dict[str, float] = {}
    stack_max = median(a.get('lockstep'), 'max_cycle_rate_hz')
    floor_max = median(b.get('pingpong'), 'max_cycle_rate_hz')
    if stack_max and floor_max:
        out['max_cycle_rate_stack_over_floor'] = stack_max / floor_max
    # The rate one full core would give (1 / CPU per cycle): independent of the CPU share
    # the scheduler grants on a loaded machine.
    stack_cpu = median(a.get('lockstep'), 'cpu_ms_per_cycle')
    floor_cpu = median(b.get('pingpong'), 'cpu_ms_per_cycle')
    if stack_cpu and floor_cpu:
        out['cpu_bound_rate_stack_hz'] = 1e3 / stack_cpu
        out['cpu_bound_rate_floor_hz'] = 1e3 / floor_cpu
        out['cpu_bound_rate_stack_over_floor'] = floor_cpu / stack_cpu
    raw_max = median(b.get('pingpong_raw'), 'max_cycle_rate_hz')
    raw_cpu = median(b.get('pingpong_raw'), 'cpu_ms_per_cycle')
    if stack_max and raw_max:
        out['max_cycle_rate_stack_over_raw_floor'] = stack_max / raw_max
    if stack_cpu and raw_cpu:
        out['cpu_bound_rate_stack_over_raw_floor'] = raw_cpu / stack_cpu
    for name in ('realtime_200', 'realtime_500', 'lockstep'):
        floor_name = 'pingpong' if name == 'lockstep' else name
        s = median(a.get(name), 'cpu_ms_per_cycle')
        f = median(b.get(floor_name), 'cpu_ms_per_cycle')
        if s and f:
            out['cpu_per_cycle_stack_over_floor_' + name] = s / f
    if 'sweep' in a and 'sweep' in b:
        s = a['sweep']['max_rate_99pct_hz']
        f = b['sweep']['max_rate_99pct_hz']
        if s and f:
            out['max_realtime_rate_stack_over_floor'] = s / f
    # Paired within rounds (see paired()): these replace the ratios of the part medians.
    for key, stats in (parts.get('ab_paired') or {}).get('ratios', {}).items():
        if stats.get('median') is not None:
            if key in out:
                out[key + '_unpaired'] = out[key]
            out[key] = stats['median']
    return out


def _target(name: str, value: object, met: bool, detail: str) -> Result:
    return {'target': name, 'value': value, 'met': met, 'detail': detail}


def targets(parts: Result, ratio: dict[str, float]) -> list[Result]:
    """Return the issue's targets with the measured values and whether each is met."""
    out: list[Result] = []
    a = parts.get('a')
    if a:
        r200 = a['realtime_200']
        runs = r200['runs']
        out.append(_target('200 Hz: every cycle delivered',
                           [r.get('cycles_missed', 0) + r.get('cycles_incomplete', 0)
                            for r in runs],
                           bool(runs) and all(sustained(r) for r in runs),
                           'missed + incomplete cycles per run'))
        p99 = median(r200, 'latency_p99_ms')
        out.append(_target('200 Hz: p99 latency < 5 ms', p99, p99 is not None and p99 < 5.0,
                           'ms, median over runs'))
        cpu = median(r200, 'cpu_percent')
        out.append(_target('200 Hz: < 50 % of one core', cpu, cpu is not None and cpu < 50.0,
                           'percent of one core'))
        r500 = a['realtime_500']
        rate = median(r500, 'source_rate_hz')
        p99 = median(r500, 'latency_p99_ms')
        fractions = [delivered(r) for r in r500['runs']]
        out.append(_target('500 Hz sustained', fractions, bool(fractions) and all(
            f >= 0.995 for f in fractions), 'fraction of cycles delivered per run, >= 0.995; '
            'achieved {} Hz'.format(fmt(rate))))
        floor_misses = [r.get('cycles_missed', 0) for r in
                        (parts.get('b') or {}).get('realtime_500', {}).get('runs', [])]
        out.append(_target('500 Hz: every cycle delivered (strict)',
                           [r.get('cycles_missed', 0) + r.get('cycles_incomplete', 0)
                            for r in r500['runs']],
                           bool(r500['runs']) and all(sustained(r) for r in r500['runs']),
                           'missed + incomplete per run; the bare floor at 500 Hz in the same '
                           'run missed {}'.format(', '.join(str(m) for m in floor_misses)
                                                  or '-')))
        out.append(_target('500 Hz: p99 latency < 2 ms', p99, p99 is not None and p99 < 2.0,
                           'ms'))
    if 'max_cycle_rate_stack_over_floor' in ratio:
        value = ratio['max_cycle_rate_stack_over_floor']
        out.append(_target('max cycle rate >= half the floor', value, value >= 0.5,
                           'stack lockstep / floor ping-pong, measured rates, median of '
                           'per-round ratios'))
    if 'cpu_bound_rate_stack_over_floor' in ratio:
        value = ratio['cpu_bound_rate_stack_over_floor']
        out.append(_target('max cycle rate >= half the floor (one full core)', value,
                           value >= 0.5, 'floor / stack CPU per cycle'))
    e = parts.get('e')
    if e and 'throughput' in e:
        for compression in ('zstd', 'none'):
            value = median(e['throughput'], 'exo_over_rosbags_' + compression)
            out.append(_target('recorder >= rosbags writer ({})'.format(compression), value,
                               value is not None and value >= 1.0, 'messages/s ratio'))
        drops = [r.get('messages_dropped') for r in e['stack_200']['runs']]
        out.append(_target('0 drops recording at 200 Hz', drops,
                           bool(drops) and all(d == 0 for d in drops),
                           'published - recorded, per run'))
    f = parts.get('f')
    if f and 'skipped' not in f:
        value = f['extra_cpu_percent']['median']
        out.append(_target('live view + 1 client on all: <= 15 % of a core more', value,
                           value is not None and value <= 15.0,
                           'stack CPU with - without, % of one core, paired rounds'))
    return out


def fmt(value: object, digits: int = 3) -> str:
    """
    Return a table cell: ``-`` for None, ``digits`` significant digits for a float.

    :param value: a number, None, or anything with a ``str``.
    :param digits: significant digits of a float below 1e5 (above, three in e-notation).
    """
    if value is None:
        return '-'
    if isinstance(value, float):
        return '{:.{}g}'.format(value, digits) if abs(value) < 1e5 else '{:.3e}'.format(value)
    return str(value)


def _row(label: str, entry: Result | None, key: str, unit: str = '', digits: int = 3) -> str:
    stats = entry['summary'].get(key) if entry else None
    if not stats or stats['median'] is None:
        return '| {} | - | - |'.format(label)
    text = '| {} | {} {} | {} - {} |'.format(label, fmt(stats['median'], digits), unit,
                                             fmt(stats['min'], digits),
                                             fmt(stats['max'], digits))
    return text.replace('  |', ' |')


def table(results: Result) -> str:
    """Return the results as a markdown table: median, and spread min - max."""
    parts = results['parts']
    lines = ['| measurement | median | spread (min - max) |', '|---|---:|---:|']
    a = parts.get('a')
    if a:
        for name in ('realtime_200', 'realtime_500'):
            rate = name.split('_')[1]
            entry = a[name]
            lines += [
                _row('a. stack {} Hz: /joint_states rate'.format(rate), entry,
                     'source_rate_hz', 'Hz'),
                _row('a. stack {} Hz: slowest drive effort rate'.format(rate), entry,
                     'sink_rate_min_hz', 'Hz'),
                _row('a. stack {} Hz: cycles missed (window)'.format(rate), entry,
                     'cycles_missed'),
                _row('a. stack {} Hz: latency p50'.format(rate), entry, 'latency_p50_ms',
                     'ms'),
                _row('a. stack {} Hz: latency p99'.format(rate), entry, 'latency_p99_ms',
                     'ms'),
                _row('a. stack {} Hz: CPU'.format(rate), entry, 'cpu_percent', '% core'),
                _row('a. stack {} Hz: CPU per cycle'.format(rate), entry, 'cpu_ms_per_cycle',
                     'ms'),
            ]
        lines += [_row('a. stack lockstep: max cycle rate', a['lockstep'], 'max_cycle_rate_hz',
                       'Hz'),
                  _row('a. stack lockstep: CPU per cycle', a['lockstep'], 'cpu_ms_per_cycle',
                       'ms')]
        if 'sweep' in a:
            lines.append('| a. stack real time: highest rate, no missed cycles | {} | {} |'.format(
                fmt(a['sweep']['max_rate_no_missed_hz']),
                '>= 99 %: ' + fmt(a['sweep']['max_rate_99pct_hz'])))
    b = parts.get('b')
    if b:
        for name in ('realtime_200', 'realtime_500'):
            rate = name.split('_')[1]
            lines += [
                _row('b. floor {} Hz: source rate'.format(rate), b[name], 'source_rate_hz',
                     'Hz'),
                _row('b. floor {} Hz: latency p99'.format(rate), b[name], 'latency_p99_ms',
                     'ms'),
                _row('b. floor {} Hz: CPU'.format(rate), b[name], 'cpu_percent', '% core'),
                _row('b. floor {} Hz: CPU per cycle'.format(rate), b[name], 'cpu_ms_per_cycle',
                     'ms'),
            ]
        lines += [_row('b. floor ping-pong: max cycle rate', b['pingpong'], 'max_cycle_rate_hz',
                       'Hz'),
                  _row('b. floor ping-pong: CPU per cycle', b['pingpong'], 'cpu_ms_per_cycle',
                       'ms')]
        if 'pingpong_raw' in b:
            lines += [_row('b. floor ping-pong, serialised: max cycle rate', b['pingpong_raw'],
                           'max_cycle_rate_hz', 'Hz'),
                      _row('b. floor ping-pong, serialised: CPU per cycle', b['pingpong_raw'],
                           'cpu_ms_per_cycle', 'ms')]
        if 'sweep' in b:
            lines.append('| b. floor real time: highest rate, no missed cycles | {} | {} |'.format(
                fmt(b['sweep']['max_rate_no_missed_hz']),
                '>= 99 %: ' + fmt(b['sweep']['max_rate_99pct_hz'])))
    ab = parts.get('ab_paired')
    if ab:
        for name, label in (('stack', 'stack lockstep'), ('floor', 'floor ping-pong'),
                            ('floor_raw', 'floor ping-pong, serialised')):
            lines.append(_row('a/b paired rounds: {}: max cycle rate'.format(label), ab[name],
                              'max_cycle_rate_hz', 'Hz'))
            lines.append(_row('a/b paired rounds: {}: CPU per cycle'.format(label), ab[name],
                              'cpu_ms_per_cycle', 'ms'))
    for key, value in results.get('ratios', {}).items():
        lines.append('| a/b. {} | {} | |'.format(key.replace('_', ' '), fmt(value)))
    c = parts.get('c')
    if c:
        for layout, entry in c.items():
            label = {'two': '2 processes', 'per_node': '13 processes'}.get(layout, layout)
            lines += [
                _row('c. {}: /joint_states rate (probe)'.format(label), entry,
                     'source_rate_hz', 'Hz'),
                _row('c. {}: slowest effort rate'.format(label), entry, 'sink_rate_min_hz',
                     'Hz'),
                _row('c. {}: incomplete cycles'.format(label), entry, 'cycles_incomplete'),
                _row('c. {}: latency p50 (probe)'.format(label), entry, 'latency_p50_ms',
                     'ms'),
                _row('c. {}: latency p99 (probe)'.format(label), entry, 'latency_p99_ms',
                     'ms'),
                _row('c. {}: CPU, all processes'.format(label), entry, 'cpu_percent_total',
                     '% core'),
                _row('c. {}: CPU per cycle'.format(label), entry, 'cpu_ms_per_cycle', 'ms'),
                _row('c. {}: drive holds in the window'.format(label), entry, 'drive_holds'),
                _row('c. {}: fault-monitor holds since start'.format(label), entry,
                     'drive_fault_holds_total'),
            ]
    d = parts.get('d')
    if d:
        m = d['model']
        lines += [
            _row('d. torque + stiffness, arrays of 12', m, 'chamber_evals_per_s_12', 'eval/s'),
            _row('d. torque + stiffness, arrays of 10^6', m, 'chamber_evals_per_s_1e6',
                 'eval/s'),
            _row('d. torque + stiffness, scalar call', m, 'chamber_scalar_us_per_eval', 'us'),
            _row('d. solver.solve', m, 'solver_us_per_call', 'us'),
            _row('d. DriveController.step', m, 'drive_step_us', 'us'),
            _row('d. plant 12 joints 1 kHz, lines closed: RTF', m, 'plant_rtf_closed', 'x'),
            _row('d. plant 12 joints 1 kHz, lines open: RTF', m, 'plant_rtf_open', 'x'),
            _row('d. ClosedLoop 12 joints 200 Hz: RTF', m, 'loop_rtf', 'x'),
        ]
    e = parts.get('e')
    if e and 'skipped' not in e:
        t = e['throughput']
        for writer in ('exo', 'rosbags'):
            for compression in ('zstd', 'none'):
                key = '{}_{}'.format(writer, compression)
                lines += [_row('e. {} writer, {}: throughput'.format(writer, compression), t,
                               key + '_msgs_per_s', 'msg/s'),
                          _row('e. {} writer, {}: throughput'.format(writer, compression), t,
                               key + '_mb_per_s', 'MB/s')]
        s = e['stack_200']
        lines += [
            _row('e. recorder on the 200 Hz stack: messages/s', s, 'recorded_msgs_per_s',
                 'msg/s'),
            _row('e. recorder: CPU per stack cycle', s, 'recorder_cpu_ms_per_cycle', 'ms'),
            _row('e. recorder: CPU at 200 Hz', s, 'recorder_cpu_percent_at_rate', '% core'),
            _row('e. stack cycle rate while recording', s, 'cycle_rate_with_hz', 'Hz'),
            _row('e. messages dropped', s, 'messages_dropped'),
        ]
    elif e:
        lines.append('| e. recording | not run: {} | |'.format(e['skipped']))
    f = parts.get('f')
    if f and 'skipped' not in f:
        lines += [
            _row('f. 200 Hz stack CPU, no live view', f['baseline'], 'cpu_percent', '% core'),
            _row('f. 200 Hz stack CPU, live view + 1 client on all', f['live_view'],
                 'cpu_percent', '% core'),
            _row('f. live view: messages forwarded', f['live_view'], 'live_forwarded_per_s',
                 'msg/s'),
            _row('f. live view: channels served', f['live_view'], 'live_subscribed'),
            _row('f. 200 Hz stack p99 latency with the live view', f['live_view'],
                 'latency_p99_ms', 'ms'),
            _row('f. live view: extra CPU', {'summary': {'x': f['extra_cpu_percent']}}, 'x',
                 '% core'),
        ]
    elif f:
        lines.append('| f. live view | not run: {} | |'.format(f['skipped']))
    return '\n'.join(lines)


def variants_table(results: Result) -> str:
    """Return the optimisation experiments (part a, 200 Hz) as a markdown table, or ''."""
    variants = results['parts'].get('a', {}).get('variants') or {}
    base = median(variants.get('baseline'), 'cpu_ms_per_cycle')
    if not base:
        return ''
    lines = ['| experiment (200 Hz, real time) | CPU per cycle, ms: median (min) | '
             'vs baseline, paired median (spread) | latency p50 / p99, ms |',
             '|---|---:|---:|---:|']
    for name, entry in variants.items():
        cpu = entry['summary'].get('cpu_ms_per_cycle', {})
        ratio = entry['summary'].get('cpu_vs_baseline', {})
        if ratio.get('median') is None:
            gain = '-'
        else:
            gain = '{:+.0f} % ({:+.0f} to {:+.0f} %)'.format(
                *(100.0 * (ratio[k] - 1.0) for k in ('median', 'min', 'max')))
        lines.append('| {} | {} ({}) | {} | {} / {} |'.format(
            name.replace(',', ' + '), fmt(cpu.get('median')), fmt(cpu.get('min')), gain,
            fmt(median(entry, 'latency_p50_ms')), fmt(median(entry, 'latency_p99_ms'))))
    return '\n'.join(lines)


def targets_table(items: Sequence[Result]) -> str:
    """Return the targets as a markdown table."""
    lines = ['| target | measured | met |', '|---|---|---|']
    for item in items:
        value = item['value']
        if isinstance(value, list):
            value = ', '.join(fmt(v) for v in value)
        else:
            value = fmt(value)
        met = 'yes' if item['met'] else '**no**'
        lines.append('| {} | {} ({}) | {} |'.format(item['target'], value, item['detail'], met))
    return '\n'.join(lines)


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    """Return the parsed command line."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--quick', action='store_true',
                        help='quick pass: short windows, one run, no sweeps')
    parser.add_argument('--smoke', action='store_true',
                        help='smoke pass (CI): --quick with half-second windows and each case '
                             'run once, reused where two parts measure it; checks that every '
                             'part runs, its figures mean nothing')
    parser.add_argument('--parts', default=','.join(PARTS),
                        help='comma-separated subset of a,b,c,d,e,f (default all)')
    parser.add_argument('--runs', type=int, default=None,
                        help='runs per case (default 3, or 1 with --quick or --smoke)')
    parser.add_argument('--out', default=None,
                        help='JSON output (default bench/results/<UTC timestamp>.json)')
    parser.add_argument('--domain', type=int, default=None,
                        help='ROS_DOMAIN_ID of the runs (default EXO_BENCH_DOMAIN_ID or 81)')
    args = parser.parse_args(argv)
    parts = [p.strip() for p in args.parts.split(',') if p.strip()]
    unknown = [p for p in parts if p not in PARTS]
    if unknown or not parts:
        parser.error('--parts: unknown part(s) {}; choose from {}'.format(
            ', '.join(unknown) or '(none)', ','.join(PARTS)))
    args.parts = parts
    if args.runs is None:
        args.runs = 1 if args.quick or args.smoke else 3
    if args.runs < 1:
        parser.error('--runs must be >= 1, got {}'.format(args.runs))
    return args


def main(argv: Sequence[str] | None = None) -> int:
    """Run the selected parts, print the tables, write the JSON; return the exit status."""
    args = parse_args(argv)
    domain = common.setup_environment(args.domain)
    started = datetime.datetime.now(datetime.timezone.utc)
    out_path = args.out or os.path.join(
        common.BENCH_DIR, 'results', started.strftime('%Y%m%dT%H%M%SZ') + '.json')

    def log(text: str) -> None:
        print(text, file=sys.stderr, flush=True)

    runner = Runner(Plan(args.quick, args.runs, smoke=args.smoke), domain, log)
    functions: dict[str, Callable[[Runner], Result]]
    functions = {'a': part_a, 'b': part_b, 'c': part_c, 'd': part_d, 'e': part_e,
                 'f': part_f}
    results: Result
    results = {'machine': machine_info(), 'started_utc': started.isoformat(),
               'command': ' '.join(['python', 'bench/run.py'] + list(
                   sys.argv[1:] if argv is None else argv)),
               'options': {'quick': args.quick, 'smoke': args.smoke, 'runs': args.runs,
                           'parts': args.parts, 'domain': domain},
               'parts': {}}
    t0 = time.monotonic()
    for part in args.parts:
        log('part {} ...'.format(part))
        results['parts'][part] = functions[part](runner)
        if part == 'b' and 'a' in args.parts:
            log('parts a and b paired ...')
            results['parts']['ab_paired'] = paired(runner)
    results['ratios'] = ratios(results['parts'])
    results['targets'] = targets(results['parts'], results['ratios'])
    results['elapsed_s'] = time.monotonic() - t0
    results['machine']['loadavg_end'] = os.getloadavg()
    errors = [error for part in results['parts'].values() for entry in _entries(part)
              for error in entry.get('errors', [])]
    results['errors'] = errors
    os.makedirs(os.path.dirname(os.path.abspath(out_path)), exist_ok=True)
    with open(out_path, 'w') as stream:
        json.dump(results, stream, indent=1, sort_keys=True)
    print(table(results))
    print()
    experiments = variants_table(results)
    if experiments:
        print(experiments)
        print()
    print(targets_table(results['targets']))
    print()
    print('machine: {nproc} cores, {cpu_model}, Python {python}, rclpy {rclpy}; load '
          'average {start:.2f} at start, {end:.2f} at end'.format(
              rclpy=results['machine']['versions']['rclpy'],
              start=results['machine']['loadavg_start'][0],
              end=results['machine']['loadavg_end'][0], **results['machine']))
    print('{} errors; {:.0f} s; JSON: {}'.format(len(errors), results['elapsed_s'], out_path))
    return 1 if errors else 0


def _entries(part: object) -> Iterator[Result]:
    """Yield every case entry (dicts with 'runs') nested in a part's results."""
    if isinstance(part, dict):
        if 'runs' in part and 'summary' in part:
            yield part
        else:
            for value in part.values():
                yield from _entries(value)


if __name__ == '__main__':
    sys.exit(main())
