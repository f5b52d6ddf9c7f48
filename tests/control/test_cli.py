import json

import numpy as np
import pytest

from vservo.servo.app.cli import main


def _run(capsys, argv):
    rc = main(argv)
    out, err = capsys.readouterr()
    return rc, out, err


@pytest.fixture
def path_csv(tmp_path):
    f = tmp_path / "path.csv"
    u = np.linspace(0, 7, 60)
    f.write_text("x,y\n" + "\n".join(f"{x:.6f},{0.5 * np.sin(1.3 * x):.6f}" for x in u) + "\n")
    return f


def test_profile_json_outputs_and_exit_codes(capsys, tmp_path, path_csv):
    out_csv, png = tmp_path / "prof.csv", tmp_path / "prof.png"
    rc, out, _ = _run(
        capsys,
        [
            "profile",
            "--path",
            str(path_csv),
            "--at-max",
            "1",
            "--ar-max",
            "1.5",
            "--v-max",
            "1.2",
            "--wheel",
            "0.05,0.3,40",
            "--out",
            str(out_csv),
            "--plot",
            str(png),
            "--json",
        ],
    )
    assert rc == 0
    d = json.loads(out)
    for key in ("feasible", "traversal_time_s", "turning_points_u", "max_ellipse_ratio", "max_speed", "compute_time_s"):
        assert key in d
    assert d["feasible"] is True and d["max_ellipse_ratio"] <= 1 + 1e-6 and d["max_speed"] <= 1.2 + 1e-9
    assert len(d["turning_points_u"]) >= 2
    header = out_csv.read_text().splitlines()[0].split(",")
    assert header[:8] == ["u", "s", "x", "y", "kappa", "v", "u_dot", "t"]
    assert png.stat().st_size > 1000
    # infeasible -> 1, JSON says so
    rc, out, _ = _run(
        capsys, ["profile", "--path", str(path_csv), "--at-max", "1", "--ar-max", "1.5", "--v-start", "5", "--json"]
    )
    assert rc == 1 and json.loads(out)["feasible"] is False and "u=" in json.loads(out)["reason"]
    # bad input -> 2, one line naming the problem
    bad = tmp_path / "bad.csv"
    bad.write_text("x,y\n0,0\n1,oops\n2,1\n")
    rc, out, err = _run(capsys, ["profile", "--path", str(bad), "--at-max", "1", "--ar-max", "1.5", "--json"])
    assert rc == 2 and json.loads(out)["error"]["code"] == 2  # CLI.md: with --json, one error object on stdout
    assert "row 3, column 'y'" in err and len(err.strip().splitlines()) == 1
    rc, _, err = _run(capsys, ["profile", "--path", str(path_csv), "--at-max", "-1", "--ar-max", "1.5"])
    assert rc == 2 and "--at-max" in err


def test_track_json_and_outputs(capsys, tmp_path):
    rc, out, _ = _run(
        capsys, ["track", "--trajectory", "figure8", "--controller", "mpc", "--json", "--out", str(tmp_path / "run")]
    )
    assert rc == 0
    d = json.loads(out)
    for key in ("rms_position_error_m", "max_position_error_m", "rms_heading_error_rad", "step_time_us_median"):
        assert key in d
    assert d["steady_state_max_position_error_m"] < 1e-3
    log = (tmp_path / "run" / "log.csv").read_text().splitlines()
    assert log[0].startswith("step,t,x,y,phi") and len(log) == 1 + 910
    assert (tmp_path / "run" / "tracking.png").stat().st_size > 1000
    rc, _, err = _run(capsys, ["track", "--trajectory", "nosuch", "--controller", "mpc"])
    assert rc == 2 and "--trajectory" in err


def test_profile_output_can_be_tracked(capsys, tmp_path, path_csv):
    prof = tmp_path / "prof.csv"
    assert (
        _run(
            capsys,
            [
                "profile",
                "--path",
                str(path_csv),
                "--at-max",
                "0.5",
                "--ar-max",
                "0.5",
                "--v-max",
                "0.8",
                "--out",
                str(prof),
            ],
        )[0]
        == 0
    )
    rc, out, _ = _run(capsys, ["track", "--trajectory", str(prof), "--controller", "qp", "--ts", "0.033", "--json"])
    assert rc == 0
    assert json.loads(out)["max_position_error_m"] < 5e-3
