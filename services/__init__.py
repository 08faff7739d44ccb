"""The vehicle services: one folder, one process each; they meet only on the bus."""
