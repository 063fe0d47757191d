"""`safety-demo`'s schedule (config), its steps (pipeline), the table it prints and the episodes it
picks for Rerun."""
