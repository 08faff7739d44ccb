"""The hardware boundary: real drivers and their simulated twins behind the same interfaces."""
