"""Control steps per second in lockstep - rclpy's floor, the direct loop, the graph composed
in one process (with and without the learner's recording), the graph as three processes -
against the physics alone; and the tick periods of the realtime sim.

Lockstep cases (interleaved, one episode each per round, so machine noise hits all alike):

* floor, floor_work - benchmarks/_floor_loop.py: the 3-hop loop (state -> reference ->
  command) with reused messages and nothing else; then with the physics, the DMP's reference
  and the controller: what rclpy allows;
* physics    - ``mujoco.mj_step(m, d, nstep)`` once per control step, fixed torques;
* direct     - ``DirectRobot.run(dmp)``: BallCupSim + InverseDynamics in one Python loop;
* composed   - sim + torque + dmp nodes and the episode client (RosRobot) in this process,
  one EventsExecutor, real DDS topics, no recording;
* learner    - the same with the learner's recorder of every topic into an MCAP bag, and the
  learner's tail per episode: its real path;
* recorder_process - composed, the recorder in a process of its own (as rosbag2 records;
  benchmarks/_recorder_process.py), beside the control loop;
* processes  - ``python -m ballcup_ros sim|torque|dmp`` as three processes, the client and
  its recorder here.

An episode is the fixed swing DMP of the tests (3 s, 31 basis functions) plus the settle time:
~2000 control steps of 2 ms. ROS cases time the whole ``RosRobot.run`` (reset, weights, start,
streaming, decoding and recording). Every ROS episode is checked against the direct one
(same ball path to 1e-9 m).

Realtime: sim ``mode:=realtime``, torque ``timing:=realtime`` and dmp as three processes, the
client running episodes for ``--realtime-seconds``; the sim reports its wall-clock tick periods
(median, p99 over the last 5000 ticks) and the ticks that ran on a late command (no new command
since the previous tick) in /sim/status.

Writes the generated part of docs/speed_graph.md (between the bench_graph markers; the rest of
the file is kept).  usage: python benchmarks/bench_graph.py [--repeats N] [--realtime-seconds S]
"""
from __future__ import annotations

import argparse
import atexit
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import machine, median, percentile, table  # noqa: E402

from ballcup_ros.motion.dmp import DMP  # noqa: E402
from ballcup_ros.task.episode import DirectRobot  # noqa: E402
from ballcup_ros.sim.config import load_sim_config  # noqa: E402
from ballcup_ros.robot.description import robot_description

REPO = Path(__file__).resolve().parents[1]
DOC = REPO / "docs" / "speed_graph.md"
BEGIN, END = "<!-- bench_graph:begin -->", "<!-- bench_graph:end -->"
REAL_TIME_STEPS = 500          # control steps per second of real time (2 ms period)


def swing_dmp(duration=3.0, n_basis=31) -> DMP:
    """The tests' swing out and back from the start posture (test/_graph.py swing_dmp)."""
    q0 = np.array(load_sim_config()["start_posture"])
    amp = np.array([0.3, 0.2, 0.3, -0.4, 0.3, 0.3, 0.4])
    t = np.arange(0, duration + 1e-9, 0.002)
    s = (1 - np.cos(2 * np.pi * t / duration)) / 2 * np.sin(np.pi * t / duration)
    return DMP(7, n_basis, duration, 0.002).fit(t, q0 + s[:, None] * amp)


# -- child processes ----------------------------------------------------------------------------

class Children:
    """Node processes, each in its own process group; stop() ends them all (SIGINT, then SIGKILL)."""

    def __init__(self, logdir: Path):
        self.logdir, self.procs = logdir, []

    def start(self, name: str, *args: str, env: dict) -> subprocess.Popen:
        log = self.logdir / f"{Path(name).stem}-{len(self.procs)}.log"
        with open(log, "wb") as out:
            command = [sys.executable, name] if name.endswith(".py") else [sys.executable, "-m", "ballcup_ros", name]
            proc = subprocess.Popen([*command, *args], env=env,
                                    stdout=out, stderr=subprocess.STDOUT, start_new_session=True,
                                    cwd=self.logdir)
        proc.log = log
        self.procs.append(proc)
        return proc

    def wait_ready(self, timeout: float = 60.0) -> None:
        deadline = time.monotonic() + timeout
        for proc in self.procs:
            while b"ready" not in proc.log.read_bytes():
                if proc.poll() is not None or time.monotonic() > deadline:
                    raise RuntimeError(f"{proc.args[3]} did not start:\n{proc.log.read_text()}")
                time.sleep(0.05)

    def stop(self, grace: float = 5.0) -> None:
        for proc in self.procs:
            _signal_group(proc, signal.SIGINT)
        deadline = time.monotonic() + grace
        for proc in self.procs:
            try:
                proc.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass
            _signal_group(proc, signal.SIGKILL)     # the group: nothing may outlive us
            proc.wait()
        self.procs.clear()


def _signal_group(proc: subprocess.Popen, sig: int) -> None:
    try:
        os.killpg(proc.pid, sig)
    except ProcessLookupError:
        pass


# -- the episode client (and the composed graph) ---------------------------------------------------

class Graph:
    """An rclpy context of its own on ``domain_id``: the graph's nodes (none for a client of
    separate processes), an episode client node with RosRobot, one EventsExecutor."""

    def __init__(self, domain_id: int, ros_args=(), factories=(), n_basis=31, record_to=None):
        import rclpy
        from rclpy.context import Context
        from rclpy.experimental import EventsExecutor
        from rclpy.signals import SignalHandlerOptions

        from ballcup_ros.ros.clients.dmp_episode_client import RosRobot

        self.rclpy, self.ctx, self.domain_id = rclpy, Context(), domain_id
        rclpy.init(args=["bench", "--ros-args", *ros_args], context=self.ctx, domain_id=domain_id,
                   signal_handler_options=SignalHandlerOptions.NO)
        self.nodes = [make(context=self.ctx) for make in factories]
        self.client = rclpy.create_node(f"bench_client_{domain_id}", context=self.ctx)
        self.executor = EventsExecutor(context=self.ctx)
        for node in [*self.nodes, self.client]:
            self.executor.add_node(node)
        self.robot = RosRobot(self.client, self.executor, robot_description().joint_names, n_basis)
        self._clients: dict = {}
        self.writer = self.recorder = None
        self.record_to = record_to

    def start_recording(self) -> None:
        """Record every topic the learner records into a bag, as the learner does (after the
        robot is there: the sensor QoS is settled)."""
        if self.record_to is None:
            return
        from ballcup_ros.io.bag import BagWriter
        from ballcup_ros.ros.learner_support import start_recording

        class Log:
            def warn(self, text):
                print("[bench_graph] " + text, file=sys.stderr)
        self.writer = BagWriter(self.record_to, metadata={"bench": "bench_graph"})
        self.recorder = start_recording(self.robot, self.writer, 10.0, Log())

    def after_episode(self) -> None:
        """What the learner does between episodes for its bag: take the tail, flush."""
        if self.writer is not None:
            from ballcup_ros.ros.learner_support import take_episode_tail
            take_episode_tail(self.executor, self.robot)
            self.writer.flush()

    def status(self, service: str) -> dict:
        from std_srvs.srv import Trigger
        client = self._clients.get(service) or self.client.create_client(Trigger, service)
        self._clients[service] = client
        return json.loads(self.robot.call(client).message)

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
        for node in [*self.nodes, self.client]:
            node.destroy_node()
        self.executor.shutdown(timeout_sec=1.0)
        self.rclpy.try_shutdown(context=self.ctx)


def timed_episode(graph: Graph, weights, direct_ball) -> tuple[float, int, float]:
    """Wall time (s) and control steps of one RosRobot.run, and the s spent decoding and
    recording after the motion; checks the ball path against the direct episode."""
    robot, spent = graph.robot, [0.0]
    decode, record = robot.flush_recording, robot._record

    def timed(fn):
        def wrapper(*a, **k):
            t0 = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                spent[0] += time.perf_counter() - t0
        return wrapper
    robot.flush_recording, robot._record = timed(decode), timed(record)
    try:
        t0 = time.perf_counter()
        rec = robot.run(weights)
        graph.after_episode()
        wall = time.perf_counter() - t0
    finally:
        del robot.flush_recording, robot._record
    err = np.abs(rec.ball_pos - direct_ball).max() if rec.ball_pos.shape == direct_ball.shape else np.inf
    if not err <= 1e-9:
        raise AssertionError(f"ROS episode differs from the direct one by {err} m")
    return wall, len(rec) - 1, spent[0]


# -- the benchmark --------------------------------------------------------------------------------

def lockstep(args, dmp, dmp_file, children, env) -> tuple[dict, dict]:
    from ballcup_ros.ros.nodes import control_graph
    from ballcup_ros.ros.dds import claim_domain_id

    direct = DirectRobot()
    direct_rec = direct.run(dmp)
    n = len(direct_rec) - 1
    raw = DirectRobot().sim
    m, d, nsub = raw.model, raw.data, raw.n_substeps
    taus = direct_rec.effort[1:]            # the torques applied during each step of the episode

    def physics():                          # the same physics work as the episode, no Python around
        raw.reset()
        for tau in taus:
            d.ctrl[:] = tau
            mujoco.mj_step(m, d, nstep=nsub)
        return n, 0.0

    def direct_run():
        rec = direct.run(dmp)
        return len(rec) - 1, 0.0

    from _floor_loop import FloorLoop

    # the three processes on this process's domain, each composed graph on a domain of its own
    children.start("sim", env=env)
    children.start("torque", env=env)
    children.start("dmp", "--ros-args", "-p", f"dmp_file:={dmp_file}", env=env)
    bags = Path(tempfile.mkdtemp(prefix="bench_graph-bags-"))
    # the learner's embedded robot on a plain run: its dmp node takes no poses
    plain = ["-p", f"dmp:dmp_file:={dmp_file}", "-p", "dmp:coupling.perception:=false"]
    composed = Graph(claim_domain_id(), plain, control_graph.factories())
    learner = Graph(claim_domain_id(), plain, control_graph.factories(), record_to=bags / "learner")
    separate = Graph(int(env["ROS_DOMAIN_ID"]), record_to=bags / "processes")
    beside = Graph(claim_domain_id(), plain, control_graph.factories())
    children.start(str(Path(__file__).with_name("_recorder_process.py")), str(bags / "beside"),
                   env=dict(env, ROS_DOMAIN_ID=str(beside.domain_id)))
    floors = [FloorLoop(claim_domain_id(), dmp, work=False), FloorLoop(claim_domain_id(), dmp, work=True)]
    graphs = [composed, learner, separate, beside]
    try:
        children.wait_ready()
        for g in graphs:
            g.robot.wait_for_robot(30)
            g.start_recording()
        cases = {"floor": lambda: (floors[0].run(n), 0.0),
                 "floor_work": lambda: (floors[1].run(n), 0.0),
                 "physics": physics, "direct": direct_run,
                 "composed": lambda: timed_episode(composed, dmp.weights, direct_rec.ball_pos)[1:],
                 "learner": lambda: timed_episode(learner, dmp.weights, direct_rec.ball_pos)[1:],
                 "recorder_process": lambda: timed_episode(beside, dmp.weights, direct_rec.ball_pos)[1:],
                 "processes": lambda: timed_episode(separate, dmp.weights, direct_rec.ball_pos)[1:]}
        for fn in cases.values():                   # warm-up (imports, caches, DDS matching)
            fn()
        per_step: dict[str, list[float]] = {k: [] for k in cases}
        post: dict[str, list[float]] = {k: [] for k in cases}
        for _ in range(args.repeats):
            for name, fn in cases.items():
                t0 = time.perf_counter()
                steps, after = fn()
                wall = time.perf_counter() - t0
                per_step[name].append(wall / steps)
                post[name].append(after / steps)
        global PROFILES
        PROFILES = {"direct": profile(direct_run),
                    "learner": profile(lambda: timed_episode(learner, dmp.weights, direct_rec.ball_pos))}
        status = {"composed": composed.status("/sim/status"), "learner": learner.status("/sim/status"),
                  "recorder_process": beside.status("/sim/status"),
                  "processes": separate.status("/sim/status")}
        for name, st in status.items():
            if st["steps"] != st["commands"] or st["rejected"]:
                raise AssertionError(f"{name}: sim counters {st}")
        for g in (learner, separate):
            g.writer.close()
            if not g.recorder.counts.get("/joint_states"):
                raise AssertionError(f"nothing recorded into {g.record_to}")
            g.writer = None
    finally:
        for g in [*graphs, *floors]:
            g.close()
        children.stop()
    return per_step, post


PROFILES: dict = {}
ROS_ROWS = ("composed", "learner", "recorder_process", "processes")


def profile(fn, top: int = 10) -> str:
    """cProfile one call of ``fn``: the ``top`` functions by own time, as a markdown table."""
    import cProfile
    import pstats
    pr = cProfile.Profile()
    pr.enable()
    fn()
    pr.disable()
    st = pstats.Stats(pr)
    total = sum(v[2] for v in st.stats.values())
    rows = sorted(st.stats.items(), key=lambda kv: -kv[1][2])[:top]
    out = []
    for (file, line, func), (cc, nc, tt, ct, _) in rows:
        where = func if file == "~" else f"{Path(file).name}:{line} {func}"
        out.append((f"`{where}`", nc, f"{1e3 * tt:.0f}", f"{100 * tt / total:.0f} %"))
    return table(["function (own time)", "calls", "ms", "share"], out)


def realtime(args, dmp, dmp_file, children, env) -> dict:
    from ballcup_ros.ros.dds import claim_domain_id
    env = dict(env, ROS_DOMAIN_ID=str(claim_domain_id()))
    children.start("sim", "--ros-args", "-p", "mode:=realtime", env=env)
    children.start("torque", "--ros-args", "-p", "timing:=realtime", env=env)
    children.start("dmp", "--ros-args", "-p", f"dmp_file:={dmp_file}", env=env)
    client = Graph(int(env["ROS_DOMAIN_ID"]))
    try:
        children.wait_ready()
        client.robot.wait_for_robot(30)
        client.robot.run(dmp.weights)               # warm-up episode
        before, t0 = client.status("/sim/status"), time.monotonic()
        episodes = 0
        while time.monotonic() - t0 < args.realtime_seconds:
            client.robot.run(dmp.weights)
            episodes += 1
        after, wall = client.status("/sim/status"), time.monotonic() - t0
    finally:
        client.close()
        children.stop()
    steps = after["steps"] - before["steps"]
    return dict(period=after["period_us"], episodes=episodes, wall=wall,
                rate=(after["ticks"] - before["ticks"]) / wall, steps=steps,
                late=after["late_ticks"] - before["late_ticks"])


LABELS = {"floor": "rclpy floor: empty 3-hop lockstep loop, reused messages, one process",
          "floor_work": "rclpy floor + the physics, DMP reference and controller",
          "physics": "physics alone: `mj_step(m, d, nstep=2)` with the episode's torques",
          "direct": "direct core loop: `DirectRobot.run`",
          "composed": "graph composed in one process, episode client, no recording",
          "learner": "the learner's real path: composed graph + client + recorder of every topic",
          "recorder_process": "composed graph + client, the recorder of every topic in a process of its own",
          "processes": "three processes (sim, torque, dmp) + client and recorder in a fourth"}
#: x real time (issue 18; the direct target is issue 3's)
TARGETS = {"direct": 50, "composed": 5, "learner": 3.5, "processes": 2.5}
#: at most this many times the floor loop with the physics and control (issue 18)
RATIO_TARGETS = {"learner": 1.6}


def lockstep_table(per_step, post) -> str:
    phys, floor = median(per_step["physics"]), median(per_step["floor_work"])
    rows = []
    for name, xs in per_step.items():
        us = median(xs)
        x_rt = 1 / (us * REAL_TIME_STEPS)
        tgt, rtgt = TARGETS.get(name), RATIO_TARGETS.get(name)
        target = f">= {tgt}x: {'met' if x_rt >= tgt else 'not met'} ({x_rt / tgt:.2f} of it)" if tgt else "-"
        if rtgt:
            ratio = us / floor
            target += f"; <= {rtgt} of floor + work: {'met' if ratio <= rtgt else 'not met'} ({ratio:.2f})"
        rows.append((LABELS[name], f"{1 / us:.0f}", f"{us * 1e6:.0f}", f"{us * 1500:.3f}",
                     f"{percentile(xs, 10) * 1e6:.0f}-{percentile(xs, 90) * 1e6:.0f}",
                     f"{median(post[name]) * 1e6:.0f}" if name in ROS_ROWS else "-",
                     f"{x_rt:.1f}x", f"{us / phys:.1f}", f"{us / floor:.2f}", target))
    return table(["path", "steps/s", "µs/step", "s per 3 s episode", "µs/step 10-90 %", "of which after the motion",
                  "x real time", "ratio to physics", "ratio to floor + work", "target"], rows)


def realtime_table(rt) -> str:
    p = rt["period"]
    return table(["tick rate", "median period", "p99 period", "max period", "late-command ticks"],
                 [(f"{rt['rate']:.1f} Hz", f"{p['median'] / 1e3:.3f} ms", f"{p['p99'] / 1e3:.3f} ms",
                   f"{p['max'] / 1e3:.1f} ms",
                   f"{rt['late']} of {rt['steps']} ({100 * rt['late'] / max(1, rt['steps']):.2f} %)")])


def report(args, per_step, post, rt) -> str:
    lines = [
        BEGIN,
        f"Generated by `python benchmarks/bench_graph.py --repeats {args.repeats} "
        f"--realtime-seconds {args.realtime_seconds:g}` on {machine()}.",
        "",
        "## Lockstep: control steps per second",
        "",
        f"One episode = {args.steps} control steps (the tests' 3 s swing DMP + 1 s settle); median of "
        f"{args.repeats} interleaved rounds (10-90 % range of µs/step shown). ROS rows time the whole "
        "`RosRobot.run` (reset, weights, start, streaming, then the record assembled and, with a "
        "recorder, the episode's messages written to the bag: the column 'after the motion') and, "
        "with a recorder, the learner's tail (the last messages taken, the bag flushed). The "
        "composed graphs are the learner's embedded robot on a plain run (`dmp` with "
        "`coupling.perception:=false`: no pose takes); the three processes run with their defaults. "
        "Every ROS episode's ball path matched the direct one to 1e-9 m.",
        "",
        lockstep_table(per_step, post),
        ""]
    for name, tab in PROFILES.items():
        lines += [f"### Where the time goes: one {name} episode under cProfile (own time; the "
                  "profiler inflates Python calls, read the shares)", "", tab, ""]
    if rt is not None:
        lines += [
            "## Realtime: sim `mode:=realtime`, torque `timing:=realtime`, dmp as three processes",
            "",
            f"{rt['episodes']} episodes in {rt['wall']:.1f} s, the episode client in a fourth process. "
            f"Periods: the sim's wall-clock timer periods over its last {rt['period']['n']} ticks. A "
            "late tick is one without a new command since the previous tick (the sim holds the last "
            "one); ticks while braked (after a reset, before the first command) are not counted.",
            "",
            realtime_table(rt),
            ""]
    return "\n".join(lines + [END])


def write_doc(generated: str) -> None:
    if DOC.exists() and BEGIN in DOC.read_text() and END in DOC.read_text():
        text = DOC.read_text()
        head, rest = text.split(BEGIN, 1)
        text = head + generated + rest.split(END, 1)[1]
    else:
        text = "# Speed of the control graph\n\n" + generated + "\n"
    DOC.parent.mkdir(exist_ok=True)
    DOC.write_text(text)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7, help="interleaved rounds of the lockstep cases")
    ap.add_argument("--realtime-seconds", type=float, default=10.0)
    ap.add_argument("--lockstep-only", action="store_true", help="skip the realtime part")
    ap.add_argument("--no-doc", action="store_true", help="print only, do not write docs/")
    args = ap.parse_args(argv)

    from ballcup_ros.ros.dds import apply_dds_defaults
    apply_dds_defaults(private_domain=True)                        # before rclpy: loopback only, a domain of our own
    env = dict(os.environ)

    tmp = Path(tempfile.mkdtemp(prefix="bench_graph-"))
    dmp = swing_dmp()
    dmp_file = tmp / "swing.yaml"
    dmp.save(dmp_file)
    children = Children(tmp)
    atexit.register(children.stop)              # also on exceptions and Ctrl-C
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    try:
        per_step, post = lockstep(args, dmp, dmp_file, children, env)
        args.steps = len(DirectRobot().run(dmp)) - 1
        rt = None if args.lockstep_only else realtime(args, dmp, dmp_file, children, env)
    finally:
        children.stop()
    text = report(args, per_step, post, rt)
    if not (args.no_doc or args.lockstep_only):
        write_doc(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
