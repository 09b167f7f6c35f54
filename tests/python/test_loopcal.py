"""The Python package against the command line (exchange format "Python package").

Run by `.ci/run` in a fresh virtual environment after `pip install .`; the command-line
binary is `LOOPCAL_BIN` or `target/release/loopcal`.
"""

import csv
import json
import os
import pathlib
import subprocess

import numpy as np
import pytest

import loopcal

ROOT = pathlib.Path(__file__).resolve().parents[2]
SETUP = ROOT / "examples" / "puma560" / "setup.toml"
BIN = pathlib.Path(os.environ.get("LOOPCAL_BIN", ROOT / "target" / "release" / "loopcal"))


def cli(*args):
    """Runs the command line; returns (exit status, stdout, stderr)."""
    if not BIN.exists():
        pytest.fail(f"the loopcal binary is not at {BIN}: build it (cargo build --release) or set LOOPCAL_BIN")
    p = subprocess.run([str(BIN), *map(str, args)], capture_output=True, text=True)
    return p.returncode, p.stdout, p.stderr


def arrays(path):
    rows = list(csv.DictReader(open(path)))
    q = [[float(r[f"q{i}"]) for i in range(1, 7)] for r in rows]
    xyz = [[float(r[c]) for c in "xyz"] for r in rows]
    return q, xyz


def estimates(result):
    return {p["name"]: p["estimate"] for p in result["parameters"]}


def test_bundled_example_matches_the_command_line(tmp_path):
    code, out, _ = cli("calibrate", SETUP, "--out", tmp_path / "cli", "--json")
    assert code == 0
    want = estimates(json.loads(out))
    by_file = loopcal.calibrate(str(SETUP))
    q, xyz = arrays(SETUP.parent / "calibration.csv")
    vq, vxyz = arrays(SETUP.parent / "validation.csv")
    by_arrays = loopcal.calibrate_arrays(SETUP, q, xyz, validation=(vq, vxyz))
    for got in (estimates(by_file), estimates(by_arrays)):
        assert got.keys() == want.keys()
        for name, v in want.items():
            assert abs(got[name] - v) <= 1e-12 * max(abs(v), 1e-3), (name, got[name], v)
    assert by_arrays["validation"]["rms_after"] == pytest.approx(by_file["validation"]["rms_after"], rel=1e-12)
    a = by_file["arrays"]
    assert isinstance(a["estimate"], np.ndarray) and a["covariance"].shape == (len(a["names"]),) * 2
    assert np.allclose(np.sqrt(np.diag(a["covariance"])), a["std"], rtol=1e-12)


def test_lists_and_numpy_arrays_give_the_same_answer():
    q, xyz = arrays(SETUP.parent / "calibration.csv")
    a = loopcal.calibrate_arrays(SETUP, q, xyz)
    b = loopcal.calibrate_arrays(SETUP, np.array(q), np.array(xyz, dtype=np.float32).astype(np.float64))
    c = loopcal.calibrate_arrays(SETUP, np.array(q), np.array(xyz))
    assert np.array_equal(a["arrays"]["estimate"], c["arrays"]["estimate"])
    assert np.allclose(a["arrays"]["estimate"], b["arrays"]["estimate"], atol=1e-6)


def test_out_writes_the_command_files_that_read_back(tmp_path):
    q, xyz = arrays(SETUP.parent / "calibration.csv")
    r = loopcal.calibrate_arrays(SETUP, q, xyz, out=tmp_path)
    for f in ["result.json", "calibrated.toml", "errors.csv", "report.html", "calibration.csv"]:
        assert (tmp_path / f).exists(), f
    # calibrated.toml holds the estimates: as a nominal model it has the fit's error.
    again = loopcal.calibrate(tmp_path / "calibrated.toml")
    assert again["calibration"]["rms_before"] == pytest.approx(r["calibration"]["rms_after"], rel=1e-9)


def bad_setups(tmp):
    """Bad inputs of the command's catalogue: (name, setup path)."""
    text = SETUP.read_text()
    data = (SETUP.parent / "calibration.csv").read_text().splitlines()
    cases = {}

    def case(name, setup_text, csv_lines=None):
        d = tmp / name
        d.mkdir()
        (d / "setup.toml").write_text(setup_text)
        if csv_lines is not None:
            (d / "calibration.csv").write_text("\n".join(csv_lines) + "\n")
            (d / "validation.csv").write_text((SETUP.parent / "validation.csv").read_text())
        cases[name] = d / "setup.toml"

    case("missing_setup", text)
    (tmp / "missing_setup" / "setup.toml").unlink()
    case("malformed_toml", text.replace("[measurement]", "[measurement"), data)
    case("unknown_kind", text.replace('kind = "position"', 'kind = "telepathy"'), data)
    case("nan", text, data[:5] + [",".join(["6"] + ["nan"] * 9)] + data[6:])
    case("missing_column", text, [",".join(c for c in data[0].split(",") if c != "q3")] + [
        ",".join(v for i, v in enumerate(row.split(",")) if i != 3) for row in data[1:]
    ])
    case("wrong_column_count", text, data[:3] + [data[3] + ",1.0"] + data[4:])
    case("missing_data_file", text)
    return cases


def test_bad_inputs_raise_input_error_with_the_command_message(tmp_path):
    for name, setup in bad_setups(tmp_path).items():
        code, _, err = cli("calibrate", setup, "--out", tmp_path / f"{name}-out")
        assert code == 2, (name, err)
        message = err.strip().splitlines()[-1]
        assert message.startswith("error: "), (name, err)
        with pytest.raises(loopcal.InputError) as e:
            loopcal.calibrate(setup)
        assert str(e.value) == message[len("error: "):], name
        assert isinstance(e.value, ValueError)


def test_bad_arrays_name_the_array_and_field():
    q, xyz = arrays(SETUP.parent / "calibration.csv")
    cases = [
        ((q, [r[:2] for r in xyz]), "measured: row 1: 2 values, but a `position` measurement needs 3 (x, y, z)"),
        (([r[:5] for r in q], xyz), "q: row 1: 5 values, but the setup's robot needs 6"),
        ((q[:5], xyz), "measured: 100 rows, but `q` has 5"),
        ((q, [[float("nan")] * 3] + xyz[1:]), "measured, row 1, column `x`: `NaN` is not a finite number"),
        ((q, "xyz"), "measured: give a 2-D array"),
        ((np.array([["a"] * 6] * len(q)), xyz), "q: give a 2-D array"),
    ]
    for args, want in cases:
        with pytest.raises(loopcal.InputError) as e:
            loopcal.calibrate_arrays(SETUP, *args)
        assert want in str(e.value), (want, str(e.value))
    with pytest.raises(loopcal.InputError, match="cannot read file"):
        loopcal.calibrate_arrays(ROOT / "no-such-setup.toml", q, xyz)
    with pytest.raises(loopcal.InputError, match="validation: give a"):
        loopcal.calibrate_arrays(SETUP, q, xyz, validation=q)


def test_an_unsolvable_problem_raises_solve_error():
    q, xyz = arrays(SETUP.parent / "calibration.csv")
    with pytest.raises(loopcal.SolveError, match="too few poses"):
        loopcal.calibrate_arrays(SETUP, q[:3], xyz[:3])


def test_simulate_and_index_match_the_commands(tmp_path):
    s = loopcal.simulate(ROOT / "examples" / "puma560" / "nominal.toml", 60, 7, tmp_path / "py")
    code, out, _ = cli("simulate", ROOT / "examples" / "puma560" / "nominal.toml", "--poses", 60, "--seed", 7,
                       "--out", tmp_path / "cli", "--json")
    assert code == 0
    c = json.loads(out)
    assert {k: s[k] for k in ("calibration_poses", "validation_poses", "seed")} == {
        k: c[k] for k in ("calibration_poses", "validation_poses", "seed")
    }
    assert (tmp_path / "py" / "calibration.csv").read_text() == (tmp_path / "cli" / "calibration.csv").read_text()
    assert loopcal.calibrate(s["setup"])["converged"]
    mech = ROOT / "examples" / "mechanisms" / "serial_full_pose.toml"
    code, out, _ = cli("index", mech, "--json", "--parameters", 30)
    assert loopcal.index(mech, 30) == json.loads(out)


def test_functions_have_examples_in_their_docstrings_that_run(tmp_path, monkeypatch):
    import doctest

    for f in (loopcal.calibrate, loopcal.calibrate_arrays, loopcal.simulate, loopcal.index):
        assert "Example" in f.__doc__ and ">>>" in f.__doc__, f.__name__
    # Run from a copy of the examples, so that `simulate`'s "sim" folder lands in tmp.
    import shutil

    shutil.copytree(ROOT / "examples", tmp_path / "examples")
    monkeypatch.chdir(tmp_path)
    for f in (loopcal.calibrate, loopcal.calibrate_arrays, loopcal.simulate, loopcal.index):
        test = doctest.DocTestParser().get_doctest(f.__doc__, {}, f.__name__, None, 0)
        runner = doctest.DocTestRunner()
        runner.run(test)
        assert runner.summarize(verbose=False).failed == 0, f.__name__


def test_ctrl_c_interrupts_a_long_call(tmp_path):
    """SIGINT during a long call (a 2,000,000-pose simulation, several seconds) raises
    KeyboardInterrupt at once: the wait checks for signals every 50 ms."""
    import signal
    import sys
    import time

    code = "import loopcal, sys; loopcal.simulate(sys.argv[1], 2000000, 1, sys.argv[2])"
    p = subprocess.Popen(
        [sys.executable, "-c", code, str(ROOT / "examples" / "puma560" / "nominal.toml"), str(tmp_path / "big")],
        stderr=subprocess.PIPE,
        text=True,
    )
    time.sleep(1.0)
    t0 = time.time()
    p.send_signal(signal.SIGINT)
    err = p.communicate(timeout=60)[1]
    assert time.time() - t0 < 2.0, "the interrupt was not taken at once"
    assert "KeyboardInterrupt" in err, err
