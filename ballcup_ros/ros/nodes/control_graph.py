"""``control_graph`` - the robot side of the graph composed in one process: sim, dmp, torque.

The same nodes as ``ros2 run ballcup_ros sim`` / ``dmp`` / ``torque``, each with its own
parameters (``--ros-args -p sim:mode:=realtime`` etc. or one ``--params-file`` with
sections ``sim:``, ``dmp:``, ``torque:``), sharing one EventsExecutor. Topics, services and
parameters: see the three nodes.

usage: ros2 run ballcup_ros control_graph [--ros-args ...]
"""
from __future__ import annotations

from ballcup_ros.ros.nodes import dmp_node, sim_node, torque_node
from ballcup_ros.ros.nodes._ros import run


def factories():
    """Node factories of the composed graph, in start order."""
    return [sim_node.make_node, torque_node.make_node, dmp_node.make_node]


def main(argv=None) -> int:
    return run("control_graph", __doc__, factories(), argv)
