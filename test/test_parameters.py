"""One declaration per parameter: every shipped YAML file holds exactly its schema's names with
valid values, and the nodes' rclpy descriptors carry the schema (description, range, choices),
as ``ros2 param describe`` would show them through the describe_parameters service."""
import pytest
import yaml

from ballcup_ros.common import resources
from ballcup_ros.common.params import flatten, validate
from ballcup_ros.learning.policy_search import available_optimizers, episodic_optimizers
from ballcup_ros.learning.swingup import SARSA_SCHEMA
from ballcup_ros.robot.description import ROBOT_SCHEMA
from ballcup_ros.robot.dynamics import TORQUE_SCHEMA
from ballcup_ros.ros.nodes import dmp_node, learner, relay, replay
from ballcup_ros.sim.config import SIM_SCHEMA
from ballcup_ros.task.catch.settings import CATCH_SCHEMA

SCHEMAS = {"sim": SIM_SCHEMA, "torque": TORQUE_SCHEMA, "dmp": dmp_node.SCHEMA, "robot": ROBOT_SCHEMA,
           "learner": learner.SCHEMA, "relay": relay.SCHEMA, "replay": replay.SCHEMA,
           "sarsa_learner": SARSA_SCHEMA, "catch": CATCH_SCHEMA}
FILES = {"sarsa_learner": "sarsa.yaml"}
#: parameters the user must give (their shipped default "" is refused on purpose)
REQUIRED = {"replay": {"bag": "runs/x/episodes.mcap"}}


@pytest.mark.parametrize("node", sorted(SCHEMAS))
def test_the_shipped_yaml_holds_exactly_the_schema(node):
    path = resources.config_path(FILES.get(node, f"{node}.yaml"))
    flat = flatten(yaml.safe_load(path.read_text())[node]["ros__parameters"])
    names = [p.name for p in SCHEMAS[node]]
    assert len(names) == len(set(names)), "a parameter declared twice"
    assert set(flat) == set(names)
    validate(SCHEMAS[node], {**flat, **REQUIRED.get(node, {})})    # every shipped value is allowed


def test_the_learners_algorithm_choices_are_the_registry():
    (algorithm,) = [p for p in learner.SCHEMA if p.name == "algorithm"]
    assert set(algorithm.choices) == set(episodic_optimizers()) == set(available_optimizers()) - {"sarsa"}


@pytest.mark.ros
def test_descriptors_are_read_through_describe_parameters():
    import rclpy
    from rcl_interfaces.srv import DescribeParameters
    from rclpy.executors import SingleThreadedExecutor

    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = dmp_node.make_node(context=context)
        client_node = rclpy.create_node("describe_client", context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        executor.add_node(client_node)
        client = client_node.create_client(DescribeParameters, "/dmp/describe_parameters")
        assert client.wait_for_service(timeout_sec=10.0)
        future = client.call_async(DescribeParameters.Request(
            names=["goto_velocity_fraction", "state_timeout", "dmp_file"]))
        executor.spin_until_future_complete(future, timeout_sec=10.0)
        fraction, timeout, dmp_file = future.result().descriptors
        schema = {p.name: p for p in dmp_node.SCHEMA}
        assert fraction.description == schema["goto_velocity_fraction"].description
        (rng,) = fraction.floating_point_range
        assert (rng.from_value, rng.to_value) == schema["goto_velocity_fraction"].bounds == (0.01, 1.0)
        assert fraction.additional_constraints == "in [0.01, 1.0]"
        assert timeout.additional_constraints == "> 0" and not timeout.floating_point_range
        assert dmp_file.description == schema["dmp_file"].description
    finally:
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        client_node.destroy_node()
        rclpy.shutdown(context=context)
