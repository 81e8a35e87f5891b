"""The decisions: strategy interface, the single-car optimum zeta, heuristics, PPO policies."""
