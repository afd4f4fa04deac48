"""``fit-modulus`` as a user runs it: a real process on the bundled example.

One full run of the example is shared by the tests that read its output (it costs about
a minute with an empty compile cache); the others are short runs that fail on purpose.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

TRUE_E, TRUE_ETA = 1.08e6, 1.5e5  # fitting/example/README.md


def _command(*args, cache: Path | None = None, **kwargs):
    env = dict(os.environ)
    if cache is not None:
        env["EHDJAX_CACHE_DIR"] = str(cache)
    return subprocess.run([sys.executable, "-m", "fitting.cli", *map(str, args)],
                          capture_output=True, text=True, timeout=900, env=env, **kwargs)


@pytest.fixture(scope="module")
def example(tmp_path_factory):
    """``fit-modulus --example`` with plots, then again with --no-plots, one cache."""
    tmp = tmp_path_factory.mktemp("example")
    cache = tmp / "jax-cache"
    plots = _command("--example", "--out", tmp / "fit", "--quiet", cache=cache)
    bare = _command("--example", "--out", tmp / "bare", "--quiet", "--no-plots", cache=cache)
    return tmp, cache, plots, bare


def test_example_fit_is_a_result_with_its_numbers(example):
    tmp, cache, run, _ = example
    assert run.returncode == 0, run.stderr
    payload = json.loads((tmp / "fit" / "fit.json").read_text())
    for key in ("model", "E_Pa", "E_Pa_stderr", "eta_s_Pa_s", "eta_s_Pa_s_stderr", "fits",
                "likelihood_ratio_p_value", "grid_n", "numerical_shift", "numerical_error",
                "noise_model_free_nm", "misfit", "valid", "h00_nm", "correlation"):
        assert key in payload, key
    assert payload["valid"] is True and payload["misfit"] is False
    assert payload["model"] == "kelvin-voigt"
    assert set(payload["fits"]) == {"elastic", "kelvin-voigt"}
    assert payload["likelihood_ratio_p_value"] < 0.05
    # The example's data come from a converged solve, independent of the fit's grid: the
    # truth within 3 standard errors.
    assert abs(payload["E_Pa"] - TRUE_E) < 3 * payload["E_Pa_stderr"]
    assert abs(payload["eta_s_Pa_s"] - TRUE_ETA) < 3 * payload["eta_s_Pa_s_stderr"]
    for name in ("profiles.png", "central_gap.png", "residuals.png", "loss.png", "report.md"):
        assert (tmp / "fit" / name).stat().st_size > 1000
    assert run.stdout.startswith("model kelvin-voigt") and "eta_s" in run.stdout
    report = (tmp / "fit" / "report.md").read_text()
    assert "Numerical check" in report and "numerical shift" in report
    # The fit's programs are kept as exported artifacts: the scan, both models'
    # Jacobians and the headline's three refined residual programs (the elastic film's
    # check is skipped here, the viscous term being decisive), and none for the plots,
    # which take the headline Jacobian program's own model; their compiled forms reach
    # the persistent cache (none holds a host callback, which would keep it out).
    exported = list((cache / "programs").glob("*.jaxexport"))
    assert len(exported) == 6, exported
    assert any(p.name.startswith("jit_call") for p in cache.iterdir())


def test_output_identical_without_plots_but_the_pictures(example):
    tmp, _, plots, bare = example
    assert bare.returncode == 0, bare.stderr
    assert sorted(p.name for p in (tmp / "bare").iterdir()) == ["fit.json", "report.md"]

    def without_timing(path):
        d = json.loads(path.read_text())
        for key in ("wall_time_s", "timing_s"):
            d.pop(key)
        return d

    assert without_timing(tmp / "fit" / "fit.json") == without_timing(tmp / "bare" / "fit.json")

    def same(text):  # but the picture links and the run's own time ("took ... s")
        return [line for line in text.splitlines() if ".png" not in line and "took " not in line]

    assert same((tmp / "fit" / "report.md").read_text()) == same(
        (tmp / "bare" / "report.md").read_text())
    assert same(plots.stdout) == same(bare.stdout)


def test_refuses_to_overwrite_and_force_replaces(example, tmp_path):
    tmp, cache, _, _ = example
    again = _command("--example", "--out", tmp / "fit", "--quiet", cache=cache)
    assert again.returncode == 2 and "--force" in again.stderr
    assert "Traceback" not in again.stderr
    # --force replaces the folder whole: a file of the old one does not survive.
    out = tmp_path / "forced"
    out.mkdir()
    (out / "old.txt").write_text("old")
    forced = _command("--example", "--out", out, "--quiet", "--no-plots", "--force",
                      "--no-numerical-check", cache=cache)
    assert forced.returncode == 0, forced.stderr
    assert sorted(p.name for p in out.iterdir()) == ["fit.json", "report.md"]


def test_names_that_spell_nan_or_infinity_are_written_as_they_are(example, tmp_path):
    # fit.json's non-finite numbers become null by value, not by editing the JSON text:
    # an experiment in a folder "NaNoGel" with a run named "Infinity-v69" keeps both.
    _, cache, _, _ = example
    example_dir = Path(__file__).resolve().parents[1] / "fitting" / "example"
    folder = tmp_path / "NaNoGel"
    folder.mkdir()
    for name in ("v137.csv", "v355.csv"):
        shutil.copy(example_dir / name, folder / name)
    shutil.copy(example_dir / "v69.csv", folder / "Infinity-v69.csv")
    toml = (example_dir / "experiment.toml").read_text().replace('"v69.csv"',
                                                                   '"Infinity-v69.csv"')
    (folder / "experiment.toml").write_text(toml)
    run = _command(folder / "experiment.toml", "--out", tmp_path / "out", "--quiet",
                   "--no-plots", "--no-numerical-check", cache=cache)
    assert run.returncode == 0, run.stderr
    payload = json.loads((tmp_path / "out" / "fit.json").read_text())
    assert payload["experiment"] == str(folder / "experiment.toml")
    assert set(payload["h00_nm"]) == {"Infinity-v69", "v137", "v355"}
    assert "NaNoGel" in (tmp_path / "out" / "report.md").read_text()


def test_killed_run_leaves_old_result_or_nothing(example, tmp_path):
    # Kill fit-modulus (SIGKILL) the moment its temporary folder appears, i.e. while it
    # writes: the result folder must be absent (new) or the complete old one (--force).
    tmp, cache, _, _ = example
    for existing in (False, True):
        out = tmp_path / f"killed{int(existing)}"
        if existing:
            out.mkdir()
            (out / "fit.json").write_text("{}")
            (out / "report.md").write_text("old")
        env = dict(os.environ, EHDJAX_CACHE_DIR=str(cache))
        child = subprocess.Popen([sys.executable, "-m", "fitting.cli", "--example", "--out",
                                  str(out), "--quiet", "--force", "--no-numerical-check"],
                                 env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        deadline = time.monotonic() + 600
        while time.monotonic() < deadline and child.poll() is None:
            if any(p.name.startswith(f".{out.name}.partial-") for p in tmp_path.iterdir()):
                child.send_signal(signal.SIGKILL)
                break
            time.sleep(0.005)
        child.wait()
        assert child.returncode == -signal.SIGKILL, "the run ended before it could be killed"
        if existing:
            assert sorted(p.name for p in out.iterdir()) == ["fit.json", "report.md"]
            assert (out / "report.md").read_text() == "old"
        else:
            assert not out.exists()


def test_ctrl_c_says_so_in_one_line_and_leaves_the_old_result(example, tmp_path):
    # SIGINT while the fit runs: one line, exit 130, no traceback, the old folder as it
    # was (the programs still being built in the background do not keep it running on).
    tmp, cache, _, _ = example
    out = tmp_path / "interrupted"
    out.mkdir()
    (out / "report.md").write_text("old")
    env = dict(os.environ, EHDJAX_CACHE_DIR=str(cache))
    # A shell's background job ignores SIGINT, and a child inherits that: the child
    # puts Python's own handler back first (no preexec_fn: a fork of a JAX process).
    start = ("import runpy, signal, sys; signal.signal(signal.SIGINT, "
             "signal.default_int_handler); sys.argv[0] = 'fit-modulus'; "
             "runpy.run_module('fitting.cli', run_name='__main__')")
    child = subprocess.Popen(
        [sys.executable, "-c", start, "--example", "--out", str(out), "--force"],
        env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    first = child.stderr.readline()  # "fitting ...": the fit has begun
    assert first.startswith("fitting "), first
    child.send_signal(signal.SIGINT)
    rest = child.communicate(timeout=300)[1]
    assert child.returncode == 130, first + rest
    assert "Traceback" not in rest and ".py:" not in rest, rest
    assert rest.strip().splitlines()[-1] == f"fit-modulus: interrupted; {out} left as it was"
    assert sorted(p.name for p in out.iterdir()) == ["report.md"]
    assert (out / "report.md").read_text() == "old"
    assert not any(p.name.startswith(f".{out.name}.partial-") for p in tmp_path.iterdir())


def test_not_converged_is_exit_1_and_says_so_first(example, tmp_path):
    _, cache, _, _ = example
    run = _command("--example", "--out", tmp_path / "o", "--quiet", "--no-plots",
                   "--max-iterations", "1", "--elastic", cache=cache)
    assert run.returncode == 1, run.stderr
    assert run.stdout.startswith("NOT A RESULT")
    assert "(not a result)" in run.stdout.splitlines()[2]
    payload = json.loads((tmp_path / "o" / "fit.json").read_text())
    assert payload["valid"] is False and payload["converged"] is False


@pytest.mark.parametrize(
    "args, fragment",
    [
        (["missing.toml"], "missing.toml"),
        (["--example", "--grid-n", "0"], "--grid-n"),
        (["--example", "--fix-young-modulus"], "--young-modulus-start-Pa"),
        (["--example", "--young-modulus-start-Pa", "-3"], "positive"),
        (["--example", "--elastic", "--kelvin-voigt"], "not allowed with"),
        (["--example", "--elastic", "--fix-solid-viscosity"], "--elastic"),
        ([], "--example"),
    ],
)
def test_bad_input_exit_2(tmp_path, args, fragment):
    out = tmp_path / "o"
    run = _command(*args, "--out", out, cwd=tmp_path)
    assert run.returncode == 2, run.stderr
    assert fragment in run.stderr
    assert "Traceback" not in run.stderr
    assert not out.exists()
