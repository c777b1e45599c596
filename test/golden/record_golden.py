"""Record the golden learning figures that test_golden.py holds the code to, bit for bit.

Run once, on the commit named in the output file, and commit the JSON; never regenerate it
with moved or changed code (that would make the test compare the code with itself):

    .venv/bin/python test/golden/record_golden.py test/golden/golden.json

Every option is passed explicitly (the defaults of the recording commit), so a deliberate later
change of defaults does not invalidate the figures. Floats are written with ``repr`` (exact);
arrays are also given as the SHA-256 of their float64 bytes.
"""
from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]

#: every option of the episodic optimizers, as shipped when the figures were recorded
POWER_OPTIONS = {"sigma": 30.0, "sigma_scaling": "phase", "n_best": 3, "exploration": "decay",
                 "decay": 0.97, "credit": "episode"}
BASELINE_OPTIONS = {"sigma": 30.0, "sigma_scaling": "phase"}
CROSSING_OFFSET = 0.02
OPTIMIZERS = ("power", "reinforce", "enac", "erwr", "fd", "cmaes")
#: the learner node's parameters for the over-topics run
NODE_EPISODES, NODE_SEED = 4, 3


def digest(array) -> str:
    return hashlib.sha256(np.ascontiguousarray(array, dtype=np.float64).tobytes()).hexdigest()


def summary(history) -> dict:
    out = {"returns": [float(r) for r in history.returns],
           "successes": [bool(s) for s in history.successes]}
    if hasattr(history, "weights"):
        out["weights_sha256"] = digest(history.weights)
        out["weights"] = np.asarray(history.weights).tolist()
    if getattr(history, "agent", None) is not None:
        out["q_sha256"] = digest(history.agent.q)
    if history.evaluation is not None:
        out["evaluation_reward"] = float(history.evaluation.reward)
    return out


def sarsa_options() -> dict:
    import yaml
    raw = yaml.safe_load((REPO / "config" / "sarsa.yaml").read_text())["sarsa_learner"]["ros__parameters"]
    skip = {"episodes", "seed", "output_dir", "use_sim", "sim_overrides", "record", "robot_timeout",
            "evaluate_final", "q_table_in", "q_table_out"}
    flat = {}

    def walk(prefix, node):
        for key, value in node.items():
            name = f"{prefix}{key}"
            if isinstance(value, dict):
                walk(name + ".", value)
            elif name not in skip:
                flat[name] = value
    walk("", raw)
    return flat


#: the options that keep a run what the golden figures were recorded with: the DMP alone, as
#: before the model-based catch existed (its default)
NO_CATCH = {"catch": "none"}
#: the node run's parameters added after the recording: the recorded ones are checked without them
NODE_LATER = {"catch.mode": "none"}


def node_run() -> dict:
    """The learner node over topics, embedded sim, every parameter given."""
    out = Path(tempfile.mkdtemp())
    params = {"episodes": NODE_EPISODES, "seed": NODE_SEED, "output_dir": str(out), "use_sim": "true",
              "dmp_file": "\"\"", "algorithm": "power", "sigma": 30.0, "sigma_scaling": "phase",
              "power.n_best": 3, "power.exploration": "decay", "power.credit": "episode",
              "power.decay": 0.97, "options": "'{}'", "crossing_offset": CROSSING_OFFSET,
              "evaluate_final": "true", "record": "false", **NODE_LATER}
    argv = [sys.executable, "-m", "ballcup_ros", "learner", "--ros-args"]
    for key, value in params.items():
        argv += ["-p", f"{key}:={value}"]
    subprocess.run(argv, check=True, cwd=REPO, stdout=subprocess.DEVNULL)
    (history,) = out.glob("*/history.json")
    data = json.loads(history.read_text())
    return {"params": {k: v for k, v in params.items() if k not in NODE_LATER} | {"output_dir": "<tmp>"},
            "returns": data["returns"], "successes": data["successes"],
            "weights_sha256": digest(data["final_weights"]), "weights": data["final_weights"],
            "evaluation_reward": data["evaluation"]["return"]}


def main(path: str) -> None:
    from ballcup_ros import learn
    commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=REPO, capture_output=True,
                            text=True, check=True).stdout.strip()
    dirty = bool(subprocess.run(["git", "status", "--porcelain", "ballcup_ros", "config", "data", "urdf"],
                                cwd=REPO, capture_output=True, text=True).stdout.strip())
    golden = {"recorded_at_commit": commit, "dirty": dirty, "crossing_offset": CROSSING_OFFSET,
              "power_options": POWER_OPTIONS, "baseline_options": BASELINE_OPTIONS}
    golden["learn_power_30_seed3"] = summary(learn(30, 3, "power", crossing_offset=CROSSING_OFFSET,
                                                   **POWER_OPTIONS, **NO_CATCH))
    golden["optimizers_10_seed3"] = {
        name: summary(learn(10, 3, name, crossing_offset=CROSSING_OFFSET, **NO_CATCH,
                            **(POWER_OPTIONS if name == "power" else BASELINE_OPTIONS)))
        for name in OPTIMIZERS}
    sarsa = sarsa_options()
    golden["sarsa_options"] = sarsa
    golden["learn_sarsa_20_seed3"] = summary(learn(20, 3, "sarsa", **sarsa))
    golden["learner_node"] = node_run()
    Path(path).write_text(json.dumps(golden, indent=1) + "\n")
    print(f"wrote {path} (commit {commit}{', dirty' if dirty else ''})")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else str(REPO / "test" / "golden" / "golden.json"))
