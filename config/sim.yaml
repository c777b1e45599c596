# The simulated world (node `sim`, and ballcup_ros.sim.simulator.BallCupSim): the ball, the string,
# contacts, time steps and perturbations; the timing of the node's hardware mode (hardware.*) and
# the rate of its 3D scene for Foxglove and RViz (scene.*).
# The arm and its cup are config/robot.yaml's.
# Units: SI (m, kg, s, rad, N, N m). Validated at start-up by ballcup_ros.sim.config.
sim:
  ros__parameters:
    mode: lockstep              # lockstep | realtime | hardware (node only)
    #   lockstep: one control period per command received, every message of a step stamped with
    #             the sim's exact clock, /ball/pose and /cup/pose at every step (deterministic)
    #   realtime: a 500 Hz wall-clock timer, zero-order hold of the last command, stamps as lockstep
    #   hardware: realtime's timer and hold, timed like a real arm driver plus motion capture
    #             (hardware.* below): /joint_states stamped with the node's ROS clock plus jitter;
    #             /ball/pose and /cup/pose (QoS best effort) from a timer of their own, late, some
    #             lost; /clock stays the physics' simulated time
    robot_config: ""            # robot description file (config/robot.yaml layout); "" = the shipped arm
    seed: 0                     # seeds the perturbations below (when enabled) and, apart, hardware.* draws
    control_period: 0.002       # s, one command per period (500 Hz)
    physics_timestep: 0.001     # s, control_period must be a whole multiple (2 ms is unstable with the stiff string)
    start_posture: [0.0, 0.5876, 0.0, 1.36, 0.0, -0.3207, -1.57]   # rad
    ball:
      radius: 0.02              # m
      mass: 0.02                # kg
    string:
      length: 0.40              # m, anchor (cup bottom) to ball centre
      stiffness: 2000.0         # N/m when taut
      damping: 2.0              # N s/m when taut
    contact:
      restitution: 0.5          # ball-cup coefficient of restitution, [0, 1)
      friction: 0.6             # ball-cup sliding friction coefficient
      timeconst: 0.004          # s, contact stiffness time constant
    perturbation:               # seeded episode-to-episode variations, off by default
      enabled: false
      ball_start_std: 0.005     # m, std of the ball's horizontal start offset (it starts swinging)
      string_length_std: 0.005  # m
      ball_mass_std: 0.1        # relative std of the ball mass
      joint_position_noise_std: 0.0005   # rad, white noise on measured joint positions
      joint_velocity_noise_std: 0.005    # rad/s, white noise on measured joint velocities
      command_delay_max: 1      # control periods; each episode draws a delay in 0..max
      distribution: normal      # normal | uniform: ball start, string length, ball mass (same stds)
      pose_noise_std: 0.0       # m, white noise on the measured ball and rim positions (/ball/pose, /cup/pose)
      pose_delay_max: 0         # control periods; each episode draws how old those are, in 0..max
      pose_loss: 0.0            # fraction of ticks whose ball and rim sample is lost (the last one repeats)
    hardware:                   # mode hardware only; jitter and loss drawn from generators seeded by seed
      stamp_jitter: 0.0002      # s, std of the Gaussian jitter on every /joint_states and mocap stamp
      mocap_rate: 200.0         # Hz, motion capture samples (real systems: 100-360 Hz)
      mocap_latency: 0.003      # s from a capture to its publication (sent at the next tick after that)
      mocap_loss: 0.01          # fraction of mocap samples lost, per body, in [0, 0.5]
      state_loss: 0.0           # fraction of /joint_states lost, in [0, 0.5]
    scene:                      # node only: the arm, cup, ball and string for Foxglove and RViz
      tf_every: 10              # control ticks between two /tf and /scene/markers (10 = 50 Hz), each
      #                           stamped as that tick's /joint_states, published after it; 0 = neither.
      #                           /tf_static (the world -> base_link mount) and /robot_description (the
      #                           URDF) are latched, published once at start-up whatever this is
      frame_prefix: ""          # prefix of every frame id it publishes (poses, /tf, markers), e.g.
      #                           "robot_0/" for robot 0 of several on one /tf; "" = world, base_link, ...
