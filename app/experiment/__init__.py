"""``navcoach experiment``: the paper's comparison of ddpg and ddpgfd on navcoach's worlds."""
