"""The command line: tables printed, bad input as one line and a non-zero exit."""

import subprocess
import sys

import pytest

from gaitkit.cli import main


def test_model_prints_the_dof_and_segment_tables(capsys):
    assert main(["model"]) == 0
    out = capsys.readouterr().out
    assert "knee_angle_r" in out and "hip_flexion_l" in out and "L18" in out
    assert "74.97" in out and "36 active" in out


def test_model_for_another_subject(capsys):
    assert main(["model", "--height", "1.60", "--mass", "60"]) == 0
    assert "body mass 60.00 kg" in capsys.readouterr().out


@pytest.mark.parametrize("argv, needle", [
    (["model", "--height", "-1"], "--height must be a positive finite number, got '-1'"),
    (["model", "--mass", "nan"], "--mass must be a positive finite number, got 'nan'"),
    (["model", "--height", "4"], "height 4.0 m is outside"),
    (["model", "--preset", "run"], "unknown preset 'run'"),
    (["dance"], "invalid choice: 'dance'"),
])
def test_bad_input_is_one_line_and_exit_2(argv, needle, capsys):
    with pytest.raises(SystemExit) as exc:
        sys.exit(main(argv))
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert needle in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_console_script_has_no_traceback():
    proc = subprocess.run([sys.executable, "-m", "gaitkit.cli", "model", "--height", "0"],
                          capture_output=True, text=True)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr and "gaitkit: error" in proc.stderr
