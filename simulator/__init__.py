"""The zenoh-swarm simulator: pymunk physics of Pioneer 2DX robots behind a driver key space."""
