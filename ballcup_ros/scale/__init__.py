"""Scale out: sweeps of independent jobs (algorithm, seed, perturbation) on Ray, with a journal
that survives a kill and a progress line; a local Ray kept on loopback. No rclpy; Ray is
imported only when a sweep starts it."""
