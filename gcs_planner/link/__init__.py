"""The links to the vehicles: state machine, bring-up, transport, setpoints, lockstep, routing."""
