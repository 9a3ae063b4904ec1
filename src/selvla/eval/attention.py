"""Saliency measured against the scene: how much of a map's mass lies on task-relevant geometry.

For one frame, a region's *mass share* is the share of the saliency map's total on the region's
pixels and its *area share* the share of the image those pixels cover; a map that ignored the
scene would put mass in proportion to area (lift = mass share / area share = 1). The regions come
from the simulator's wrist-view segmentation (`selvla.sim.segmentation`): each task's objects
(batteries, wires, the valves, their handles, the button), the destinations, the gripper, and two
derived here: `contact`, the pixels within `CONTACT_RADIUS` of both the gripper and an object
(where they meet), and `relevant`, the objects and the contact region together.

`PhaseOverlap` averages the shares over the frames of each phase. Knows nothing of policies,
of how the maps were made or of MuJoCo: it is given id images, geom groups and maps.
"""

from collections import defaultdict
from dataclasses import dataclass, field
from typing import Any

import numpy as np

CONTACT = "contact"
RELEVANT = "relevant"
CONTACT_RADIUS = 2
"""Pixels (at 64 px, ~4 mm at a grasp) around the gripper and an object that make the contact
region: a finger and the object it touches are within a pixel or two of each other."""


def dilate(mask: np.ndarray, radius: int) -> np.ndarray:
    """bool [H, W] grown by a (2·radius+1)² square."""
    if radius <= 0:
        return mask.copy()
    padded = np.pad(mask, radius)
    height, width = mask.shape
    out = np.zeros_like(mask)
    for dy in range(2 * radius + 1):
        for dx in range(2 * radius + 1):
            out |= padded[dy : dy + height, dx : dx + width]
    return out


def region_masks(
    ids: np.ndarray,
    groups: dict[str, np.ndarray],
    objects: tuple[str, ...],
    gripper: str = "gripper",
    radius: int = CONTACT_RADIUS,
) -> dict[str, np.ndarray]:
    """Region → bool [H, W] from an id image int [H, W] and region → ids of its geoms.

    Adds `contact` (within `radius` px of both `gripper` and one of `objects`) and `relevant`
    (the `objects` regions and `contact`).
    """
    masks = {name: np.isin(ids, geoms) for name, geoms in groups.items()}
    on_object = np.zeros(ids.shape, dtype=bool)
    for name in objects:
        on_object |= masks[name]
    masks[CONTACT] = dilate(masks[gripper], radius) & dilate(on_object, radius)
    masks[RELEVANT] = on_object | masks[CONTACT]
    return masks


def shares(saliency: np.ndarray, mask: np.ndarray) -> tuple[float | None, float]:
    """(mass share, area share) of a region mask bool [H, W] under a map [H, W] ≥ 0; the mass
    share is None for a map with no mass."""
    total = float(saliency.sum())
    area = float(mask.mean())
    return (float(saliency[mask].sum()) / total if total > 0 else None), area


@dataclass
class PhaseOverlap:
    """Mass and area shares of every region, collected frame by frame, averaged per phase."""

    mass: dict[str, dict[str, list[float]]] = field(
        default_factory=lambda: defaultdict(lambda: defaultdict(list))
    )
    area: dict[str, dict[str, list[float]]] = field(
        default_factory=lambda: defaultdict(lambda: defaultdict(list))
    )

    def add(self, phase: str, saliency: np.ndarray, masks: dict[str, np.ndarray]) -> None:
        """One frame: its phase, its map [H, W] and its region masks."""
        for region, mask in masks.items():
            mass, area = shares(saliency, mask)
            if mass is not None:
                self.mass[phase][region].append(mass)
                self.area[phase][region].append(area)

    def extend(self, other: "PhaseOverlap") -> None:
        for phase in other.mass:
            for region in other.mass[phase]:
                self.mass[phase][region] += other.mass[phase][region]
                self.area[phase][region] += other.area[phase][region]

    def summary(self, phases: tuple[str, ...] | None = None) -> dict[str, Any]:
        """{phase: {region: {"mass", "area", "lift", "frames"}}} in `phases` order (default:
        as first seen). A mean over no frames or a lift over zero area is None."""
        out: dict[str, Any] = {}
        for phase in phases or tuple(self.mass):
            regions = self.mass.get(phase, {})
            out[phase] = {}
            for region, masses in regions.items():
                mass = float(np.mean(masses)) if masses else None
                area = float(np.mean(self.area[phase][region])) if masses else None
                lift = mass / area if mass is not None and area else None
                out[phase][region] = {
                    "mass": mass,
                    "area": area,
                    "lift": lift,
                    "frames": len(masses),
                }
        return out
