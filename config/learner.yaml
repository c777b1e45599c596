# The learner (node `learner`): PoWER episodes over topics, recorded to MCAP.
learner:
  ros__parameters:
    episodes: 100               # learning episodes (each fed to the optimizer), the whole run's total
    seed: 0                     # seeds the run's numpy Generator (exploration); recorded in the bag
    output_dir: runs            # a new folder per run: <output_dir>/<date-time>-seed<seed>/
    use_sim: true               # true: bring up sim, dmp and torque in this process; false: use the running graph
    dmp_file: ""                # initial DMP; "" = the shipped one, imitated from the shipped demonstration
    robot_config: ""            # robot description file (config/robot.yaml layout); "" = the shipped arm
    algorithm: power            # power | reinforce | enac | erwr | fd | cmaes
    sigma: 30.0                 # exploration std (weight units), every algorithm ...
    sigma_scaling: phase        # ... divided by the phase at each basis centre (phase) or not (uniform)
    power:
      n_best: 3                 # rollouts reused by importance sampling (see docs/learning.md)
      exploration: decay        # fixed | adaptive | decay
      credit: episode           # episode | time: weight each basis by the return-to-go (docs/power.md)
      decay: 0.97               # with exploration decay: sigma = sigma0 * decay^episode (docs/learning.md)
    coupling:                   # a perceptually coupled DMP (Kober, Mohler & Peters 2008; docs/robustness.md)
      enabled: false            # true: learn the weights and coupling gains together; one episode of the initial DMP first gives the expected perception
      n_basis: 5                # phase basis functions of the gains per joint and feature
      sigma: 300.0              # exploration std of the gains (phase-scaled like the weights)
    options: "{}"               # JSON: further options of the algorithm, e.g. '{"alpha": 0.3}'
                                # (see docs/power.md, docs/baselines.md)
    crossing_offset: 0.02       # m: reward's crossing plane above the rim plane; 0.02 = the ball radius
                                # (the ball passes the rim when its lowest point does); 0 = its centre
    evaluate_final: true        # run the final mean policy once without exploration
    robot_timeout: 10.0         # s: no /joint_states at start-up, or the robot gone mid-run -> exit 1
    data_timeout: 0.5           # s without /joint_states during an episode -> the episode is aborted (robot lost)
    gap_limit: 0.1              # s: an episode whose longest data gap is longer is aborted; shorter gaps are flagged
    max_clock_skew: 0.05        # s: pose stamps this far from the joint states' clock (median arrival - stamp) abort the episode
    max_sample_age:             # s: a tick whose pose is further (stamp time) from any sample is stale: the episode is aborted
      ball: 0.05
      cup: 0.05
    health:                     # the arm's health per movement (the torque node's /torque/health), realtime runs only
      max_late_share: 0.05      # a movement with more of its ticks late or stale, or with a safety stop, is a tracking fault: aborted, retried, not learned from
      max_faults: 3             # tracking faults in a row that stop the run (exit 1; resume_from continues it)
    host_check:
      duration: 3.0             # s the arm holds its start posture before the first realtime episode, the late share measured (> health.max_late_share: exit 1); 0 = off
    qos:                        # subscription reliability: reliable | best_effort | auto (the publishers' found at start-up)
      joint_states: auto
      ball: auto                # motion capture drivers (vrpn_mocap, mocap4ros2) often publish best effort
      cup: auto
    cup_source: auto            # mocap (/cup/pose) | kinematics (from the measured joints) | auto (mocap if /cup/pose is published)
    unattended: false           # real arm: true = no operator; wait unattended_wait s after goto_start instead of asking on stdin
    unattended_wait: 10.0       # s to let the ball settle by itself in an unattended run
    batch: 1                    # explored samples per update, run at once on as many simulated robots
                                # (/robot_0, /robot_1, ...: every topic and service, tf frames prefixed); use_sim only
    record: true                # MCAP bag of every episode in the run folder
    resume_from: ""             # bag of an earlier run: continue it (its seed, algorithm, options) up to `episodes` in total
    live_view: false            # true: serve the run to Foxglove (foxglove-sdk WebSocket; docs/foxglove_layout.json)
    live_view.port: 8765        # TCP port of the live view; 0 = a free one (printed at start-up); in use -> exit 2
    live_view.host: 127.0.0.1   # bind address; anything but localhost: warned, the protocol has no authentication
