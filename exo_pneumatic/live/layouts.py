"""
The package's layouts for Lichtblick and the Foxglove app, and for PlotJuggler, generated.

Two layouts in the classic *layout data* shape that both apps import (Lichtblick checks it
with its ``validateLayoutData``: objects ``configById`` and ``globalVariables``,
``playbackConfig.speed`` a number, ``userNodes`` an object, ``layout`` a panel id or a mosaic
of panel ids; the Foxglove app imports the same shape):

* ``config/foxglove/exo_pneumatic_live.json`` (:func:`live_layout`), for the live view
  (``bringup --foxglove``, ``session --live``): the plots follow the last
  :data:`FOLLOWING_VIEW_S` seconds, and a Publish button per mode;
* ``config/foxglove/exo_pneumatic_review.json`` (:func:`review_layout`), for a recorded bag:
  the plots and the state timeline span the whole recording, no buttons.

One tab per arm (joint angles against the set positions and the commands; line pressures
against their targets; stiffness and effort) and one with the mode and the drive states as
state timelines, the diagnostics summary and the latched mode.  ``/joint_states`` carries the
joints in the order of the full stack (:data:`~exo_pneumatic.model.joints.JOINT_NAMES`), so
its series are indexed by that order.  ``python -m exo_pneumatic.live.layouts [ROOT]``
writes both and the PlotJuggler layout ``config/plotjuggler/exo_pneumatic.xml``
(:func:`plotjuggler_xml`); ``test/test_layouts.py`` checks that the shipped files are this
output, applies Lichtblick's acceptance rules, resolves every panel id and checks every
topic and field against the stack.  Plain data (no foxglove-sdk).
"""

import json
import os
import sys
from typing import Any
from typing import Optional
from typing import Sequence

from exo_pneumatic.control.drive_control import MODES
from exo_pneumatic.model.joints import arm_joints
from exo_pneumatic.model.joints import JOINT_NAMES
from exo_pneumatic.wire import topics

ARMS = ('left', 'right')
LIVE_LAYOUT_PATH = os.path.join('config', 'foxglove', 'exo_pneumatic_live.json')
"""The live view's layout, relative to the repository (and to ``share/exo_pneumatic``)."""
REVIEW_LAYOUT_PATH = os.path.join('config', 'foxglove', 'exo_pneumatic_review.json')
"""The layout for a recorded bag."""
PLOTJUGGLER_PATH = os.path.join('config', 'plotjuggler', 'exo_pneumatic.xml')
"""The PlotJuggler layout with the same plots, from :func:`plotjuggler_xml`."""
FOLLOWING_VIEW_S = 20.0
"""The live layout's plots show the last this many seconds."""
TAB_PANEL_ID = 'Tab!exo_pneumatic'
TITLE_KEYS = ('lichtblickPanelTitle', 'foxglovePanelTitle')
"""The config keys of a panel's title in Lichtblick and in the Foxglove app."""
COLOURS = ('#1f77b4', '#d62728', '#2ca02c', '#ff7f0e', '#9467bd', '#8c564b', '#e377c2',
           '#7f7f7f', '#bcbd22', '#17becf', '#1ac938', '#f14cc1')

Mosaic = Any
"""A panel id, or ``{'direction', 'first', 'second', 'splitPercentage'}``."""


class _Builder:
    """Collects panel configs by id while the mosaic is built."""

    def __init__(self, live: bool) -> None:
        self.live = live
        self.config_by_id: dict[str, dict[str, Any]] = {}

    def panel(self, panel_type: str, key: str, title: str, config: dict[str, Any]) -> str:
        panel_id = '{}!{}'.format(panel_type, key)
        if panel_id in self.config_by_id:
            raise ValueError('panel id {} twice'.format(panel_id))
        config = dict(config)
        for title_key in TITLE_KEYS:
            config[title_key] = title
        self.config_by_id[panel_id] = config
        return panel_id

    def plot(self, key: str, title: str, series: Sequence[tuple[str, str]],
             y_label: str) -> str:
        config: dict[str, Any] = {
            'paths': [{'value': value, 'label': label, 'enabled': True,
                       'timestampMethod': 'receiveTime'} for value, label in series],
            'showLegend': True, 'legendDisplay': 'floating', 'showPlotValuesInLegend': False,
            'showXAxisLabels': True, 'showYAxisLabels': True, 'isSynced': True,
            'xAxisVal': 'timestamp', 'yAxisLabel': y_label, 'sidebarDimension': 240,
        }
        if self.live:
            config['followingViewWidth'] = FOLLOWING_VIEW_S
        return self.panel('Plot', key, title, config)


def _split(direction: str, items: Sequence[Mosaic],
           weights: Optional[Sequence[float]] = None) -> Mosaic:
    """Return a mosaic of ``items`` one after the other (``row`` or ``column``)."""
    weights = list(weights or [1.0] * len(items))
    if len(items) == 1:
        return items[0]
    first = weights[0] / sum(weights)
    return {'direction': direction, 'first': items[0],
            'second': _split(direction, items[1:], weights[1:]),
            'splitPercentage': round(100.0 * first, 3)}


def angles_panel(builder: _Builder, arm: str) -> str:
    """Return the plot of an arm's joint angles, set positions and commanded positions."""
    series = []
    for joint in arm_joints([arm]):
        series.append(('{}.position[{}]'.format(topics.JOINT_STATES, JOINT_NAMES.index(joint)),
                       joint))
        series.append((topics.joint_topic(joint, 'set_position') + '.data', joint + ' set'))
    series.append((topics.JOINT_COMMAND + '.position[:]', 'command'))
    return builder.plot(arm + '_angles', '{} arm: angle, set position, command'.format(arm),
                        series, 'rad')


def pressures_panel(builder: _Builder, arm: str) -> str:
    """Return the plot of an arm's line pressures and the targets the drives regulate to."""
    series = []
    for joint in arm_joints([arm]):
        for k, line in enumerate(('a', 'b')):
            series.append((topics.joint_topic(joint, 'pressure_' + line) + '.fluid_pressure',
                           '{} p_{}'.format(joint, line)))
            series.append(('{}.data[{}]'.format(topics.joint_topic(joint, 'pressure_targets'),
                                                k), '{} p_{} target'.format(joint, line)))
    return builder.plot(arm + '_pressures', '{} arm: line pressures and targets'.format(arm),
                        series, 'Pa')


def stiffness_effort_panel(builder: _Builder, arm: str) -> str:
    """Return the plot of an arm's joint stiffness K and pneumatic torque Q_p."""
    series = []
    for joint in arm_joints([arm]):
        series.append((topics.joint_topic(joint, 'stiffness') + '.data', joint + ' K N m/rad'))
        series.append((topics.joint_topic(joint, 'effort') + '.data', joint + ' Q_p N m'))
    return builder.plot(arm + '_stiffness_effort', '{} arm: stiffness and effort'.format(arm),
                        series, 'N m/rad, N m')


def states_panel(builder: _Builder) -> str:
    """Return the state timeline of the mode and of every drive state."""
    paths = [{'value': topics.MODE + '.data', 'label': 'mode', 'timestampMethod': 'receiveTime'}]
    paths += [{'value': topics.joint_topic(j, 'drive_state') + '.data', 'label': j,
               'timestampMethod': 'receiveTime'} for j in JOINT_NAMES]
    config: dict[str, Any] = {'paths': paths, 'isSynced': True, 'showPoints': True}
    if builder.live:
        config['xAxisRange'] = FOLLOWING_VIEW_S
    return builder.panel('StateTransitions', 'modes', 'mode and drive states', config)


def publish_panel(builder: _Builder, mode: str) -> str:
    """Return a Publish panel asking the mode manager for ``mode``."""
    return builder.panel('Publish', mode, 'request ' + mode, {
        'topicName': topics.MODE_REQUEST, 'datatype': 'std_msgs/msg/String',
        'buttonText': mode, 'buttonTooltip': 'publish {} on {}'.format(
            mode, topics.MODE_REQUEST),
        'advancedView': False, 'value': json.dumps({'data': mode})})


def modes_tab(builder: _Builder) -> Mosaic:
    """Return the mosaic of the mode tab: states, diagnostics, the mode, (live) the buttons."""
    diagnostics = builder.panel('DiagnosticSummary', 'drives', 'diagnostics', {
        'topicToRender': topics.DIAGNOSTICS, 'sortByLevel': True, 'minLevel': 0,
        'pinnedIds': [], 'hardwareIdFilter': ''})
    mode = builder.panel('RawMessages', 'mode', 'mode', {
        'topicPath': topics.MODE, 'diffEnabled': False, 'diffMethod': 'custom',
        'diffTopicPath': '', 'showFullMessageForDiff': False})
    rows = [states_panel(builder), _split('row', [diagnostics, mode])]
    weights = [3.0, 2.0]
    if builder.live:
        rows.append(_split('row', [publish_panel(builder, m) for m in MODES]))
        weights.append(1.0)
    return _split('column', rows, weights)


def layout_data(live: bool) -> dict[str, Any]:
    """
    Return a layout as layout data: ``configById``, ``layout``, ``globalVariables``, ...

    :param live: the live layout (following window, mode buttons), else the review layout.
    """
    builder = _Builder(live)
    tabs = []
    for arm in ARMS:
        tabs.append({'title': '{} arm'.format(arm), 'layout': _split('column', [
            angles_panel(builder, arm), pressures_panel(builder, arm),
            stiffness_effort_panel(builder, arm)])})
    tabs.append({'title': 'mode, drives, diagnostics', 'layout': modes_tab(builder)})
    builder.config_by_id[TAB_PANEL_ID] = {'activeTabIdx': 0, 'tabs': tabs}
    return {'configById': builder.config_by_id, 'globalVariables': {}, 'userNodes': {},
            'playbackConfig': {'speed': 1.0}, 'layout': TAB_PANEL_ID}


def live_layout() -> dict[str, Any]:
    """Return the live view's layout (plots follow the last :data:`FOLLOWING_VIEW_S` s)."""
    return layout_data(live=True)


def review_layout() -> dict[str, Any]:
    """Return the layout for a recorded bag (plots span the whole recording)."""
    return layout_data(live=False)


def layout_json(layout: dict[str, Any]) -> str:
    """Return a layout as the shipped file holds it: indented JSON, keys sorted, newline."""
    return json.dumps(layout, indent=2, sort_keys=True) + '\n'


def plotjuggler_curves(arm: str) -> list[tuple[str, list[str]]]:
    """
    Return the three plots of an arm for PlotJuggler: ``[(title, [curve name, ...]), ...]``.

    PlotJuggler names a ROS 2 field ``<topic>/<field>`` (``[i]`` for an array element) and a
    ``sensor_msgs/JointState`` field ``<topic>/<joint>/<field>``.
    """
    joints = arm_joints([arm])
    angles = []
    pressures = []
    stiffness = []
    for joint in joints:
        angles += ['{}/{}/position'.format(topics.JOINT_STATES, joint),
                   topics.joint_topic(joint, 'set_position') + '/data',
                   '{}/{}/position'.format(topics.JOINT_COMMAND, joint)]
        for k, line in enumerate(('a', 'b')):
            pressures += [topics.joint_topic(joint, 'pressure_' + line) + '/fluid_pressure',
                          '{}/data[{}]'.format(topics.joint_topic(joint, 'pressure_targets'), k)]
        stiffness += [topics.joint_topic(joint, 'stiffness') + '/data',
                      topics.joint_topic(joint, 'effort') + '/data']
    return [('angles', angles), ('pressures', pressures), ('stiffness_effort', stiffness)]


def plotjuggler_xml() -> str:
    """Return the PlotJuggler layout: a tab per arm with the plots of the layouts above."""
    from xml.sax.saxutils import quoteattr
    lines = ["<?xml version='1.0' encoding='UTF-8'?>", '<root>',
             ' <tabbed_widget name="Main Window" parent="main_window">']
    for arm in ARMS:
        plots = plotjuggler_curves(arm)
        lines += ['  <Tab containers="1" tab_name={}>'.format(quoteattr(arm + ' arm')),
                  '   <Container>',
                  '    <DockSplitter count="{}" orientation="-" sizes="{}">'.format(
                      len(plots), ';'.join(['{:.4f}'.format(1.0 / len(plots))] * len(plots)))]
        for title, curves in plots:
            lines += ['     <DockArea name={}>'.format(quoteattr(title)),
                      '      <plot flip_x="false" flip_y="false" mode="TimeSeries" '
                      'style="Lines">',
                      '       <range bottom="0" left="0" right="1" top="1"/>',
                      '       <limitY/>']
            lines += ['       <curve color="{}" name={}/>'.format(
                COLOURS[i % len(COLOURS)], quoteattr(curve)) for i, curve in enumerate(curves)]
            lines += ['      </plot>', '     </DockArea>']
        lines += ['    </DockSplitter>', '   </Container>', '  </Tab>']
    lines += ['  <currentTabIndex index="0"/>', ' </tabbed_widget>',
              ' <use_relative_time_offset enabled="1"/>',
              ' <Plugins>', '  <plugin ID="DataLoad MCAP"/>',
              '  <plugin ID="DataStreamROS2"/>', ' </Plugins>', '</root>']
    return '\n'.join(lines) + '\n'


def shipped_files() -> dict[str, str]:
    """Return ``{path relative to the repository: text}`` of every generated layout."""
    return {LIVE_LAYOUT_PATH: layout_json(live_layout()),
            REVIEW_LAYOUT_PATH: layout_json(review_layout()),
            PLOTJUGGLER_PATH: plotjuggler_xml()}


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Write the layouts under ``argv[0]`` (default: the repository, the current folder)."""
    argv = sys.argv[1:] if argv is None else argv
    root = argv[0] if argv else '.'
    for path, text in shipped_files().items():
        path = os.path.join(root, path)
        os.makedirs(os.path.dirname(path), exist_ok=True)
        with open(path, 'w', encoding='utf-8') as stream:
            stream.write(text)
        print(path)
    return 0


if __name__ == '__main__':
    sys.exit(main())
