"""DDS stays on loopback: ballcup_ros.ros.dds's defaults, the shipped Fast DDS profile, and a real
rclpy graph on the session's domain (received through the middleware, not seen from another
domain, listening only on 127.0.0.1)."""
from __future__ import annotations

import os
import sys
import tempfile
import time
import uuid
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from ballcup_ros.common import resources
from ballcup_ros.ros import dds as ros_env_module
from ballcup_ros.ros.dds import NETWORK_SWITCH, apply_dds_defaults, pick_domain_id

REPO = Path(__file__).resolve().parents[1]
PROFILE = REPO / "config" / "fastdds_loopback.xml"
PROFILE_VARS = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")
ALL_VARS = ("ROS_AUTOMATIC_DISCOVERY_RANGE", *PROFILE_VARS, "RMW_IMPLEMENTATION", "ROS_DOMAIN_ID")


# --------------------------------------------------------------------------------------------
# apply_dds_defaults on plain dicts
# --------------------------------------------------------------------------------------------
def test_defaults_in_an_empty_environment():
    env: dict[str, str] = {}
    changed = apply_dds_defaults(env, announce=False)
    assert changed == env
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert env["RMW_IMPLEMENTATION"] == "rmw_fastrtps_cpp"
    # a node started by hand: ROS's default domain, so that nodes in other terminals meet it
    assert "ROS_DOMAIN_ID" not in env


def test_only_self_contained_runs_claim_a_private_domain():
    env: dict[str, str] = {}
    changed = apply_dds_defaults(env, private_domain=True, announce=False)
    assert changed == env and 1 <= int(env["ROS_DOMAIN_ID"]) <= 100
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    mine = {"ROS_DOMAIN_ID": "0"}                   # the user's choice wins, also when self-contained
    apply_dds_defaults(mine, private_domain=True, announce=False)
    assert mine["ROS_DOMAIN_ID"] == "0"


@pytest.mark.parametrize("argv, expected", [
    ([], True),
    (["--ros-args", "-p", "use_sim:=false"], False),
    (["--ros-args", "-p", "episodes:=3", "--param", "use_sim:=False"], False),
    (["--ros-args", "-p", "learner:use_sim:=false", "-p", "use_sim:=true"], True),   # the last wins
    (["use_sim:=false"], True),                     # not a ROS argument
])
def test_the_use_sim_parameter_is_read_from_the_command_line_before_rclpy(argv, expected):
    from ballcup_ros.ros.dds import argv_parameter
    assert argv_parameter(argv, "use_sim", True) is expected


def test_the_use_sim_parameter_is_read_from_a_params_file(tmp_path):
    from ballcup_ros.ros.dds import argv_parameter
    f = tmp_path / "p.yaml"
    f.write_text("learner:\n  ros__parameters:\n    use_sim: false\n")
    assert argv_parameter(["--ros-args", "--params-file", str(f)], "use_sim", True) is False
    assert argv_parameter(["--ros-args", "--params-file", str(tmp_path / "missing.yaml")], "use_sim", True) is True


def test_profile_variables_point_at_the_shipped_profile():
    env: dict[str, str] = {}
    apply_dds_defaults(env, announce=False)
    for var in PROFILE_VARS:
        path = Path(env[var])
        assert path.is_absolute() and path.is_file(), env[var]
        assert path.name == "fastdds_loopback.xml"
        assert path.resolve() == resources.config_path("fastdds_loopback.xml").resolve()
        assert path.read_bytes() == PROFILE.read_bytes()


def test_domain_is_set_only_where_unset():
    env = {"ROS_DOMAIN_ID": "42"}
    changed = apply_dds_defaults(env, announce=False)
    assert env["ROS_DOMAIN_ID"] == "42" and "ROS_DOMAIN_ID" not in changed
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"


def test_values_already_set_are_respected():
    mine = {"ROS_DOMAIN_ID": "7", "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET",
            "FASTRTPS_DEFAULT_PROFILES_FILE": "/robot/profile.xml",
            "FASTDDS_DEFAULT_PROFILES_FILE": "/robot/profile.xml",
            "RMW_IMPLEMENTATION": "rmw_fastrtps_cpp", "OTHER": "x"}
    env = dict(mine)
    assert apply_dds_defaults(env, announce=False) == {}
    assert env == mine


def test_only_the_missing_profile_variable_is_filled():
    env = {"FASTRTPS_DEFAULT_PROFILES_FILE": "/robot/profile.xml"}
    changed = apply_dds_defaults(env, announce=False)
    assert env["FASTRTPS_DEFAULT_PROFILES_FILE"] == "/robot/profile.xml"
    assert "FASTRTPS_DEFAULT_PROFILES_FILE" not in changed
    assert Path(env["FASTDDS_DEFAULT_PROFILES_FILE"]).is_file()


def test_an_empty_value_counts_as_unset():
    env = {"ROS_DOMAIN_ID": "", "ROS_AUTOMATIC_DISCOVERY_RANGE": ""}
    apply_dds_defaults(env, private_domain=True, announce=False)
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert 1 <= int(env["ROS_DOMAIN_ID"]) <= 100


@pytest.mark.parametrize("value", ["robot", "ROBOT", " Robot "])
def test_robot_switch_sets_nothing(value):
    env = {NETWORK_SWITCH: value}
    assert apply_dds_defaults(env) == {}
    assert env == {NETWORK_SWITCH: value}


@pytest.mark.parametrize("value", ["", "loopback", "local"])
def test_other_switch_values_keep_the_defaults(value):
    env = {NETWORK_SWITCH: value}
    apply_dds_defaults(env, announce=False)
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"


def test_picked_domain_is_announced_on_stderr(capsys):
    env: dict[str, str] = {}
    apply_dds_defaults(env, private_domain=True)
    out, err = capsys.readouterr()
    assert out == ""
    assert f"ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']}" in err and NETWORK_SWITCH in err
    assert "self-contained" in err
    apply_dds_defaults({"ROS_DOMAIN_ID": "3"}, private_domain=True)
    apply_dds_defaults({}, private_domain=True, announce=False)
    apply_dds_defaults({})                          # nothing claimed, nothing to say
    assert capsys.readouterr() == ("", "")


def test_default_environ_is_os_environ(monkeypatch):
    for var in (*ALL_VARS, NETWORK_SWITCH):
        monkeypatch.delenv(var, raising=False)
    changed = apply_dds_defaults(private_domain=True, announce=False)
    assert set(changed) == set(ALL_VARS)
    assert all(os.environ[k] == v for k, v in changed.items())


def test_pick_domain_id_stays_in_1_to_100_and_claims_it():
    from ballcup_ros.ros.dds import release_domain_id
    ids = []
    for _ in range(200):
        domain = pick_domain_id()
        ids.append(domain)
        release_domain_id(domain)
    assert min(ids) >= 1 and max(ids) <= 100
    assert len(set(ids)) > 50      # random, not a constant
    a = pick_domain_id()
    b = pick_domain_id()           # held ids are not handed out twice
    assert a != b
    release_domain_id(a)
    release_domain_id(b)


def test_a_domain_just_given_back_is_not_handed_out_again_while_others_are_quiet(tmp_path, monkeypatch):
    # a finished run's participants (and their services) linger in discovery for their lease
    from ballcup_ros.ros import dds
    monkeypatch.setattr(dds, "_LOCK_DIR", tmp_path)
    seen = set()
    for _ in range(60):
        domain = dds.claim_domain_id()
        assert domain not in seen
        seen.add(domain)
        dds.release_domain_id(domain)
    assert all(dds._last_held(d) > 0 for d in seen)


def test_the_switch_is_documented():
    assert NETWORK_SWITCH == "BALLCUP_ROS_NETWORK"
    assert f"{NETWORK_SWITCH}=robot" in (ros_env_module.__doc__ or "")


# --------------------------------------------------------------------------------------------
# the shipped Fast DDS profile
# --------------------------------------------------------------------------------------------
def _local(tag: str) -> str:
    return tag.rsplit("}", 1)[-1]


def _find(el: ET.Element, name: str) -> list[ET.Element]:
    return [e for e in el.iter() if _local(e.tag) == name]


@pytest.fixture(scope="module")
def profile() -> ET.Element:
    return ET.parse(PROFILE).getroot()


def test_profile_every_address_is_127_0_0_1(profile):
    addresses = _find(profile, "address")
    assert addresses
    assert all((a.text or "").strip() == "127.0.0.1" for a in addresses), \
        [a.text for a in addresses]
    # no other way of naming an address or a multicast group
    assert not _find(profile, "addressesBlacklist")
    for tag in ("metatrafficMulticastLocatorList", "defaultMulticastLocatorList",
                "udpv6", "tcpv4", "tcpv6"):
        assert not _find(profile, tag), tag


def test_profile_transports_udp_loopback_and_shm_only(profile):
    descriptors = {}
    for d in _find(profile, "transport_descriptor"):
        ident = [e.text.strip() for e in d if _local(e.tag) == "transport_id"]
        kind = [e.text.strip() for e in d if _local(e.tag) == "type"]
        assert len(ident) == 1 and len(kind) == 1
        descriptors[ident[0]] = (kind[0], d)
    kinds = sorted(k for k, _ in descriptors.values())
    assert kinds == ["SHM", "UDPv4"], kinds
    for kind, d in descriptors.values():
        if kind == "UDPv4":
            whitelist = _find(d, "interfaceWhiteList")
            assert len(whitelist) == 1
            assert [a.text.strip() for a in _find(whitelist[0], "address")] == ["127.0.0.1"]


def test_profile_default_participant_uses_only_these_transports(profile):
    participants = [p for p in _find(profile, "participant")
                    if p.get("is_default_profile") == "true"]
    assert len(participants) == 1
    p = participants[0]
    builtin = _find(p, "useBuiltinTransports")
    assert [b.text.strip().lower() for b in builtin] == ["false"]
    used = [e.text.strip() for e in _find(p, "transport_id")]
    defined = {e.text.strip() for d in _find(profile, "transport_descriptor")
               for e in d if _local(e.tag) == "transport_id"}
    assert used and set(used) <= defined and set(used) == defined
    for tag in ("metatrafficUnicastLocatorList", "initialPeersList"):
        lists = _find(p, tag)
        assert len(lists) == 1, tag
        addrs = [a.text.strip() for a in _find(lists[0], "address")]
        assert addrs == ["127.0.0.1"], (tag, addrs)


# --------------------------------------------------------------------------------------------
# the test session itself (test/conftest.py)
# --------------------------------------------------------------------------------------------
def test_session_env_has_the_loopback_defaults(ros_env):
    if ros_env.get(NETWORK_SWITCH, "").strip().lower() == "robot":
        pytest.skip(f"{NETWORK_SWITCH}=robot: the session runs on your network settings")
    assert os.environ.get("ROS_DOMAIN_ID") == ros_env["ROS_DOMAIN_ID"]
    for var in ALL_VARS:
        assert ros_env.get(var), var
    # a user's own setting would be kept; otherwise the project's values are in effect
    if ros_env["ROS_AUTOMATIC_DISCOVERY_RANGE"] != "LOCALHOST":
        pytest.skip("ROS_AUTOMATIC_DISCOVERY_RANGE comes from your environment")
    assert Path(ros_env["FASTRTPS_DEFAULT_PROFILES_FILE"]).is_file()


@pytest.mark.process
def test_claimed_domains_are_locked_against_other_sessions(session_domain_id, free_domain_id,
                                                           spawn):
    assert 1 <= free_domain_id <= 100 and free_domain_id != session_domain_id
    lock = Path(tempfile.gettempdir()) / "ballcup_ros-domain-locks" / f"{free_domain_id}.lock"
    code = ("import fcntl, os, sys\n"
            f"fd = os.open({str(lock)!r}, os.O_RDWR)\n"
            "try:\n    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)\n"
            "except OSError:\n    sys.exit(0)\n"
            "sys.exit(1)\n")
    child = spawn.run([sys.executable, "-c", code], timeout=30)
    assert child.returncode == 0, "another process could claim the domain\n" + child.output()


# --------------------------------------------------------------------------------------------
# a real rclpy graph on the session's settings
# --------------------------------------------------------------------------------------------
NODE_SCRIPT = r'''
"""python node.py pub|sub TOPIC TOKEN SECONDS: publish TOKEN messages, or wait for one."""
import sys
import time

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from std_msgs.msg import String

role, topic, token, seconds = sys.argv[1], sys.argv[2], sys.argv[3], float(sys.argv[4])
rclpy.init()
node = Node(f"ballcup_test_{role}")
status = 0
try:
    print("DOMAIN", node.context.get_domain_id(), flush=True)
    end = time.monotonic() + seconds
    if role == "pub":
        pub = node.create_publisher(String, topic, 10)
        print("READY", flush=True)
        i = 0
        while time.monotonic() < end:
            pub.publish(String(data=f"{token} {i}"))
            i += 1
            rclpy.spin_once(node, timeout_sec=0.05)
    else:
        got = []
        node.create_subscription(String, topic, lambda m: got.append(m.data), 10)
        print("READY", flush=True)
        while time.monotonic() < end and not got:
            rclpy.spin_once(node, timeout_sec=0.05)
        mine = [g for g in got if g.split()[0] == token]
        print("RECEIVED " + mine[0] if mine else "NOTHING", flush=True)
        status = 0 if mine else 3
except (KeyboardInterrupt, ExternalShutdownException):
    print("INTERRUPTED", flush=True)
finally:
    node.destroy_node()
    if rclpy.ok():
        rclpy.shutdown()
print("CLEAN EXIT", flush=True)
sys.exit(status)
'''


@pytest.fixture
def node_script(tmp_path) -> Path:
    path = tmp_path / "node.py"
    path.write_text(NODE_SCRIPT)
    return path


def _topic_and_token() -> tuple[str, str]:
    token = uuid.uuid4().hex
    return f"/ballcup_test_{token[:12]}", token


@pytest.mark.ros
def test_message_through_the_middleware_and_not_across_domains(spawn, ros_env, node_script,
                                                               session_domain_id,
                                                               free_domain_id):
    topic, token = _topic_and_token()
    py = [sys.executable, str(node_script)]
    other = spawn([*py, "sub", topic, token, "30"], name="sub_other_domain",
                  extra_env={"ROS_DOMAIN_ID": str(free_domain_id)})
    same = spawn([*py, "sub", topic, token, "20"], name="sub_same_domain")
    pub = spawn([*py, "pub", topic, token, "30"], name="pub")
    other.wait_for(r"READY", 20)
    # a separate process on the same domain receives it: loopback UDP / SHM really carry data
    assert same.wait(25) == 0, same.output()
    assert f"RECEIVED {token}" in same.stdout() and "CLEAN EXIT" in same.stdout(), same.output()
    if session_domain_id is not None:
        assert f"DOMAIN {session_domain_id}" in same.stdout(), same.output()
    # ... while one on another domain, listening all along, gets nothing
    time.sleep(1.0)
    assert other.poll() is None, other.output()
    other.stop()
    assert "RECEIVED" not in other.stdout(), other.output()
    assert f"DOMAIN {free_domain_id}" in other.stdout(), other.output()
    assert pub.poll() is None, pub.output()   # it was publishing the whole time
    pub.stop()


def _udp_sockets(pid: int) -> list[tuple[str, int]]:
    """(local IPv4 address, port) of every UDP socket the process holds (Linux /proc)."""
    inodes = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            link = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if link.startswith("socket:["):
            inodes.add(link[8:-1])
    found = []
    for table in ("udp", "udp6"):
        with open(f"/proc/{pid}/net/{table}") as f:
            for line in f.readlines()[1:]:
                fields = line.split()
                if fields[9] not in inodes:
                    continue
                hexaddr, hexport = fields[1].split(":")
                if table == "udp":
                    addr = ".".join(str(int(hexaddr[i:i + 2], 16)) for i in (6, 4, 2, 0))
                else:
                    addr = "ipv6:" + hexaddr
                found.append((addr, int(hexport, 16)))
    return found


@pytest.mark.ros
@pytest.mark.skipif(not Path("/proc/self/net/udp").exists(), reason="needs Linux /proc")
def test_node_listens_only_on_loopback(spawn, ros_env, node_script, session_domain_id):
    """Every UDP port a node listens on (the domain's discovery and user ports, and any other
    fixed port) is bound to 127.0.0.1, and the multicast discovery port is not open at all.

    (Send-only sockets on ephemeral ports may be bound elsewhere; what they send to is
    127.0.0.1 only, since every locator the node knows is.)"""
    if ros_env.get(NETWORK_SWITCH, "").strip().lower() == "robot":
        pytest.skip(f"{NETWORK_SWITCH}=robot")
    if ros_env.get("FASTRTPS_DEFAULT_PROFILES_FILE") != str(
            resources.config_path("fastdds_loopback.xml")):
        pytest.skip("the session uses your own Fast DDS profile")
    domain = session_domain_id if session_domain_id is not None else 0
    with open("/proc/sys/net/ipv4/ip_local_port_range") as f:
        ephemeral_lo = int(f.read().split()[0])
    block = range(7400 + 250 * domain, 7400 + 250 * (domain + 1))   # RTPS well-known ports
    if block.stop > ephemeral_lo:
        pytest.skip(f"domain {domain}'s ports overlap the ephemeral range")
    topic, token = _topic_and_token()
    node = spawn([sys.executable, str(node_script), "sub", topic, token, "30"], name="sub")
    node.wait_for(r"READY", 20)
    time.sleep(0.3)
    sockets = _udp_sockets(node.pid)
    fixed = [(a, p) for a, p in sockets if p < ephemeral_lo]
    assert [p for _, p in fixed if p in block], f"no socket on domain {domain}'s ports: {sockets}"
    assert all(a == "127.0.0.1" for a, _ in fixed), sockets
    assert block.start not in {p for _, p in sockets}, f"multicast discovery port open: {sockets}"
    node.stop()
