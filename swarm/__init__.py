"""Swarm-level services: the docking-request broker and the scheduler."""
