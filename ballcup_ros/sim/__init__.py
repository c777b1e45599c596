"""The simulated robot: the MuJoCo scene built from the robot description and the toy."""
