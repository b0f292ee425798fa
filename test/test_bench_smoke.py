"""
Smoke test of the benchmarks: ``bench/run.py --smoke`` runs and writes its JSON.

The figures themselves are not checked (they depend on the machine and its load); only
that every part ran without error and the JSON has the documented keys.  The statistics
helpers are checked against closed forms.
"""

import importlib
import json
import os
import subprocess
import sys

import pytest

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RUN = os.path.join(REPO, 'bench', 'run.py')
sys.path.insert(0, os.path.join(REPO, 'bench'))
common = importlib.import_module('common')  # bench/ is not a package


def test_percentile_and_summary_of_known_values():
    values = [4.0, 1.0, 3.0, 2.0, 5.0]
    assert common.percentile(values, 50.0) == 3.0
    assert common.percentile(values, 0.0) == 1.0
    assert common.percentile(values, 100.0) == 5.0
    assert common.percentile(values, 25.0) == 2.0
    assert common.percentile([0.0, 10.0], 99.0) == pytest.approx(9.9)
    summary = common.summarise([3.0, None, float('nan'), 1.0, 2.0])
    assert summary == {'median': 2.0, 'min': 1.0, 'max': 3.0, 'n': 3}


def test_lab_rounds_reads_outcomes_and_figures_from_the_junit_report(tmp_path):
    lab_rounds = importlib.import_module('lab_rounds')
    report = tmp_path / 'junit.xml'
    report.write_text(
        '<testsuites><testsuite>'
        '<testcase name="test_restart" time="20.5"><system-out>'
        'largest excursion: 0.031 rad (left_j2)\nlargest excursion: 0.012 rad (right_j1)'
        '</system-out></testcase>'
        '<testcase name="test_signal[SIGINT]" time="9.0">'
        '<failure message="AssertionError: left_j4 degraded&#10;more">trace</failure>'
        '<system-out>all valves closed 1.250 s after the signal</system-out></testcase>'
        '<testcase name="test_skipped" time="0"><skipped message="no nft"/></testcase>'
        '</testsuite></testsuites>')
    import xml.etree.ElementTree as ElementTree
    records = [lab_rounds.read_case(case) for case in ElementTree.parse(report).iter('testcase')]
    assert records[0] == {'case': 'test_restart', 'seconds': 20.5, 'outcome': 'passed',
                          'excursion_rad': [0.031, 0.012]}
    assert records[1]['outcome'] == 'failure'
    assert records[1]['failure'] == 'AssertionError: left_j4 degraded'
    assert records[1]['valves_closed_s'] == [1.25]
    assert records[2]['outcome'] == 'skipped'
    table = lab_rounds.summarise(records + [dict(records[0], excursion_rad=[0.05])])
    assert table['test_restart']['passed'] == table['test_restart']['rounds'] == 2
    assert table['test_restart']['excursion_rad'] == {'min': 0.012, 'max': 0.05, 'n': 3}
    assert table['test_signal[SIGINT]']['failures'] == ['AssertionError: left_j4 degraded']
    assert table['test_skipped'] == {'rounds': 1, 'passed': 0, 'failures': []}


def test_cycle_tracker_latency_rates_and_incomplete_cycles():
    tracker = common.CycleTracker(['j1', 'j2'])
    tracker.window = [0.0, 1.0]
    tracker.source_times = {1: 0.1, 2: 0.2, 3: 0.98}  # cycle 3 is inside the grace time
    tracker.sink_times = {1: {'j1': 0.3, 'j2': 0.4}, 2: {'j1': 0.25}}
    tracker.sink_counts = {'j1': 2, 'j2': 1}
    out = tracker.results(nominal_rate_hz=5.0)
    assert out['cycles'] == 3
    assert out['source_rate_hz'] == pytest.approx(3.0)
    assert out['cycles_incomplete'] == 1  # cycle 2: j2 never answered
    assert out['latency_p50_ms'] == pytest.approx(300.0)  # cycle 1: 0.4 - 0.1 s
    assert out['sink_rate_min_hz'] == pytest.approx(1.0)
    assert out['interval_max_ms'] == pytest.approx(780.0)
    assert out['cycles_missed'] == 1  # 5 expected, 3 seen, one of tolerance


def test_the_smoke_runner_measures_a_case_once_the_full_one_every_time(monkeypatch):
    run = importlib.import_module('run')
    calls = []

    def child(module, args, timeout_s):
        calls.append((module, list(args)))
        return {'max_cycle_rate_hz': 100.0 * len(calls)}
    monkeypatch.setattr(common, 'run_child', child)
    smoke = run.Runner(run.Plan(False, 1, smoke=True), 85, lambda text: None)
    first = smoke.case('floor_bench', ['--case', 'pingpong', '--duration', 0.5])
    again = smoke.case('floor_bench', ['--case', 'pingpong', '--duration', 0.5], runs=1)
    other = smoke.case('floor_bench', ['--case', 'pingpong', '--raw', '--duration', 0.5])
    assert len(calls) == 2 and again == first and other != first
    again['runs'].clear()  # a copy: what one part does to it leaves the other's alone
    assert smoke.case('floor_bench', ['--case', 'pingpong', '--duration', 0.5]) == first
    assert smoke.plan.quick and smoke.plan.window_s == 0.5
    full = run.Runner(run.Plan(False, 2), 85, lambda text: None)
    full.case('floor_bench', ['--case', 'pingpong'])
    full.case('floor_bench', ['--case', 'pingpong'])
    assert len(calls) == 6


@pytest.mark.slow
def test_unknown_part_is_refused():
    proc = subprocess.run([sys.executable, RUN, '--parts', 'a,x'], capture_output=True,
                          text=True, timeout=30, cwd=REPO)
    assert proc.returncode == 2
    assert '--parts' in proc.stderr and 'x' in proc.stderr


@pytest.mark.slow
def test_smoke_pass_runs_and_writes_json(tmp_path):
    out = tmp_path / 'bench.json'
    env = dict(os.environ, AMENT_PREFIX_PATH=os.environ.get('AMENT_PREFIX_PATH', sys.prefix))
    proc = subprocess.run(
        [sys.executable, RUN, '--smoke', '--out', str(out),
         '--domain', os.environ.get('ROS_DOMAIN_ID', '85')],
        capture_output=True, text=True, timeout=150, cwd=REPO, env=env)
    assert proc.returncode == 0, proc.stderr[-2000:] + proc.stdout[-2000:]
    results = json.loads(out.read_text())
    for key in ('machine', 'options', 'parts', 'ratios', 'targets', 'errors', 'elapsed_s'):
        assert key in results
    assert results['errors'] == []
    assert results['options']['smoke'] and results['options']['runs'] == 1
    assert results['machine']['nproc'] >= 1
    parts = results['parts']
    assert sorted(parts) == ['a', 'ab_paired', 'b', 'c', 'd', 'e', 'f']
    for name in ('realtime_200', 'realtime_500', 'lockstep'):
        run = parts['a'][name]['runs'][0]
        for key in ('source_rate_hz', 'latency_p99_ms', 'cpu_percent', 'cpu_ms_per_cycle'):
            assert key in run
    assert 'max_cycle_rate_hz' in parts['b']['pingpong']['runs'][0]
    assert 'max_cycle_rate_hz' in parts['b']['pingpong_raw']['runs'][0]
    paired = parts['ab_paired']['ratios']['max_cycle_rate_stack_over_floor']['median']
    assert results['ratios']['max_cycle_rate_stack_over_floor'] == paired
    assert 'cpu_percent_total' in parts['c']['two']['runs'][0]
    assert 'plant_rtf_closed' in parts['d']['model']['runs'][0]
    if 'skipped' not in parts['e']:
        assert 'exo_zstd_msgs_per_s' in parts['e']['throughput']['runs'][0]
        assert 'messages_dropped' in parts['e']['stack_200']['runs'][0]
    if 'skipped' not in parts['f']:
        for key in ('live_forwarded_per_s', 'live_subscribed', 'cpu_percent'):
            assert key in parts['f']['live_view']['runs'][0]
        assert parts['f']['live_view']['runs'][0]['live_subscribed'] > 0
        assert 'median' in parts['f']['extra_cpu_percent']
    assert 'max_cycle_rate_stack_over_floor' in results['ratios']
    assert {'target', 'value', 'met', 'detail'} <= set(results['targets'][0])
    assert '| measurement |' in proc.stdout
