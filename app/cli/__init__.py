"""The `terrex` command-line tool: one module per command group, registered in `main`."""
