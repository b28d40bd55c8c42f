"""Intruder aircraft geometry shared by the renderer's model and the ground truth (SPEC §3).

The Cessna 172's reference dimensions (wingspan 11.0 m, length 8.28 m, height 2.72 m, high wing with
~1.7 deg dihedral, root chord ~1.6 m, tip chord ~1.1 m, horizontal tail span ~3.4 m) and the wingtip
reference points, in the intruder body frame (x nose, y right wing, z down, metres, origin at the
fuselage reference point under the wing). The renderer's mesh (``assets.cessna172``) is built from these
numbers, so the ground-truth tips and the rendered tips are the same points.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["CESSNA172", "AircraftGeometry"]


@dataclass(frozen=True, kw_only=True)
class AircraftGeometry:
    """High-wing light aircraft, metres and degrees (body frame: x nose, y right, z down)."""

    name: str
    wingspan_m: float
    length_m: float
    height_m: float
    dihedral_deg: float
    root_chord_m: float
    tip_chord_m: float
    htail_span_m: float
    wing_root_le_x_m: float       # leading edge of the root chord
    tip_le_x_m: float             # leading edge of the tip chord (straight LE, taper at the TE)
    wing_root_z_m: float          # wing reference plane at the root (negative = above the origin)
    nose_x_m: float               # spinner tip

    def wingtips_body_m(self) -> np.ndarray:
        """(2, 3) ndarray: left and right wingtip points (outermost tip, mid-chord)."""
        half = self.wingspan_m / 2.0
        x_mid = self.tip_le_x_m - self.tip_chord_m / 2.0
        z_tip = self.wing_root_z_m - half * np.tan(np.radians(self.dihedral_deg))
        return np.array([[x_mid, -half, z_tip], [x_mid, half, z_tip]])

    def wing_midpoint_body_m(self) -> np.ndarray:
        """(3,) midpoint between the two tips (the 'centroid' point of SPEC §5)."""
        return self.wingtips_body_m().mean(axis=0)

    def to_dict(self) -> dict:
        d = dict(self.__dict__)
        d["wingtips_body_m"] = self.wingtips_body_m().tolist()
        return d


CESSNA172 = AircraftGeometry(
    name="cessna172", wingspan_m=11.0, length_m=8.28, height_m=2.72, dihedral_deg=1.7,
    root_chord_m=1.6, tip_chord_m=1.1, htail_span_m=3.4,
    wing_root_le_x_m=0.55, tip_le_x_m=0.45, wing_root_z_m=-1.0, nose_x_m=2.35)
