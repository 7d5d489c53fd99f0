"""xela."""
