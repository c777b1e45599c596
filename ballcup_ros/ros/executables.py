"""The package's executables: name -> ``module:function``.

The single list read by ``setup.py`` (console scripts installed to
``lib/ballcup_ros/<name>``, where ``ros2 run ballcup_ros <name>`` finds them) and by
``python -m ballcup_ros <name>``, so both run the very same function. Each function
takes ``argv`` (list of str, without the program name) and returns an exit status.
This file must stay importable without any dependency (setup.py reads it).
"""

EXECUTABLES = {
    "demo": "ballcup_ros.ros.nodes.demo:main",
    "sim": "ballcup_ros.ros.nodes.sim_node:main",
    "torque": "ballcup_ros.ros.nodes.torque_node:main",
    "dmp": "ballcup_ros.ros.nodes.dmp_node:main",
    "control_graph": "ballcup_ros.ros.nodes.control_graph:main",
    "learner": "ballcup_ros.ros.nodes.learner:main",
    "sarsa_learner": "ballcup_ros.ros.nodes.sarsa_learner:main",
    "teach_in": "ballcup_ros.ros.nodes.teach_in:main",
    "make_demo": "ballcup_ros.ros.nodes.make_demo:main",
    "fit": "ballcup_ros.ros.nodes.fit:main",
    "replay": "ballcup_ros.ros.nodes.replay:main",
    "relay": "ballcup_ros.ros.nodes.relay:main",
}

#: one line per executable, for ``python -m ballcup_ros --help``
SUMMARIES = {
    "demo": "one short simulated episode, printed (no ROS graph)",
    "sim": "the MuJoCo hardware stand-in: joint states, ball and cup poses; takes effort commands",
    "torque": "Pinocchio inverse dynamics: the reference's accelerations -> joint torques",
    "dmp": "the DMP trajectory node: streams the reference one control tick at a time",
    "control_graph": "sim, torque and dmp composed in one process",
    "learner": "PoWER (or a baseline) episodes over topics, recorded to MCAP - the main job",
    "sarsa_learner": "the value-function alternative: SARSA swing-up + analytic catch over topics",
    "teach_in": "kinesthetic teach-in: gravity compensation and a recorded demonstration bag",
    "make_demo": "the synthetic demonstration, recorded through the graph",
    "fit": "imitation: a DMP fitted to a demonstration bag",
    "replay": "recorded episodes of a bag: play back, list, re-simulate, render to video",
    "relay": "fault injection: forwards a topic, dropping or delaying messages",
}
