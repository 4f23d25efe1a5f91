"""Calibration file formats -> :class:`CameraRig` and back.

Formats (name used by ``format=`` arguments and ``pfmocap calib convert``):

``toml``
    anipose / Pose2Sim ``calibration.toml``: one table per camera (anipose ``[cam_0]``, Pose2Sim
    names tables by camera) with ``name``, ``size = [w, h]``, ``matrix`` (3x3), ``distortions``
    (k1 k2 p1 p2 [k3]), ``rotation`` (Rodrigues, world->camera), ``translation`` (m),
    ``fisheye = false``; plus ``[metadata]``. Every table with ``matrix`` and ``rotation`` is a
    camera, in file order.
``humaneva``
    HumanEva / Bouguet ``.cal``: 22 whitespace-separated numbers ``fc(2) cc(2) alpha_c kc(5)
    R(9, row-major) T(3, mm)``, one file per camera (a folder of them is one rig). The image
    size is not in the file (``size=`` argument, default 656x490).
``qualisys``
    Qualisys ``Calib.qca.txt`` (XML), read only. Converted as Pose2Sim does: intrinsics in 1/64
    sensor units, principal point relative to ``fov_video``, ``R = diag(1, -1, -1) M``,
    ``t = -R C``; the distortion terms are divided by 64 too unless ``qualisys_divide_dist=False``.
``opencv``
    OpenCV / EasyMocap ``intri.yml`` + ``extri.yml`` (cv2.FileStorage): ``names``, ``K_<n>``,
    ``dist_<n>``, ``R_<n>`` (Rodrigues) or ``Rot_<n>``, ``T_<n>``; the image size comes from
    ``W_<n>``/``H_<n>`` when present (we write them) or from ``size=``.

Every problem reading a file raises :class:`~pfmocap.errors.CalibrationError` naming the file
and the camera / key.
"""

from __future__ import annotations

import logging
import math
import re
import tomllib
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from pfmocap.cameras.camera import Camera, CameraRig, rodrigues
from pfmocap.errors import CalibrationError

log = logging.getLogger(__name__)

__all__ = [
    "FORMATS",
    "detect_format",
    "read_calibration",
    "read_calibration_toml",
    "read_humaneva_cal",
    "read_humaneva_folder",
    "read_opencv_yml",
    "read_qualisys",
    "write_calibration",
    "write_calibration_toml",
    "write_humaneva_cal",
    "write_opencv_yml",
]

FORMATS = ("toml", "humaneva", "qualisys", "opencv")
HUMANEVA_SIZE = (656, 490)


def _err(path, msg: str) -> CalibrationError:
    return CalibrationError(msg, path)


def _make_camera(path, name, size, K, dist, R=None, rvec=None, t=None) -> Camera:
    """Build a camera, turning any validation problem into an error naming the file."""
    try:
        if rvec is not None:
            return Camera.from_rvec(name, size, K, dist, rvec, t)
        return Camera(name, size, K, dist, R, t)
    except CalibrationError as exc:
        raise _err(path, str(exc)) from None


def _rig(path, cams: list, what: str) -> CameraRig:
    """The rig of the cameras read from ``path``; no cameras or a rig problem names the file."""
    if not cams:
        raise _err(path, f"no {what} found")
    try:
        return CameraRig(tuple(cams))
    except CalibrationError as exc:
        raise _err(path, str(exc)) from None


def _unknown_format(path, fmt: str | None = None) -> CalibrationError:
    named = "" if fmt is None else f" {fmt!r}"
    return _err(path, f"unknown calibration format{named} (expected one of {', '.join(FORMATS)})")


def _matrix(path, cam: str, key: str, value, shape: tuple[int, ...], allow=()) -> np.ndarray:
    """Parse a nested list / array into a float array of ``shape`` (or one of ``allow``)."""
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise _err(path, f"camera {cam!r}: {key!r} is not a numeric array: {value!r}") from None
    if a.shape != shape and a.shape not in allow:
        want = " or ".join(str(s) for s in (shape, *allow))
        raise _err(path, f"camera {cam!r}: {key!r} must have shape {want}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise _err(path, f"camera {cam!r}: {key!r} has non-finite values (NaN/inf)")
    return a


# ============================================================================ toml
_NON_CAMERA_TABLES = {"metadata", "capture_volume", "charuco", "checkerboard"}


def read_calibration_toml(path) -> CameraRig:
    """Read an anipose / Pose2Sim ``calibration.toml``."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise _err(path, "calibration file not found") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise _err(path, f"not a valid TOML file: {exc}") from None
    cams = []
    for key, tab in data.items():
        if not isinstance(tab, dict) or key in _NON_CAMERA_TABLES:
            continue
        if "matrix" not in tab and "rotation" not in tab:
            continue
        name = str(tab.get("name", key))
        where = f"camera {name!r} (table [{key}])"
        for k in ("size", "matrix", "distortions", "rotation", "translation"):
            if k not in tab:
                raise _err(path, f"{where}: missing key {k!r}")
        if tab.get("fisheye", False):
            raise _err(path, f"{where}: fisheye calibrations are not supported (fisheye = true)")
        size = _matrix(path, name, "size", tab["size"], (2,))
        if not all(float(s).is_integer() and s > 0 for s in size):
            raise _err(path, f"{where}: 'size' must be two positive integers [w, h], got {size.tolist()}")
        K = _matrix(path, name, "matrix", tab["matrix"], (3, 3))
        dist = _matrix(path, name, "distortions", tab["distortions"], (5,), allow=((4,),))
        rot = _matrix(path, name, "rotation", tab["rotation"], (3,), allow=((3, 3),))
        t = _matrix(path, name, "translation", tab["translation"], (3,))
        size_t = (int(size[0]), int(size[1]))
        if rot.shape == (3, 3):
            cams.append(_make_camera(path, name, size_t, K, dist, R=rot, t=t))
        else:
            cams.append(_make_camera(path, name, size_t, K, dist, rvec=rot, t=t))
    return _rig(path, cams, "camera tables (with 'matrix' and 'rotation')")


def write_calibration_toml(path, rig: CameraRig, metadata: dict | None = None) -> Path:
    """Write ``rig`` as an anipose-style ``calibration.toml`` (tables ``[cam_0]``, ``[cam_1]``, ...).

    Table keys are zero-padded when there are 10 or more cameras, so that anipose (which
    sorts the keys) keeps the rig order. Floats are written with full precision.
    """
    import tomli_w

    path = Path(path)
    width = len(str(len(rig) - 1))
    doc: dict = {}
    for i, cam in enumerate(rig):
        doc[f"cam_{i:0{width}d}"] = {
            "name": cam.name,
            "size": [int(cam.size[0]), int(cam.size[1])],
            "matrix": cam.K.tolist(),
            "distortions": cam.dist.tolist(),
            "rotation": rodrigues(cam.R).tolist(),
            "translation": cam.t.tolist(),
            "fisheye": False,
        }
    doc["metadata"] = dict(metadata) if metadata else {"adjusted": False, "error": 0.0}
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(tomli_w.dumps(doc), encoding="utf-8")
    return path


# ============================================================================ HumanEva .cal
def read_humaneva_cal(path, size=HUMANEVA_SIZE, name: str | None = None) -> Camera:
    """Read one HumanEva / Bouguet ``.cal`` file (22 numbers, translation in mm).

    Parameters
    ----------
    size : (int, int)
        Image ``(width, height)``; not stored in the file (HumanEva colour cameras: 656x490).
    name : str, optional
        Camera name (default: the file stem, e.g. ``C1``).
    """
    path = Path(path)
    name = path.stem if name is None else name
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise _err(path, f"camera {name!r}: calibration file not found") from None
    except UnicodeDecodeError:
        raise _err(path, f"camera {name!r}: not a text file") from None
    tokens = text.split()
    try:
        v = np.array([float(x) for x in tokens])
    except ValueError as exc:
        raise _err(path, f"camera {name!r}: non-numeric value in .cal file ({exc})") from None
    if v.size != 22:
        raise _err(path, f"camera {name!r}: a HumanEva .cal file holds 22 numbers "
                         f"(fc 2, cc 2, alpha_c 1, kc 5, R 9, T 3), got {v.size}")
    if not np.all(np.isfinite(v)):
        raise _err(path, f"camera {name!r}: non-finite values (NaN/inf) in .cal file")
    fc, cc, alpha, kc, R, T = v[0:2], v[2:4], v[4], v[5:10], v[10:19].reshape(3, 3), v[19:22]
    K = np.array([[fc[0], alpha * fc[0], cc[0]], [0.0, fc[1], cc[1]], [0.0, 0.0, 1.0]])
    return _make_camera(path, name, size, K, kc, R=R, t=T / 1000.0)


def write_humaneva_cal(path, cam: Camera) -> Path:
    """Write one camera as a HumanEva ``.cal`` file (translation in mm, full precision)."""
    path = Path(path)
    K = cam.K
    fc = [K[0, 0], K[1, 1]]
    cc = [K[0, 2], K[1, 2]]
    alpha = K[0, 1] / K[0, 0]
    vals = fc + cc + [alpha] + cam.dist.tolist() + cam.R.ravel().tolist() + (cam.t * 1000.0).tolist()
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(repr(float(x)) for x in vals) + "\n", encoding="utf-8")
    return path


def read_humaneva_folder(folder, size=HUMANEVA_SIZE) -> CameraRig:
    """Read every ``*.cal`` file of a folder (sorted by name) as one rig."""
    folder = Path(folder)
    files = sorted(folder.glob("*.cal"))
    if not files:
        raise _err(folder, "no HumanEva .cal files in folder")
    return CameraRig(tuple(read_humaneva_cal(f, size=size) for f in files))


# ============================================================================ Qualisys
def _qca_number(path, tag, where: str, elem_name: str, attr: str) -> float:
    """One finite number ``<elem_name attr=...>`` of a Qualisys ``<camera>`` element."""
    elem = tag.find(elem_name)
    if elem is None:
        raise _err(path, f"{where}: missing element <{elem_name}>")
    val = elem.get(attr)
    if val is None:
        raise _err(path, f"{where}: missing attribute {elem_name}.{attr}")
    try:
        x = float(val)
    except ValueError:
        raise _err(path, f"{where}: {elem_name}.{attr} is not a number: {val!r}") from None
    if not math.isfinite(x):
        raise _err(path, f"{where}: {elem_name}.{attr} is not finite: {val!r}")
    return x


def read_qualisys(path, divide_dist: bool = True, naming: str = "index") -> CameraRig:
    """Read a Qualisys ``Calib.qca.txt`` (XML) calibration.

    Parameters
    ----------
    divide_dist : bool
        Divide k1, k2, p1, p2 by 64 like Pose2Sim (default, so the rig matches Pose2Sim's
        converted toml); ``False`` takes them as written in the file.
    naming : ``"index"`` or ``"serial"``
        Camera names ``cam_01, cam_02, ...`` (Pose2Sim's) or the camera serials. With
        ``"index"``, serials that are all a name and a distinct small number (``cam01``, ``cam03``) give
        the number (``cam_01``, ``cam_03``), so that a file with a camera removed keeps the
        names of the others; otherwise the position in the file is the number.
    """
    path = Path(path)
    if naming not in ("index", "serial"):
        raise ValueError(f"naming must be 'index' or 'serial', got {naming!r}")
    try:
        root = ET.parse(path).getroot()
    except FileNotFoundError:
        raise _err(path, "calibration file not found") from None
    except ET.ParseError as exc:
        raise _err(path, f"not a valid Qualisys XML file: {exc}") from None
    cams = []
    tags = list(root.iter("camera"))
    numbers = [re.fullmatch(r"[A-Za-z_-]+0*(\d{1,3})", tag.get("serial", "")) for tag in tags]
    by_serial = all(numbers) and len({int(m.group(1)) for m in numbers}) == len(tags)
    for i, tag in enumerate(tags):
        serial = tag.get("serial", str(i + 1))
        number = int(numbers[i].group(1)) if by_serial else i + 1
        name = f"cam_{number:02d}" if naming == "index" else serial
        where = f"camera {name!r} (serial {serial})"

        def num(elem_name: str, attr: str, tag=tag, where=where) -> float:
            return _qca_number(path, tag, where, elem_name, attr)

        rot = tag.get("viewrotation", "0")
        if rot.strip() not in ("0", "0.0", ""):
            raise _err(path, f"{where}: viewrotation={rot} is not supported (only unrotated views)")
        left, right = num("fov_video", "left"), num("fov_video", "right")
        top, bottom = num("fov_video", "top"), num("fov_video", "bottom")
        size = (int(right - left + 1), int(bottom - top + 1))
        fx = num("intrinsic", "focalLengthU") / 64.0
        fy = num("intrinsic", "focalLengthV") / 64.0
        cx = num("intrinsic", "centerPointU") / 64.0 - left
        cy = num("intrinsic", "centerPointV") / 64.0 - top
        K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
        dist = np.array([
            num("intrinsic", "radialDistortion1"),
            num("intrinsic", "radialDistortion2"),
            num("intrinsic", "tangentalDistortion1"),
            num("intrinsic", "tangentalDistortion2"),
            0.0,
        ])
        if divide_dist:
            dist[:4] /= 64.0
        M = np.array([[num("transform", f"r{a}{b}") for b in (1, 2, 3)] for a in (1, 2, 3)])
        C = np.array([num("transform", k) for k in ("x", "y", "z")]) / 1000.0
        R = np.diag([1.0, -1.0, -1.0]) @ M
        cams.append(_make_camera(path, name, size, K, dist, R=R, t=-R @ C))
    return _rig(path, cams, "<camera> elements")


# ============================================================================ OpenCV yml
def _yml_pair(path) -> tuple[Path, Path]:
    path = Path(path)
    if path.is_dir():
        return path / "intri.yml", path / "extri.yml"
    if path.name.startswith("extri"):
        return path.with_name(path.name.replace("extri", "intri", 1)), path
    return path, path.with_name(path.name.replace("intri", "extri", 1))


def read_opencv_yml(path, size=None) -> CameraRig:
    """Read OpenCV / EasyMocap ``intri.yml`` + ``extri.yml``.

    ``path`` is either file or their folder. ``size=(w, h)`` is used for cameras whose
    ``W_<name>`` / ``H_<name>`` entries are missing.
    """
    import cv2

    intri_p, extri_p = _yml_pair(path)
    for p in (intri_p, extri_p):
        if not p.is_file():
            raise _err(p, "calibration file not found (OpenCV calibrations need intri.yml and extri.yml)")

    def open_fs(p: Path):
        try:
            fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_READ)
        except cv2.error as exc:
            raise _err(p, f"cannot parse as OpenCV FileStorage: {exc.err}") from None
        if not fs.isOpened():
            raise _err(p, "cannot open as OpenCV FileStorage")
        return fs

    fi, fe = open_fs(intri_p), open_fs(extri_p)
    try:
        node = fi.getNode("names")
        if node.empty():
            node = fe.getNode("names")
        if node.empty() or not node.isSeq():
            raise _err(intri_p, "missing key 'names' (list of camera names)")
        names = [node.at(i).string() for i in range(node.size())]

        def mat(fs, p, key, cam):
            n = fs.getNode(key)
            if n.empty():
                raise _err(p, f"camera {cam!r}: missing key {key!r}")
            m = n.mat()
            if m is None:
                raise _err(p, f"camera {cam!r}: {key!r} is not a matrix")
            return np.asarray(m, dtype=np.float64)

        cams = []
        for nm in names:
            K = _matrix(intri_p, nm, f"K_{nm}", mat(fi, intri_p, f"K_{nm}", nm), (3, 3))
            d = mat(fi, intri_p, f"dist_{nm}", nm).ravel()
            if d.size > 5 and np.all(d[5:] == 0):
                d = d[:5]
            dist = _matrix(intri_p, nm, f"dist_{nm}", d, (5,), allow=((4,),))
            wn, hn = fi.getNode(f"W_{nm}"), fi.getNode(f"H_{nm}")
            if not wn.empty() and not hn.empty():
                cam_size = (wn.real(), hn.real())
            elif size is not None:
                cam_size = tuple(size)
            else:
                raise _err(intri_p, f"camera {nm!r}: no image size (keys W_{nm}/H_{nm}); pass size=(w, h)")
            if not fe.getNode(f"Rot_{nm}").empty():
                R = _matrix(extri_p, nm, f"Rot_{nm}", mat(fe, extri_p, f"Rot_{nm}", nm), (3, 3))
                rvec = None
            else:
                R = None
                rvec = _matrix(extri_p, nm, f"R_{nm}", mat(fe, extri_p, f"R_{nm}", nm).ravel(), (3,))
            t = _matrix(extri_p, nm, f"T_{nm}", mat(fe, extri_p, f"T_{nm}", nm).ravel(), (3,))
            cams.append(_make_camera(extri_p, nm, cam_size, K, dist, R=R, rvec=rvec, t=t))
    finally:
        fi.release()
        fe.release()
    if not cams:
        raise _err(intri_p, "'names' is empty")
    return CameraRig(tuple(cams))


def write_opencv_yml(path, rig: CameraRig) -> tuple[Path, Path]:
    """Write ``intri.yml`` + ``extri.yml`` (EasyMocap layout, plus ``W_<n>``/``H_<n>``).

    ``path`` is the folder or the ``intri.yml`` path; returns both paths.
    """
    import cv2

    path = Path(path)
    if path.suffix == "":
        path.mkdir(parents=True, exist_ok=True)
    intri_p, extri_p = _yml_pair(path)
    intri_p.parent.mkdir(parents=True, exist_ok=True)

    def names(fs):
        fs.startWriteStruct("names", cv2.FileNode_SEQ)
        for c in rig:
            fs.write("", c.name)
        fs.endWriteStruct()

    fi = cv2.FileStorage(str(intri_p), cv2.FILE_STORAGE_WRITE)
    names(fi)
    for c in rig:
        fi.write(f"K_{c.name}", c.K)
        fi.write(f"dist_{c.name}", c.dist.reshape(1, 5))
        fi.write(f"W_{c.name}", int(c.size[0]))
        fi.write(f"H_{c.name}", int(c.size[1]))
    fi.release()
    fe = cv2.FileStorage(str(extri_p), cv2.FILE_STORAGE_WRITE)
    names(fe)
    for c in rig:
        fe.write(f"R_{c.name}", rodrigues(c.R).reshape(3, 1))
        fe.write(f"Rot_{c.name}", c.R)
        fe.write(f"T_{c.name}", c.t.reshape(3, 1))
    fe.release()
    return intri_p, extri_p


# ============================================================================ dispatch
def detect_format(path) -> str:
    """Guess the calibration format of a file or folder (one of :data:`FORMATS`)."""
    path = Path(path)
    if path.is_dir():
        if (path / "intri.yml").is_file() or (path / "extri.yml").is_file():
            return "opencv"
        if any(path.glob("*.cal")):
            return "humaneva"
        if (path / "calibration.toml").is_file():
            return "toml"
        raise _err(path, "folder holds no known calibration (intri.yml/extri.yml, *.cal, calibration.toml)")
    name = path.name.lower()
    if name.endswith(".toml"):
        return "toml"
    if name.endswith(".cal"):
        return "humaneva"
    if name.endswith((".qca.txt", ".qca")):
        return "qualisys"
    if name.endswith((".yml", ".yaml")):
        return "opencv"
    if not path.exists():
        raise _err(path, "calibration file not found")
    try:
        head = path.read_bytes()[:512].decode("utf-8", errors="replace").lstrip()
    except OSError as exc:
        raise _err(path, f"cannot read: {exc}") from None
    if head.startswith("<") and "<calibration" in head:
        return "qualisys"
    if head.startswith("%YAML"):
        return "opencv"
    if head.startswith("["):
        return "toml"
    toks = head.split()
    if toks and all(_is_float(t) for t in toks[:22]):
        return "humaneva"
    raise _unknown_format(path)


def _is_float(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


def read_calibration(path, format: str | None = None, size=None, qualisys_divide_dist: bool = True,
                     qualisys_naming: str = "index", names: Sequence[str] | None = None) -> CameraRig:
    """Read a calibration file or folder of any supported format into a :class:`CameraRig`.

    Parameters
    ----------
    path : file or folder
    format : one of :data:`FORMATS`, default detected from the suffix / content.
    size : (int, int), optional
        Image size for formats that do not store it (HumanEva: default 656x490; OpenCV yml
        without ``W_``/``H_`` entries).
    qualisys_divide_dist, qualisys_naming : see :func:`read_qualisys`.
    names : optional, keep only these cameras, in this order.
    """
    path = Path(path)
    fmt = detect_format(path) if format is None else format
    if fmt == "toml":
        p = path / "calibration.toml" if path.is_dir() else path
        rig = read_calibration_toml(p)
    elif fmt == "humaneva":
        sz = HUMANEVA_SIZE if size is None else tuple(size)
        rig = read_humaneva_folder(path, sz) if path.is_dir() else CameraRig((read_humaneva_cal(path, sz),))
    elif fmt == "qualisys":
        rig = read_qualisys(path, divide_dist=qualisys_divide_dist, naming=qualisys_naming)
    elif fmt == "opencv":
        rig = read_opencv_yml(path, size=size)
    else:
        raise _unknown_format(path, fmt)
    if names is not None:
        try:
            rig = rig.subset(list(names))
        except KeyError as exc:
            raise _err(path, str(exc.args[0])) from None
    return rig


def write_calibration(path, rig: CameraRig, format: str | None = None) -> list[Path]:
    """Write ``rig`` in ``format`` (default from the suffix: .toml, .cal, .yml; a folder -> opencv).

    ``humaneva`` writes one ``<name>.cal`` per camera into the folder ``path`` (or one file
    when ``path`` ends in ``.cal`` and the rig has one camera). Returns the written paths.
    """
    path = Path(path)
    fmt = format
    if fmt is None:
        low = path.name.lower()
        if low.endswith(".toml"):
            fmt = "toml"
        elif low.endswith(".cal"):
            fmt = "humaneva"
        elif low.endswith((".yml", ".yaml")) or path.suffix == "":
            fmt = "opencv"
        else:
            raise _err(path, f"cannot tell the calibration format from the name; pass format= ({', '.join(FORMATS)})")
    if fmt == "toml":
        return [write_calibration_toml(path, rig)]
    if fmt == "humaneva":
        if path.name.lower().endswith(".cal"):
            if len(rig) != 1:
                raise _err(path, f"a .cal file holds one camera, the rig has {len(rig)}; give a folder")
            return [write_humaneva_cal(path, rig[0])]
        path.mkdir(parents=True, exist_ok=True)
        return [write_humaneva_cal(path / f"{c.name}.cal", c) for c in rig]
    if fmt == "opencv":
        return list(write_opencv_yml(path, rig))
    if fmt == "qualisys":
        raise _err(path, "writing Qualisys .qca.txt is not supported (read only)")
    raise _unknown_format(path, fmt)
