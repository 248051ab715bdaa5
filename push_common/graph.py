"""Who is on the graph: the readiness checks that let nodes start in any order.

An *executor* is any node that subscribes ``/push_command`` and publishes ``/push_result``
(executor_node, or a test's stand-in); a recorder or a collector that only listens to
``/push_command`` is not one. A command sent before the sender's publisher has matched the
executor's subscription is lost, and so is a result sent before the sender's result subscription
has matched the executor's publisher, so both matches are checked, not only the graph.
"""
from __future__ import annotations

COMMAND_TOPIC = "/push_command"
RESULT_TOPIC = "/push_result"


def _nodes(infos) -> set:
    return {(i.node_namespace, i.node_name) for i in infos}


def executor_missing(node, command_pub, result_sub=None) -> str:
    """'' when an executor is on the graph and ``command_pub`` (our /push_command publisher) has
    matched every subscriber of /push_command and ``result_sub`` (our /push_result
    subscription, if any) every publisher of /push_result; else what is missing, worded to
    follow "waiting for " in a status line or log."""
    subscribers = node.get_subscriptions_info_by_topic(COMMAND_TOPIC)
    publishers = node.get_publishers_info_by_topic(RESULT_TOPIC)
    if not _nodes(subscribers) & _nodes(publishers):
        return (f"an executor on the graph (a node that subscribes {COMMAND_TOPIC} and "
                f"publishes {RESULT_TOPIC}, e.g. executor_node)")
    if command_pub.get_subscription_count() < len(subscribers):
        return f"our {COMMAND_TOPIC} publisher matching the executor's subscription"
    if result_sub is not None and result_sub.get_publisher_count() < len(publishers):
        return f"our {RESULT_TOPIC} subscription matching the executor's publisher"
    return ""
