# Inverse-dynamics torque controller (node `torque`, and ballcup_ros.robot.dynamics.InverseDynamics).
torque:
  ros__parameters:
    mode: computed               # computed | gravity_comp
    robot_config: ""             # robot description file (config/robot.yaml layout); "" = the shipped arm
    timing: lockstep             # lockstep (answer each reference) | realtime (answer each /joint_states, watchdog)
    kp: [200.0, 300.0, 100.0, 100.0, 10.0, 10.0, 2.5]    # N m / rad
    kd: [7.0, 15.0, 5.0, 2.5, 0.3, 0.3, 0.05]            # N m s / rad
    watchdog_timeout: 0.05       # s without a fresh reference -> hold the current posture
    position_margin: 0.05        # rad: every reference is stopped this short of the URDF position limits
    qos:
      joint_states: reliable     # reliable | best_effort (a driver publishing best effort)
