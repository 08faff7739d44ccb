"""The shore operator dashboard (rerun)."""
