"""aMussel agents: many simulated aMussels in one process, each with its own identity."""
