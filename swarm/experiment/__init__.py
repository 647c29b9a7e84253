"""``swarm experiment``: the paper's protocol as many real ``swarm run`` trials."""
