"""``fit``: the initial DMP from a demonstration bag - accuracy on the shipped demonstration,
the shipped DMP on the nominal simulator (it misses by centimetres), and bad bags rejected
with a clear error, a non-zero exit and nothing written."""
import subprocess
import sys

import numpy as np
import pytest

from ballcup_ros.common import resources
from ballcup_ros.io.bag import BagWriter
from ballcup_ros.ros.nodes import fit as fit_cli

BAG = resources.data_path("demonstration.mcap")
JOINTS = ["wam_j1", "wam_j2", "wam_j3", "wam_j4", "wam_j5", "wam_j6", "wam_j7"]


@pytest.fixture(scope="module")
def fitted():
    return fit_cli.fit_bag(BAG, n_basis=31)


def test_imitation_reproduces_the_demonstration(fitted):
    dmp, rep = fitted
    assert dmp.n_basis == 31 and dmp.n_joints == 7
    assert rep["fit_error"]["rms_all"] <= 0.005
    assert max(rep["fit_error"]["rms"]) <= 0.005           # every joint
    t, q = rep["t"], rep["q"]
    np.testing.assert_array_equal(dmp.start, q[0])         # starts at the demonstration's start
    np.testing.assert_array_equal(dmp.goal, q[-1])         # attracted to its goal
    t_r, q_r, qd_r, _ = dmp.rollout(dmp.duration + 1.0)
    np.testing.assert_array_equal(q_r[0], q[0])
    assert np.abs(q_r[dmp.n_steps] - q[-1]).max() < 0.005   # ends at the goal ...
    assert np.abs(q_r[-1] - q[-1]).max() < 0.002             # ... and stays there
    assert abs(dmp.duration - (t[-1] - t[0])) < 1e-9


def test_trimming_keeps_the_movement_and_a_margin_of_rest(fitted):
    _, rep = fitted
    tr = rep["trimming"]
    assert tr["samples"] < tr["samples_in_bag"]
    assert tr["first_moving_s"] - tr["start_s"] == pytest.approx(tr["margin"], abs=0.003)
    # at the end the margin is cut short where the recording ends (the ball still knocks the
    # wrist until then)
    assert 0.0 <= tr["end_s"] - tr["last_moving_s"] <= tr["margin"] + 0.003
    assert 2.5 < rep["t"][-1] - rep["t"][0] < 4.5          # a ~3-4 s movement


def test_shipped_dmp_is_the_fit_of_the_shipped_demonstration(fitted):
    from ballcup_ros.task.episode import default_dmp
    dmp, rep = fitted
    shipped = default_dmp()
    assert shipped.n_basis == 31
    np.testing.assert_allclose(shipped.weights, dmp.weights, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(shipped.start, dmp.start)
    np.testing.assert_array_equal(shipped.goal, dmp.goal)
    meta = shipped.metadata
    assert meta["source_bag_name"] == "demonstration.mcap"
    assert meta["source_bag_sha256"] == rep["source_bag_sha256"]      # the shipped bag, unchanged
    assert meta["source_bag_metadata"]["synthetic"] == "true"
    assert meta["n_basis"] == 31 and meta["fit_error"]["rms_all"] <= 0.005


def test_imitated_demonstration_misses_on_the_nominal_sim(figures):
    from ballcup_ros import rollout
    from ballcup_ros.task.reward import rim_heights
    res = rollout(crossing_offset=0.0)     # the miss as issue 4 quotes it: ball centre, rim plane
    rec = res.record
    h = rim_heights(rec.ball_pos, rec.cup_pos, rec.cup_axis)
    assert h.max() > 0.0                                   # the ball goes above the rim ...
    assert res.t_c is not None                             # ... and comes down through its plane
    assert 0.03 <= res.miss_distance <= 0.15, res.miss_distance
    assert not res.success
    figures["imitated demonstration: miss on the nominal sim [m]"] = round(res.miss_distance, 4)


def test_cross_validation_picks_a_count(tmp_path):
    out = tmp_path / "auto.yaml"
    dmp, rep = fit_cli.fit_bag(BAG, out, n_basis="auto", candidates=[11, 21, 31, 41])
    cv = rep["cross_validation"]
    assert cv["choice"] in (11, 21, 31, 41) and dmp.n_basis == cv["choice"]
    assert set(cv["held_out_rms"]) == {"11", "21", "31", "41"}
    assert out.is_file()


# -- command line and bad input ------------------------------------------------------------------

def _run(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "ballcup_ros.ros.nodes.fit", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=120)


@pytest.mark.process
def test_cli_writes_the_dmp(tmp_path):
    out = tmp_path / "dmp.yaml"
    res = _run("--ros-args", "-p", f"bag:={BAG}", "-p", "n_basis:=21", "-p", f"output:={out}")
    assert res.returncode == 0, res.stderr
    from ballcup_ros.motion.dmp import DMP
    dmp = DMP.load(out)
    assert dmp.n_basis == 21 and dmp.metadata["source_bag"] == str(BAG)
    assert dmp.metadata["source_bag_resolved"] == str(BAG.resolve())
    assert "wrote" in res.stdout


def _joint_state(stamp_ns, names, pos):
    from sensor_msgs.msg import JointState
    msg = JointState(name=list(names), position=[float(v) for v in pos])   # no velocities:
    # fit's trimming falls back to position differences
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(stamp_ns), 1_000_000_000)
    return msg


def _bag(path, *, names=JOINTS, n=400, stamps=None, nan_at=None, topic="/joint_states"):
    """A small bag of a smooth movement of ``names`` (2 ms apart)."""
    from geometry_msgs.msg import PoseStamped
    t = np.arange(n) * 0.002
    with BagWriter(path) as w:
        for k in range(n):
            s = stamps[k] if stamps is not None else 1_000_000_000 + k * 2_000_000
            pos = 0.3 * np.sin(np.pi * t[k] / t[-1]) ** 2 * np.ones(len(names))
            if nan_at is not None and k == nan_at:
                pos[2] = np.nan
            if topic == "/joint_states":
                w.write(topic, "sensor_msgs/msg/JointState", _joint_state(s, names, pos), s)
            pose = PoseStamped()
            pose.header.stamp.sec, pose.header.stamp.nanosec = divmod(int(s), 1_000_000_000)
            w.write("/ball/pose", "geometry_msgs/msg/PoseStamped", pose, s)
    return path


@pytest.mark.process
def test_a_good_small_bag_fits(tmp_path):
    out = tmp_path / "ok.json"
    res = _run("--bag", str(_bag(tmp_path / "ok.mcap")), "--output", str(out), "--n-basis", "11")
    assert res.returncode == 0, res.stderr
    assert out.is_file()


@pytest.mark.parametrize("case, expected", [
    ("no_joint_states", "/joint_states"),
    ("six_joints", "missing ['wam_j7']"),
    ("other_names", "unexpected ['shoulder_pan'"),
    ("time_backwards", "time goes backwards"),
    ("nan", "non-finite positions (wam_j3 = nan)"),
    ("not_a_bag", "not"),
    ("no_movement", "no movement"),
])
@pytest.mark.process
def test_bad_bags_are_rejected(tmp_path, case, expected):
    path = tmp_path / f"{case}.mcap"
    if case == "no_joint_states":
        _bag(path, topic="/ball/pose")
    elif case == "six_joints":
        _bag(path, names=JOINTS[:6])
    elif case == "other_names":
        _bag(path, names=["shoulder_pan"] + JOINTS[1:])
    elif case == "time_backwards":
        stamps = [1_000_000_000 + k * 2_000_000 for k in range(400)]
        stamps[200] = stamps[198]
        _bag(path, stamps=stamps)
    elif case == "nan":
        _bag(path, nan_at=123)
    elif case == "not_a_bag":
        path.write_text("this is not an MCAP file\n")
    elif case == "no_movement":
        from ballcup_ros.io.bag import BagWriter as W
        with W(path) as w:
            for k in range(100):
                s = 1_000_000_000 + k * 2_000_000
                w.write("/joint_states", "sensor_msgs/msg/JointState", _joint_state(s, JOINTS, [0.1] * 7), s)
    out = tmp_path / "out" / "dmp.yaml"
    out.parent.mkdir()
    res = _run("--ros-args", "-p", f"bag:={path}", "-p", f"output:={out}")
    assert res.returncode == 2, (res.returncode, res.stdout, res.stderr)
    assert expected in res.stderr, res.stderr
    assert "nothing written" in res.stderr
    assert list(out.parent.iterdir()) == []               # no output, no partial file


def test_missing_file_and_bad_parameters_exit_non_zero(tmp_path):
    assert fit_cli.main(["--ros-args", "-p", f"bag:={tmp_path / 'absent.mcap'}",
                         "-p", f"output:={tmp_path / 'x.yaml'}"]) == 2
    assert fit_cli.main(["--ros-args", "-p", "n_basis:=1", "-p", f"bag:={BAG}"]) == 2
    assert fit_cli.main(["--ros-args", "-p", "colour:=red", "-p", f"bag:={BAG}"]) == 2
    assert fit_cli.main(["--output", str(tmp_path / "x.yaml")]) == 2          # no bag
    assert not (tmp_path / "x.yaml").exists()


def test_parameters_parse_like_ros():
    p = fit_cli.parse_arguments(["--ros-args", "-p", "bag:=a.mcap", "-p", "n_basis:=auto",
                                 "-p", "candidates:=[11, 21]", "-p", "trim_margin:=0.2",
                                 "-r", "__node:=fit"])
    assert p["bag"] == "a.mcap" and p["n_basis"] == "auto" and p["candidates"] == [11, 21]
    assert p["trim_margin"] == 0.2 and p["output"] == "initial_dmp.yaml"
    p = fit_cli.parse_arguments(["--bag=b.mcap", "--n-basis", "41"])
    assert p["bag"] == "b.mcap" and p["n_basis"] == 41
