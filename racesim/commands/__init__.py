"""Subcommands of the `racesim` console script, one module per group (see racesim.cli)."""
