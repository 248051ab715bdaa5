"""push_models."""
