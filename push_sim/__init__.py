"""push_sim."""
