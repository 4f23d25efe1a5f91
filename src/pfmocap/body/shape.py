"""Body size: segment lengths (bone rest offsets) and girths, from anthropometric ratios.

Proportions of the body height ``H`` follow Drillis & Contini (1966) as tabulated by
Winter, *Biomechanics and Motor Control of Human Movement* (segment lengths: upper arm
0.186 H, forearm 0.146 H, hand 0.108 H, thigh 0.245 H, shank 0.246 H, foot 0.152 H, ankle
height 0.039 H, shoulder joint height ~0.80 H, head 0.13 H ...). Joint-centre heights used
here (standing, floor at 0): ankle 0.039 H, knee 0.285 H, hip 0.52 H, neck base (C7) 0.82 H,
head top 1.0 H; hip joint centres 0.095 H apart, shoulder joint centres 0.23 H apart.

Size space (:func:`size_from_coefficients`): ``K = 5`` standardized coefficients, each
bounded to ``[-3, 3]`` (+-3 population standard deviations, so sizes stay plausible):

===  ======================  ===================================================
k    mode                    effect per unit coefficient
===  ======================  ===================================================
0    stature                 height * (1 + 0.04 c0)
1    leg / torso ratio       leg segments * (1 + 0.03 c1), torso absorbs the rest
2    arm length              arm segments * (1 + 0.04 c2)
3    shoulder / hip width    shoulders * (1 + 0.06 c3), hips * (1 + 0.03 c3)
4    girth                   every radius * (1 + 0.12 c4)
===  ======================  ===================================================
"""

from __future__ import annotations

import dataclasses

import numpy as np

from pfmocap._arrays import readonly
from pfmocap.body.skeleton import BONE_NAMES
from pfmocap.errors import ConfigError, check_array
from pfmocap.io.session import STATURE_RANGE_M

__all__ = ["N_SIZE_COEFFS", "SIZE_COEFF_BOUNDS", "BodySize", "n_size_coeffs", "normalize_sex",
           "size_from_coefficients"]

N_SIZE_COEFFS = 5
SIZE_COEFF_BOUNDS = readonly([[-3.0, 3.0]] * N_SIZE_COEFFS)
_MODE_STD = np.array([0.04, 0.03, 0.04, 0.06, 0.12])

# Per-bone girth rings (x half-depth, y half-width) at proximal / middle / distal stations,
# as fractions of the height. For feet / toes the pair is (z half-height, y half-width).
_RADII = {
    "pelvis": [(0.050, 0.075), (0.062, 0.098), (0.058, 0.090)],
    "lower_spine": [(0.058, 0.088), (0.063, 0.094), (0.060, 0.092)],
    "upper_spine": [(0.062, 0.092), (0.068, 0.103), (0.052, 0.088)],
    "neck": [(0.034, 0.036), (0.031, 0.032), (0.030, 0.031)],
    "head": [(0.057, 0.045), (0.057, 0.045), (0.065, 0.065)],  # ellipsoid: rx, ry / rz, - (see head_radii)
    "clavicle": [(0.030, 0.030), (0.032, 0.032), (0.033, 0.033)],
    "upper_arm": [(0.030, 0.028), (0.029, 0.027), (0.024, 0.022)],
    "forearm": [(0.022, 0.021), (0.022, 0.020), (0.017, 0.013)],
    "hand": [(0.016, 0.010), (0.030, 0.013), (0.022, 0.009)],
    "thigh": [(0.052, 0.050), (0.045, 0.043), (0.032, 0.031)],
    "shank": [(0.032, 0.031), (0.031, 0.029), (0.021, 0.020)],
    "foot": [(0.018, 0.020), (0.0149, 0.027), (0.011, 0.029)],  # middle height ~ linear: flat sole
    "toes": [(0.010, 0.028), (0.009, 0.026), (0.006, 0.020)],
}


def n_size_coeffs() -> int:
    """Number of size coefficients ``K``."""
    return N_SIZE_COEFFS


@dataclasses.dataclass(frozen=True, eq=False)
class BodySize:
    """Segment lengths and girths of one person (metres).

    Attributes
    ----------
    height : float
        Standing height (floor to head top), metres.
    offsets : (B, 3) float
        Rest position of each bone's origin (its proximal joint centre) in the parent's
        frame; the root's row is zero (the root translation is the hip-centre midpoint).
    radii : (B, 3, 2) float
        Girth rings per bone at proximal / middle / distal stations: (half-depth along x,
        half-width along y); feet and toes: (half-height along z, half-width along y).
    head_radii : (3,) float
        Head ellipsoid semi-axes (x, y, z).
    head_top : float
        Height of the head top above the head bone's origin (along the head's z).
    hand_length, foot_length, heel_length, ankle_height : float
        Hand (wrist to fingertip), foot (heel to toe tip), heel behind the ankle joint,
        ankle joint height above the sole.
    hip_width, shoulder_width : float
        Distance between the hip joint centres / between the shoulder joint centres.
    coeffs : (K,) float
        The size coefficients this size was made from.
    """

    height: float
    offsets: np.ndarray
    radii: np.ndarray
    head_radii: np.ndarray
    head_top: float
    hand_length: float
    foot_length: float
    heel_length: float
    ankle_height: float
    hip_width: float
    shoulder_width: float
    coeffs: np.ndarray
    sex: str | None = None

    @classmethod
    def from_height(cls, height_m: float = 1.75, sex: str | None = None) -> BodySize:
        """The average body of a given height (all size coefficients zero)."""
        return size_from_coefficients(np.zeros(N_SIZE_COEFFS), height_m, sex)

    def segment_length(self, bone: str) -> float:
        """Length of the rest offset of ``bone`` (distance to its parent's joint)."""
        return float(np.linalg.norm(self.offsets[BONE_NAMES.index(bone)]))


_SEX_NAMES = {None: None, "male": "male", "female": "female", "m": "male", "f": "female"}


def normalize_sex(sex: str | None) -> str | None:
    """``None``, ``"male"`` or ``"female"`` from any accepted spelling (``"m"`` / ``"f"`` too)."""
    try:
        return _SEX_NAMES[sex]
    except (KeyError, TypeError):
        raise ConfigError(f"sex must be None, 'male' / 'm' or 'female' / 'f', got {sex!r}") from None


def size_from_coefficients(coeffs: np.ndarray, height_m: float = 1.75, sex: str | None = None) -> BodySize:
    """Body size from ``K`` standardized size coefficients and a reference height.

    Parameters
    ----------
    coeffs : (K,) float
        Size coefficients, each within ``SIZE_COEFF_BOUNDS`` (see module table).
    height_m : float
        Reference stature in metres (the actual stature is ``height_m * (1 + 0.04 c0)``).
    sex : {None, "male", "female", "m", "f"}
        Optional sex-specific width proportions (female: hips wider, shoulders narrower);
        ``"m"`` / ``"f"`` (the ``subject.toml`` spelling) mean ``"male"`` / ``"female"``.
    """
    c = check_array("coeffs", coeffs, (N_SIZE_COEFFS,), "fiu").astype(np.float64)
    if not np.all(np.isfinite(c)) or np.any(c < SIZE_COEFF_BOUNDS[:, 0] - 1e-9) or np.any(
        c > SIZE_COEFF_BOUNDS[:, 1] + 1e-9
    ):
        raise ConfigError(f"size coefficients {c.tolist()} outside the plausible bounds [-3, 3]")
    lo, hi = STATURE_RANGE_M
    if not (lo <= float(height_m) <= hi):
        raise ConfigError(f"height {height_m!r} m is not a plausible human stature ({lo}..{hi} m)")
    sex = normalize_sex(sex)
    f = 1.0 + _MODE_STD * c
    H = float(height_m) * f[0]
    f_leg, f_arm, f_sh, f_g = f[1], f[2], f[3], f[4]
    f_hip = 1.0 + 0.5 * (f_sh - 1.0)
    w_sh, w_hip = {None: (1.0, 1.0), "male": (1.03, 0.97), "female": (0.94, 1.06)}[sex]

    ankle_h = 0.039 * H
    thigh = 0.235 * H * f_leg
    shank = 0.246 * H * f_leg
    z_hip = ankle_h + shank + thigh
    u = H - z_hip  # hip centre to head top (nominally 0.48 H)
    sh_half = 0.115 * H * f_sh * w_sh
    hip_half = 0.0475 * H * f_hip * w_hip
    stern = 0.02 * H * f_sh * w_sh
    upper_arm, forearm, hand = 0.186 * H * f_arm, 0.146 * H * f_arm, 0.108 * H * f_arm
    foot_len = 0.152 * H
    mtp = 0.6 * foot_len
    off = {
        "pelvis": (0.0, 0.0, 0.0),
        "lower_spine": (0.0, 0.0, 0.125 * u),
        "upper_spine": (0.0, 0.0, 0.25 * u),
        "neck": (0.0, 0.0, 0.25 * u),
        "head": (0.0, 0.0, 0.135 * u),
        "l_clavicle": (0.0, stern, 0.229 * u),
        "l_upper_arm": (0.0, sh_half - stern, -0.021 * u),
        "l_forearm": (0.0, 0.0, -upper_arm),
        "l_hand": (0.0, 0.0, -forearm),
        "l_thigh": (0.0, hip_half, 0.0),
        "l_shank": (0.0, 0.0, -thigh),
        "l_foot": (0.0, 0.0, -shank),
        "l_toes": (mtp, 0.0, -(ankle_h - 0.010 * H)),
    }
    offsets = np.zeros((len(BONE_NAMES), 3))
    radii = np.zeros((len(BONE_NAMES), 3, 2))
    for i, b in enumerate(BONE_NAMES):
        side, base = (b[0], b[2:]) if b[:2] in ("l_", "r_") else ("", b)
        o = np.array(off["l_" + base] if side else off[b])
        if side == "r":
            o[1] = -o[1]
        offsets[i] = o
        torso_w = {"pelvis": f_hip * w_hip, "upper_spine": f_sh * w_sh}.get(base, 1.0)
        r = np.array(_RADII[base]) * H * f_g
        if base in ("pelvis", "upper_spine", "lower_spine"):
            r[:, 1] *= torso_w
        radii[i] = r
    hr = np.array([0.057, 0.045, 0.065]) * H * np.array([f_g**0.3, f_g**0.3, 1.0])
    return BodySize(
        height=H,
        offsets=readonly(offsets, np.float64),
        radii=readonly(radii, np.float64),
        head_radii=readonly(hr, np.float64),
        head_top=0.24 * u,
        hand_length=hand,
        foot_length=foot_len,
        heel_length=0.2 * foot_len,
        ankle_height=ankle_h,
        hip_width=2.0 * hip_half,
        shoulder_width=2.0 * sh_half,
        coeffs=readonly(c, np.float64),
        sex=sex,
    )
