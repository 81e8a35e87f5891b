"""Two cars on one lap as a game: the generic Nash machinery, the lap game, the follower's response."""
