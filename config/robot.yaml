# The robot the whole graph shares (sim, torque, dmp, learner): its description file and what
# the URDF cannot say - the reflected motor inertia and the tool (the cup) with the ball hanging
# from it. On a real arm, measure these (docs/architecture.md). Units: SI (m, kg, rad).
# Validated by ballcup_ros.robot.description.
robot:
  ros__parameters:
    urdf: ""                    # robot description file; "" = the shipped urdf/wam7.urdf
    armature: [0.1, 0.1, 0.05, 0.05, 0.002, 0.002, 0.0005]   # kg m^2 per joint, URDF order
    cup:                        # the tool, mounted on the `flange` link
      mass: 0.13                # kg
      inner_radius: 0.04        # m
      depth: 0.09               # m, inner depth, bottom surface to rim
      wall_thickness: 0.004     # m
      bottom_thickness: 0.01    # m
      mount_xyz: [0.0, 0.0, 0.05]               # m, cup bottom (outside) in the flange frame
      mount_rpy: [1.5707963267948966, -1.5707963267948966, 0.0]   # rad, cup axis = flange -y
    ball_mass: 0.02             # kg, the ball hanging from the cup, as the controller's model holds it
