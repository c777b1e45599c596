"""A recorder in a process of its own, as rosbag2 records: the learner's recorded topics, raw
subscriptions, each message written into an MCAP bag as it arrives (the project's
TopicRecorder, immediate mode, screening NaN/inf), until SIGINT or SIGTERM.

For bench_graph's comparison of a recorder beside the control loop against one in the
learner's process. usage: python _recorder_process.py BAG_PATH  (prints "ready" when matched)
"""
from __future__ import annotations

import signal
import sys
import time


def main(argv) -> int:
    import rclpy
    from rclpy.experimental import EventsExecutor

    from ballcup_ros.io.bag import BagWriter
    from ballcup_ros.ros.interfaces import LATCHED, RECORDED, STREAMED, TOPIC_TYPES
    from ballcup_ros.ros.recording import TopicRecorder

    rclpy.init(args=["recorder"])
    node = rclpy.create_node("bench_recorder")
    executor = EventsExecutor()
    executor.add_node(node)
    writer = BagWriter(argv[0])
    # log time: the arrival's wall clock, as rosbag2 logs (this process sees no episode)
    recorder = TopicRecorder(node, {t: TOPIC_TYPES[t] for t in RECORDED}, time.time_ns, writer,
                             latched=LATCHED)
    stop = []
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    deadline = time.monotonic() + 30
    while not recorder.matched(STREAMED) and time.monotonic() < deadline and not stop:
        executor.spin_once(timeout_sec=0.05)
    print("ready", flush=True)
    while not stop:
        executor.spin_once(timeout_sec=0.1)
    writer.close()
    print(f"recorded {sum(recorder.counts.values())} messages", flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
