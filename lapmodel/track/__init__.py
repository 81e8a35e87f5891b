"""A circuit: its files, its spatial grid, its measurement points and its picture."""
