"""Activation logic (design 04-monitor.md 4.4, 4.5): the output enums
(:mod:`.codes`, values of the DBC value tables), the thresholds
(:mod:`.config`) and the state machine (:mod:`.state_machine`)."""
