"""The charger monitor: dock boards' latches and charging status."""
