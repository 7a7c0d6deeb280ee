"""Solver and bake settings of the HiRad add-on as dataclasses (no bpy, no string-keyed dicts).

The Blender glue reads `scene.hirad` into these once, at the operator boundary; everything
past that point takes the dataclass. `SolverSettings.solver_kwargs()` is the one place where
the settings become keyword arguments of `_hirad.Solver`.
"""

from __future__ import annotations

import dataclasses
import enum
from typing import Optional, Union


class Quality(enum.Enum):
    """Quality presets of the panel. CUSTOM means the user's own values are used."""

    DRAFT = "DRAFT"
    MEDIUM = "MEDIUM"
    HIGH = "HIGH"
    CUSTOM = "CUSTOM"


class UpdateMethod(enum.Enum):
    """How a light change reaches the solution (seed paper §3): the value is the solver's name."""

    AR = "ar"  # adaptive refine, §3.1
    FE = "fe"  # fractional emissivity, §3.2
    NAIVE = "naive"  # full re-solve with the lights as geometry (ground truth)

    @classmethod
    def from_blender(cls, identifier: str) -> "UpdateMethod":
        """'AR' | 'FE' | 'NAIVE' (the Blender enum identifiers) -> UpdateMethod."""
        try:
            return cls[identifier]
        except KeyError:
            raise ValueError(
                f"update method must be one of AR, FE, NAIVE, got {identifier!r}"
            ) from None


@dataclasses.dataclass(frozen=True)
class SolverSettings:
    """Keyword settings of `_hirad.Solver` (see the README's settings table).

    bf_epsilon: BF refinement threshold relative to the emitted power (0 = uniform).
    min_area: smallest element in scene units^2; None = automatic (2e-5 x total area).
    visibility_rays: jittered shadow rays per link (0 = no occlusion).
    max_iterations, tolerance: refinement pass cap and relative convergence threshold.
    threads: worker threads (0 = all cores). seed: visibility jitter seed.
    clustering: True, False or "auto" (a cluster hierarchy above the patches instead of
    linking every pair of them first; "auto" clusters scenes of more than 1000 patches).
    """

    bf_epsilon: float = 1e-3
    min_area: Optional[float] = None
    visibility_rays: int = 16
    max_iterations: int = 100
    tolerance: float = 1e-4
    threads: int = 0
    seed: int = 1
    clustering: Union[bool, str] = "auto"

    def __post_init__(self) -> None:
        if not self.bf_epsilon >= 0.0:
            raise ValueError(f"bf_epsilon must be >= 0, got {self.bf_epsilon}")
        if self.min_area is not None and not self.min_area > 0.0:
            raise ValueError(f"min_area must be > 0 or None (automatic), got {self.min_area}")
        if self.visibility_rays < 0:
            raise ValueError(f"visibility_rays must be >= 0, got {self.visibility_rays}")
        if self.threads < 0:
            raise ValueError(f"threads must be >= 0, got {self.threads}")
        if self.clustering not in (True, False, "auto"):
            raise ValueError(f"clustering must be True, False or 'auto', got {self.clustering!r}")

    def solver_kwargs(self) -> dict:
        """The keyword arguments of `_hirad.Solver(scene, **kwargs)`."""
        return dataclasses.asdict(self)


# The presets trade accuracy for time. Wall time of `build/hirad_solve scenes/cornell_box.obj
# --threads 1` with these values on the 2-core development machine: DRAFT 0.17 s,
# MEDIUM 0.43 s, HIGH 1.0 s.
PRESETS = {
    Quality.DRAFT: SolverSettings(bf_epsilon=1e-2, visibility_rays=4),
    Quality.MEDIUM: SolverSettings(bf_epsilon=3e-3, visibility_rays=16),
    Quality.HIGH: SolverSettings(bf_epsilon=1e-3, visibility_rays=32),
}


def resolve_settings(quality: Quality, custom: SolverSettings) -> SolverSettings:
    """The settings in force: a preset's refinement values, or `custom` for Quality.CUSTOM.

    A preset fixes bf_epsilon and visibility_rays; min_area, threads and the rest always come
    from `custom` (the user's values), so a preset never overrides the thread count.
    """
    if quality is Quality.CUSTOM:
        return custom
    preset = PRESETS[quality]
    return dataclasses.replace(
        custom, bf_epsilon=preset.bf_epsilon, visibility_rays=preset.visibility_rays
    )


def min_area_or_auto(value: float) -> Optional[float]:
    """The panel's min_area (0 = automatic) -> the solver's (None = automatic)."""
    if value < 0.0:
        raise ValueError(f"min_area must be >= 0 (0 = automatic), got {value}")
    return None if value == 0.0 else float(value)


@dataclasses.dataclass(frozen=True)
class LightmapSettings:
    """Scene-wide lightmap defaults (the lightmap baker may override per object).

    resolution: texels per side of each object's image. margin: dilation in texels.
    uv_map: UV map name ('' = create or use `hirad_lightmap`). output_dir: where images go.
    save_png: also write an 8-bit PNG, tone-mapped with `exposure` (stops).
    """

    resolution: int = 256
    margin: int = 4
    uv_map: str = ""
    output_dir: str = "//hirad_lightmaps"
    save_png: bool = False
    exposure: float = 0.0

    def __post_init__(self) -> None:
        if self.resolution < 1:
            raise ValueError(f"lightmap resolution must be >= 1, got {self.resolution}")
        if self.margin < 0:
            raise ValueError(f"lightmap margin must be >= 0, got {self.margin}")
