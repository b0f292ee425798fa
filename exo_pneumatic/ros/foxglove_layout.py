"""
The Foxglove layout of the package, ``config/foxglove/exo_pneumatic.json``, generated.

Built with the layout classes of ``foxglove-sdk`` (``foxglove.layouts``); the shipped file is
the output of :func:`layout_json` (``python -m exo_pneumatic.ros.foxglove_layout [ROOT]``
writes it, and the PlotJuggler layout ``config/plotjuggler/exo_pneumatic.xml`` of
:func:`plotjuggler_xml`; ``test/test_layouts.py`` checks that they match and that every
topic and field named is one the stack publishes).  One tab per arm (joint angles against the
set positions and the commands; line pressures against their targets; stiffness and effort),
one tab with the mode and the drive states as state timelines, the diagnostics and a Publish
panel per mode.
``/joint_states`` carries the joints in the order of the full stack
(:data:`~exo_pneumatic.model.joints.JOINT_NAMES`), so its series are indexed by that order.
"""

import os
import sys

from exo_pneumatic.control.drive_control import MODES
from exo_pneumatic.model.joints import arm_joints
from exo_pneumatic.model.joints import JOINT_NAMES
from exo_pneumatic.ros import topics
import foxglove.layouts as fl

ARMS = ('left', 'right')
LAYOUT_PATH = os.path.join('config', 'foxglove', 'exo_pneumatic.json')
"""Where the layout is shipped, relative to the repository (and to ``share/exo_pneumatic``)."""
PLOTJUGGLER_PATH = os.path.join('config', 'plotjuggler', 'exo_pneumatic.xml')
"""The PlotJuggler layout with the same plots, from :func:`plotjuggler_xml`."""
COLOURS = ('#1f77b4', '#d62728', '#2ca02c', '#ff7f0e', '#9467bd', '#8c564b', '#e377c2',
           '#7f7f7f', '#bcbd22', '#17becf', '#1ac938', '#f14cc1')


def _series(value, label):
    return fl.PlotSeries(value=value, label=label, timestamp_method='receiveTime')


def _plot(title, series, y_label):
    return fl.PlotPanel(title=title, config=fl.PlotConfig(
        paths=series, show_legend=True, y_axis_label=y_label, following_view_width=20.0))


def angles_panel(arm):
    """Return the plot of an arm's joint angles, set positions and commanded positions."""
    series = []
    for joint in arm_joints([arm]):
        series.append(_series('{}.position[{}]'.format(topics.JOINT_STATES,
                                                       JOINT_NAMES.index(joint)), joint))
        series.append(_series(topics.joint_topic(joint, 'set_position') + '.data',
                              joint + ' set'))
    series.append(_series(topics.JOINT_COMMAND + '.position[:]', 'command'))
    return _plot('{} arm: angle, set position, command'.format(arm), series, 'rad')


def pressures_panel(arm):
    """Return the plot of an arm's line pressures and the targets the drives regulate to."""
    series = []
    for joint in arm_joints([arm]):
        for k, line in enumerate(('a', 'b')):
            series.append(_series(topics.joint_topic(joint, 'pressure_' + line)
                                  + '.fluid_pressure', '{} p_{}'.format(joint, line)))
            series.append(_series('{}.data[{}]'.format(
                topics.joint_topic(joint, 'pressure_targets'), k),
                '{} p_{} target'.format(joint, line)))
    return _plot('{} arm: line pressures and targets'.format(arm), series, 'Pa')


def stiffness_effort_panel(arm):
    """Return the plot of an arm's joint stiffness K and pneumatic torque Q_p."""
    series = []
    for joint in arm_joints([arm]):
        series.append(_series(topics.joint_topic(joint, 'stiffness') + '.data',
                              joint + ' K N m/rad'))
        series.append(_series(topics.joint_topic(joint, 'effort') + '.data',
                              joint + ' Q_p N m'))
    return _plot('{} arm: stiffness and effort'.format(arm), series, 'N m/rad, N m')


def arm_tab(arm):
    """Return the tab of one arm: three plots, one above the other."""
    panels = (angles_panel(arm), pressures_panel(arm), stiffness_effort_panel(arm))
    return fl.TabItem(title='{} arm'.format(arm), content=fl.SplitContainer(
        direction='column', items=[fl.SplitItem(proportion=1, content=p) for p in panels]))


def states_panel():
    """Return the state timeline of the mode and of every drive state."""
    paths = [fl.StateTransitionsSeries(value=topics.MODE + '.data', label='mode',
                                       timestamp_method='receiveTime')]
    paths += [fl.StateTransitionsSeries(value=topics.joint_topic(j, 'drive_state') + '.data',
                                        label=j, timestamp_method='receiveTime')
              for j in JOINT_NAMES]
    return fl.StateTransitionsPanel(title='mode and drive states', config=fl.
                                    StateTransitionsConfig(paths=paths, show_points=True))


def publish_panel(mode):
    """Return a Publish panel asking the mode manager for ``mode``."""
    return fl.PublishPanel(title='request ' + mode, config=fl.PublishConfig(
        topic_name=topics.MODE_REQUEST, datatype='std_msgs/msg/String',
        button_text=mode, value='{{"data": "{}"}}'.format(mode)))


def modes_tab():
    """Return the tab of the mode, the drive states, the diagnostics and the mode buttons."""
    buttons = fl.SplitContainer(direction='row', items=[
        fl.SplitItem(proportion=1, content=publish_panel(mode)) for mode in MODES])
    diagnostics = fl.SplitContainer(direction='row', items=[
        fl.SplitItem(proportion=1, content=fl.DiagnosticsSummaryPanel(
            title='diagnostics', config=fl.DiagnosticsSummaryConfig(
                topic_to_render=topics.DIAGNOSTICS, sort_by_level=True))),
        fl.SplitItem(proportion=1, content=fl.RawMessagesPanel(
            title='mode', config=fl.RawMessagesConfig(topic_path=topics.MODE)))])
    return fl.TabItem(title='mode, drives, diagnostics', content=fl.SplitContainer(
        direction='column', items=[fl.SplitItem(proportion=3, content=states_panel()),
                                   fl.SplitItem(proportion=2, content=diagnostics),
                                   fl.SplitItem(proportion=1, content=buttons)]))


def layout():
    """Return the package's ``foxglove.layouts.Layout``."""
    return fl.Layout(content=fl.TabContainer(
        selected_tab_index=0, tabs=[arm_tab(arm) for arm in ARMS] + [modes_tab()]))


def layout_json():
    """Return the layout as the shipped file holds it: indented JSON, keys sorted, newline."""
    import json
    return json.dumps(json.loads(layout().to_json()), indent=2, sort_keys=True) + '\n'


def plotjuggler_curves(arm):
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


def plotjuggler_xml():
    """Return the PlotJuggler layout: a tab per arm with the plots of the Foxglove layout."""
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


def main(argv=None):
    """Write both layouts under ``argv[0]`` (default: the repository, the current folder)."""
    argv = sys.argv[1:] if argv is None else argv
    root = argv[0] if argv else '.'
    for path, text in ((LAYOUT_PATH, layout_json()), (PLOTJUGGLER_PATH, plotjuggler_xml())):
        path = os.path.join(root, path)
        os.makedirs(os.path.dirname(path), exist_ok=True)
        with open(path, 'w', encoding='utf-8') as stream:
            stream.write(text)
        print(path)
    return 0


if __name__ == '__main__':
    sys.exit(main())
