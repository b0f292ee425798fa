"""
The lab's scenarios in many rounds, with one core kept busy beside them.

A lab's PC also runs a viewer, a recorder and a browser.  This repeats the real-process
scenarios of ``test/test_lab_graph.py`` (the two start orders, each with a restart under the
running half; every stop signal; ``calibrate`` of a 30 % heavier segment on a running stack)
``--rounds`` times, each round a fresh pytest process, while a process beside them spins at
the stack's own priority (``--no-busy``: an idle machine).  The scenarios' own bounds hold in
every round they pass: no latched fault, no joint beyond 0.1 rad, every drive ``ok`` once its
inputs are there, every valve closed within 1 s of a stop signal, the calibrated mass within
10 %.  Reported per scenario: rounds passed, the first line of each failure, and the figures
the scenario prints (largest excursion, rad; valves closed after a signal, s; calibrated
mass, kg).

Run: ``python bench/lab_rounds.py [--rounds 10] [--scenarios restart,signals,calibrate]
[--out FILE]``; prints the table and writes JSON.  The figures are in docs/reliability.md
(In a lab's shared graph).
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from typing import Any
import xml.etree.ElementTree as ElementTree

BENCH_DIR = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(BENCH_DIR)
sys.path.insert(0, BENCH_DIR)
import common  # noqa: E402, I100

LAB_GRAPH = 'test/test_lab_graph.py'
SCENARIOS = {
    'restart': ['test_drives_first_then_the_plant_restarted_under_them',
                'test_plant_first_then_the_drives_restarted_under_it'],
    'signals': ['test_every_stop_signal_leaves_every_valve_closed_within_a_second'],
    'calibrate': ['test_calibrate_on_a_running_stack_writes_its_file_with_a_core_busy'],
}
"""Scenario group -> the test functions of :data:`LAB_GRAPH` it runs (every parameter)."""

BUSY_BESIDE_ENV = 'EXO_TEST_BUSY_CORE_BESIDE'
"""Set for the tests: a core is kept busy beside them, their own busy-core fixture adds none."""

FIGURES = {
    'excursion_rad': re.compile(r'largest excursion: ([0-9.]+) rad'),
    'valves_closed_s': re.compile(r'all valves closed ([0-9.]+) s after the signal'),
    'calibrated_mass_kg': re.compile(r'calibrated \S+ mass ([0-9.]+) kg'),
}
"""What a scenario prints, by the figure it gives (every match is kept)."""


def run_round(tests: Sequence[str], domain_id: int, timeout_s: float) -> list[dict[str, Any]]:
    """
    Run ``tests`` once in a fresh pytest process; return one record per test case.

    :returns: ``[{'case', 'outcome', 'failure', 'seconds', <figure>: [values]}]``.
    """
    with tempfile.TemporaryDirectory() as scratch:
        report = os.path.join(scratch, 'junit.xml')
        command = [sys.executable, '-m', 'pytest', '-p', 'no:cacheprovider', '-q',
                   '--junitxml', report, '-o', 'junit_logging=system-out',
                   '-k', ' or '.join(tests), LAB_GRAPH]
        env = dict(os.environ, EXO_TEST_DOMAIN_ID=str(domain_id), **{BUSY_BESIDE_ENV: '1'})
        try:
            subprocess.run(command, cwd=REPO, env=env, timeout=timeout_s,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        except subprocess.TimeoutExpired:
            return [{'case': ' or '.join(tests), 'outcome': 'timeout',
                     'failure': 'no result within {:.0f} s'.format(timeout_s)}]
        if not os.path.exists(report):
            return [{'case': ' or '.join(tests), 'outcome': 'error',
                     'failure': 'pytest wrote no report'}]
        return [read_case(case) for case in ElementTree.parse(report).iter('testcase')]


def read_case(case: ElementTree.Element) -> dict[str, Any]:
    """Return one ``testcase`` of a junit report as a record (outcome, failure, figures)."""
    record: dict[str, Any] = {'case': case.get('name', '?'),
                              'seconds': float(case.get('time', 'nan'))}
    problem = case.find('failure')
    if problem is None:
        problem = case.find('error')
    skipped = case.find('skipped')
    if problem is not None:
        record['outcome'] = problem.tag
        text = problem.get('message') or problem.text or ''
        record['failure'] = text.strip().splitlines()[0][:300] if text.strip() else problem.tag
    elif skipped is not None:
        record['outcome'] = 'skipped'
        record['failure'] = skipped.get('message', '')
    else:
        record['outcome'] = 'passed'
    output = ''.join(node.text or '' for node in case.iter('system-out'))
    for name, pattern in FIGURES.items():
        values = [float(v) for v in pattern.findall(output)]
        if values:
            record[name] = values
    return record


def summarise(records: Sequence[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Return per case: rounds, passed, failures, and each figure's min and max."""
    table: dict[str, dict[str, Any]] = {}
    for record in records:
        row = table.setdefault(record['case'], {'rounds': 0, 'passed': 0, 'failures': []})
        row['rounds'] += 1
        if record['outcome'] == 'passed':
            row['passed'] += 1
        elif record['outcome'] != 'skipped':
            row['failures'].append(record.get('failure', record['outcome']))
        for name in FIGURES:
            values = record.get(name, [])
            if values:
                row.setdefault(name, []).extend(values)
    for row in table.values():
        for name in FIGURES:
            if name in row:
                values = row[name]
                row[name] = {'min': min(values), 'max': max(values), 'n': len(values)}
    return table


def print_table(table: dict[str, dict[str, Any]]) -> None:
    """Print one line per case, then every failure."""
    print('{:<78} {:>9}  {}'.format('scenario', 'passed', 'figures (min - max)'))
    for case, row in table.items():
        figures = ', '.join('{} {:.3f}-{:.3f}'.format(name, row[name]['min'], row[name]['max'])
                            for name in FIGURES if name in row)
        print('{:<78} {:>4}/{:<4}  {}'.format(case[:78], row['passed'], row['rounds'], figures))
    for case, row in table.items():
        for failure in row['failures']:
            print('FAILED {}: {}'.format(case, failure))


def main(argv: Sequence[str] | None = None) -> int:
    """Run the rounds; print the table, write the JSON; exit 1 if any round failed."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--rounds', type=int, default=10, help='rounds (default 10)')
    parser.add_argument('--scenarios', default=','.join(SCENARIOS),
                        help='comma-separated groups of {} (default all)'.format(
                            ', '.join(SCENARIOS)))
    parser.add_argument('--no-busy', action='store_true',
                        help='no busy core beside the scenarios (an idle machine)')
    parser.add_argument('--domain', type=int, default=int(os.environ.get(
        'EXO_BENCH_DOMAIN_ID', 86)), help='ROS_DOMAIN_ID of the rounds (default 86)')
    parser.add_argument('--round-timeout-s', type=float, default=900.0,
                        help='give up on a round after this long (default 900)')
    parser.add_argument('--out', default='lab_rounds.json', help='output file')
    options = parser.parse_args(argv)
    groups = [g for g in options.scenarios.split(',') if g]
    unknown = sorted(set(groups) - set(SCENARIOS))
    if unknown or options.rounds < 1:
        parser.error('unknown scenarios {} (known: {})'.format(unknown, ', '.join(SCENARIOS))
                     if unknown else '--rounds must be >= 1')
    common.setup_environment(options.domain)
    tests = [test for group in groups for test in SCENARIOS[group]]
    busy = None if options.no_busy else subprocess.Popen(
        [sys.executable, '-c', 'while True: pass'])
    records: list[dict[str, Any]] = []
    start_s = time.monotonic()
    try:
        for index in range(options.rounds):
            round_records = run_round(tests, options.domain, options.round_timeout_s)
            for record in round_records:
                record['round'] = index
            records.extend(round_records)
            done = sum(r['outcome'] == 'passed' for r in round_records)
            print('round {}: {}/{} passed ({:.0f} s in all)'.format(
                index + 1, done, len(round_records), time.monotonic() - start_s), flush=True)
    finally:
        if busy is not None:
            busy.kill()
            busy.wait(timeout=10)
    table = summarise(records)
    print_table(table)
    result = {'rounds': options.rounds, 'busy_core': not options.no_busy, 'scenarios': groups,
              'elapsed_s': time.monotonic() - start_s, 'cases': table, 'records': records}
    with open(options.out, 'w', encoding='utf-8') as stream:
        json.dump(result, stream, indent=2)
    return 0 if all(row['passed'] == row['rounds'] for row in table.values()) else 1


if __name__ == '__main__':
    sys.exit(main())
