# The simulated world (node `sim`, and ballcup_ros.sim.simulator.BallCupSim): the ball, the string,
# contacts, time steps and perturbations. The arm and its cup are config/robot.yaml's.
# Units: SI (m, kg, s, rad, N, N m). Validated at start-up by ballcup_ros.sim.config.
sim:
  ros__parameters:
    mode: lockstep              # lockstep | realtime (node only)
    robot_config: ""            # robot description file (config/robot.yaml layout); "" = the shipped arm
    seed: 0                     # seeds the perturbations below (when enabled)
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
