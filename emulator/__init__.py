"""Plant node: induction motor, power stage, encoder, current sensors, scenarios, faults, bench."""
