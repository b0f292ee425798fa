"""
One authority per topic: who else publishes what this stack owns, read from the ROS graph.

A drive acts only on one source of ``/joint_states``, of its pressures and of ``/exo/mode``,
and it must be the only publisher of its valve commands.  These helpers read the graph
(``get_publishers_info_by_topic``) and say, in words naming the nodes, when that is not so.

A node killed with SIGKILL leaves its endpoints in the graph until its DDS participant's lease
runs out (Fast DDS: 20 s); a restarted node of the same name then shows twice.  Where a hold
would itself be unsafe in that window (the measurements: the plant restarted, its arm must be
carried again), several endpoints of *one* node name are not a conflict; a live second source
of the same name is caught from the data instead (the drive's stamp check).  For the valve
commands and the mode, any second publisher is a conflict: holding is safe there.
"""

from collections.abc import Callable
from collections.abc import Iterable
import time
from typing import TypeVar

from rclpy.node import Node

Result = TypeVar('Result')

UNKNOWN_NODE = '_NODE_NAME_UNKNOWN_'
"""The name the graph gives an endpoint whose node it has not learnt yet."""

STACK_NODE_NAMES = ('sim_plant', 'mode_manager', 'drive_fanout', 'trajectory_follower')
"""Node names of a running stack besides its drives (``<joint>_drive``)."""


def full_name(namespace: str, name: str) -> str:
    """Return ``/namespace/name`` (``/name`` in the root namespace)."""
    return '{}/{}'.format(namespace.rstrip('/'), name)


def publisher_names(node: Node, topic: str) -> list[str]:
    """Return the full node names of the publishers of ``topic``, one per endpoint, sorted."""
    return sorted(full_name(info.node_namespace, info.node_name)
                  for info in node.get_publishers_info_by_topic(topic))


def named_publishers(node: Node, topic: str) -> list[str]:
    """Return :func:`publisher_names` once every endpoint's node is known, else []."""
    names = publisher_names(node, topic)
    return [] if any(UNKNOWN_NODE in name for name in names) else names


def conflict(node: Node, topic: str, own: bool = False,
             same_name_is_ghost: bool = False) -> str | None:
    """
    Return why ``topic`` has more than one publisher, or None.

    :param node: the node asking (its graph view).
    :param topic: the topic.
    :param own: True when ``node`` itself publishes ``topic`` (one endpoint of its own name
        is then expected and not counted).
    :param same_name_is_ghost: count endpoints of one node name once (see the module text).
    """
    names = publisher_names(node, topic)
    if own:
        mine = full_name(node.get_namespace(), node.get_name())
        if mine in names:
            names.remove(mine)
        others = names
        if not others:
            return None
        return 'conflict: another publisher of {}: {}'.format(topic, ', '.join(others))
    distinct = sorted(set(names)) if same_name_is_ghost else names
    if len(distinct) <= 1:
        return None
    return 'conflict: {} publishers of {}: {}'.format(len(distinct), topic, ', '.join(distinct))


def nodes_named(node: Node, names: Iterable[str]) -> list[str]:
    """
    Return the full names of the nodes ``node`` can see whose name is in ``names``, sorted.

    ``node`` itself is left out.  Node names are known as soon as a participant is, before
    the endpoints of a whole stack have been announced.
    """
    wanted = set(names)
    mine = full_name(node.get_namespace(), node.get_name())
    found = {full_name(namespace, name)
             for name, namespace in node.get_node_names_and_namespaces() if name in wanted}
    found.discard(mine)
    return sorted(found)


def running_stack(node: Node, joints: Iterable[str], with_plant: bool = True) -> list[str]:
    """
    Return the full names of the nodes of a running stack that ``node`` can see.

    :param joints: the joint names whose drives (``<joint>_drive``) count.
    :param with_plant: count a ``sim_plant`` too (False for drives that expect one).
    """
    wanted = set(STACK_NODE_NAMES) | {'{}_drive'.format(joint) for joint in joints}
    if not with_plant:
        wanted.discard('sim_plant')
    return nodes_named(node, wanted)


def wait_for_discovery(predicate: Callable[[], Result], wait_s: float,
                       poll_s: float = 0.05) -> Result:
    """
    Wait up to ``wait_s`` for ``predicate()`` to return something true; return its last value.

    Discovery runs in the middleware's threads: nothing needs spinning meanwhile.
    """
    deadline = time.monotonic() + wait_s
    while True:
        value = predicate()
        if value or time.monotonic() >= deadline:
            return value
        time.sleep(poll_s)
