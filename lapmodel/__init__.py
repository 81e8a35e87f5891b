"""Everything about ONE lap: track, car, slipstream, lap optimum, Nash game, lap models."""
