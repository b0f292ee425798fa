"""
Checks of live endpoints against the contract (:mod:`exo_pneumatic.wire.contract`).

The graph (``get_publishers_info_by_topic``, ``get_subscriptions_info_by_topic``) gives each
endpoint's type, reliability and durability; it does not carry the history depth (DDS
discovery does not send it), so the depth is read from the nodes' own publishers and
subscriptions.
"""

import time

from exo_pneumatic.runtime.qos import DURABILITY
from exo_pneumatic.runtime.qos import RELIABILITY
from exo_pneumatic.wire import contract

ROS_OWN = ('/rosout', '/parameter_events')
"""Topics every node has; not the package's."""


def graph_topics(observer):
    """Return ``{name: types}`` of the graph the observer sees, without the ROS-own topics."""
    return {name: tuple(types) for name, types in observer.get_topic_names_and_types()
            if name not in ROS_OWN}


def wait_for_topics(observer, names, timeout_s=10.0, spin=None):
    """
    Wait until every topic of ``names`` is on the observer's graph (bounded).

    :param spin: called while waiting (a stack's executor round), or None.
    :returns: the topics still missing.
    """
    deadline = time.monotonic() + timeout_s
    while True:
        missing = set(names) - set(graph_topics(observer))
        if not missing or time.monotonic() > deadline:
            return missing
        if spin is not None:
            spin()
        else:
            time.sleep(0.05)


def qos_problems(observer, name, entry, ignore_nodes=()):
    """
    Return what differs between the graph's endpoints of topic ``name`` and ``entry``.

    :param ignore_nodes: node names whose endpoints are not checked (the observer, probes).
    :returns: a list of texts, empty when every endpoint matches.
    """
    problems = []
    sides = (('publisher', observer.get_publishers_info_by_topic(name), entry.publisher_qos),
             ('subscription', observer.get_subscriptions_info_by_topic(name),
              entry.subscriber_qos))
    for side, infos, wanted in sides:
        for info in infos:
            if info.node_name in ignore_nodes:
                continue
            who = '{} {} of {}'.format(info.node_name, side, name)
            if info.topic_type != entry.msg_type:
                problems.append('{}: type {} (contract {})'.format(
                    who, info.topic_type, entry.msg_type))
            qos = info.qos_profile
            if qos.reliability != RELIABILITY[wanted.reliability]:
                problems.append('{}: reliability {} (contract {})'.format(
                    who, qos.reliability.name, wanted.reliability.value))
            if qos.durability != DURABILITY[wanted.durability]:
                problems.append('{}: durability {} (contract {})'.format(
                    who, qos.durability.name, wanted.durability.value))
    return problems


def depth_problems(nodes):
    """Return what differs between the depths of the nodes' endpoints and the contract's."""
    problems = []
    for node in nodes:
        for side, endpoints, attribute in (('publisher', node.publishers, 'publisher_qos'),
                                           ('subscription', node.subscriptions,
                                            'subscriber_qos')):
            for endpoint in endpoints:
                name = endpoint.topic_name
                entry = contract.find(name)
                if name in ROS_OWN or entry is None:
                    continue
                wanted = getattr(entry, attribute).depth
                if endpoint.qos_profile.depth != wanted:
                    problems.append('{} {} of {}: depth {} (contract {})'.format(
                        node.get_name(), side, name, endpoint.qos_profile.depth, wanted))
    return problems
