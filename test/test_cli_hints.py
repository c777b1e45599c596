"""What an executable says about arguments rcl would not take: the command as it was meant
(``-p`` not doubled), a bare word named and never passed on to rclpy (which would die on it)."""
from __future__ import annotations

import pytest

from ballcup_ros.ros.executables import EXECUTABLES
from ballcup_ros.ros.nodes._ros import stray_arguments

#: executables whose command line is rcl's (the others parse their own: fit, demo, make_demo)
ROS_CLI = sorted(set(EXECUTABLES) - {"fit", "demo", "make_demo"})


@pytest.mark.parametrize("argv, meant", [
    (["-p", "bag:=x"], "python -m ballcup_ros replay --ros-args -p bag:=x"),
    (["bag:=x"], "python -m ballcup_ros replay --ros-args -p bag:=x"),
    (["bag:=x", "--ros-args", "-p", "seed:=1"], "python -m ballcup_ros replay --ros-args -p seed:=1 -p bag:=x"),
    (["--param", "bag:=x", "-r", "/a:=/b"], "python -m ballcup_ros replay --ros-args -p bag:=x -r /a:=/b"),
])
def test_parameters_before_ros_args_are_shown_where_they_belong(argv, meant):
    msg = stray_arguments("replay", argv)
    assert msg.endswith(meant) and "-p -p" not in msg, msg
    assert "not a ROS argument" in msg


@pytest.mark.parametrize("argv", [["stray"], ["--ros-args", "stray"], ["--ros-args", "-p", "a:=1", "stray"],
                                  ["stray", "--ros-args", "-p", "a:=1"]])
def test_a_bare_word_is_named_and_never_suggested(argv):
    msg = stray_arguments("learner", argv)
    assert "'stray': not an argument of learner" in msg and "--help" in msg, msg
    assert "did you mean" not in msg                 # nothing meant: no command that would fail too


@pytest.mark.parametrize("argv", [[], ["--help"], ["--ros-args", "-p", "a:=1", "--log-level", "debug"],
                                  ["--ros-args", "--params-file", "f.yaml", "-r", "__ns:=/robot_0",
                                   "--disable-stdout-logs", "--log-level=debug"]])
def test_what_rcl_takes_passes(argv):
    assert stray_arguments("sim", argv) is None


@pytest.mark.process
@pytest.mark.parametrize("exe", ROS_CLI)
def test_every_ros_executable_names_a_bare_word_and_shows_the_command_meant(spawn, exe):
    child = spawn.exe(exe, "-p", "seed:=1", "stray")
    assert child.wait(60) == 2, child.output()
    err = child.stderr()
    assert f"python -m ballcup_ros {exe} --ros-args -p seed:=1" in err and "-p -p" not in err, err
    assert "'stray': not an argument of" in err and "Traceback" not in err, err


@pytest.mark.process
@pytest.mark.parametrize("exe", ["fit", "demo", "make_demo"])
def test_the_executables_with_their_own_options_refuse_a_bare_word_without_a_traceback(spawn, exe):
    child = spawn.exe(exe, "stray")
    assert child.wait(60) == 2, child.output()
    assert "stray" in child.stderr() and "Traceback" not in child.stderr(), child.output()
