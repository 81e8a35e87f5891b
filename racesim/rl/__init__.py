"""PPO against an opponent pool: the race as RL environments, the pool, training, checkpoints."""
