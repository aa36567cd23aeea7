"""The data model every layer shares: terrain maps, runs and trajectories, robots, costs,
errors, the cell budget, maps at another resolution.

Nothing here reads files or imports torch; the io package reads and writes these types and the
model package scores them.
"""
