"""What the service does with a request, apart from HTTP: the costmap and planning workflows
(the routes parse, call one of these, and answer)."""
