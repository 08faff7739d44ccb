"""The simulator service: the world, its clock, and the simulated hardware's wire."""
