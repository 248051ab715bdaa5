"""push_planner."""
