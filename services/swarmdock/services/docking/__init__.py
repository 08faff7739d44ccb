"""The docking service: state machine, visual-servoing guidance, pan alignment, safety."""
