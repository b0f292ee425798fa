"""
The documentation: README.md as the front door, docs/*.md for the depth, and what they name.

Checked without ROS: every ``docs/<page>.md`` path named in the code, the tests, the
benchmarks, the README or the docs exists; every relative Markdown link resolves, and so does
its anchor; the README is short and starts with the two set-up commands; its executables and
topics are the code's; the generated tables of docs/benchmarks.md are what
bench/results_table.py makes of bench/results/reference.json; and no tracker references
(an issue or ticket number, a hash followed by digits) appear in code, tests or docs.
"""

import glob
import importlib
import os
import re
import sys

from exo_pneumatic.executables import EXECUTABLES
from exo_pneumatic.wire import topics
import pytest

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
README = os.path.join(REPO, 'README.md')
DOCS = os.path.join(REPO, 'docs')
README_MAX_LINES = 260
FIRST_COMMANDS = ('./exo.sh session', './exo.sh test')
CODE_DIRS = ('exo_pneumatic', 'bench', 'test')
TEXT_SUFFIXES = ('.py', '.md', '.yaml', '.yml', '.cfg', '.xml', '.sh', '.txt', '.json')
OTHER_FILES = ('setup.py', 'setup.cfg', 'package.xml', 'exo.sh', os.path.join('.ci', 'run'))

DOC_PATH_RE = re.compile(r'docs/[A-Za-z0-9_.-]+\.md')
LINK_RE = re.compile(r'\[[^\]]*\]\(([^()\s]+)(?:\s+"[^"]*")?\)')
ANCHOR_REF_RE = re.compile(r'((?:README|docs/[A-Za-z0-9_.-]+)\.md)#([A-Za-z0-9_-]+)')
FENCE_RE = re.compile(r'^(```|~~~).*?^\1[ \t]*$', re.MULTILINE | re.DOTALL)
INLINE_CODE_RE = re.compile(r'`[^`\n]*`')
TRACKER_RES = (
    re.compile(r'\b(?:issues?|tickets?|bugs?|pull requests?|PRs?|MRs?)\s*(?:no\.?\s*)?#?\d+\b',
               re.IGNORECASE),
    re.compile(r'(?<![\w&#/])#\d+\b'),
    re.compile(r'\bgh-\d+\b', re.IGNORECASE),
    re.compile(r'\b[\w.-]+/[\w.-]+#\d+\b'),
)


def read(path):
    with open(path, encoding='utf-8') as stream:
        return stream.read()


def markdown_files():
    """Return the Markdown files of the documentation: README, docs/, bench/README.md."""
    files = [README] + sorted(glob.glob(os.path.join(DOCS, '*.md')))
    bench_readme = os.path.join(REPO, 'bench', 'README.md')
    if os.path.isfile(bench_readme):
        files.append(bench_readme)
    return files


def code_files():
    """Return the text files of the code, the tests and the benchmarks, and the top level."""
    files = []
    for top in CODE_DIRS:
        for root, dirs, names in os.walk(os.path.join(REPO, top)):
            dirs[:] = [d for d in dirs if d != '__pycache__' and not d.startswith('.')]
            files += [os.path.join(root, name) for name in sorted(names)
                      if name.endswith(TEXT_SUFFIXES)]
    files += [os.path.join(REPO, name) for name in OTHER_FILES
              if os.path.isfile(os.path.join(REPO, name))]
    return files


def rel(path):
    return os.path.relpath(path, REPO)


def without_code(markdown):
    """Return ``markdown`` with fenced code blocks and inline code removed."""
    return INLINE_CODE_RE.sub('', FENCE_RE.sub('', markdown))


def slug(heading):
    """Return GitHub's anchor of a heading text."""
    text = heading.strip().lower().replace('`', '')
    text = re.sub(r'[^\w\- ]', '', text)
    return text.replace(' ', '-')


def anchors(path):
    """Return the anchors of a Markdown file's headings (outside code blocks), as GitHub."""
    seen = {}
    out = set()
    for line in FENCE_RE.sub('', read(path)).splitlines():
        match = re.match(r'#{1,6}\s+(.*?)\s*#*\s*$', line)
        if not match:
            continue
        base = slug(match.group(1))
        count = seen.get(base, 0)
        seen[base] = count + 1
        out.add(base if count == 0 else '{}-{}'.format(base, count))
    return out


def test_docs_pages_exist():
    for page in ('model', 'plant', 'drive', 'session', 'recording', 'reliability',
                 'benchmarks', 'development'):
        assert os.path.isfile(os.path.join(DOCS, page + '.md')), page


def test_every_page_starts_with_a_title_and_a_summary_paragraph():
    for path in glob.glob(os.path.join(DOCS, '*.md')):
        lines = read(path).splitlines()
        assert lines[0].startswith('# '), rel(path)
        assert lines[1] == '', rel(path)
        summary = []
        for line in lines[2:]:
            if not line.strip():
                break
            summary.append(line)
        assert len(' '.join(summary)) >= 200, '{}: no summary paragraph'.format(rel(path))
        assert not summary[0].startswith(('#', '|', '```', '* ', '- ')), rel(path)


@pytest.mark.parametrize('path', code_files() + markdown_files(), ids=rel)
def test_every_docs_path_named_exists(path):
    missing = sorted({name for name in DOC_PATH_RE.findall(read(path))
                      if not os.path.isfile(os.path.join(REPO, name))})
    assert not missing, '{} names {}'.format(rel(path), ', '.join(missing))


@pytest.mark.parametrize('path', markdown_files(), ids=rel)
def test_relative_links_and_their_anchors_resolve(path):
    problems = []
    for target in LINK_RE.findall(without_code(read(path))):
        if re.match(r'[a-z][a-z0-9+.-]*:', target):  # http:, https:, mailto:
            continue
        name, _, fragment = target.partition('#')
        resolved = os.path.normpath(os.path.join(os.path.dirname(path), name)) if name else path
        if not os.path.exists(resolved):
            problems.append('{}: no such file'.format(target))
        elif fragment and resolved.endswith('.md') and fragment not in anchors(resolved):
            problems.append('{}: no heading with that anchor in {}'.format(
                target, rel(resolved)))
    assert not problems, '{}: {}'.format(rel(path), '; '.join(problems))


@pytest.mark.parametrize('path', code_files(), ids=rel)
def test_anchors_named_in_code_resolve(path):
    problems = ['{}#{}'.format(name, fragment)
                for name, fragment in ANCHOR_REF_RE.findall(read(path))
                if not os.path.isfile(os.path.join(REPO, name))
                or fragment not in anchors(os.path.join(REPO, name))]
    assert not problems, '{} names {}'.format(rel(path), ', '.join(problems))


def test_readme_is_a_front_door():
    lines = read(README).splitlines()
    assert len(lines) <= README_MAX_LINES, 'README.md: {} lines'.format(len(lines))


def test_readme_first_code_block_starts_with_the_two_set_up_commands():
    match = re.search(r'^```[^\n]*\n(.*?)^```', read(README), re.MULTILINE | re.DOTALL)
    assert match, 'README.md has no code block'
    commands = [line.split('#')[0].strip() for line in match.group(1).splitlines()]
    commands = [command for command in commands if command]
    assert tuple(commands[:2]) == FIRST_COMMANDS, commands[:2]


def readme_section(title):
    """Return the text of the README's ``## title`` section."""
    match = re.search(r'^## {}\n(.*?)(?=^## |\Z)'.format(re.escape(title)), read(README),
                      re.MULTILINE | re.DOTALL)
    assert match, 'README.md has no section {!r}'.format(title)
    return match.group(1)


def test_readme_lists_exactly_the_executables():
    rows = re.findall(r'^\| `([a-z_]+)` \|', readme_section('Executables'), re.MULTILINE)
    assert sorted(rows) == sorted(EXECUTABLES)


def test_readme_topics_are_the_codes():
    fixed = {value for name, value in vars(topics).items()
             if name.isupper() and isinstance(value, str)}
    source = ''.join(read(path) for path in code_files() if path.endswith('.py')
                     and rel(path).startswith('exo_pneumatic'))
    text = readme_section('Topics')
    names = re.findall(r'`(/[^`\s]+)`', text)
    leaves = re.findall(r'`(?:/exo/<joint>/)?([a-z_]+)`', text)
    assert '/joint_states' in names
    for name in names:
        if name.startswith('/exo/<joint>/'):
            leaf = name.split('/')[-1]
            assert "'{}'".format(leaf) in source, name
        elif name.startswith('/exo/stiffness_targets/'):
            assert topics.stiffness_targets('x') == '/exo/stiffness_targets/x'
        elif name.startswith('/exo/set_mode/'):
            assert topics.set_mode_service(name.split('/')[-1]) == name
        elif name.startswith('/right_j5_drive'):
            continue  # a node's name (the lifecycle example), not a topic
        else:
            assert name in fixed, name
    for leaf in ('pressure_b', 'stiffness', 'pressure_targets', 'set_position',
                 'tracking_error'):
        assert leaf in leaves, leaf
        assert "'{}'".format(leaf) in source, leaf


def test_benchmark_tables_are_generated_from_the_reference_json():
    sys.path.insert(0, os.path.join(REPO, 'bench'))
    try:
        results_table = importlib.import_module('results_table')  # bench/ is not a package
    finally:
        sys.path.remove(os.path.join(REPO, 'bench'))
    doc = read(os.path.join(DOCS, 'benchmarks.md'))
    assert sorted(results_table.found_blocks(doc)) == sorted(results_table.BLOCKS)
    generated = results_table.blocks(results_table.load())
    for name, text in results_table.found_blocks(doc).items():
        assert text == generated[name], (
            'docs/benchmarks.md block {!r} differs from bench/results/reference.json: run '
            'python bench/results_table.py --write docs/benchmarks.md'.format(name))


def test_reference_results_name_machine_date_and_commit():
    import json
    with open(os.path.join(REPO, 'bench', 'results', 'reference.json')) as stream:
        results = json.load(stream)
    assert results['machine']['nproc'] and results['machine']['cpu_model']
    assert re.fullmatch(r'[0-9a-f]{40}', results['machine']['code']['commit'])
    assert re.match(r'\d{4}-\d\d-\d\dT', results['started_utc'])
    assert {'a', 'b', 'c', 'd', 'e'} <= set(results['parts'])


@pytest.mark.parametrize('path', code_files() + markdown_files(), ids=rel)
def test_no_tracker_references(path):
    text = read(path)
    if path.endswith('.md'):
        text = re.sub(r'\]\([^)]*\)', ']()', text)  # link targets carry anchors, not trackers
    found = sorted({match.group(0) for pattern in TRACKER_RES
                    for match in pattern.finditer(text)})
    assert not found, '{}: {} (say what the change does, not which ticket asked)'.format(
        rel(path), ', '.join(found))
