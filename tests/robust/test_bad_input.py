"""Every subcommand, hostile input: the exit code of shared/CLI.md, one line naming the input, no
traceback, no NumPy repr; with ``--json`` one JSON error object on stdout; nothing written.

Each case: (id, arguments with ``{name}`` placeholders for the files of ``conftest.files``,
expected exit code, the input the message must name). Every case runs with and without ``--json``.
"""

from __future__ import annotations

import json
import shlex
from pathlib import Path

import pytest
from _robust import vservo

# fmt: off
CASES = [
    # ------------------------------------------------------------------ the command line itself
    ("no-such-command", "bogus", 2, "COMMAND"),
    ("unknown-option", "scenes --bogus", 2, "--bogus"),
    ("missing-required", "profile --at-max 1 --ar-max 1", 2, "--path"),
    ("bad-int", "teach --out {tmp}/o --max-steps x", 2, "--max-steps"),
    # ------------------------------------------------------------------ snapshot
    ("snapshot-pose-two-numbers", "snapshot --pose 1,2 --out {tmp}/a.png", 2, "--pose"),
    ("snapshot-pose-nan", "snapshot --pose nan,0,0 --out {tmp}/a.png", 2, "--pose"),
    ("snapshot-pose-off-map", "snapshot --pose -9,9,0 --out {tmp}/a.png", 2, "--pose"),
    ("snapshot-pose-in-wall", "snapshot --pose 3.0,0,0 --out {tmp}/a.png", 2, "--pose"),
    ("snapshot-out-not-image", "snapshot --out {tmp}/a.txt", 2, "--out"),
    ("snapshot-out-missing-folder", "snapshot --out {tmp}/missing/a.png", 2, "--out"),
    ("snapshot-out-under-file", "snapshot --out {file_txt}/a.png", 2, "--out"),
    ("snapshot-out-readonly", "snapshot --out {ro}/a.png", 2, "--out"),
    ("snapshot-out-empty", "snapshot --out ''", 2, "--out"),
    ("snapshot-size-huge", "snapshot --out {tmp}/a.png --size 100000x100000", 2, "--size"),
    ("snapshot-size-zero", "snapshot --out {tmp}/a.png --size 0x10", 2, "--size"),
    ("snapshot-camera-out-missing-folder", "snapshot --out {tmp}/a.png --camera-out {tmp}/missing/c.yaml", 2, "--camera-out"),
    ("snapshot-camera-out-readonly", "snapshot --out {tmp}/a.png --camera-out {ro}/c.yaml", 2, "--camera-out"),
    ("snapshot-truth-out-under-file", "snapshot --out {tmp}/a.png --truth-out {file_txt}/t.json", 2, "--truth-out"),
    ("snapshot-scene-missing", "snapshot --scene nosuch --out {tmp}/a.png", 2, "nosuch"),
    ("snapshot-scene-binary", "snapshot --scene {binary_bin} --out {tmp}/a.png", 2, "binary.bin"),
    ("snapshot-scene-huge-camera", "snapshot --scene {bigcam_toml} --out {tmp}/a.png", 2, "bigcam.toml"),
    ("snapshot-scene-fx-1e308", "snapshot --scene {fx_scene_toml} --out {tmp}/a.png", 2, "fx_scene.toml"),
    # ------------------------------------------------------------------ features
    ("features-missing-image", "features {missing} --camera {cam_yaml}", 2, "IMG"),
    ("features-truncated-jpeg", "features {trunc_jpg} --camera {cam_yaml}", 2, "IMG"),
    ("features-binary-image", "features {binary_bin} --camera {cam_yaml}", 2, "IMG"),
    ("features-image-is-folder", "features {tmp} --camera {cam_yaml}", 2, "IMG"),
    ("features-camera-yaml-syntax", "features {img_png} --camera {bad_cv_yaml}", 2, "--camera"),
    ("features-camera-binary", "features {img_png} --camera {binary_bin}", 2, "--camera"),
    ("features-camera-is-image", "features {img_png} --camera {img_png}", 2, "--camera"),
    ("features-camera-fx-1e308", "features {img_png} --camera {fx_cam_yaml}", 2, "--camera"),
    ("features-camera-missing", "features {img_png} --camera {missing}", 2, "--camera"),
    ("features-annotate-overwrites-input", "features {img_png} --camera {cam_yaml} --annotate {img_png}", 2, "--annotate"),
    ("features-annotate-readonly", "features {img_png} --camera {cam_yaml} --annotate {ro}/a.png", 2, "--annotate"),
    ("features-annotate-under-file", "features {img_png} --camera {cam_yaml} --annotate {file_txt}/a.png", 2, "--annotate"),
    ("features-annotate-missing-folder", "features {img_png} --camera {cam_yaml} --annotate {tmp}/no/a.png", 2, "--annotate"),
    ("features-reference-truncated", "features {img_png} --camera {cam_yaml} --reference {trunc_jpg}", 2, "--reference"),
    ("features-reference-size", "features {img_png} --camera {cam_yaml} --reference {small_png}", 2, "--reference"),
    ("features-color-range", "features {img_png} --camera {cam_yaml} --kind regions --color 300,0,0", 2, "--color"),
    ("features-family", "features {img_png} --camera {cam_yaml} --family bogus", 2, "--family"),
    ("features-kind", "features {img_png} --camera {cam_yaml} --kind blobs", 2, "--kind"),
    # ------------------------------------------------------------------ sim
    ("sim-binary-config", "sim --config {binary_bin}", 2, "--config"),
    ("sim-missing-config", "sim --config {missing}", 2, "--config"),
    ("sim-config-is-folder", "sim --config {tmp}", 2, "--config"),
    ("sim-toml-syntax", "sim --config {sim_syntax_toml}", 2, "--config"),
    ("sim-seed-negative", "sim --config {sim} --seed -1", 2, "--seed"),
    ("sim-seed-huge", "sim --config {sim} --seed 99999999999999999999", 2, "--seed"),
    ("sim-max-steps-limit", "sim --config {sim_steps_toml}", 2, "max_steps"),
    ("sim-fx-1e308", "sim --config {sim_fx_toml}", 2, "--config"),
    # ------------------------------------------------------------------ profile
    *[(f"profile-ds-{v}", f"profile --path {{ok_csv}} --at-max 1 --ar-max 1 --ds {v}", 2, "--ds")
      for v in ("0", "-1", "nan", "inf", "100")],
    *[(f"profile-{o}-{v}", f"profile --path {{ok_csv}} --at-max 1 --ar-max 1 --{o} {v}", 2, f"--{o}")
      for o, v in (("at-max", "0"), ("at-max", "nan"), ("ar-max", "-1"), ("v-max", "-1"), ("v-max", "0"),
                   ("v-start", "-1"), ("v-end", "nan"), ("v-start", "inf"), ("wheel", "1,2"), ("wheel", "0.05,0.3,-1"))],
    ("profile-at-max-inf", "profile --path {ok_csv} --at-max inf --ar-max 1", 2, "--at-max"),
    ("profile-path-binary", "profile --path {binary_bin} --at-max 1 --ar-max 1", 2, "--path"),
    ("profile-path-missing", "profile --path {missing} --at-max 1 --ar-max 1", 2, "--path"),
    ("profile-path-folder", "profile --path {tmp} --at-max 1 --ar-max 1", 2, "--path"),
    ("profile-path-not-csv", "profile --path {file_txt} --at-max 1 --ar-max 1", 2, "file.txt"),
    ("profile-out-is-input", "profile --path {ok_csv} --at-max 1 --ar-max 1 --out {ok_csv}", 2, "--out"),
    ("profile-out-readonly", "profile --path {ok_csv} --at-max 1 --ar-max 1 --out {ro}/p.csv", 2, "--out"),
    ("profile-out-missing-folder", "profile --path {ok_csv} --at-max 1 --ar-max 1 --out {tmp}/no/p.csv", 2, "--out"),
    ("profile-plot-under-file", "profile --path {ok_csv} --at-max 1 --ar-max 1 --plot {file_txt}/p.png", 2, "--plot"),
    ("profile-plot-readonly", "profile --path {ok_csv} --at-max 1 --ar-max 1 --plot {ro}/p.png", 2, "--plot"),
    # ------------------------------------------------------------------ track
    ("track-horizon-limit", "track --trajectory circle --horizon 10000", 2, "--horizon"),
    ("track-horizon-zero", "track --trajectory circle --horizon 0", 2, "--horizon"),
    ("track-ts-too-long", "track --trajectory circle --ts 100", 2, "--ts"),
    ("track-ts-too-many-steps", "track --trajectory circle --ts 1e-9", 2, "--ts"),
    ("track-ts-nan", "track --trajectory circle --ts nan", 2, "--ts"),
    ("track-ts-negative", "track --trajectory circle --ts -1", 2, "--ts"),
    ("track-ts-csv-too-long", "track --trajectory {traj_csv} --ts 100", 2, "--ts"),
    ("track-v-max-negative", "track --trajectory circle --v-max -1", 2, "--v-max"),
    ("track-omega-max-zero", "track --trajectory circle --omega-max 0", 2, "--omega-max"),
    ("track-seed-negative", "track --trajectory circle --controller pso --seed -1", 2, "--seed"),
    ("track-trajectory-binary", "track --trajectory {binary_bin}", 2, "--trajectory"),
    ("track-trajectory-unknown", "track --trajectory nosuch", 2, "--trajectory"),
    ("track-trajectory-not-csv", "track --trajectory {ok_csv}", 2, "ok.csv"),
    ("track-start-bad", "track --trajectory circle --start 1,2", 2, "--start"),
    ("track-out-is-file", "track --trajectory circle --out {file_txt}", 2, "--out"),
    ("track-out-under-file", "track --trajectory circle --out {file_txt}/run", 2, "--out"),
    ("track-out-readonly", "track --trajectory circle --out {ro}/run", 2, "--out"),
    ("track-controller", "track --trajectory circle --controller lqr", 2, "--controller"),
    # ------------------------------------------------------------------ teach
    ("teach-seed-negative", "teach --out {tmp}/o --seed -1", 2, "--seed"),
    ("teach-standoff-inf", "teach --out {tmp}/o --standoff inf", 2, "--standoff"),
    ("teach-standoff-negative", "teach --out {tmp}/o --standoff -1", 2, "--standoff"),
    ("teach-standoff-off-map", "teach --out {tmp}/o --standoff 100", 2, "--standoff"),
    ("teach-dt-10", "teach --out {tmp}/o --dt 10", 2, "--dt"),
    ("teach-dt-zero", "teach --out {tmp}/o --dt 0", 2, "--dt"),
    ("teach-dt-nan", "teach --out {tmp}/o --dt nan", 2, "--dt"),
    ("teach-odometry-noise-1", "teach --out {tmp}/o --odometry-noise 1", 2, "--odometry-noise"),
    ("teach-max-steps-zero", "teach --out {tmp}/o --max-steps 0", 2, "--max-steps"),
    ("teach-max-steps-limit", "teach --out {tmp}/o --max-steps 10000000", 2, "--max-steps"),
    ("teach-out-empty", "teach --out ''", 2, "--out"),
    ("teach-out-is-file", "teach --out {file_txt}", 2, "--out"),
    ("teach-out-under-file", "teach --out {file_txt}/o", 2, "--out"),
    ("teach-out-readonly", "teach --out {ro}/o", 2, "--out"),
    ("teach-out-not-empty", "teach --out {nonempty}", 2, "--out"),
    ("teach-out-holds-reference", "teach --reference {run}/reference.png --out {run}", 2, "--out"),
    ("teach-start-in-wall", "teach --out {tmp}/o --start 3.0,0,0", 2, "--start"),
    ("teach-start-off-map", "teach --out {tmp}/o --start -9,9,0", 2, "--start"),
    ("teach-start-two-numbers", "teach --out {tmp}/o --start 1,2", 2, "--start"),
    ("teach-reference-truncated", "teach --out {tmp}/o --reference {trunc_jpg}", 2, "--reference"),
    ("teach-reference-binary", "teach --out {tmp}/o --reference {binary_bin}", 2, "--reference"),
    ("teach-reference-size", "teach --out {tmp}/o --reference {small_png}", 2, "--reference"),
    ("teach-reference-missing", "teach --out {tmp}/o --reference {missing}", 2, "--reference"),
    ("teach-scene-a-max-1e-9", "teach --out {tmp}/o --scene {amax_toml}", 2, "amax.toml"),
    ("teach-scene-huge-camera", "teach --out {tmp}/o --scene {bigcam_toml}", 2, "bigcam.toml"),
    ("teach-scene-fx-1e308", "teach --out {tmp}/o --scene {fx_scene_toml}", 2, "fx_scene.toml"),
    ("teach-scheme", "teach --out {tmp}/o --scheme vs", 2, "--scheme"),
    # ------------------------------------------------------------------ demo
    ("demo-out-empty", "demo --out ''", 2, "--out"),
    ("demo-out-is-file", "demo --out {file_txt}", 2, "--out"),
    ("demo-out-readonly", "demo --out {ro}/o", 2, "--out"),
    ("demo-out-not-empty", "demo --out {nonempty}", 2, "--out"),
    # ------------------------------------------------------------------ replay
    ("replay-input-missing", "replay {missing} --reference {img_png} --camera {cam_yaml} --out {tmp}/o", 2, "no-such-file.csv"),
    ("replay-reference-truncated", "replay {frames} --reference {trunc_jpg} --camera {cam_yaml} --out {tmp}/o", 2, "--reference"),
    ("replay-reference-missing", "replay {frames} --reference {missing} --camera {cam_yaml} --out {tmp}/o", 2, "--reference"),
    ("replay-camera-yaml-syntax", "replay {frames} --reference {img_png} --camera {bad_cv_yaml} --out {tmp}/o", 2, "--camera"),
    ("replay-camera-fx-1e308", "replay {frames} --reference {img_png} --camera {fx_cam_yaml} --out {tmp}/o", 2, "--camera"),
    ("replay-config-binary", "replay {frames} --reference {img_png} --config {binary_bin} --out {tmp}/o", 2, "--config"),
    ("replay-depth-zero", "replay {frames} --reference {img_png} --camera {cam_yaml} --depth 0 --out {tmp}/o", 2, "--depth"),
    ("replay-depth-nan", "replay {frames} --reference {img_png} --camera {cam_yaml} --depth nan --out {tmp}/o", 2, "--depth"),
    ("replay-max-frames-zero", "replay {frames} --reference {img_png} --camera {cam_yaml} --max-frames 0 --out {tmp}/o", 2, "--max-frames"),
    ("replay-out-is-input", "replay {frames} --reference {img_png} --camera {cam_yaml} --out {frames}", 2, "--out"),
    ("replay-out-inside-input", "replay {frames} --reference {img_png} --camera {cam_yaml} --out {frames}/sub", 2, "--out"),
    ("replay-out-holds-reference", "replay {frames} --reference {run}/reference.png --camera {cam_yaml} --out {run}", 2, "--out"),
    ("replay-out-not-empty", "replay {frames} --reference {img_png} --camera {cam_yaml} --out {nonempty}", 2, "--out"),
    ("replay-out-is-file", "replay {frames} --reference {img_png} --camera {cam_yaml} --out {file_txt}", 2, "--out"),
    ("replay-out-readonly", "replay {frames} --reference {img_png} --camera {cam_yaml} --out {ro}/o", 2, "--out"),
    # ------------------------------------------------------------------ calibrate
    ("calibrate-input-missing", "calibrate {missing} --board chessboard:9x6:0.025 --out {tmp}/c.yaml", 2, "INPUT"),
    ("calibrate-board", "calibrate {img_png} --board bogus --out {tmp}/c.yaml", 2, "--board"),
    ("calibrate-out-missing-folder", "calibrate {img_png} --board chessboard:9x6:0.025 --out {tmp}/no/c.yaml", 2, "--out"),
    ("calibrate-out-not-yaml", "calibrate {img_png} --board chessboard:9x6:0.025 --out {tmp}/c.png", 2, "--out"),
    ("calibrate-out-readonly", "calibrate {img_png} --board chessboard:9x6:0.025 --out {ro}/c.yaml", 2, "--out"),
    ("calibrate-plot-under-file", "calibrate {img_png} --board chessboard:9x6:0.025 --out {tmp}/c.yaml --plot {file_txt}/p.png", 2, "--plot"),
    # ------------------------------------------------------------------ live
    ("live-goal-missing", "live --goal {missing} --source 0", 2, "--goal"),
    ("live-timeout-zero", "live --goal {run} --source 0 --timeout 0", 2, "--timeout"),
    ("live-timeout-nan", "live --goal {run} --source 0 --timeout nan", 2, "--timeout"),
    ("live-standoff-negative", "live --goal {run} --source 0 --standoff -1", 2, "--standoff"),
    ("live-max-steps-zero", "live --goal {run} --source 0 --max-steps 0", 2, "--max-steps"),
    ("live-record-is-file", "live --goal {run} --source 0 --record {file_txt}", 2, "--record"),
    ("live-record-readonly", "live --goal {run} --source 0 --record {ro}/r", 2, "--record"),
    # ------------------------------------------------------------------ target
    ("target-missing", "target print {missing} --out {tmp}/t.png", 2, "TARGET"),
    ("target-binary", "target print {binary_bin} --out {tmp}/t.png", 2, "TARGET"),
    ("target-out-not-png", "target print {sim} --out {tmp}/t.jpg", 2, "--out"),
    ("target-out-readonly", "target print {sim} --out {ro}/t.png", 2, "--out"),
    ("target-dpi", "target print {sim} --out {tmp}/t.png --dpi 10", 2, "--dpi"),
    ("target-margin", "target print {sim} --out {tmp}/t.png --margin -1", 2, "--margin"),
    ("target-action", "target draw {sim} --out {tmp}/t.png", 2, "action"),
    # ------------------------------------------------------------------ sweep
    ("sweep-spec-missing", "sweep {missing} --out {tmp}/s", 2, "SPEC"),
    ("sweep-spec-binary", "sweep {binary_bin} --out {tmp}/s", 2, "SPEC"),
    ("sweep-spec-syntax", "sweep {sim_syntax_toml} --out {tmp}/s", 2, "SPEC"),
    ("sweep-runs-limit", "sweep {sweep_runs_toml} --out {tmp}/s", 2, "runs"),
    ("sweep-workers-zero", "sweep {sweep_toml} --out {tmp}/s --workers 0", 2, "--workers"),
    ("sweep-workers-limit", "sweep {sweep_toml} --out {tmp}/s --workers 100000", 2, "--workers"),
    ("sweep-out-is-file", "sweep {sweep_toml} --out {file_txt}", 2, "--out"),
    ("sweep-out-under-file", "sweep {sweep_toml} --out {file_txt}/s", 2, "--out"),
    ("sweep-out-readonly", "sweep {sweep_toml} --out {ro}/s", 2, "--out"),
    ("sweep-out-empty", "sweep {sweep_toml} --out ''", 2, "--out"),
]
# fmt: on


def _argv(template: str, files: dict) -> list[str]:
    return shlex.split(template.format(**files))


def _needs_readonly(template: str, files: dict) -> None:
    if "{ro}" in template and not files["ro"]:
        pytest.skip("no folder here refuses new files (root, and no sysfs)")


@pytest.mark.parametrize("as_json", [False, True], ids=["text", "json"])
@pytest.mark.parametrize("case, template, code, name", CASES, ids=[c[0] for c in CASES])
def test_bad_input(files, case, template, code, name, as_json):
    _needs_readonly(template, files)
    before = sorted(Path(files["tmp"]).rglob("*"))
    argv = _argv(template, files) + (["--json"] if as_json else [])
    rc, out, err = vservo(*argv)
    assert rc == code, f"{case}: exit {rc}, expected {code}\n{err}"
    assert "Traceback" not in err and "np.float" not in err and "np.int" not in err, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, f"{case}: expected one line on stderr, got:\n{err}"
    assert name in lines[0], f"{case}: the message does not name {name!r}: {lines[0]}"
    assert "error:" in lines[0]
    if as_json:
        doc = json.loads(out)  # exactly one object: json.loads refuses trailing data
        assert set(doc) == {"error"} and set(doc["error"]) == {"code", "message", "input"}
        assert doc["error"]["code"] == code
        assert doc["error"]["message"] in lines[0]
        assert doc["error"]["input"] is not None and (name in doc["error"]["input"] or doc["error"]["input"] in name), (
            doc
        )
    else:
        assert out == ""
    assert sorted(Path(files["tmp"]).rglob("*")) == before, "a refused command wrote into the output folder"
    assert not Path(files["frames"], "sub").exists() and sorted(Path(files["run"]).iterdir()) == [
        Path(files["run"], "reference.png")
    ]
    assert [p.name for p in Path(files["nonempty"]).iterdir()] == ["notes.txt"]


def test_every_subcommand_has_cases():
    from vservo.servo.app.cli import COMMANDS

    covered = {c[1].split()[0] for c in CASES}
    assert set(COMMANDS) <= covered | {"scenes"} and "scenes" in covered
