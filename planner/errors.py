"""The one error the planner raises for bad input."""


class PlanningError(ValueError):
    """A planning request that cannot be served as asked (bad costmap, option, start or goal).

    "No path exists" is not an error: it is a :class:`planner.PlannedPath` with ``found=False``.
    """
