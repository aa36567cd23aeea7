"""Terrex service, command-line tool and store: thin adapters around `costmodel` and `planner`."""
