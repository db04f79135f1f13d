"""`stabmon plot tires`: PNGs and CSVs of the seed 2.7-2.11 curves."""

import csv

import numpy as np
import pytest

from monitor.cli import main


def read_csv(path):
    with path.open() as fh:
        rows = list(csv.reader(fh))
    return rows[0], np.array(rows[1:], dtype=float)


@pytest.fixture(scope="module")
def out_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("tires")
    assert main(["plot", "tires", "--out", str(out), "--csv"]) == 0
    return out


@pytest.mark.parametrize("name", ["linear", "brush", "dugoff", "modified_dugoff", "magic_formula"])
def test_every_model_gets_a_png_and_three_csvs(out_dir, name):
    png = out_dir / f"tires_{name}.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and 10_000 < png.stat().st_size < 200_000
    header, data = read_csv(out_dir / f"tires_{name}_longitudinal.csv")
    assert header == ["slip_ratio [-]", "Fx/Fz at mu=0.3 [-]", "Fx/Fz at mu=0.5 [-]", "Fx/Fz at mu=1 [-]"]
    assert data[0, 0] == -1.0 and data[-1, 0] == 1.0
    header, data = read_csv(out_dir / f"tires_{name}_lateral.csv")
    assert header[0] == "slip_angle [deg]" and header[-1] == "Fy/Fz at mu=1 [-]"
    assert np.all(data[data[:, 0] > 0, 1:] < 0)  # Fy opposes alpha
    header, data = read_csv(out_dir / f"tires_{name}_combined.csv")
    assert header == ["slip_angle [deg]", "slip_ratio [-]", "Fx/Fz at mu=1 [-]", "|Fy|/Fz at mu=1 [-]"]
    assert set(data[:, 0]) == {2.0, 5.0, 10.0}


def test_csv_values_are_the_model_characteristics(out_dir):
    _, fx = read_csv(out_dir / "tires_magic_formula_longitudinal.csv")
    assert fx[:, 3].max() == pytest.approx(1.08, rel=0.01) and fx[0, 3] == pytest.approx(-0.71, rel=1e-3)
    assert fx[:, 1].max() == pytest.approx(0.3 * 1.08, rel=0.01)
    _, fy = read_csv(out_dir / "tires_brush_lateral.csv")
    assert fy[:, 1:].max(axis=0) == pytest.approx([0.3, 0.5, 1.0], rel=1e-6)  # brush saturates at mu Fz
    _, comb = read_csv(out_dir / "tires_dugoff_combined.csv")
    five = comb[comb[:, 0] == 5.0]
    at_zero = five[five[:, 1] == 0.0, 3][0]
    assert five[np.abs(five[:, 1]) > 0.5, 3].max() < at_zero  # lateral force falls with slip


def test_single_model_and_rear_axle(tmp_path):
    assert main(["plot", "tires", "--model", "modified_dugoff", "--axle", "rear", "--out", str(tmp_path)]) == 0
    assert [p.name for p in tmp_path.iterdir()] == ["tires_modified_dugoff.png"]
