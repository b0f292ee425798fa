"""
Helpers shared by the benchmarks: statistics, CPU accounting, child processes, ROS set-up.

Every measurement of a ROS part runs in a fresh child process (``python bench/<part>.py
--case ...``) that prints one JSON object on its last stdout line, so runs do not share
state and the CPU of a process is that of the thing measured.
"""

import argparse
from collections.abc import Callable
from collections.abc import Iterable
from collections.abc import Mapping
from collections.abc import Sequence
import json
import math
import os
import subprocess
import sys
import time
from typing import Any
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # rclpy only where a child runs ROS
    from rclpy.context import Context
    from rclpy.executors import Executor
    from rclpy.publisher import Publisher

BENCH_DIR = os.path.dirname(os.path.abspath(__file__))
REPO_DIR = os.path.dirname(BENCH_DIR)
DEFAULT_DOMAIN_ID = 81
RESULT_PREFIX = 'BENCH_RESULT '

Result = dict[str, Any]
"""A benchmark result: a JSON object (numbers, texts, lists and objects of them)."""
Stats = dict[str, float | int | None]
"""``{'median', 'min', 'max', 'n'}`` of :func:`summarise`."""


def setup_environment(domain_id: int | None = None) -> int:
    """
    Pin the ROS environment of this process (and its children) before rclpy initialises.

    :param domain_id: ROS_DOMAIN_ID; default ``EXO_BENCH_DOMAIN_ID`` or 81.
    :returns: the domain id used.
    """
    if domain_id is None:
        domain_id = int(os.environ.get('EXO_BENCH_DOMAIN_ID', DEFAULT_DOMAIN_ID))
    os.environ['ROS_DOMAIN_ID'] = str(domain_id)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ.pop('ROS_STATIC_PEERS', None)
    os.environ.setdefault('AMENT_PREFIX_PATH', sys.prefix)
    os.environ['PYTHONUNBUFFERED'] = '1'
    if REPO_DIR not in sys.path:
        sys.path.insert(0, REPO_DIR)
    return domain_id


def child_parser(doc: str) -> argparse.ArgumentParser:
    """
    Return the argument parser of a benchmark child: ``doc``'s first line, and ``--domain``.

    :param doc: the child module's docstring.
    """
    parser = argparse.ArgumentParser(description=doc.splitlines()[1])
    parser.add_argument('--domain', type=int, default=None, help='ROS_DOMAIN_ID')
    return parser


def child_main(parser: argparse.ArgumentParser, argv: Sequence[str] | None,
               run_case: Callable[[argparse.Namespace], Result]) -> int:
    """
    Parse ``argv``, pin the ROS environment, and print the JSON result of ``run_case(args)``.

    :param parser: from :func:`child_parser`, with the child's own arguments added.
    :param argv: the arguments (None: ``sys.argv``).
    :param run_case: callable taking the parsed arguments, returning the result dict.
    :returns: 0, the exit status.
    """
    args = parser.parse_args(argv)
    setup_environment(args.domain)
    emit(run_case(args))
    return 0


def percentile(values: Iterable[float], q: float) -> float:
    """Return the q-th percentile of ``values``, q in [0, 100], interpolated; NaN if empty."""
    ordered = sorted(values)
    if not ordered:
        return math.nan
    pos = (len(ordered) - 1) * q / 100.0
    lo = int(math.floor(pos))
    hi = min(lo + 1, len(ordered) - 1)
    return ordered[lo] + (ordered[hi] - ordered[lo]) * (pos - lo)


def summarise(values: Iterable[float | None]) -> Stats:
    """
    Return ``{'median', 'min', 'max', 'n'}`` of the finite numbers in ``values``.

    :param values: numbers (None and NaN are skipped).
    """
    finite = [float(v) for v in values if v is not None and math.isfinite(v)]
    if not finite:
        return {'median': None, 'min': None, 'max': None, 'n': 0}
    return {'median': percentile(finite, 50.0), 'min': min(finite), 'max': max(finite),
            'n': len(finite)}


def summarise_runs(runs: Sequence[Mapping[str, Any]]) -> dict[str, Stats]:
    """
    Summarise a list of flat result dicts key by key (numbers only).

    :param runs: list of dicts from repeated runs of one case.
    :returns: dict key -> :func:`summarise` of that key over the runs.
    """
    keys: list[str] = []
    for run in runs:
        for key, value in run.items():
            if isinstance(value, (int, float)) and not isinstance(value, bool) \
                    and key not in keys:
                keys.append(key)
    return {key: summarise([run.get(key) for run in runs]) for key in keys}


class CpuWindow:
    """CPU time of this process over a wall-time window (percent of one core)."""

    def start(self) -> None:
        """Start the window."""
        self.wall0 = time.perf_counter()
        self.cpu0 = time.process_time()

    def stop(self) -> tuple[float, float]:
        """
        End the window.

        :returns: ``(wall_s, cpu_s)``.
        """
        self.wall_s = time.perf_counter() - self.wall0
        self.cpu_s = time.process_time() - self.cpu0
        return self.wall_s, self.cpu_s

    @property
    def percent(self) -> float:
        """CPU of the window in percent of one core."""
        return 100.0 * self.cpu_s / self.wall_s


def proc_cpu_s(pid: int) -> float:
    """Return user + system CPU seconds of process ``pid`` from /proc, or NaN if gone."""
    try:
        with open('/proc/{}/stat'.format(pid)) as stat:
            fields = stat.read().rsplit(')', 1)[1].split()
    except OSError:
        return math.nan
    # fields[0] is the state (field 3); utime and stime are fields 14 and 15.
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def emit(result: Result) -> None:
    """Print ``result`` as the child's JSON result line."""
    print(RESULT_PREFIX + json.dumps(result), flush=True)


def run_child(module: str, args: Iterable[object], timeout_s: float,
              env: Mapping[str, str] | None = None) -> Result:
    """
    Run ``python bench/<module>.py args`` and return its JSON result.

    :param module: file name in bench/ without ``.py``.
    :param args: command-line arguments (strings).
    :param timeout_s: wall-time bound; the child is killed beyond it.
    :returns: the result dict, or ``{'error': ...}``.
    """
    cmd = [sys.executable, os.path.join(BENCH_DIR, module + '.py')] + [str(a) for a in args]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s,
                              cwd=REPO_DIR, env=env)
    except subprocess.TimeoutExpired:
        return {'error': 'timeout after {} s: {}'.format(timeout_s, ' '.join(cmd))}
    for line in reversed(proc.stdout.splitlines()):
        if line.startswith(RESULT_PREFIX):
            result: Result = json.loads(line[len(RESULT_PREFIX):])
            return result
    tail = (proc.stderr or proc.stdout or '').strip().splitlines()[-5:]
    return {'error': 'exit {}: {}'.format(proc.returncode, ' | '.join(tail))}


def spin_for(executor: 'Executor', context: 'Context | None', seconds: float,
             timeout_sec: float = 0.1) -> None:
    """Spin ``executor`` for ``seconds`` of wall time, as the package's executables spin."""
    from exo_pneumatic.runtime import spinning
    spinning.spin(executor, context=context, timeout_sec=timeout_sec, duration_s=seconds)


class PublishProxy:
    """
    Stand-in for a publisher that stamps ``time.perf_counter()`` around each ``publish``.

    :param publisher: the real rclpy publisher.
    :param before: callable ``before(msg)`` run just before the real publish, or None.
    :param after: callable ``after(msg)`` run just after it returns, or None.
    """

    def __init__(self, publisher: 'Publisher', before: Callable[[Any], object] | None = None,
                 after: Callable[[Any], object] | None = None) -> None:
        self.publisher = publisher
        self.before = before
        self.after = after

    def publish(self, msg: Any) -> None:
        """Publish ``msg`` through the real publisher, calling the hooks around it."""
        if self.before is not None:
            self.before(msg)
        self.publisher.publish(msg)
        if self.after is not None:
            self.after(msg)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.publisher, name)


class CycleTracker:
    """
    Cycle latency: a source publication (key) to the last of ``sinks`` publications for it.

    Times are ``time.perf_counter()`` stamps taken in the publishing process; only cycles
    whose source was published while :attr:`active` count.

    :param sinks: the sink names expected once per cycle (e.g. the twelve joints).
    """

    def __init__(self, sinks: Iterable[str]) -> None:
        self.sinks = tuple(sinks)
        self.active = False
        self.source_times: dict[object, float] = {}
        self.sink_times: dict[object, dict[str, float]] = {}
        self.sink_counts = dict.fromkeys(self.sinks, 0)
        self.window: list[float | None] | None = None  # [start, stop], perf_counter s

    def source(self, key: object) -> None:
        """Record the source publication of cycle ``key`` (now)."""
        if self.active:
            self.source_times[key] = time.perf_counter()

    def sink(self, key: object, name: str) -> None:
        """Record sink ``name``'s publication for cycle ``key`` (now)."""
        if self.active:
            self.sink_counts[name] += 1
            if key in self.source_times:
                self.sink_times.setdefault(key, {})[name] = time.perf_counter()

    def start(self) -> None:
        """Start counting (the measurement window)."""
        self.window = [time.perf_counter(), None]
        self.active = True

    def stop(self) -> None:
        """Stop counting."""
        assert self.window is not None, 'stop() before start()'
        self.window[1] = time.perf_counter()
        self.active = False

    def results(self, nominal_rate_hz: float | None = None, grace_s: float = 0.05) -> Result:
        """
        Return rates, intervals and latencies of the window as a flat dict (ms, Hz).

        :param nominal_rate_hz: the rate asked for (for the missed-cycle count), or None.
        :param grace_s: cycles published this close to the window end are not judged.
        """
        assert self.window is not None, 'results() before start()'
        t0, t1 = self.window
        assert t0 is not None and t1 is not None, 'results() before stop()'
        wall = t1 - t0
        times = sorted(self.source_times.values())
        out: Result
        out = {'window_s': wall, 'cycles': len(times),
               'source_rate_hz': len(times) / wall}
        rates = [self.sink_counts[name] / wall for name in self.sinks]
        out['sink_rate_min_hz'] = min(rates)
        out['sink_rate_median_hz'] = percentile(rates, 50.0)
        gaps = [b - a for a, b in zip(times, times[1:])]
        out['interval_p99_ms'] = 1e3 * percentile(gaps, 99.0)
        out['interval_max_ms'] = 1e3 * max(gaps) if gaps else math.nan
        latencies: list[float] = []
        incomplete = 0
        for key, started in self.source_times.items():
            if started > t1 - grace_s:
                continue
            got = self.sink_times.get(key, {})
            if len(got) < len(self.sinks):
                incomplete += 1
                continue
            latencies.append(max(got.values()) - started)
        out['cycles_incomplete'] = incomplete
        out['latency_p50_ms'] = 1e3 * percentile(latencies, 50.0)
        out['latency_p99_ms'] = 1e3 * percentile(latencies, 99.0)
        out['latency_max_ms'] = 1e3 * max(latencies) if latencies else math.nan
        if nominal_rate_hz:
            out['nominal_rate_hz'] = nominal_rate_hz
            out['cycles_missed'] = max(0, int(round(nominal_rate_hz * wall - len(times))) - 1)
        return out
