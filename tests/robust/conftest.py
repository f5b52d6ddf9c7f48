"""Shared fixtures of the robustness tests: hostile input files, folders and the CLI run in-process."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from _robust import DEFAULT_SCENE, ROOT, SAMPLE, SIM_EXAMPLE


def _can_create_in(d: Path) -> bool:
    try:
        (d / ".probe").write_text("x")
    except OSError:
        return False
    (d / ".probe").unlink()
    return True


@pytest.fixture(scope="session")
def files(tmp_path_factory) -> dict[str, str]:
    """Named hostile and valid inputs; ``{tmp}`` is an empty folder for outputs."""
    d = tmp_path_factory.mktemp("robust")
    f: dict[str, str] = {"tmp": str(d / "tmp")}
    (d / "tmp").mkdir()
    rng = np.random.default_rng(0)
    # paths: a plain one, one that reverses at a node and one that reverses between nodes
    (d / "ok.csv").write_text("x,y\n0,0\n1,0.2\n2,0\n3,0.5\n")
    (d / "cusp.csv").write_text("x,y\n0,0\n1,0\n2,0\n1,0\n0,0\n")
    (d / "cusp_between.csv").write_text("x,y\n0,0\n1,0\n1.9,0\n1.5,0\n0,0\n")
    (d / "traj.csv").write_text("t,x,y\n" + "\n".join(f"{0.1 * k:.1f},{0.1 * k:.3f},0" for k in range(40)) + "\n")
    (d / "binary.bin").write_bytes(rng.integers(0, 256, 4000, dtype=np.uint8).tobytes())
    (d / "file.txt").write_text("a plain file, not a folder\n")
    # images: a good PNG, a JPEG cut in half (decoders return the top part), the wrong size
    img = rng.integers(0, 256, (480, 640, 3), dtype=np.uint8)
    cv2.imwrite(str(d / "img.png"), img)
    cv2.imwrite(str(d / "img.jpg"), img)
    data = (d / "img.jpg").read_bytes()
    (d / "trunc.jpg").write_bytes(data[: len(data) // 2])
    cv2.imwrite(str(d / "small.png"), img[:120, :160])
    # calibrations: a good one, an OpenCV YAML with a syntax error, fx = 1e308
    from vservo.vision import Camera, save_camera

    save_camera(Camera(500.0, 500.0, 319.5, 239.5, 640, 480), d / "cam.yaml")
    (d / "bad_cv.yaml").write_text("%YAML:1.0\n---\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: [3\n")
    (d / "fx_cam.yaml").write_text(
        "image_width: 640\nimage_height: 480\ncamera_matrix:\n  rows: 3\n  cols: 3\n"
        "  data: [1e308, 0, 319.5, 0, 1e308, 239.5, 0, 0, 1]\n"
    )
    # scenes: a 100000 x 100000 camera, fx = 1e308, a_max = 1e-9 (a 96,000 s approach)
    scene = DEFAULT_SCENE.read_text()
    assert "width = 640" in scene and "hfov_deg = 60.0" in scene and "a_max = 0.5" in scene
    (d / "bigcam.toml").write_text(
        scene.replace("width = 640", "width = 100000").replace("height = 480", "height = 100000")
    )
    (d / "fx_scene.toml").write_text(scene.replace("hfov_deg = 60.0", "fx = 1e308\nfy = 1e308"))
    (d / "amax.toml").write_text(scene.replace("a_max = 0.5", "a_max = 1e-9"))
    # sim configs: too many steps, fx = 1e308, a TOML syntax error
    sim = SIM_EXAMPLE.read_text()
    assert "max_steps = 500" in sim and "fx = 800.0" in sim
    (d / "sim_steps.toml").write_text(sim.replace("max_steps = 500", "max_steps = 1000000000"))
    (d / "sim_fx.toml").write_text(sim.replace("fx = 800.0", "fx = 1e308"))
    (d / "sim_syntax.toml").write_text("[camera\nfx = 1\n")
    base = ROOT / "data" / "sweeps" / "camera_4points.toml"
    spec = f'seed = 1\ntask = "sim"\nbase = "{base}"\n[vary]\nstart_translation_m = [0.0, 0.5]\n'
    (d / "sweep.toml").write_text("runs = 4\n" + spec)
    (d / "sweep_runs.toml").write_text("runs = 1000000000000\n" + spec)
    # a folder of frames and a teach-like run folder holding its reference
    frames = d / "frames"
    frames.mkdir()
    for j in range(2):
        cv2.imwrite(str(frames / f"frame_{j:06d}.png"), img)
    run = d / "run"
    run.mkdir()
    cv2.imwrite(str(run / "reference.png"), img)
    (d / "nonempty").mkdir()
    (d / "nonempty" / "notes.txt").write_text("the user's\n")
    # a folder nobody may create files in (root ignores permission bits: then sysfs)
    ro = d / "readonly"
    ro.mkdir()
    ro.chmod(0o555)
    if _can_create_in(ro):
        ro = Path("/sys")
    f["ro"] = str(ro) if not _can_create_in(ro) else ""
    for p in d.iterdir():  # "ok.csv" -> f["ok_csv"], "frames" -> f["frames"]
        f.setdefault(p.name.replace(".", "_"), str(p))
    f["sample"] = str(SAMPLE)
    f["sim"] = str(SIM_EXAMPLE)
    f["missing"] = str(d / "no-such-file.csv")
    yield f
    (d / "readonly").chmod(0o755)
