"""
The shipped layouts (live, review, PlotJuggler): generated, accepted, naming what the stack has.

``config/foxglove/exo_pneumatic_live.json``, ``exo_pneumatic_review.json`` (Lichtblick and the
Foxglove app) and ``config/plotjuggler/exo_pneumatic.xml`` must be the output of
``exo_pneumatic/live/layouts.py``.  The two app layouts must pass Lichtblick's
acceptance rules (:func:`lichtblick_errors`, re-implemented from its ``validateLayoutData``,
``packages/suite-base/src/util/layout.ts``), every panel id of the mosaic and of each Tab
panel's tabs must resolve to a config, every panel type be one both apps ship; every topic
they name must be built by ``exo_pneumatic/wire/topics.py`` and be in the graph of a lockstep
stack (published by it, or a command it subscribes to), and every field must exist in that
topic's message type.
"""

import importlib
import json
import os
import re
import xml.etree.ElementTree as ET

from exo_pneumatic.control.drive_control import MODES
from exo_pneumatic.live import layouts
from exo_pneumatic.live.view import COMMAND_TOPICS
from exo_pneumatic.model.joints import JOINT_NAMES
from exo_pneumatic.ros.bringup import Stack
from exo_pneumatic.wire import topics
import pytest
from rclpy.node import Node

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
_ELEMENT = re.compile(r'^([a-z_0-9]+)(?:\[(\d+|:)\])?$')
APP_LAYOUTS = (layouts.LIVE_LAYOUT_PATH, layouts.REVIEW_LAYOUT_PATH)
PANEL_TYPES = {'Plot', 'StateTransitions', 'DiagnosticSummary', 'RawMessages', 'Publish', 'Tab'}
"""Panel types of the layouts; each is in Lichtblick's panel list (``panels/index.ts``) and
the Foxglove app's, under the same id."""


def contract_topics():
    """Return every topic name ``topics.py`` builds."""
    names = {v for k, v in vars(topics).items()
             if k.isupper() and isinstance(v, str) and v.startswith('/')}
    names |= {topics.stiffness_targets(mode) for mode in MODES}
    leaves = ('pressure_a', 'pressure_b', 'valves', 'effort', 'stiffness', 'pressure_targets',
              'set_position', 'tracking_error', 'drive_state')
    names |= {topics.joint_topic(j, leaf) for j in JOINT_NAMES for leaf in leaves}
    return names


@pytest.fixture(scope='module')
def graph():
    """Return ``{topic: (type name, publisher count)}`` of a lockstep twelve-joint stack."""
    import rclpy
    from rclpy.context import Context
    context = Context()
    rclpy.init(context=context)
    stack = Stack(context=context, realtime=False, manager_params={})
    try:
        node = Node('layout_probe', context=context)
        stack.add_node(node)
        stack.run_for(0.2)
        stack.spin_until(lambda: False, 1.0)
        return {name: (types[0], node.count_publishers(name))
                for name, types in node.get_topic_names_and_types()}
    finally:
        stack.shutdown()
        rclpy.try_shutdown(context=context)


def message_fields(type_name):
    """Return ``{field: type}`` of a ``pkg/msg/Type``."""
    package, _, name = type_name.split('/')
    cls = getattr(importlib.import_module(package + '.msg'), name)
    return cls.get_fields_and_field_types()


def check_field(type_name, path):
    """Assert that the dotted ``path`` (``a.b[0]``, ``c[:]``) exists in ``type_name``."""
    for part in path.split('.'):
        match = _ELEMENT.match(part)
        assert match, (type_name, path)
        field, index = match.groups()
        fields = message_fields(type_name)
        assert field in fields, '{} has no field {!r} ({})'.format(type_name, field, path)
        kind = fields[field]
        if index is not None:
            assert kind.startswith('sequence<') or kind.endswith(']'), (type_name, path)
            kind = kind[len('sequence<'):-1] if kind.startswith('sequence<') else kind
        type_name = kind.replace('/', '/msg/', 1) if '/' in kind else kind


def check_topic(graph, topic):
    """Assert the topic is the contract's and in the stack's graph; return its type."""
    assert topic in contract_topics(), '{} is not built by topics.py'.format(topic)
    assert topic in graph, '{} is not in the stack graph'.format(topic)
    type_name, publishers = graph[topic]
    assert publishers > 0 or topic in COMMAND_TOPICS, '{} has no publisher'.format(topic)
    return type_name


def split_path(path):
    """Split a Foxglove message path ``/topic.field...`` into (topic, field path)."""
    topic, _, field = path.partition('.')
    return topic, field


def read(path):
    """Return the text of a file of the repository."""
    with open(os.path.join(REPO, path), encoding='utf-8') as stream:
        return stream.read()


def is_plain_object(value):
    """Lichtblick's ``isPlainObject``: a JSON object (not null, not an array)."""
    return isinstance(value, dict)


def is_number(value):
    """Return JavaScript's ``typeof value === 'number'`` for parsed JSON (a bool is not one)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def lichtblick_errors(data):
    """
    Return the message Lichtblick's ``validateLayoutData`` throws for ``data``, or None.

    Its rules: an object; ``configById`` and ``globalVariables`` objects and ``playbackConfig``
    an object with a numeric ``speed`` (the missing ones named together); ``userNodes`` an
    object if present; ``layout`` a string or an object if defined; ``version`` a number if
    defined.
    """
    if not is_plain_object(data):
        return 'expected an object'
    errors = []
    missing = [f for f in ('configById', 'globalVariables') if not is_plain_object(data.get(f))]
    playback = data.get('playbackConfig')
    if not is_plain_object(playback) or not is_number(playback.get('speed')):
        missing.append('playbackConfig')
    if len(missing) == 1:
        errors.append('missing or invalid "{}"'.format(missing[0]))
    elif missing:
        errors.append('missing or invalid fields: {}'.format(
            ', '.join('"{}"'.format(f) for f in missing)))
    if 'userNodes' in data and not is_plain_object(data['userNodes']):
        errors.append('invalid "userNodes"')
    if data.get('layout') is not None and not isinstance(data['layout'], (str, dict)):
        errors.append('invalid "layout"')
    if data.get('version') is not None and not is_number(data['version']):
        errors.append('invalid "version"')
    return ', '.join(errors) or None


def mosaic_leaves(node, where):
    """Return the panel ids of a mosaic (a panel id, or ``{first, second, direction}``)."""
    if isinstance(node, str):
        return [node]
    assert isinstance(node, dict), '{}: a mosaic node is a panel id or an object'.format(where)
    assert node.get('direction') in ('row', 'column'), (where, node)
    assert 0.0 < node.get('splitPercentage', 50.0) < 100.0, (where, node)
    assert set(node) <= {'direction', 'first', 'second', 'splitPercentage'}, (where, set(node))
    return mosaic_leaves(node['first'], where) + mosaic_leaves(node['second'], where)


def resolved_panels(data):
    """
    Return ``[(panel id, config)]`` of every panel the layout shows, checking each id.

    Every id in the mosaic and in each Tab panel's tabs must be in ``configById`` and of a
    known type (its id's part before ``!``), and every config must be shown somewhere.
    """
    shown = []
    todo = [(data['layout'], 'layout')]
    while todo:
        node, where = todo.pop()
        for panel_id in mosaic_leaves(node, where):
            assert panel_id in data['configById'], '{}: panel id {} has no config'.format(
                where, panel_id)
            panel_type = panel_id.split('!')[0]
            assert panel_type in PANEL_TYPES, '{}: unknown panel type {}'.format(where, panel_id)
            assert panel_id not in [p for p, _ in shown], 'panel {} shown twice'.format(panel_id)
            config = data['configById'][panel_id]
            shown.append((panel_id, config))
            if panel_type == 'Tab':
                assert isinstance(config['activeTabIdx'], int), panel_id
                assert 0 <= config['activeTabIdx'] < len(config['tabs']), panel_id
                for tab in config['tabs']:
                    assert isinstance(tab['title'], str) and tab['title'], panel_id
                    todo.append((tab['layout'], '{} tab {!r}'.format(panel_id, tab['title'])))
    assert sorted(data['configById']) == sorted(p for p, _ in shown), 'configs not shown'
    return shown


@pytest.fixture(scope='module', params=APP_LAYOUTS, ids=['live', 'review'])
def app_layout(request):
    """Return ``(path, parsed layout)`` of one shipped app layout."""
    return request.param, json.loads(read(request.param))


def test_shipped_layouts_are_the_generators_output():
    for path, text in layouts.shipped_files().items():
        assert read(path) == text, path
    assert sorted(f for f in os.listdir(os.path.join(REPO, 'config', 'foxglove'))) == sorted(
        os.path.basename(p) for p in APP_LAYOUTS)


def test_lichtblicks_rules_as_reimplemented_reject_what_lichtblick_rejects():
    # The foxglove-sdk `layouts` shape that Lichtblick refused, with its own message.
    sdk_shape = {'content': {'selectedTabIndex': 0, 'tabs': []}}
    assert lichtblick_errors(sdk_shape) == (
        'missing or invalid fields: "configById", "globalVariables", "playbackConfig"')
    good = {'configById': {}, 'globalVariables': {}, 'playbackConfig': {'speed': 1}}
    assert lichtblick_errors(good) is None
    assert lichtblick_errors([]) == 'expected an object'
    assert lichtblick_errors(dict(good, playbackConfig={'speed': '1'})) == \
        'missing or invalid "playbackConfig"'
    assert lichtblick_errors(dict(good, playbackConfig={'speed': True})) == \
        'missing or invalid "playbackConfig"'
    assert lichtblick_errors(dict(good, userNodes=[])) == 'invalid "userNodes"'
    assert lichtblick_errors(dict(good, layout=['Plot!a'])) == 'invalid "layout"'
    assert lichtblick_errors(dict(good, version='1')) == 'invalid "version"'


def test_app_layouts_pass_lichtblicks_acceptance_rules(app_layout):
    path, data = app_layout
    assert lichtblick_errors(data) is None, path
    assert isinstance(data['layout'], str)


def test_every_panel_id_resolves_in_the_mosaic_and_the_tabs(app_layout):
    path, data = app_layout
    panels = resolved_panels(data)
    kinds = {p.split('!')[0] for p, _ in panels}
    live = path == layouts.LIVE_LAYOUT_PATH
    assert kinds == PANEL_TYPES - (set() if live else {'Publish'}), (path, kinds)
    tab = data['configById'][data['layout']]
    assert [t['title'] for t in tab['tabs']] == ['left arm', 'right arm',
                                                 'mode, drives, diagnostics']
    # Broken on purpose, the same checks fail: an id without config, an unknown type.
    broken = json.loads(json.dumps(data))
    broken['configById'][data['layout']]['tabs'][0]['layout']['first'] = 'Plot!nowhere'
    with pytest.raises(AssertionError, match='Plot!nowhere has no config'):
        resolved_panels(broken)
    broken = json.loads(json.dumps(data))
    broken['configById']['Gauge!x'] = {}
    broken['configById'][data['layout']]['tabs'][0]['layout']['first'] = 'Gauge!x'
    with pytest.raises(AssertionError, match='unknown panel type Gauge!x'):
        resolved_panels(broken)


def test_live_plots_follow_a_window_and_review_plots_span_the_recording(app_layout):
    path, data = app_layout
    live = path == layouts.LIVE_LAYOUT_PATH
    plots = [c for p, c in resolved_panels(data) if p.startswith('Plot!')]
    assert len(plots) == 6
    for config in plots:
        assert config['xAxisVal'] == 'timestamp'
        if live:
            assert config['followingViewWidth'] == layouts.FOLLOWING_VIEW_S
        else:
            # A following window on a recording shows an empty -20..0 axis.
            assert 'followingViewWidth' not in config
            assert not {'minXValue', 'maxXValue'} & set(config)
    states = [c for p, c in resolved_panels(data) if p.startswith('StateTransitions!')]
    assert len(states) == 1 and ('xAxisRange' in states[0]) == live


def test_app_layouts_name_only_topics_and_fields_of_the_stack(graph, app_layout):
    path, data = app_layout
    checked = 0
    publish = []
    for panel_id, config in resolved_panels(data):
        kind = panel_id.split('!')[0]
        if kind != 'Tab':
            for key in layouts.TITLE_KEYS:
                assert config[key], panel_id
        if kind in ('Plot', 'StateTransitions'):
            for series in config['paths']:
                assert series['timestampMethod'] in ('receiveTime', 'headerStamp')
                topic, field = split_path(series['value'])
                check_field(check_topic(graph, topic), field)
                checked += 1
        elif kind == 'Publish':
            assert config['topicName'] == topics.MODE_REQUEST
            assert check_topic(graph, config['topicName']) == config['datatype']
            value = json.loads(config['value'])
            assert value['data'] in MODES
            for field in value:
                check_field(config['datatype'], field)
            publish.append(value['data'])
        elif kind == 'DiagnosticSummary':
            assert check_topic(graph, config['topicToRender']) == \
                'diagnostic_msgs/msg/DiagnosticArray'
        elif kind == 'RawMessages':
            check_topic(graph, config['topicPath'])
    assert checked > 50
    if path == layouts.LIVE_LAYOUT_PATH:
        assert sorted(publish) == sorted(MODES)
    else:
        assert publish == []


def test_plotjuggler_layout_names_only_topics_and_fields_of_the_stack(graph):
    root = ET.fromstring(read(layouts.PLOTJUGGLER_PATH))
    curves = [c.get('name') for c in root.iter('curve')]
    assert len(curves) > 50
    for curve in curves:
        # The longest topic of the graph the name starts with; the rest is the field.
        topic = max((t for t in graph if curve.startswith(t + '/')), key=len, default=None)
        assert topic is not None, curve
        type_name = check_topic(graph, topic)
        rest = curve[len(topic) + 1:]
        if type_name == 'sensor_msgs/msg/JointState' and '/' in rest:
            joint, rest = rest.split('/')
            assert joint in JOINT_NAMES, curve
            assert rest in ('position', 'velocity', 'effort'), curve
            rest += '[:]'
        check_field(type_name, rest.replace('/', '.'))
