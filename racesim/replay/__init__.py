"""Watching a race or a lap: Rerun recordings, car motion, colours, plots, run outputs."""
