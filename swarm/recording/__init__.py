"""Recording sessions: an append-only, crash-safe log of every sample of a world."""
