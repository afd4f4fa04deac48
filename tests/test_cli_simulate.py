"""``ehdjax simulate`` end to end, as a user without Python runs it."""

import subprocess
import sys

import numpy as np

from _helpers import APPARATUS_TOML

EXPERIMENT = APPARATUS_TOML + """[[run]]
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


def _write_example(tmp_path):
    (tmp_path / "exp.toml").write_text(EXPERIMENT)
    rows = ["t_s,r_um,h_nm"] + [f"{t},{r},{2500 + r * r / 35.0}"
                                for t in (0.0, 5.0, 10.0) for r in (0.0, 50.0, 100.0)]
    (tmp_path / "v137.csv").write_text("\n".join(rows) + "\n")


def test_no_plots_gives_the_same_files_and_warnings_are_one_line(tmp_path):
    _write_example(tmp_path)
    with_plots = subprocess.run(_cmd(tmp_path), capture_output=True, text=True, timeout=600)
    assert with_plots.returncode == 0, with_plots.stderr
    # The same experiment with an unknown key, which warns: one line, no file:line.
    (tmp_path / "exp.toml").write_text(EXPERIMENT.replace("[fluid]\n", "[fluid]\ncolour = 1\n"))
    cmd = _cmd(tmp_path)
    cmd[cmd.index(str(tmp_path / "out"))] = str(tmp_path / "bare")
    bare = subprocess.run(cmd + ["--no-plots"], capture_output=True, text=True, timeout=600)
    assert bare.returncode == 0, bare.stderr
    warning_lines = [ln for ln in bare.stderr.splitlines() if "warning" in ln]
    assert warning_lines == [f"ehdjax: warning: {tmp_path / 'exp.toml'}: [fluid]: unknown "
                             "key 'colour' is ignored"], bare.stderr
    assert ".py:" not in bare.stderr + with_plots.stderr and "Traceback" not in bare.stderr
    out, plain = tmp_path / "out", tmp_path / "bare"
    pngs = sorted(p.name for p in out.glob("*.png"))
    assert pngs == ["run2.png", "v137.png"] and not list(plain.glob("*.png"))
    others = sorted(p.name for p in out.iterdir() if p.suffix != ".png")
    assert others == sorted(p.name for p in plain.iterdir())
    assert "summary.csv" in others
    for name in others:
        assert (out / name).read_bytes() == (plain / name).read_bytes(), name
    # stdout holds only the result summary: one line per run and the files written
    assert len(bare.stdout.splitlines()) == 3 and "peak strain" in bare.stdout


def _kill_when(tmp_path, cmd, ready, timeout=300.0):
    """Start ``cmd``; SIGKILL it as soon as ``ready()`` holds. True if it was killed."""
    import time

    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + timeout
    try:
        while proc.poll() is None and time.monotonic() < deadline:
            if ready():
                proc.kill()
                proc.wait()
                return True
            time.sleep(0.001)
        return False
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def _partials(tmp_path):
    return [p for p in tmp_path.iterdir() if p.name.startswith(".out.partial-")]


def test_killed_run_leaves_the_folder_complete_or_absent(tmp_path):
    _write_example(tmp_path)
    out = tmp_path / "out"
    # Killed while plotting (a PNG in the temporary folder): no out folder at all.
    killed = _kill_when(tmp_path, _cmd(tmp_path),
                        lambda: any(p.glob("*.png") for p in _partials(tmp_path)))
    assert killed and not out.exists()
    # A complete folder, then a --force run killed the moment its temporary folder
    # appears: the complete folder is still there, unchanged.
    done = subprocess.run(_cmd(tmp_path), capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    assert len(before) == 7  # 2 runs x (csv, force csv, png) + summary
    for p in _partials(tmp_path):
        import shutil

        shutil.rmtree(p)
    killed = _kill_when(tmp_path, _cmd(tmp_path, "--force"), lambda: bool(_partials(tmp_path)))
    assert killed
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
