"""The race: SimPy simulator, scenarios, charging, logs, tournaments, replay and advice.

Importing racesim registers the race environment ``racesim/Race-v0`` with Gymnasium as soon
as Gymnasium is loaded (racesim/rl/gym_registration.py), without loading it here.
"""

from racesim.rl.gym_registration import register_when_gymnasium_loads

register_when_gymnasium_loads()
