"""The learning machinery every method shares: networks (batched ensembles), SAC with its
optimistic critic ensemble (`sac`), the replay buffer, episode rollouts, reward networks, and
absorbing states. It knows nothing of methods, runs or the report."""
