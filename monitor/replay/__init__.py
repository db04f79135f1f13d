"""Replay of recorded CAN logs: log reading, the compiled block path, the
per-cycle output, summaries, verdicts against expected outcomes and plots."""
