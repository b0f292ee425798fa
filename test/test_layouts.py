"""
The shipped Foxglove and PlotJuggler layouts: generated, and naming only what the stack has.

``config/foxglove/exo_pneumatic.json`` and ``config/plotjuggler/exo_pneumatic.xml`` must be the
output of ``exo_pneumatic/ros/foxglove_layout.py``; every topic they name must be built by
``exo_pneumatic/ros/topics.py`` and be in the graph of a lockstep stack (published by it, or a
command it subscribes to), and every field must exist in that topic's message type.
"""

import importlib
import json
import os
import re
import xml.etree.ElementTree as ET

from exo_pneumatic.control.drive_control import MODES
from exo_pneumatic.model.joints import JOINT_NAMES
from exo_pneumatic.ros import foxglove_layout
from exo_pneumatic.ros import topics
from exo_pneumatic.ros.bringup import Stack
from exo_pneumatic.ros.live_view import COMMAND_TOPICS
import pytest
from rclpy.node import Node

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
_ELEMENT = re.compile(r'^([a-z_0-9]+)(?:\[(\d+|:)\])?$')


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


def foxglove_panels(node):
    """Yield every panel dict of a layout tree."""
    if isinstance(node, dict):
        if node.get('type') == 'panel':
            yield node
        for value in node.values():
            yield from foxglove_panels(value)
    elif isinstance(node, list):
        for value in node:
            yield from foxglove_panels(value)


def read(path):
    """Return the text of a file of the repository."""
    with open(os.path.join(REPO, path), encoding='utf-8') as stream:
        return stream.read()


def test_shipped_layouts_are_the_generators_output():
    assert read(foxglove_layout.LAYOUT_PATH) == foxglove_layout.layout_json()
    assert read(foxglove_layout.PLOTJUGGLER_PATH) == foxglove_layout.plotjuggler_xml()


def test_foxglove_layout_names_only_topics_and_fields_of_the_stack(graph):
    panels = list(foxglove_panels(json.loads(read(foxglove_layout.LAYOUT_PATH))))
    kinds = {p['panelType'] for p in panels}
    assert {'Plot', 'StateTransitions', 'Publish', 'DiagnosticsSummary'} <= kinds, kinds
    checked = 0
    for panel in panels:
        config = panel['config']
        if panel['panelType'] in ('Plot', 'StateTransitions'):
            for series in config['paths']:
                topic, field = split_path(series['value'])
                check_field(check_topic(graph, topic), field)
                checked += 1
        elif panel['panelType'] == 'Publish':
            assert config['topicName'] == topics.MODE_REQUEST
            assert check_topic(graph, config['topicName']) == config['datatype']
            assert json.loads(config['value'])['data'] in MODES
            for field in json.loads(config['value']):
                check_field(config['datatype'], field)
        elif panel['panelType'] == 'DiagnosticsSummary':
            check_topic(graph, config['topicToRender'])
        elif panel['panelType'] == 'RawMessages':
            check_topic(graph, config['topicPath'])
    assert checked > 50
    publish = [p['config']['value'] for p in panels if p['panelType'] == 'Publish']
    assert sorted(json.loads(v)['data'] for v in publish) == sorted(MODES)


def test_plotjuggler_layout_names_only_topics_and_fields_of_the_stack(graph):
    root = ET.fromstring(read(foxglove_layout.PLOTJUGGLER_PATH))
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
