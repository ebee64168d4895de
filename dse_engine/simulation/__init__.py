"""The plant and the observers run forward: deterministic trajectories, noise, lost messages, Monte Carlo."""
