# Fault-injection relay (node `relay`): forwards input_topic to output_topic, dropping or delaying.
relay:
  ros__parameters:
    input_topic: /raw/joint_states
    output_topic: /joint_states
    message_type: sensor_msgs/msg/JointState   # or std_msgs/msg/Float64MultiArray, trajectory_msgs/msg/JointTrajectory, geometry_msgs/msg/PoseStamped
    drop: 0.0                  # fraction of messages dropped, [0, 1]
    delay: 0.0                 # s each forwarded message is held back (wall clock)
    seed: 0                    # seeds the drop decisions
