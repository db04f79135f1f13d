"""Activation logic: the output enums
(:mod:`.codes`, values of the DBC value tables), the thresholds
(:mod:`.config`) and the state machine (:mod:`.state_machine`)."""
