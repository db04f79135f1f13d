"""Figures (matplotlib, Agg backend). Units convert to deg, km/h here only."""

import matplotlib

matplotlib.use("Agg")
