"""hw_interface package."""
