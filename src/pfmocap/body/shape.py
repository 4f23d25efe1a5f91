"""Body size: segment lengths (bone rest offsets) and girths, from anthropometric ratios.

Proportions of the body height ``H`` follow Drillis & Contini (1966) as tabulated by
Winter, *Biomechanics and Motor Control of Human Movement* (segment lengths: upper arm
0.186 H, forearm 0.146 H, hand 0.108 H, thigh 0.245 H, shank 0.246 H, foot 0.152 H, ankle
height 0.039 H, shoulder joint height ~0.80 H, head 0.13 H ...). Joint-centre heights used
here (standing, floor at 0): ankle 0.039 H, knee 0.285 H, hip 0.52 H, neck base (C7) 0.82 H,
head top 1.0 H; hip joint centres 0.095 H apart, shoulder joint centres 0.23 H apart.

Size space (:func:`size_from_coefficients`): ``K = 17`` standardized coefficients, each
bounded to ``[-3, 3]`` (+-3 population standard deviations, so sizes stay plausible). The
first five are whole-body modes; the rest scale ONE segment each (the proportions that a
subject's segments show and five modes cannot: a long shank with a short upper arm, a long
trunk on long legs), each with the spread of that proportion in adult populations (segment
length / stature varies by 3-5 %, the shoulder drop and the ankle height by more; Winter's
tables, ANSUR-type surveys):

===  ======================  ===================================================
k    mode                    effect per unit coefficient
===  ======================  ===================================================
0    stature                 height * (1 + 0.04 c0)
1    leg / torso ratio       leg segments * (1 + 0.03 c1), torso absorbs the rest
2    arm length              arm segments * (1 + 0.04 c2)
3    shoulder / hip width    shoulders * (1 + 0.06 c3), hips * (1 + 0.03 c3)
4    girth                   every radius * (1 + 0.12 c4)
5    thigh                   thigh * (1 + 0.035 c5)
6    shank                   shank * (1 + 0.035 c6)
7    upper arm               upper arm * (1 + 0.05 c7)
8    forearm                 forearm * (1 + 0.04 c8)
9    trunk                   pelvis -> neck base (spine segments) * (1 + 0.035 c9)
10   neck + head             neck base -> head top * (1 + 0.06 c10)
11   shoulder width          shoulder joint distance * (1 + 0.05 c11)
12   hip width               hip joint distance * (1 + 0.06 c12)
13   ankle height            ankle joint above the sole * (1 + 0.10 c13)
14   shoulder drop           shoulder joints below the neck base * (1 + 0.30 c14)
15   torso girth             trunk depth and width * (1 + 0.08 c15)
16   hand                    hand length * (1 + 0.08 c16)
===  ======================  ===================================================

Modes 5-15 leave the stature of :meth:`BodySize.from_height` unless they change a vertical
segment: ``BodySize.height`` is always the model's own floor-to-head-top height. A vector of
the first five coefficients only (the size space before modes 5-15, e.g. an older
``state.npz``) is read with the others at zero: the same body.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from pfmocap._arrays import readonly
from pfmocap.body.skeleton import BONE_NAMES
from pfmocap.errors import ConfigError, check_array
from pfmocap.io.session import STATURE_RANGE_M

__all__ = [
    "JOINT_MODES",
    "MODE_STD",
    "N_SIZE_COEFFS",
    "SIZE_COEFF_BOUNDS",
    "SIZE_MODE_NAMES",
    "BodySize",
    "full_coefficients",
    "n_size_coeffs",
    "normalize_sex",
    "size_from_coefficients",
]

N_SIZE_COEFFS = 17
SIZE_COEFF_BOUNDS = readonly([[-3.0, 3.0]] * N_SIZE_COEFFS)
#: Relative change per unit coefficient of each mode (module table).
MODE_STD = readonly([0.04, 0.03, 0.04, 0.06, 0.12,
                     0.035, 0.035, 0.05, 0.04, 0.035, 0.06, 0.05, 0.06, 0.10, 0.30, 0.08, 0.08])
#: Name of each size coefficient (module table).
SIZE_MODE_NAMES: tuple[str, ...] = (
    "stature", "leg_torso", "arm_length", "width", "girth", "thigh", "shank", "upper_arm", "forearm",
    "trunk", "neck_head", "shoulder_width", "hip_width", "ankle_height", "shoulder_drop", "torso_girth", "hand")
N_WHOLE_BODY_MODES = 5
#: The modes that move any of the 15 evaluation joints (all but the girths, the ankle height
#: and the hand length).
JOINT_MODES: tuple[int, ...] = (0, 1, 2, 3, 5, 6, 7, 8, 9, 10, 11, 12, 14)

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
    head_front : float
        The head top's offset in front of the head bone's axis (along the head's x): the head
        ellipsoid sits in front of the neck, and the head-top joint is the top of that surface.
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
    head_front: float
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


def full_coefficients(coeffs) -> np.ndarray:
    """``(K,)`` float64 coefficients from ``(K,)`` or the five whole-body modes ``(5,)`` (others 0)."""
    c = np.asarray(coeffs)
    if c.ndim == 1 and c.shape[0] == N_WHOLE_BODY_MODES:
        c = np.concatenate([c, np.zeros(N_SIZE_COEFFS - N_WHOLE_BODY_MODES, c.dtype)])
    return check_array("coeffs", c, (N_SIZE_COEFFS,), "fiu").astype(np.float64)


def size_from_coefficients(coeffs: np.ndarray, height_m: float = 1.75, sex: str | None = None) -> BodySize:
    """Body size from ``K`` standardized size coefficients and a reference height.

    Parameters
    ----------
    coeffs : (K,) float, or (5,) float
        Size coefficients, each within ``SIZE_COEFF_BOUNDS`` (see module table). Five values
        are the whole-body modes alone (modes 5.. at zero).
    height_m : float
        Reference stature in metres (the stature with modes 5.. at zero is
        ``height_m * (1 + 0.04 c0)``).
    sex : {None, "male", "female", "m", "f"}
        Optional sex-specific width proportions (female: hips wider, shoulders narrower);
        ``"m"`` / ``"f"`` (the ``subject.toml`` spelling) mean ``"male"`` / ``"female"``.
    """
    c = full_coefficients(coeffs)
    if not np.all(np.isfinite(c)) or np.any(c < SIZE_COEFF_BOUNDS[:, 0] - 1e-9) or np.any(
        c > SIZE_COEFF_BOUNDS[:, 1] + 1e-9
    ):
        raise ConfigError(f"size coefficients {c.tolist()} outside the plausible bounds [-3, 3]")
    lo, hi = STATURE_RANGE_M
    if not (lo <= float(height_m) <= hi):
        raise ConfigError(f"height {height_m!r} m is not a plausible human stature ({lo}..{hi} m)")
    sex = normalize_sex(sex)
    f = 1.0 + MODE_STD * c
    H = float(height_m) * f[0]
    f_leg, f_arm, f_sh, f_g = f[1], f[2], f[3], f[4]
    (f_thigh, f_shank, f_upper, f_fore, f_trunk, f_head, f_shw, f_hipw, f_ankle, f_drop,
     f_tg, f_hand) = f[N_WHOLE_BODY_MODES:]
    f_hip = 1.0 + 0.5 * (f_sh - 1.0)
    w_sh, w_hip = {None: (1.0, 1.0), "male": (1.03, 0.97), "female": (0.94, 1.06)}[sex]

    # the whole-body modes' stature split (the five-mode body), then each segment's own factor
    ankle0 = 0.039 * H
    thigh0, shank0 = 0.235 * H * f_leg, 0.246 * H * f_leg
    u = H - (ankle0 + shank0 + thigh0)  # hip centre to head top (nominally 0.48 H)
    ankle_h, thigh, shank = ankle0 * f_ankle, thigh0 * f_thigh, shank0 * f_shank
    t = u * f_trunk  # trunk factor: spine segments (and the clavicles' height on them)
    hu = u * f_head  # neck + head factor: head bone offset and head top
    drop = 0.042 * u * f_drop  # shoulder joint below the neck base (nominally 0.042 u)
    sh_half = 0.115 * H * f_sh * w_sh * f_shw
    hip_half = 0.0475 * H * f_hip * w_hip * f_hipw
    stern = 0.02 * H * f_sh * w_sh
    upper_arm, forearm, hand = 0.186 * H * f_arm * f_upper, 0.146 * H * f_arm * f_fore, 0.108 * H * f_arm * f_hand
    foot_len = 0.152 * H
    mtp = 0.6 * foot_len
    off = {
        "pelvis": (0.0, 0.0, 0.0),
        "lower_spine": (0.0, 0.0, 0.125 * t),
        "upper_spine": (0.0, 0.0, 0.25 * t),
        "neck": (0.0, 0.0, 0.25 * t),
        "head": (0.0, 0.0, 0.135 * hu),
        "l_clavicle": (0.0, stern, 0.229 * t),
        "l_upper_arm": (0.0, sh_half - stern, 0.021 * t - drop),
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
        torso_w = {"pelvis": f_hip * w_hip * f_hipw, "upper_spine": f_sh * w_sh * f_shw}.get(base, 1.0)
        r = np.array(_RADII[base]) * H * f_g
        if base in ("pelvis", "upper_spine", "lower_spine"):
            r[:, 1] *= torso_w
            r *= f_tg
        radii[i] = r
    hr = np.array([0.057, 0.045, 0.065]) * H * np.array([f_g**0.3, f_g**0.3, 1.0])
    height = float(ankle_h + shank + thigh + 0.625 * t + 0.375 * hu)
    return BodySize(
        height=height,
        offsets=readonly(offsets, np.float64),
        radii=readonly(radii, np.float64),
        head_radii=readonly(hr, np.float64),
        head_top=0.24 * hu,
        head_front=0.012 * height,
        hand_length=hand,
        foot_length=foot_len,
        heel_length=0.2 * foot_len,
        ankle_height=ankle_h,
        hip_width=2.0 * hip_half,
        shoulder_width=2.0 * sh_half,
        coeffs=readonly(c, np.float64),
        sex=sex,
    )
