"""ZED factory calibration files (``SN<serial>.conf``, INI), every generation.

Sections ``[LEFT_CAM_<RES>]`` / ``[RIGHT_CAM_<RES>]`` (fx fy cx cy k1 k2 [p1 p2 k3]) and ``[STEREO]``
(``Baseline``, ``TY``, ``TZ`` in mm; ``RX_<RES>``, ``CV_<RES>``, ``RZ_<RES>`` Rodrigues, rad). Section
and key names are case-insensitive, as Stereolabs' reader (SimpleIni, ``CSimpleIniA`` = no-case) is:
old ZED files say ``BaseLine=119.997`` and lack ``TY``/``TZ``/``k3``/``p1``/``p2`` (all default to 0).

**Which section for which image size.** The sections are different sensor modes, not scaled copies of
each other: FHD is a crop of 2K (same fx), HD720 is 2x2-binned (exactly half the 2K fx), VGA is binned
again and cropped. Scaling the 2K section to a 640x360 stream gives fx 405.7 px where HD/2 gives the
true 350.0: every depth 15.9 % too large. So a requested size must come from one native section by a
whole-number factor with the same aspect ratio (640x360 <- HD/2, 336x188 <- VGA/2, 960x540 <- FHD/2); the
smallest factor wins when several fit (640x360 is also FHD/3: recorders halve HD far more often). No fit
is refused with the native sizes listed; ``zed_section`` (``--zed-section``) names the section to scale.

**Signs of TY, TZ and RX/CV/RZ.** Stereolabs' own OpenCV rectification (zed-open-capture,
``examples/include/calibration.hpp``, ``initCalibration``; the same code in their zed-opencv-native
sample) builds ``T = (Baseline, TY, TZ)`` (``ty_<res>`` falling back to ``ty``) and
``R = Rodrigues(RX, CV, RZ)`` and passes both unchanged to ``cv::stereoRectify(..., R, T, ...,
CALIB_ZERO_DISPARITY)``. Negating all of T leaves stereoRectify's R1/R2 unchanged (it aligns the
baseline's line with x) and only flips the sign of P2[0,3], so the OpenCV-convention translation
with the right camera on the right is ``T = -(Baseline, TY, TZ) / 1000`` m with the same R. Negating the
baseline alone (and keeping TY/TZ) tilts the epipolar line by ~2 TY/Baseline and leaves the rows misaligned.
"""

from __future__ import annotations

import configparser
import re
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np

from stereotrack.sources.calib.model import StereoCalibration, check_left_right
from stereotrack.sources.calib.plausibility import warn_if_implausible

# Native section sizes (ZED, ZED Mini, ZED 2/2i: 2K/FHD/HD/VGA; ZED X / X Mini: FHD1200/FHD/SVGA).
ZED_RESOLUTIONS: dict[str, tuple[int, int]] = {
    "2K": (2208, 1242),
    "FHD": (1920, 1080),
    "HD": (1280, 720),
    "VGA": (672, 376),
    "FHD1200": (1920, 1200),
    "SVGA": (960, 600),
}
_ZED_ALIASES = {
    "HD2K": "2K",
    "2208X1242": "2K",
    "1080P": "FHD",
    "HD1080": "FHD",
    "1920X1080": "FHD",
    "720P": "HD",
    "HD720": "HD",
    "1280X720": "HD",
    "376P": "VGA",
    "672X376": "VGA",
    "1200P": "FHD1200",
    "HD1200": "FHD1200",
    "1920X1200": "FHD1200",
    "600P": "SVGA",
    "960X600": "SVGA",
}
_HEAD = re.compile(r"^\s*\[\s*(left_cam_|right_cam_|stereo\s*\])", re.IGNORECASE | re.MULTILINE)


def looks_like_zed(path: Path) -> bool:
    """True for an INI file with ZED camera or stereo sections."""
    try:
        head = path.read_text(errors="replace")[:8192]
    except OSError:
        return False
    return bool(_HEAD.search(head))


def zed_resolution_name(resolution: str | None = None, image_size: tuple[int, int] | None = None) -> str:
    """Canonical ZED section suffix (HD, FHD, 2K, VGA, ...) from a name or an exact native per-eye size."""
    if resolution:
        key = resolution.strip().upper().replace(" ", "")
        key = _ZED_ALIASES.get(key, key)
        if key not in ZED_RESOLUTIONS:
            raise ValueError(
                f"ZED section {resolution!r} unknown; use one of {sorted(ZED_RESOLUTIONS)} (or 720p/1080p/2K)"
            )
        return key
    if image_size is not None:
        for name, size in ZED_RESOLUTIONS.items():
            if size == tuple(image_size):
                return name
        raise ValueError(
            f"no ZED mode is {image_size[0]}x{image_size[1]} per eye; modes: {_sizes(ZED_RESOLUTIONS)}"
        )
    return "HD"


def _sizes(sections: dict[str, tuple[int, int]] | list[str]) -> str:
    names = list(sections)
    return ", ".join(
        f"{n} {ZED_RESOLUTIONS[n][0]}x{ZED_RESOLUTIONS[n][1]}" for n in names if n in ZED_RESOLUTIONS
    )


def choose_section(available: list[str], image_size: tuple[int, int], where: str) -> tuple[str, int]:
    """(section, factor) with native size == factor x ``image_size`` (smallest factor); ValueError if none."""
    w, h = image_size
    fits = []
    for name in available:
        nw, nh = ZED_RESOLUTIONS[name]
        if nw % w == 0 and nh % h == 0 and nw // w == nh // h:
            fits.append((nw // w, name))
    if not fits:
        raise ValueError(
            f"{where}: {w}x{h} per eye is not a native ZED section size or a whole-number fraction of one "
            f"(native sizes in this file: {_sizes(available)}); record at one of them (or half, a third...), "
            "or name the section the stream was scaled from: --zed-section NAME (source option zed_section)"
        )
    factor, name = min(fits)
    return name, factor


def _read_ini(path: Path) -> dict[str, dict[str, str]]:
    ini = configparser.ConfigParser(strict=False, interpolation=None)
    ini.optionxform = str.lower  # type: ignore[assignment,method-assign]  # configparser's documented key-case hook; typeshed types it as a method
    try:
        ini.read_string(path.read_text(errors="replace").lstrip("\ufeff"))  # SimpleIni skips a UTF-8 BOM too
    except configparser.Error as err:
        raise ValueError(f"{path}: not a ZED calibration INI file ({str(err).splitlines()[0]})") from err
    out: dict[str, dict[str, str]] = {}
    for sec in ini.sections():
        out.setdefault(sec.strip().upper(), {}).update(ini[sec])
    return out


def _float(value: str, where: str) -> float:
    try:
        return float(value.strip().replace(",", "."))  # some locales wrote decimal commas
    except ValueError as err:
        raise ValueError(f"{where}: {value!r} is not a number") from err


def read_zed_conf(
    path: str | Path,
    resolution: str | None = None,
    image_size: tuple[int, int] | None = None,
    zed_section: str | None = None,
) -> StereoCalibration:
    """The rig for one stream size: the native section it derives from, scaled (see module doc).

    ``zed_section`` (or its older name ``resolution``) picks the section by name (HD, 720p, FHD, 2K...);
    ``image_size`` (w, h) is the per-eye size of the stream; neither: the HD section at 1280x720.
    """
    path = Path(path)
    sections = _read_ini(path)
    available = [
        _ZED_ALIASES.get(s.split("_CAM_", 1)[1], s.split("_CAM_", 1)[1])
        for s in sections
        if s.startswith("LEFT_CAM_")
    ]
    available = [r for r in available if r in ZED_RESOLUTIONS]
    if not available:
        raise ValueError(
            f"{path}: no [LEFT_CAM_<RES>] section (RES one of {sorted(ZED_RESOLUTIONS)}); not a ZED file?"
        )
    name = zed_section or resolution
    if name:
        res = zed_resolution_name(name)
        if res not in available:
            raise ValueError(f"{path}: no [LEFT_CAM_{res}] section; this file has {_sizes(available)}")
        factor = 0
    elif image_size is not None:
        res, factor = choose_section(available, (int(image_size[0]), int(image_size[1])), str(path))
    else:
        res, factor = ("HD" if "HD" in available else available[0]), 1
    calib = _read_section(path, sections, res)
    if image_size is not None and tuple(image_size) != calib.size:
        label = (
            f"{res} /{factor}" if factor else f"{res} scaled to {image_size[0]}x{image_size[1]} (zed_section)"
        )
        calib = replace(calib.scaled(*image_size), source=f"{path} [{label}]")
    check_left_right(calib, "LEFT_CAM", "RIGHT_CAM")
    warn_if_implausible(calib)
    return calib


def _section_key(sections: dict[str, dict[str, str]], res: str, side: str) -> dict[str, str]:
    for sec, values in sections.items():
        if (
            sec.startswith(f"{side}_CAM_")
            and _ZED_ALIASES.get(sec.split("_CAM_", 1)[1], sec.split("_CAM_", 1)[1]) == res
        ):
            return values
    raise KeyError(f"{side}_CAM_{res}")


def _read_section(path: Path, sections: dict[str, dict[str, str]], res: str) -> StereoCalibration:
    cams = []
    for side in ("LEFT", "RIGHT"):
        try:
            s = {
                k: _float(v, f"{path} [{side}_CAM_{res}] {k}")
                for k, v in _section_key(sections, res, side).items()
            }
        except KeyError as err:
            raise ValueError(f"{path}: no [{err.args[0]}] section") from err
        missing = [k for k in ("fx", "fy", "cx", "cy") if k not in s]
        if missing:
            raise ValueError(f"{path}: [{side}_CAM_{res}] lacks {', '.join(missing)}")
        K = np.array([[s["fx"], 0, s["cx"]], [0, s["fy"], s["cy"]], [0, 0, 1]])
        D = [s.get(k, 0.0) for k in ("k1", "k2", "p1", "p2", "k3")]
        extra = [s.get(k, 0.0) for k in ("k4", "k5", "k6")]
        cams.append((K, np.array(D + extra if any(extra) else D)))
    st = sections.get("STEREO")
    if st is None:
        raise ValueError(f"{path}: no [STEREO] section (Baseline, TY, TZ, RX/CV/RZ)")
    where = f"{path} [STEREO]"

    def val(*names: str) -> float:
        for n in names:
            if n.lower() in st:
                return _float(st[n.lower()], f"{where} {n}")
        return 0.0

    if "baseline" not in st:
        raise ValueError(f"{where}: no Baseline (mm); keys found: {', '.join(sorted(st)) or 'none'}")
    r = res.lower()
    T = -np.array([val("baseline"), val(f"ty_{r}", "ty"), val(f"tz_{r}", "tz")]) / 1000.0
    rvec = np.array([val(f"rx_{r}", "rx"), val(f"cv_{r}", "cv"), val(f"rz_{r}", "rz")])
    R, _ = cv2.Rodrigues(rvec)
    (K1, D1), (K2, D2) = cams
    return StereoCalibration(K1, D1, K2, D2, R, T, *ZED_RESOLUTIONS[res], source=f"{path} [{res}]")


def write_zed_conf(calibs: dict[str, StereoCalibration], path: str | Path) -> None:
    """Write a ZED-style .conf; ``calibs`` maps section name (HD, FHD, ...) -> calibration at that size.

    Baseline/TY/TZ (mm, Stereolabs' sign: T = -(Baseline, TY, TZ)) come from the first entry (ZED files
    share them across sections); RX/CV/RZ are written per section.
    """
    if not calibs:
        raise ValueError("write_zed_conf: give at least one resolution")
    ini = configparser.ConfigParser()
    ini.optionxform = str  # type: ignore[assignment,method-assign]  # configparser's documented key-case hook; typeshed types it as a method
    first = next(iter(calibs.values()))
    stereo = {k: f"{-v * 1000.0:.6f}" for k, v in zip(("Baseline", "TY", "TZ"), first.T, strict=True)}
    for name, calib in calibs.items():
        res = zed_resolution_name(name)
        if calib.model != "pinhole":
            raise ValueError("write_zed_conf: ZED files hold pinhole (radial-tangential) models only")
        for side, K, D in (("LEFT", calib.K1, calib.D1), ("RIGHT", calib.K2, calib.D2)):
            d = list(D) + [0.0] * (5 - len(D))
            sec = {"fx": K[0, 0], "fy": K[1, 1], "cx": K[0, 2], "cy": K[1, 2]}
            sec.update(dict(zip(("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6"), d, strict=False)))
            ini[f"{side}_CAM_{res}"] = {k: repr(float(v)) for k, v in sec.items()}
        rvec = cv2.Rodrigues(calib.R)[0].ravel()
        stereo.update({f"{k}_{res}": repr(float(v)) for k, v in zip(("RX", "CV", "RZ"), rvec, strict=True)})
    ini["STEREO"] = stereo
    ini["MISC"] = {"Sensor_ID": "0"}
    with Path(path).open("w") as fh:
        ini.write(fh)
