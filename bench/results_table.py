"""
Render the generated tables of docs/benchmarks.md from a benchmark results JSON.

The JSON is what ``bench/run.py`` writes (``bench/results/<UTC timestamp>.json``); the tables
are the ones ``bench/run.py`` prints, made by the same functions.  The committed reference
run is ``bench/results/reference.json``::

    python bench/results_table.py                          # print every block
    python bench/results_table.py --json bench/results/20261214T101300Z.json
    python bench/results_table.py --write docs/benchmarks.md   # replace the blocks in place
    python bench/results_table.py --check docs/benchmarks.md   # exit 1 if a block differs

A block in the Markdown file sits between ``<!-- results_table.py: NAME -->`` and
``<!-- results_table.py: end -->``, each marker on its own line with a blank line between
marker and text (so that Markdown ends the table before the marker); NAME is one of
:data:`BLOCKS`.
"""

import argparse
from collections.abc import Mapping
from collections.abc import Sequence
import json
import os
import re
import sys

from common import Result
import run

BENCH_DIR = os.path.dirname(os.path.abspath(__file__))
REFERENCE_JSON = os.path.join(BENCH_DIR, 'results', 'reference.json')
DOC = os.path.join(os.path.dirname(BENCH_DIR), 'docs', 'benchmarks.md')
BLOCKS = ('machine', 'results', 'experiments', 'targets')
"""The generated blocks, in the order they appear in docs/benchmarks.md."""
BLOCK_RE = re.compile(
    r'(<!-- results_table\.py: (\w+) -->\n)(.*?)(<!-- results_table\.py: end -->)', re.DOTALL)


def load(path: str = REFERENCE_JSON) -> Result:
    """Return the results dict of a JSON file written by ``bench/run.py``."""
    with open(path) as stream:
        results: Result = json.load(stream)
    return results


def machine(results: Result) -> str:
    """Return what the run measured, on what and when, as one Markdown paragraph."""
    m = results['machine']
    versions = m.get('versions') or {}
    code = m.get('code') or {}
    commit = (code.get('commit') or 'unknown')[:7]
    load_start = (m.get('loadavg_start') or [None])[0]
    load_end = (m.get('loadavg_end') or [None])[0]
    template = ('Machine: {nproc} cores, `{cpu}`, Python {python}, rclpy {rclpy}, RMW {rmw}, '
                'numpy {numpy}, rosbags {rosbags}, mcap {mcap}. Code: commit `{commit}`'
                '{modified}. Run: `{command}`, started {started}, {elapsed:.0f} s, {runs} runs '
                'per case; load average {load_start} at start, {load_end} at end.')
    return template.format(
        nproc=m.get('nproc'), cpu=m.get('cpu_model') or 'unknown CPU',
        python=m.get('python'), rclpy=versions.get('rclpy'), rmw=m.get('rmw'),
        numpy=versions.get('numpy'), rosbags=versions.get('rosbags'), mcap=versions.get('mcap'),
        commit=commit,
        modified=(' plus modified files ' + ', '.join(code['modified'])
                  if code.get('modified') else ''),
        command=results.get('command'), started=results.get('started_utc'),
        elapsed=results.get('elapsed_s') or 0.0, runs=results['options']['runs'],
        load_start=run.fmt(load_start), load_end=run.fmt(load_end))


def blocks(results: Result) -> dict[str, str]:
    """Return ``{name: Markdown text}`` of every block in :data:`BLOCKS`."""
    return {'machine': machine(results),
            'results': run.table(results),
            'experiments': run.variants_table(results),
            'targets': run.targets_table(results['targets'])}


def render_into(markdown: str, generated: Mapping[str, str]) -> str:
    """
    Return ``markdown`` with every block replaced by its generated text.

    :param markdown: the document text.
    :param generated: from :func:`blocks`.
    :raises ValueError: for a block name that is not generated.
    """
    def replace(match: re.Match[str]) -> str:
        name = match.group(2)
        if name not in generated:
            raise ValueError('unknown block {!r}; blocks are {}'.format(name, ', '.join(BLOCKS)))
        return match.group(1) + '\n' + generated[name] + '\n\n' + match.group(4)
    return BLOCK_RE.sub(replace, markdown)


def found_blocks(markdown: str) -> dict[str, str]:
    """Return ``{name: text}`` of the blocks present in ``markdown`` (text without markers)."""
    return {match.group(2): match.group(3).strip('\n') for match in BLOCK_RE.finditer(markdown)}


def main(argv: Sequence[str] | None = None) -> int:
    """Print, write or check the blocks; return the exit status."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--json', default=REFERENCE_JSON,
                        help='results JSON (default bench/results/reference.json)')
    group = parser.add_mutually_exclusive_group()
    group.add_argument('--write', metavar='MD', help='replace the blocks of this file in place')
    group.add_argument('--check', metavar='MD', help='exit 1 if a block of this file differs')
    args = parser.parse_args(argv)
    generated = blocks(load(args.json))
    if args.write or args.check:
        path = args.write or args.check
        with open(path) as stream:
            markdown = stream.read()
        missing = [name for name in BLOCKS if name not in found_blocks(markdown)]
        if missing:
            print('{}: no block {}'.format(path, ', '.join(missing)), file=sys.stderr)
            return 1
        updated = render_into(markdown, generated)
        if args.check:
            if updated != markdown:
                print('{}: generated tables differ from {}; run python bench/results_table.py '
                      '--write {}'.format(path, args.json, path), file=sys.stderr)
                return 1
            return 0
        with open(path, 'w') as stream:
            stream.write(updated)
        return 0
    for name in BLOCKS:
        print('<!-- results_table.py: {} -->\n'.format(name))
        print(generated[name])
        print('\n<!-- results_table.py: end -->')
        print()
    return 0


if __name__ == '__main__':
    sys.exit(main())
