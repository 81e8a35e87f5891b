"""The pit wall: race states, the decisions open to a car, their odds by rollouts, the report."""
