"""The hierarchical sampler's plan over named partitions (no pfmocap imports: any stage may use it).

One class for both sides: :mod:`pfmocap.body.skeleton` builds the body's plan and
:mod:`pfmocap.sampling` searches by it (re-exported as ``pfmocap.sampling.Hierarchy``), so
``sampling`` needs no body and nobody converts between two copies.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

__all__ = ["Hierarchy"]


@dataclass(frozen=True)
class Hierarchy:
    """Which partitions the hierarchical strategy anneals first and how limbs group.

    ``torso``: partition names annealed together first, in order. ``limb_groups``: groups of
    limbs searched by parallel pipelines (limbs of one group are independent given the
    torso), each limb a proximal-to-distal tuple of partition names, e.g.
    ``((("l_thigh", "l_shank"), ("r_thigh", "r_shank")), (("l_upper_arm", ...), ...))``.
    """

    torso: tuple[str, ...]
    limb_groups: tuple[tuple[tuple[str, ...], ...], ...] = ()

    def __post_init__(self):
        object.__setattr__(self, "torso", tuple(str(t) for t in self.torso))
        object.__setattr__(self, "limb_groups", tuple(tuple(tuple(str(s) for s in limb) for limb in g)
                                                      for g in self.limb_groups))

    @classmethod
    def coerce(cls, obj) -> Hierarchy | None:
        """Accept a Hierarchy, None or a mapping with ``torso`` and ``limb_groups`` (a TOML table)."""
        if obj is None or isinstance(obj, Hierarchy):
            return obj
        if not isinstance(obj, Mapping):
            raise TypeError(f"hierarchy: expected a Hierarchy or a mapping, got {type(obj).__name__}")
        return cls(tuple(obj.get("torso", ())), tuple(obj.get("limb_groups", ())))

    def names(self) -> list[str]:
        """Every partition named, torso first."""
        out = list(self.torso)
        for g in self.limb_groups:
            for limb in g:
                out.extend(limb)
        return out
