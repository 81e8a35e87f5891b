"""The race: SimPy simulator, scenarios, charging, logs, tournaments, replay, advice."""
