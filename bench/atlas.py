"""The robustness atlas: runs the atlas sweeps (data/sweeps/atlas-*.toml) and publishes their tables.

    .venv/bin/python bench/atlas.py --run camera [--workers 2]   # 5 x 10^4 ideal-feature runs
    .venv/bin/python bench/atlas.py --run teach                  # 12 rows x 500 rendered teach runs
    .venv/bin/python bench/atlas.py --publish                    # docs/atlas.md + docs/atlas/*.png
    .venv/bin/python bench/atlas.py --restore                    # a fresh clone: runs/atlas from docs/atlas

Each sweep goes to ``runs/atlas/<name>/`` and is resumable: run the same command again to go
on where it stopped (``--deadline HH:MM`` stops a sweep with SIGTERM at that UTC time, and
``--budget-min M`` each sweep after M minutes; their rows are kept and the published table says
how many runs each holds). ``--publish`` reads each folder's
``summary.json`` and ``results.csv`` and writes the markdown tables (success rate and Wilson 95 %
interval, failures, the region of >= 99 % convergence and what happens outside it, final errors
of the converged runs) and copies the basin maps and histograms. It also keeps each rendered
row's ``results.csv`` as ``docs/atlas/teach-<name>-results.csv.gz`` (gzip without a time stamp,
so an unchanged row gives the same bytes): those rows took hours on two cores, and ``runs/`` is
not in git. ``--restore`` puts them back in ``runs/atlas/`` (with the spec beside them) where a
folder is missing, so that ``--run teach`` resumes them on another machine.
"""

from __future__ import annotations

import datetime as _dt
import gzip
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from _common import parser

ROOT = Path(__file__).resolve().parent.parent
SPECS = ROOT / "data" / "sweeps"
RUNS = ROOT / "runs" / "atlas"
DOCS = ROOT / "docs"
CAMERA = ["ibvs-current", "ibvs-desired", "ibvs-mean", "pbvs", "hybrid"]
#: the atlas's workers (``--workers``' default): the published run time is the runs' own wall
#: times summed over this many
ATLAS_WORKERS = 2
TEACH = [
    "ibvs-dots",
    "ibvs-tags",
    "ibvs-lines",
    "ibvs-regions",
    "pbvs-tags",
    "hybrid-tags",
    "hybrid-keypoints",
    "ibvs-keypoints",
    "ibvs-ellipse",
    "ibvs-segments",
    "ibvs-luminance",
    "ibvs-dots-pan",
]


def _run(kind: str, name: str, workers: int, deadline: _dt.datetime | None, budget_s: float | None = None) -> None:
    spec = SPECS / f"atlas-{kind}-{name}.toml"
    out = RUNS / f"{kind}-{name}"
    cmd = ["nice", "-n", "10", sys.executable, "-m", "vservo.servo.app.cli", "sweep", str(spec), "--out", str(out)]
    cmd += ["--workers", str(workers), "--no-progress", "--json"]
    RUNS.mkdir(parents=True, exist_ok=True)
    with open(RUNS / f"{kind}-{name}.json", "w") as fo, open(RUNS / f"{kind}-{name}.log", "a") as fe:
        p = subprocess.Popen(cmd, stdout=fo, stderr=fe, env={**os.environ, "PYOPENGL_PLATFORM": "egl"})
        t0 = time.monotonic()
        while p.poll() is None:
            if deadline and _dt.datetime.now(_dt.UTC) >= deadline:
                p.send_signal(signal.SIGTERM)
                p.wait()
                raise SystemExit(f"deadline reached during {kind}-{name}: stopped (resumable)")
            if budget_s and time.monotonic() - t0 > budget_s:
                p.send_signal(signal.SIGTERM)  # this sweep's time is up: the next one gets its share
                p.wait()
                print(f"{kind}-{name}: time budget used, stopped (resumable)", flush=True)
                return
            time.sleep(2)
    if p.returncode in (130, 143):  # stopped from outside (SIGINT / SIGTERM): not the cue for the next row
        raise SystemExit(f"{kind}-{name} was interrupted (exit {p.returncode}): stopped here (resumable)")
    if p.returncode != 0:
        raise SystemExit(f"{kind}-{name}: vservo sweep exited {p.returncode}; see {RUNS / f'{kind}-{name}.log'}")


def _pct(x) -> str:
    return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{100 * x:.1f}"


def _ci(s) -> str:
    lo, hi = s.get("success_rate_ci95", [None, None])
    return f"{_pct(s.get('success_rate'))} % [{_pct(lo)}, {_pct(hi)}]"


def _fails(f: dict) -> str:
    return ", ".join(f"{k} {v}" for k, v in sorted(f.items(), key=lambda kv: -kv[1]) if k != "not_in_view") or "none"


def _final_errors(rows: list[dict], key: str, scale: float) -> tuple[float, float]:
    v = np.array([float(r[key]) for r in rows if r["converged"] == "1" and r.get(key, "") not in ("", "nan")])
    return (float(np.median(v) * scale), float(np.percentile(v, 95) * scale)) if v.size else (math.nan, math.nan)


def _region(s: dict, units: dict) -> tuple[str, str]:
    reg = s.get("region_99")
    if not reg or not reg.get("best"):
        return "none at this number of runs", "–"
    b = reg["best"]
    box = ", ".join(f"{k} ≤ {v:.3g}{units.get(k, '')}" for k, v in b["bounds"].items())
    o = reg["outside"]
    outside = f"{_ci(o)} of {o['runs']}; {_fails(o['failures'])}"
    return f"{box} ({b['converged']}/{b['runs']}, lower bound {_pct(b['ci95_low'])} %)", outside


def _archived(name: str) -> Path:
    return DOCS / "atlas" / f"teach-{name}-results.csv.gz"


def _archive(src: Path, dst: Path) -> None:
    """``src`` gzipped into ``dst`` with mtime 0: the same rows give the same bytes."""
    with open(src, "rb") as f, open(dst, "wb") as raw, gzip.GzipFile(fileobj=raw, mode="wb", mtime=0) as gz:
        shutil.copyfileobj(f, gz)


def restore() -> None:
    """Unpack each archived rendered row into ``runs/atlas/teach-<name>/`` where that folder is missing."""
    for name in TEACH:
        src, out = _archived(name), RUNS / f"teach-{name}"
        if not src.exists():
            continue
        if out.exists():
            print(f"restore: {out} exists, left as it is")
            continue
        out.mkdir(parents=True)
        shutil.copy(SPECS / f"atlas-teach-{name}.toml", out / "spec.toml")
        with gzip.open(src, "rb") as gz, open(out / "results.csv", "wb") as f:
            shutil.copyfileobj(gz, f)
        print(f"restore: {out} from {src}")


def publish() -> None:
    from vservo.servo.app import read_results

    (DOCS / "atlas").mkdir(parents=True, exist_ok=True)
    units = {
        "start_rotation_z_deg": "°",
        "start_orbit_deg": "°",
        "start_translation_m": " m",
        "image_noise_std": "",
    }
    lines = []
    cam_rows, teach_rows, notes = [], [], []
    # a sweep with no folder here (a fresh clone: runs/ is not in git) keeps its published line
    # and note, instead of becoming "not run"
    kept, kept_notes = {}, {}
    if (DOCS / "atlas" / "tables.md").exists():
        for ln in (DOCS / "atlas" / "tables.md").read_text().splitlines():
            if ln.startswith("| "):
                kept.setdefault(ln.split("|")[1].strip(), ln)
            elif ln.startswith("- ") and ":" in ln:
                kept_notes[ln[2:].split(":")[0]] = ln
    for kind, names in (("camera", CAMERA), ("teach", TEACH)):
        for name in names:
            folder = RUNS / f"{kind}-{name}"
            sj = folder / "summary.json"
            if not sj.exists():
                (cam_rows if kind == "camera" else teach_rows).append(kept.get(name, f"| {name} | not run | | | | | |"))
                if f"{kind}-{name}" in kept_notes:
                    notes.append(kept_notes[f"{kind}-{name}"])
                continue
            s = json.loads(sj.read_text())
            if "success_rate" not in s:  # a sweep still running, or one that never got a row
                (cam_rows if kind == "camera" else teach_rows).append(f"| {name} | no rows yet | | | | | |")
                continue
            region, outside = _region(s, units)
            _, rows = read_results(folder / "results.csv")  # once per sweep
            if kind == "camera":
                pm, p95 = _final_errors(rows, "final_position_error_m", 1e3)
                rm, r95 = _final_errors(rows, "final_rotation_error_rad", 180 / math.pi)
                cam_rows.append(
                    f"| {name} | {s['runs_done']} ({s['not_in_view']} not in view) | {_ci(s)} | {_fails(s['failures'])} "
                    f"| {region} | {outside} | {pm:.1f} / {p95:.1f} mm, {rm:.2f} / {r95:.2f}° |"
                )
            else:
                pm, p95 = _final_errors(rows, "final_position_error_m", 1e3)
                fm, f95 = _final_errors(rows, "final_error", 1.0)
                # the runs' own wall times over the atlas's workers: a resumed sweep's summary
                # holds only its last call's wall time and workers (a re-run of a few rows on one
                # worker would halve the divisor)
                walls = [float(r["wall_time_s"]) for r in rows if r.get("wall_time_s", "") not in ("", "nan")]
                wall = sum(walls) / ATLAS_WORKERS if walls else s.get("wall_time_s", math.nan)
                teach_rows.append(
                    f"| {name} | {s['runs_done']} of {s['runs']} | {_ci(s)} | {_fails(s['failures'])} "
                    f"| {pm:.1f} / {p95:.1f} mm, {fm:.2f} / {f95:.2f} px | {wall / 60:.0f} min |"
                )
                _archive(folder / "results.csv", _archived(name))
            for plot in ("basin", "errors", "failures"):
                src = folder / f"{plot}.png"
                if src.exists():
                    shutil.copy(src, DOCS / "atlas" / f"{kind}-{name}-{plot}.png")
            fi = s.get("region_99", {}).get("failing_inside") if s.get("region_99") else None
            if fi:
                notes.append(f"- {kind}-{name}: runs failing inside the region: {fi}")
    lines += [
        "| scheme | runs | success [95 % CI] | failures | region of ≥ 99 % (lower bound) | outside it | final error, converged (median / p95) |",
        "|---|---|---|---|---|---|---|",
        *cam_rows,
        "",
        "| row | runs done | success [95 % CI] | failures | final position / feature error, converged (median / p95) | run time on 2 workers (the runs' wall times summed / 2) |",
        "|---|---|---|---|---|---|",
        *teach_rows,
    ]
    if notes:
        lines += ["", *notes]
    (DOCS / "atlas" / "tables.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


def main() -> None:
    p = parser(__doc__)
    p.add_argument("--run", choices=["camera", "teach", "all"])
    p.add_argument("--only", help="comma-separated names (default: all of the kind)")
    p.add_argument("--workers", type=int, default=ATLAS_WORKERS)
    p.add_argument("--deadline", help="HH:MM UTC: stop (SIGTERM, resumable) at this time")
    p.add_argument("--budget-min", type=float, help="stop each sweep after this many minutes (resumable)")
    p.add_argument("--publish", action="store_true")
    p.add_argument("--restore", action="store_true", help="runs/atlas/teach-* from docs/atlas where missing")
    args = p.parse_args()
    deadline = None
    if args.deadline:
        h, m = (int(x) for x in args.deadline.split(":"))
        deadline = _dt.datetime.now(_dt.UTC).replace(hour=h, minute=m, second=0, microsecond=0)
    if args.restore:
        restore()
    if args.run:
        kinds = ["camera", "teach"] if args.run == "all" else [args.run]
        for kind in kinds:
            names = CAMERA if kind == "camera" else TEACH
            if args.only:
                names = [n for n in names if n in args.only.split(",")]
            for name in names:
                _run(kind, name, args.workers, deadline, 60 * args.budget_min if args.budget_min else None)
    if args.publish:
        publish()


if __name__ == "__main__":
    main()
