"""The layered observation model of a run: shape, static blocking, appearance, dynamic blocking.

``TrackConfig.observation`` switches the layers, cumulatively, for ablations (paper secs. 3.3-3.4):

- ``shape``: silhouette XOR of the foreground alone (no blocking layer);
- ``static``: + the static blocking layer I_B from occluders.toml (tables, doors);
- ``appearance``: + the colour appearance term, omega = alpha (1 - NORM(e_S)) + beta NORM(c_A);
- ``full``: + the implicit environment model, I'_F = AND(I_F, I_H), I''_B (eqs. 5-7), plugged
  into the blocking layer per frame (``BlockingLayer.with_human``).

With ``appearance.gate_m > 0`` the colour masks are gated in space by the previous frame's
estimate (:attr:`AppearanceLayer.prior`, saved with the model): by default the person-coloured
foreground is kept only in the connected blobs that hold a pixel matching a part near that
part's projection (``gate = "components"``), so a second person's skin and dark trousers, cut
off from the subject by their own shirt, are blocked instead of pulling a limb.

:class:`AppearanceLayer` keeps the run's :class:`~pfmocap.observe.appearance.AppearanceModel`:
learned from the first frame's estimate and refined every ``appearance.refine_every`` frames
from a confident estimate (:meth:`AppearanceLayer.learn`, called by the tracker), at the
likelihood's scale like the layers (with ``likelihood.scale`` > 1 from the centre pixels of the
coarse images and the estimate rendered by the coarse cameras). Until
anything is learned the frame is scored as ``static``. Per camera and frame, an image that
cannot be trusted for colour (grayscale, black, saturated) or where too few foreground pixels
look like the person falls back to shape with static blocking there (logged once per camera
and reason). :meth:`AppearanceLayer.layer` makes one frame's layered observation
(:class:`LayeredFrame`); :class:`pfmocap.tracking.frames.FrameObservation` caches it per model
version and :func:`pfmocap.tracking.scoring.make_score` scores it.
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from pfmocap.errors import SessionError
from pfmocap.observe.appearance import (
    AppearanceConfig,
    AppearanceFrame,
    AppearanceModel,
    frame_problem,
    gate_by_components,
    human_and_part_bits,
    near_part_bits,
)
from pfmocap.observe.blocking import BlockingLayer
from pfmocap.observe.silhouette import ObservationFrame, downsample_mask, silhouette_errors
from pfmocap.render.reference import triangle_parts
from pfmocap.render.zbuffer import facing_cameras, render_triangle_ids

log = logging.getLogger(__name__)

OBSERVATIONS = ("shape", "static", "appearance", "full")
STATE_KEY = "appearance_"  # prefix of the model's arrays in the tracker's saved state


def uses_appearance(observation: str) -> bool:
    """Whether an observation mode has the colour term."""
    return observation in ("appearance", "full")


def image_stack(images, size, names, root=None) -> np.ndarray:
    """(C, Hm, Wm, 3) uint8 BGR of the cameras' frames (padded with black to the largest).

    ``images``: one (H, W, 3) uint8 (or (H, W) grayscale, repeated to 3 channels) per camera;
    ``size (C, 2)`` (width, height). Anything else raises a SessionError naming the camera.
    """
    size = np.asarray(size)
    Wm, Hm = size.max(axis=0)
    out = np.zeros((len(names), int(Hm), int(Wm), 3), np.uint8)
    for c, (cam, img) in enumerate(zip(names, images)):
        img = np.asarray(img)
        if img.ndim == 2:
            img = np.repeat(img[..., None], 3, axis=2)
        if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
            raise SessionError(f"camera {cam}: expected an 8-bit colour image, got shape {img.shape} "
                               f"{img.dtype}", root)
        out[c, :img.shape[0], :img.shape[1]] = img[:Hm, :Wm]
    return out


def coarse_images(images, scale: int) -> np.ndarray:
    """(C, ceil(H/s), ceil(W/s), 3): the centre pixel (s // 2) of every s x s block of images
    (C, H, W, 3) (no colour mixing at edges, unlike an average), padded with black."""
    s = int(scale)
    C, H, W, _ = images.shape
    out = np.zeros((C, -(-H // s), -(-W // s), 3), images.dtype)
    sub = images[:, s // 2::s, s // 2::s]
    out[:, :sub.shape[1], :sub.shape[2]] = sub
    return out


@dataclass(frozen=True, eq=False)
class LayeredFrame:
    """One frame's layered observation (what the score uses, and the pictures of Fig. 7/8).

    Attributes
    ----------
    images : (C, H, W, 3) uint8 BGR camera images (padded)
    human : (C, H, W) bool I_H (the human appearance mask)
    fg : (C, H, W) bool the foreground the shape term uses (I'_F in ``full``, else I_F)
    block : (C, H, W) bool the blocking layer it uses (I''_B in ``full``, else I_B)
    use : (C,) bool cameras whose colours were trusted this frame
    appearance : AppearanceFrame (its ``obs`` is the silhouette observation of fg / block)
    version : the appearance model's version it was built with
    scale : the masks' and images' downsampling (the likelihood's scale: with scale > 1 the
        colour layers are built on the centre pixel of every scale x scale block and the
        majority-downsampled foreground, not at full resolution)
    """

    images: np.ndarray
    human: np.ndarray
    fg: np.ndarray
    block: np.ndarray
    use: np.ndarray
    appearance: AppearanceFrame
    version: int
    scale: int = 1


class AppearanceLayer:
    """The run's appearance model and the per-frame appearance / dynamic blocking layers.

    Parameters
    ----------
    body : pfmocap.tracking.scoring.BodyModel
    cams : CameraArrays, full resolution, model frame
    static : BlockingLayer of the session's occluders
    observation : ``appearance`` or ``full``
    config : AppearanceConfig
    scale, near : the likelihood's settings (``LikelihoodConfig``)
    """

    def __init__(self, body, cams, static: BlockingLayer, observation: str = "full",
                 config: AppearanceConfig | None = None, scale: int = 1, near: float | None = None):
        if not uses_appearance(observation):
            raise ValueError(f"AppearanceLayer: observation must be 'appearance' or 'full', got {observation!r}")
        self.body = body
        self.cams = cams
        self.static = static
        self.observation = observation
        self.config = config or AppearanceConfig()
        self.scale = int(scale)
        self.near = near
        self.names = tuple(static.names)
        mesh = body.mesh
        self.model = AppearanceModel(mesh.triangles, triangle_parts(mesh.triangles, mesh.part_ranges),
                                     mesh.part_ranges.shape[0], self.config, self.names)
        self.fallbacks: dict = {}
        self._since_refine = 0
        #: the last estimate given to :meth:`learn` (D,): the spatial gate of the next frame's colours
        self.prior: np.ndarray | None = None

    @property
    def version(self) -> int:
        """Changes whenever the model (and its lookup tables) changes."""
        return self.model.version

    def _fallback(self, cam: str, frame: int, reason: str) -> None:
        key = (cam, reason)
        self.fallbacks[key] = self.fallbacks.get(key, 0) + 1
        if self.fallbacks[key] == 1:
            log.warning("appearance: camera %s, frame %d: %s; its colours are not used there (shape with "
                        "static blocking; further frames of this camera and reason are not logged)",
                        cam, frame, reason)

    def problems(self, images) -> list:
        """Per camera why its image cannot be trusted for colour, or None."""
        return [frame_problem(images[c, :h, :w]) for c, (w, h) in enumerate(self.static.size)]

    # ------------------------------------------------------------------ per frame
    def layer(self, frame: int, fg: np.ndarray, images) -> LayeredFrame | None:
        """The layered observation of one frame, or None while nothing is learned.

        fg : (C, H, W) bool I_F; images : one BGR image per camera.
        """
        if not self.model.is_learned:
            return None
        imgs = image_stack(images, self.static.size, self.names)
        problems = self.problems(imgs)
        sc = self.scale
        static, cams = self.static, self.cams
        if sc > 1:  # the colour layers at the likelihood's scale: the centre pixel of each block
            imgs = coarse_images(imgs, sc)
            fg = downsample_mask(fg, sc)
            static, cams = self._coarse
        block = static.mask
        human, bits = human_and_part_bits(imgs, self.model)
        use = np.ones(len(self.names), bool)
        for c, (cam, problem) in enumerate(zip(self.names, problems)):
            if problem is not None:
                use[c] = False
                self._fallback(cam, frame, f"{problem} image")
                continue
            n_fg = int(np.count_nonzero(fg[c]))
            if n_fg >= 50 and int(np.count_nonzero(fg[c] & human[c])) < self.config.min_human_fraction * n_fg:
                use[c] = False
                self._fallback(cam, frame, f"under {100 * self.config.min_human_fraction:.0f} % of the "
                                           "foreground looks like the person")
        if self.config.gate_m > 0 and self.prior is not None:
            wv = self.body.vertices(self.prior[None])[0]
            kw = {} if self.near is None else {"near": self.near}
            near = near_part_bits(wv, self.body.mesh.part_ranges, cams, self.config.gate_m, bits.shape, **kw)
            if self.config.gate == "parts":
                bits = bits & near
                human = bits != 0
            else:
                bits, human = gate_by_components(fg, bits, near)
        fg_used, block_used = fg, block
        if self.observation == "full":
            dynamic, fgp = static.with_human(fg, human)
            if use.all():  # the arrays np.where would copy (nothing writes them)
                fg_used, block_used = fgp, dynamic.mask
            else:
                fg_used = np.where(use[:, None, None], fgp, fg)
                block_used = np.where(use[:, None, None], dynamic.mask, block)
        aframe = AppearanceFrame.build(fg_used, block_used, bits, self.model.n_parts, 1, use)
        if sc > 1:
            aframe = dataclasses.replace(aframe, obs=dataclasses.replace(aframe.obs, scale=sc))
        return LayeredFrame(imgs, human, fg_used, block_used, use, aframe, self.version, sc)

    @cached_property
    def _coarse(self) -> tuple[BlockingLayer, object]:
        """The static blocking layer and the cameras at the likelihood's scale."""
        sc = self.scale
        size = -(-np.asarray(self.static.size) // sc)
        mask = downsample_mask(self.static.mask, sc)
        mask.setflags(write=False)
        return BlockingLayer((("static", mask),), size, self.names), self.cams.scaled(sc)

    # ------------------------------------------------------------------ learning
    def learn(self, frame: int, pose: np.ndarray, fg: np.ndarray, images, obs: ObservationFrame,
              initial: bool = False) -> dict | None:
        """Learn from the first estimate (``initial``), or refine every ``refine_every`` frames
        when the estimate is confident (its e_S on ``obs`` < ``confident_error`` x |F & B|).

        Returns the model's learning info (``added``, ``cameras``, ``hidden``, ``confident``), or
        None when this frame is not a learning frame.
        """
        cfg = self.config
        self.prior = np.array(pose, float)
        if not initial and self.model.is_learned:
            self._since_refine += 1
            if not cfg.refine_every or self._since_refine < cfg.refine_every:
                return None
        self._since_refine = 0
        pose = np.asarray(pose, float)
        wv = self.body.vertices(pose[None])
        kw = {} if self.near is None else {"near": self.near}
        e = int(silhouette_errors(wv, self.body.mesh.part_ranges, self.cams, obs, topology=self.body.topology,
                                  **kw)[0].sum())
        area = float(obs.count_fb.sum())
        confident = area > 0 and e < cfg.confident_error * area
        first = not self.model.is_learned
        if not first and not confident:
            return {"added": 0, "cameras": (), "hidden": (), "confident": False}
        imgs = image_stack(images, self.static.size, self.names)
        problems = self.problems(imgs)
        for cam, problem in zip(self.names, problems):
            if problem is not None:
                self._fallback(cam, frame, f"{problem} image")
        ok = np.array([p is None for p in problems])
        static, cams, erode = self.static, self.cams, cfg.erode_px
        if self.scale > 1:  # learn where the colours are used: the centre pixels at the likelihood's scale
            imgs = coarse_images(imgs, self.scale)
            fg = downsample_mask(fg, self.scale)
            static, cams = self._coarse
            erode = -(-erode // self.scale)  # erode_px is in full-resolution pixels: coarse ones, rounded up
        zb = render_triangle_ids(wv[0], self.body.mesh.part_ranges, self.body.mesh.triangles, cams, **kw)
        face = facing_cameras(wv[0], self.body.mesh.triangles, cams, cfg.facing_cos)
        info = self.model.learn(imgs, zb.ids, face, fg, static.mask, frame=frame, confident=True,
                                initial=first, cameras_ok=ok, erode_px=erode)
        info["confident"] = confident
        if first and not self.model.is_learned:
            log.warning("appearance: nothing learned from frame %d (no camera showed the estimate in "
                        "colour); scoring on shape until a frame teaches the model", frame)
        return info

    # ------------------------------------------------------------------ resume
    def state(self) -> dict:
        """The model's arrays, keyed for the tracker's saved state."""
        out = {STATE_KEY + k: v for k, v in self.model.state().items()}
        out[STATE_KEY + "since_refine"] = np.int64(self._since_refine)
        if self.prior is not None:
            out[STATE_KEY + "prior"] = self.prior
        return out

    def restore(self, extra: dict) -> bool:
        """Restore the model from a saved state's ``extra``; False when it holds none."""
        mine = {k[len(STATE_KEY):]: v for k, v in extra.items() if k.startswith(STATE_KEY)}
        if not mine:
            return False
        self._since_refine = int(mine.pop("since_refine", 0))
        prior = mine.pop("prior", None)
        self.prior = None if prior is None else np.array(prior, float)
        self.model.restore(mine)
        return True
