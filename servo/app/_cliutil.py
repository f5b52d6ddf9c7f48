"""Shared pieces of the command line: user errors, argument types and checks, JSON output, logging.

Every check here raises :class:`UserError` (exit code 2) with a message that names the input,
says what was expected and what was found; limits are checked before anything is allocated.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import re
import sys
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import numpy as np

log = logging.getLogger("vservo")

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_INTERNAL = 0, 1, 2, 3
EXIT_SIGINT, EXIT_SIGTERM = 130, 143

#: largest rendered or read image side [px]: an 8192 x 8192 RGBA frame is 256 MB, and the EGL
#: software renderer's framebuffer limit is 8192-16384 on the machines we know
MAX_IMAGE_SIDE_PX = 8192
#: largest focal length relative to the image width: 1000 x width is a 0.06 deg field of view;
#: beyond it the projection of anything but the optical axis overflows or loses all precision
MAX_FOCAL_PER_WIDTH = 1000.0
#: largest seed: NumPy takes any non-negative integer, OpenCV's RNG (reseeded from it) 32 bits
MAX_SEED = 2**32 - 1


class UserError(Exception):
    """Bad input from the user: printed as one line, exit code 2, no traceback.

    ``input`` names the argument or file at fault (for the JSON error object); by default it
    is read from the message's ``NAME: ...`` prefix.
    """

    def __init__(self, message: str, input: str | None = None):
        super().__init__(message)
        self.input = input if input is not None else input_of(message)


# --------------------------------------------------------------------------- messages
_NP_REPR = re.compile(r"np\.(?:float|int|uint|bool_|str_)\w*\(([^()]*)\)")


def clean_message(msg: object) -> str:
    """The first non-empty line of ``msg``, with NumPy scalar reprs (``np.float64(0.5)``) unwrapped."""
    lines = [ln.strip() for ln in str(msg).splitlines() if ln.strip()]
    text = lines[0] if lines else ""
    return _NP_REPR.sub(r"\1", text)


def input_of(msg: object) -> str | None:
    """The input a message names: its prefix before the first ``": "`` when that looks like a
    name (an option, a file, a TOML key), e.g. ``"--ds"`` in ``"--ds: expected ..."``."""
    head, sep, rest = str(msg).partition(": ")
    if not sep:
        return None
    head = head.strip()
    if head in ("unrecognized arguments", "the following arguments are required"):
        return rest.replace(",", " ").split()[0] if rest.strip() else None
    m = re.match(r"^argument (\S+)$", head)  # argparse: "argument --horizon: invalid int value"
    if m:
        return m.group(1).split("/")[0]
    if head.startswith("scene ") or head.startswith("file "):
        return head.split(" ", 1)[1].strip("'\"")
    if " " in head and not head.startswith("-") and os.sep not in head:
        return None
    return head


def fmt_value(v) -> str:
    """A value as the user typed it: ``0.5``, ``nan``, ``inf``, ``'text'`` (no NumPy reprs)."""
    import numpy as np  # here, not at start-up: ``vservo --help`` loads no numpy

    if isinstance(v, (bool, np.bool_)):
        return str(bool(v))
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        return f"{float(v):g}"
    return repr(v)


# --------------------------------------------------------------------------- numbers
def check_number(
    value,
    name: str,
    *,
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
    hi_open: bool = False,
    allow_inf: bool = False,
    what: str = "a number",
) -> float:
    """``value`` as a float in the given range, or ``UserError`` naming ``name``.

    NaN is always refused; infinity only with ``allow_inf`` (and when inside the range).
    """
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise UserError(f"{name}: expected {what}, got {fmt_value(value)}", name) from None
    rng = _range_text(lo, hi, lo_open, hi_open)
    ok = not math.isnan(v) and (allow_inf or math.isfinite(v))
    ok = ok and (lo is None or (v > lo if lo_open else v >= lo)) and (hi is None or (v < hi if hi_open else v <= hi))
    if not ok:
        kind = what if allow_inf else re.sub(r"^an? ", "a finite ", what, count=1)
        raise UserError(f"{name}: expected {kind}{rng}, got {fmt_value(v)}", name)
    return v


def _range_text(lo, hi, lo_open, hi_open) -> str:
    parts = []
    if lo is not None:
        parts.append(f"{'>' if lo_open else '>='} {fmt_value(lo)}")
    if hi is not None:
        parts.append(f"{'<' if hi_open else '<='} {fmt_value(hi)}")
    return (" " + " and ".join(parts)) if parts else ""


def check_int(value, name: str, lo: int | None = None, hi: int | None = None, why_hi: str = "") -> int:
    """``value`` as an int in ``[lo, hi]``; ``why_hi`` explains the upper limit in the message."""
    try:
        v = int(value)
        if v != value:
            raise ValueError
    except (TypeError, ValueError, OverflowError):
        raise UserError(f"{name}: expected an integer, got {fmt_value(value)}", name) from None
    if lo is not None and v < lo:
        raise UserError(f"{name}: expected an integer >= {lo}, got {v}", name)
    if hi is not None and v > hi:
        why = f" ({why_hi})" if why_hi else ""
        raise UserError(f"{name}: {v} is above the limit {hi}{why}", name)
    return v


def number(lo: float | None = None, hi: float | None = None, **kw):
    """An argparse ``type=``: a float checked as :func:`check_number` (``lo_open``, ``hi_open``,
    ``allow_inf``, ``what`` passed on); argparse names the option in the message."""

    def parse(text: str) -> float:
        try:
            return check_number(text, "", lo=lo, hi=hi, **kw)
        except UserError as exc:
            raise argparse.ArgumentTypeError(str(exc).removeprefix(": ")) from None

    parse.__name__ = "number"
    return parse


def integer(lo: int | None = None, hi: int | None = None, why_hi: str = ""):
    """An argparse ``type=``: an int in ``[lo, hi]``."""

    def parse(text: str) -> int:
        try:
            v = int(str(text).strip())
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        try:
            return check_int(v, "", lo, hi, why_hi)
        except UserError as exc:
            raise argparse.ArgumentTypeError(str(exc).removeprefix(": ")) from None

    parse.__name__ = "integer"
    return parse


def seed_type():
    """An argparse ``type=`` for ``--seed``: an integer in ``[0, 2^32 - 1]``."""
    return integer(0, MAX_SEED, "OpenCV's random generator takes 32-bit seeds")


def parse_pose(text: str, name: str = "--pose") -> tuple[float, float, float]:
    """Parse ``x,y,phi_deg`` into (x [m], y [m], phi [rad])."""
    parts = [p.strip() for p in str(text).split(",")]
    try:
        if len(parts) != 3:
            raise ValueError
        x, y, phi_deg = (float(p) for p in parts)
    except ValueError:
        raise UserError(f"{name}: expected 'x,y,phi_deg' (three numbers), got {text!r}", name) from None
    if not all(math.isfinite(v) for v in (x, y, phi_deg)):
        raise UserError(f"{name}: expected finite numbers, got {text!r}", name)
    return x, y, math.radians(phi_deg)


def parse_size(text: str, name: str = "--size") -> tuple[int, int]:
    """Parse ``WxH`` into (width, height) in pixels."""
    try:
        w, h = (int(p) for p in str(text).lower().split("x"))
        if w <= 0 or h <= 0:
            raise ValueError
    except ValueError:
        raise UserError(f"{name}: expected WIDTHxHEIGHT in pixels (e.g. 640x480), got {text!r}", name) from None
    if max(w, h) > MAX_IMAGE_SIDE_PX:
        raise UserError(f"{name}: {w}x{h} is above the limit of {MAX_IMAGE_SIDE_PX} px per side", name)
    return w, h


def check_camera(camera, source: str) -> None:
    """Refuse a camera whose image would not fit in memory or whose projection overflows.

    ``source`` names where the camera came from (a scene, a calibration file).
    """
    w, h = camera.width, camera.height
    if max(w, h) > MAX_IMAGE_SIDE_PX:
        raise UserError(f"{source}: camera image {w}x{h} is above the limit of {MAX_IMAGE_SIDE_PX} px per side", source)
    for key in ("fx", "fy"):
        f = getattr(camera, key)
        if not (math.isfinite(f) and 0 < f <= MAX_FOCAL_PER_WIDTH * max(w, h)):
            raise UserError(
                f"{source}: camera {key} = {fmt_value(f)} px is outside (0, {MAX_FOCAL_PER_WIDTH:g} x the image "
                f"side = {MAX_FOCAL_PER_WIDTH * max(w, h):g} px]",
                source,
            )
    for key, side in (("cx", w), ("cy", h)):
        c = getattr(camera, key)
        if not (math.isfinite(c) and abs(c) <= 10 * side):
            raise UserError(f"{source}: camera {key} = {fmt_value(c)} px is more than 10 image sides off", source)


# --------------------------------------------------------------------------- files
def check_input_file(path, name: str, text: bool = False, what: str = "file") -> Path:
    """An existing, readable file; with ``text``, one that decodes as UTF-8 text (no NUL bytes)."""
    a = "an" if what[0] in "aeiou" else "a"
    if path is None or str(path) == "":
        raise UserError(f"{name}: expected {a} {what} name, got an empty string", name)
    p = Path(path)
    if not p.exists():
        raise UserError(f"{name} {path}: no such file", name)
    if p.is_dir():
        raise UserError(f"{name} {path}: expected {a} {what}, got a folder", name)
    try:
        with open(p, "rb") as f:
            head = f.read(1 << 20)
    except OSError as exc:
        raise UserError(f"{name} {path}: cannot read ({exc.strerror or exc})", name) from None
    if text:
        bad = b"\x00" in head
        if not bad:
            try:
                head.decode("utf-8")
            except UnicodeDecodeError as exc:
                # a multi-byte character cut at the 1 MiB boundary is fine
                bad = exc.start < len(head) - 4
        if bad:
            raise UserError(f"{name} {path}: expected a text {what}, got binary data", name)
    return p


def read_image_arg(path, name: str) -> np.ndarray:
    """An image file as RGB uint8 (H, W, 3), read by THE image reader
    (:func:`vservo.vision.read_image`), complete and of a sane size.

    Refuses missing, unreadable, truncated (a decoder returns the top part of a cut JPEG) and
    oversized images with ``UserError`` naming ``name``.
    """
    from vservo.vision import InputError, read_image

    p = check_input_file(path, name, what="image file")
    try:
        img = read_image(p)  # refuses a truncated JPEG or PNG (a decoder would return a part of it)
    except InputError as exc:
        why = clean_message(exc).removeprefix(str(p) + ": ")
        raise UserError(f"{name} {path}: not a readable image ({why})", name) from None
    if max(img.shape[:2]) > MAX_IMAGE_SIDE_PX:
        raise UserError(
            f"{name} {path}: {img.shape[1]}x{img.shape[0]} is above the limit of {MAX_IMAGE_SIDE_PX} px per side",
            name,
        )
    return img


def load_camera_arg(path, name: str = "--camera"):
    """A calibration file read by :func:`vservo.vision.load_camera`, checked by :func:`check_camera`."""
    import cv2

    from vservo.vision import load_camera

    check_input_file(path, name, what="calibration file")
    try:
        camera = load_camera(path)
    except (cv2.error, SystemError) as exc:  # FileStorage on a syntax error (SystemError: cv2's wrapper)
        text = clean_message(getattr(exc, "err", None) or exc.__cause__ or exc)
        m = re.search(r"\(-?\d+:([^)]*)\)", text)  # "(-212:Parsing error) parseValue ..." -> "Parsing error"
        why = m.group(1).strip() if m else "syntax error"
        raise UserError(f"{name} {path}: OpenCV could not parse the file ({why})", name) from None
    except ValueError as exc:
        raise UserError(f"{name} {clean_message(exc)}", name) from None
    check_camera(camera, f"{name} {path}")
    return camera


def _first_existing(p: Path) -> Path:
    q = p
    while not q.exists() and q != q.parent:
        q = q.parent
    return q


def _writable_dir(d: Path) -> bool:
    """True if a file can be created in folder ``d`` (tried: ``os.access`` is wrong for root)."""
    try:
        fd = os.open(str(d / f".vservo-write-test-{os.getpid()}"), os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o600)
    except OSError:
        return False
    os.close(fd)
    os.unlink(str(d / f".vservo-write-test-{os.getpid()}"))
    return True


def check_output_file(path, name: str, suffixes: tuple[str, ...] | None = None, inputs: dict | None = None) -> Path:
    """A file the command may write: its folder exists and is writable, it is not a folder, it
    is none of the ``inputs`` ({name: path}), and it has one of ``suffixes`` (lower case)."""
    if path is None or str(path).strip() == "":
        raise UserError(f"{name}: expected a file name, got an empty string", name)
    p = Path(path)
    if suffixes is not None and p.suffix.lower() not in suffixes:
        raise UserError(f"{name}: expected a file name ending in {', '.join(suffixes)}, got {str(path)!r}", name)
    if p.is_dir():
        raise UserError(f"{name} {path}: is a folder, expected a file name", name)
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.exists():
        q = _first_existing(parent)
        if q.exists() and not q.is_dir():
            raise UserError(f"{name} {path}: {q} is a file, not a folder", name)
        raise UserError(f"{name} {path}: folder {parent} does not exist", name)
    if not parent.is_dir():
        raise UserError(f"{name} {path}: {parent} is a file, not a folder", name)
    if not _writable_dir(parent):
        raise UserError(f"{name} {path}: folder {parent} is not writable", name)
    for other, q in (inputs or {}).items():
        if q is not None and _same_file(p, Path(q)):
            raise UserError(f"{name} {path}: is the input {other}; it would be overwritten", name)
    return p


def check_output_dir(path, name: str = "--out", inputs: dict | None = None) -> Path:
    """A folder the command may create or write into: not a file, not under a file, writable,
    and containing none of the ``inputs`` ({name: path}) when it is not new."""
    if path is None or str(path).strip() == "":
        raise UserError(f"{name}: expected a folder name, got an empty string", name)
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise UserError(f"{name} {path}: is a file, expected a folder", name)
    q = _first_existing(p)
    if not q.is_dir():
        raise UserError(f"{name} {path}: {q} is a file, not a folder", name)
    if not _writable_dir(q):
        raise UserError(f"{name} {path}: folder {q} is not writable", name)
    for other, f in (inputs or {}).items():
        if f is None:
            continue
        fp = Path(f).resolve()
        if _inside(fp, p.resolve()) or _inside(p.resolve(), fp):
            raise UserError(
                f"{name} {path}: contains or is inside the input {other} {f}; it would be overwritten", name
            )
    return p


def _same_file(a: Path, b: Path) -> bool:
    try:
        if a.exists() and b.exists():
            return a.samefile(b)
        return a.resolve() == b.resolve()
    except OSError:
        return False


def _inside(p: Path, folder: Path) -> bool:
    return p == folder or folder in p.parents


# --------------------------------------------------------------------------- output
def to_jsonable(obj):
    """numpy arrays and scalars, Paths and tuples to plain JSON types; NaN/inf to null."""
    import numpy as np  # here, not at start-up: ``vservo --help`` loads no numpy

    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, (np.bool_, bool)):
        return bool(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, Path):
        return str(obj)
    return obj


def emit_json(obj) -> None:
    """Write exactly one JSON object to standard output."""
    sys.stdout.write(json.dumps(to_jsonable(obj), indent=2) + "\n")
    sys.stdout.flush()


def setup_logging(verbose: bool = False) -> None:
    logging.basicConfig(
        level=logging.DEBUG if verbose else logging.INFO,
        format="%(message)s",
        stream=sys.stderr,
    )
    logging.getLogger("OpenGL").setLevel(logging.WARNING)  # "No OpenGL_accelerate module loaded"
    logging.getLogger("trimesh").setLevel(logging.WARNING)


def add_json_flag(parser) -> None:
    parser.add_argument("--json", action="store_true", help="print exactly one JSON object on stdout")


def add_force_flag(parser) -> None:
    parser.add_argument(
        "--force",
        action="store_true",
        help="write into a non-empty folder: remove what this command writes there first (nothing else)",
    )
