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

__all__ = ["C172P", "CESSNA172", "AircraftGeometry"]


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
    # Measured tip points (left, right) of a real mesh; when given they ARE the ground truth.
    tips_measured_body_m: tuple | None = None

    def wingtips_body_m(self) -> np.ndarray:
        """(2, 3) ndarray: left and right wingtip points (outermost tip, mid-chord)."""
        if self.tips_measured_body_m is not None:
            return np.array(self.tips_measured_body_m, dtype=np.float64)
        half = self.wingspan_m / 2.0
        x_mid = self.tip_le_x_m - self.tip_chord_m / 2.0
        z_tip = self.wing_root_z_m - half * np.tan(np.radians(self.dihedral_deg))
        return np.array([[x_mid, -half, z_tip], [x_mid, half, z_tip]])

    def wing_midpoint_body_m(self) -> np.ndarray:
        """(3,) midpoint between the two tips (the 'centroid' point of SPEC §5)."""
        return self.wingtips_body_m().mean(axis=0)

    def to_dict(self) -> dict:
        d = dict(self.__dict__)
        if d.get("tips_measured_body_m") is None:
            d.pop("tips_measured_body_m", None)   # keeps the metadata of analytic models unchanged
        d["wingtips_body_m"] = self.wingtips_body_m().tolist()
        return d


CESSNA172 = AircraftGeometry(
    name="cessna172", wingspan_m=11.0, length_m=8.28, height_m=2.72, dihedral_deg=1.7,
    root_chord_m=1.6, tip_chord_m=1.1, htail_span_m=3.4,
    wing_root_le_x_m=0.55, tip_le_x_m=0.45, wing_root_z_m=-1.0, nose_x_m=2.35)


# FlightGear's Cessna 172P (Debian flightgear-data-base 1:2020.3.16, Aircraft/c172p/Models/c172p.ac, GPL-2+),
# measured on the mesh by assets.c172p (body frame after c172p.xml's pitch -3 deg, z -0.065 m): the tips are
# the centres, at mid-chord, of the flat wingtip caps at |y| 5.622-5.636 m, mirrored: the two caps differ
# by 1.5 mm in height and 0.6 mm in x (modelling slack), and their mean, reflected, puts the tip line on
# the body y axis, so that ground-truth alpha from the tips is exact at wings level (thesis 1.1). Each
# tip is < 1 mm from its cap (tests/test_fg_assets.py re-measures them). length_m is the file's x extent.
C172P = AircraftGeometry(
    name="c172p", wingspan_m=11.272, length_m=8.233, height_m=2.80, dihedral_deg=1.1,
    root_chord_m=1.65, tip_chord_m=1.09, htail_span_m=3.542,
    wing_root_le_x_m=0.184, tip_le_x_m=0.045, wing_root_z_m=-0.356, nose_x_m=2.135,
    tips_measured_body_m=((-0.5007, -5.6360, -0.4554), (-0.5007, 5.6360, -0.4554)))
