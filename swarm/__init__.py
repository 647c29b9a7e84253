"""zenoh-swarm: cooperatively learning robots over Eclipse Zenoh (shared layer)."""

__version__ = "0.1.0"
