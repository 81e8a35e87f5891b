"""PPO policies trained against an opponent pool."""
