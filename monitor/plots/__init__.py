"""Figures (matplotlib, Agg backend). Units convert to deg, km/h here only."""

import matplotlib

matplotlib.use("Agg")


def write_rows(path, header, rows) -> None:
    """One CSV file: the header row, then ``rows``."""
    import csv

    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        w.writerows(rows)


def save_figure(fig, path) -> None:
    """Lay ``fig`` out, write it to ``path`` and free it."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
