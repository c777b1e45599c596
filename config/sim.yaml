# Parameters of the simulated robot and toy (node `sim`, and ballcup_ros.sim.simulator.BallCupSim).
# Units: SI (m, kg, s, rad, N, N m). Validated at start-up by ballcup_ros.sim.config.
sim:
  ros__parameters:
    mode: lockstep              # lockstep | realtime (node only)
    seed: 0                     # seeds the perturbations below (when enabled)
    control_period: 0.002       # s, one command per period (500 Hz)
    physics_timestep: 0.001     # s, control_period must be a whole multiple (2 ms is unstable with the stiff string)
    joint_names: [wam_j1, wam_j2, wam_j3, wam_j4, wam_j5, wam_j6, wam_j7]
    start_posture: [0.0, 0.5876, 0.0, 1.36, 0.0, -0.3207, -1.57]   # rad
    armature: [0.1, 0.1, 0.05, 0.05, 0.002, 0.002, 0.0005]        # kg m^2, reflected motor inertia
    cup:
      mass: 0.13                # kg
      inner_radius: 0.04        # m
      depth: 0.09               # m, inner depth, bottom surface to rim
      wall_thickness: 0.004     # m
      bottom_thickness: 0.01    # m
      mount_xyz: [0.0, 0.0, 0.05]               # m, cup bottom (outside) in the flange frame
      mount_rpy: [1.5707963267948966, -1.5707963267948966, 0.0]   # rad, cup axis = flange -y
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
