"""Tire models (seed 2.2; design 02-models.md 2.2)."""
