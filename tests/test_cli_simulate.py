"""``ehdjax simulate`` end to end, as a user without Python runs it."""

import subprocess
import sys

import numpy as np

EXPERIMENT = """[fluid]
viscosity_Pa_s = 0.2
[sphere]
radius_m = 0.0175
[spring]
stiffness_N_per_m = 165.3
[film]
poisson_ratio = 0.5
[[run]]
velocity_nm_per_s = 137.0
profiles = "v137.csv"
[[run]]
velocity_nm_per_s = 355.0
initial_gap_nm = 2500
duration_s = 10
"""


def _cmd(tmp_path, *extra):
    return [sys.executable, "-m", "ehdjax.cli", "simulate", str(tmp_path / "exp.toml"),
            "--young-modulus-Pa", "1.08e6", "--out", str(tmp_path / "out"), "--quiet",
            "--grid-n", "61", *extra]


def test_simulate_writes_every_point_and_refuses_overwrite(tmp_path):
    (tmp_path / "exp.toml").write_text(EXPERIMENT)
    rows = ["t_s,r_um,h_nm"] + [f"{t},{r},{2500 + r * r / 35.0}"
                                for t in (0.0, 5.0, 10.0) for r in (0.0, 50.0, 100.0)]
    (tmp_path / "v137.csv").write_text("\n".join(rows) + "\n")
    run = subprocess.run(_cmd(tmp_path), capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr
    out = tmp_path / "out"
    data = np.loadtxt(out / "v137.csv", delimiter=",", skiprows=1)
    assert data.shape == (9, 3)  # one row per measured point
    # At t = 0 the gap is the undeformed sphere: h00 + r^2/(2R) exactly.
    first = data[data[:, 0] == 0.0]
    assert np.allclose(first[:, 2], 2500 + first[:, 1] ** 2 / 35.0, atol=1e-6)
    assert np.all(data[data[:, 0] == 10.0][:, 2] < 2500)  # the gap closes
    force = np.loadtxt(out / "v137.force.csv", delimiter=",", skiprows=1)
    assert force.shape[1] == 4 and np.all(np.diff(force[:, 1]) > 0)
    assert (out / "run2.csv").exists() and (out / "run2.png").stat().st_size > 1000
    again = subprocess.run(_cmd(tmp_path), capture_output=True, text=True, timeout=600)
    assert again.returncode == 2 and "--force" in again.stderr


def test_simulate_bad_input_exit_2(tmp_path):
    (tmp_path / "exp.toml").write_text(EXPERIMENT.replace("0.2", "-0.2", 1))
    run = subprocess.run(_cmd(tmp_path), capture_output=True, text=True, timeout=120)
    assert run.returncode == 2
    assert "viscosity_Pa_s" in run.stderr and "Traceback" not in run.stderr
    assert not (tmp_path / "out").exists()
