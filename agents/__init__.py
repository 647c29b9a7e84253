"""zenoh-swarm agents: one per robot; they know only the robot's key space."""
