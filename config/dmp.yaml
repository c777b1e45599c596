# Trajectory node (node `dmp`): streams the DMP reference one control tick at a time.
dmp:
  ros__parameters:
    dmp_file: ""                 # DMP file (YAML/JSON from `fit`); "" = the shipped initial DMP
    robot_config: ""             # robot description file (config/robot.yaml layout); "" = the shipped arm
    settle_time: 1.0             # s of holding the final posture after a movement, before "done"
    goto_velocity_fraction: 0.3  # goto_start peak joint speed as a fraction of the URDF velocity limit
    goto_min_duration: 1.0       # s, shortest goto_start motion
    position_margin: 0.05        # rad kept free of the URDF position limits: a movement reaching closer is refused
    velocity_margin: 0.9         # a movement whose reference exceeds this fraction of a joint's URDF velocity limit is refused
                                 # (tracking overshoots on a real arm must stay below the torque node's safety stop)
    state_timeout: 1.0           # s without /joint_states (wall clock) during a motion -> the motion is aborted (never resumed)
    max_stamp_step: 0.05         # s: a /joint_states stamp this far after the previous aborts the motion (a clock jump, lost states)
    qos:
      joint_states: reliable     # reliable | best_effort (a driver publishing best effort)
      poses: auto                # /ball/pose and /cup/pose: reliable | best_effort | auto (the publishers' at start-up,
                                 # best_effort - which takes either - when none is found)
    coupling:                    # the poses a catch (config/catch.yaml) or a perceptually coupled DMP runs on
      perception: true           # take /ball/pose and /cup/pose; false: plain DMPs only (a coupled start is refused),
                                 # no pose takes in the control loop (the learner's embedded sim, when not coupled)
      sync: auto                 # same_stamp (lockstep sim: the poses of the state's stamp) | latest (mocap at its own rate)
                                 # | auto (same_stamp when the poses carry the starting state's stamp, else latest)
      wait: 1.0                  # s a state waits for its poses (same_stamp) before the movement is aborted
      max_age: 0.1               # s: latest poses stamped this long before the state abort the movement (a few
                                 # mocap frames lost to an occlusion or a loaded host are held over)
    cup_source: mocap            # mocap (/cup/pose) | kinematics (the cup from the answered state's joints): for a catch
                                 # or a coupled movement on a robot without cup mocap
