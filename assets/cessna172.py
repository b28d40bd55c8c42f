"""A Cessna 172 built from code (no downloads): vertices, faces, material ids, wingtip points.

Everything is in the intruder **body frame** (x nose, y right wing, z down), metres, float64.
Dimensions come from :data:`vsaa.aircraft.CESSNA172` (SPEC §3: wingspan 11.0 m, length 8.28 m,
height 2.72 m, 1.7 deg dihedral, root chord 1.6 m, tip chord 1.1 m, horizontal tail span 3.4 m).

The body origin is the fuselage reference point under the wing (as in :mod:`vsaa.aircraft`). The wingtip reference
points (ground truth) are the outermost point of each tip at mid-chord, mid-thickness: the centre of
the flat tip cap of the mesh, so the mesh and the ground truth agree by construction.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vsaa.aircraft import CESSNA172, AircraftGeometry

__all__ = ["MATERIALS", "CessnaDimensions", "Mesh", "build_cessna172", "wingtip_points_body_m"]

# Material ids of the faces.
MATERIALS = ("white_paint", "livery_stripe", "glass", "metal_prop", "rubber_dark")
WHITE, STRIPE, GLASS, METAL, DARK = range(5)


@dataclass(frozen=True, kw_only=True)
class CessnaDimensions:
    """Main dimensions (from :data:`vsaa.aircraft.CESSNA172`) plus mesh-only details, metres."""

    geometry: AircraftGeometry = CESSNA172
    wing_thickness_root_m: float = 0.20
    wing_thickness_tip_m: float = 0.12

    def __post_init__(self):
        if not isinstance(self.geometry, AircraftGeometry):
            raise ValueError(f"geometry: {self.geometry!r} is not allowed; expected an AircraftGeometry")  # noqa: TRY004
        for name in ("wing_thickness_root_m", "wing_thickness_tip_m"):
            val = getattr(self, name)
            if not (isinstance(val, (int, float)) and 0 < val < 1):
                raise ValueError(f"{name}: {val!r} is not allowed; expected 0 < value < 1")


@dataclass(frozen=True)
class Mesh:
    """Triangle/quad mesh: ``vertices`` (V, 3) float64 body metres, ``faces`` list of index tuples,
    ``material_ids`` (F,) int, ``part`` names per face (F,) for debugging."""

    vertices: np.ndarray
    faces: list
    material_ids: np.ndarray
    parts: list


class _Builder:
    def __init__(self):
        self.v, self.f, self.m, self.p = [], [], [], []

    def add(self, verts, faces, mat, part):
        base = sum(len(x) for x in self.v)
        verts = np.asarray(verts, dtype=np.float64)
        self.v.append(verts)
        mats = np.broadcast_to(np.asarray(mat), (len(faces),))
        for face, mm in zip(faces, mats):
            self.f.append(tuple(int(i) + base for i in face))
            self.m.append(int(mm))
            self.p.append(part)

    def mesh(self) -> Mesh:
        return Mesh(np.concatenate(self.v), self.f, np.asarray(self.m, dtype=np.int64), self.p)


def _loft(rings, closed_ends=True):
    """Faces joining consecutive rings of equal size n; rings (S, n, 3). Returns verts, faces."""
    rings = np.asarray(rings, dtype=np.float64)
    S, n, _ = rings.shape
    verts = rings.reshape(-1, 3)
    faces = []
    for s in range(S - 1):
        for k in range(n):
            a, b = s * n + k, s * n + (k + 1) % n
            faces.append((a, b, b + n, a + n))
    if closed_ends:
        faces.append(tuple(range(n - 1, -1, -1)))
        faces.append(tuple((S - 1) * n + k for k in range(n)))
    return verts, faces


def _airfoil_ring(chord_m, thickness_m, n=16):
    """Closed symmetric-ish airfoil outline in (x, z) (x forward from mid-chord), (n, 2)."""
    s = np.linspace(0, 2 * np.pi, n, endpoint=False)
    x = 0.5 * chord_m * np.cos(s)
    xt = (x / chord_m + 0.5)  # 0 at trailing edge, 1 at leading edge
    half = 0.5 * thickness_m * np.sin(s) * (0.55 + 0.45 * np.clip(xt, 0, 1))
    return np.stack([x, half], -1)


def _box(centre, size, R=None):
    R = np.eye(3) if R is None else R
    c = np.asarray(centre, float)
    h = np.asarray(size, float) / 2
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * h
    verts = corners @ np.asarray(R).T + c
    faces = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    return verts, faces


def _rod(p0, p1, radius_m, n=8):
    """A closed cylinder between two points."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    d = p1 - p0
    d /= np.linalg.norm(d)
    a = np.cross(d, [0, 0, 1.0]) if abs(d[2]) < 0.9 else np.cross(d, [1.0, 0, 0])
    a /= np.linalg.norm(a)
    b = np.cross(d, a)
    s = np.linspace(0, 2 * np.pi, n, endpoint=False)
    ring = radius_m * (np.cos(s)[:, None] * a + np.sin(s)[:, None] * b)
    return _loft([p0 + ring, p1 + ring])


def _wheel(centre, radius_m, width_m, n=16):
    c = np.asarray(centre, float)
    s = np.linspace(0, 2 * np.pi, n, endpoint=False)
    ring = np.stack([radius_m * np.cos(s), np.zeros(n), radius_m * np.sin(s)], -1)
    return _loft([c + ring + [0, -width_m / 2, 0], c + ring + [0, width_m / 2, 0]])


def _wing_geometry(dim: CessnaDimensions):
    """Stations (y, chord, thickness, x_mid, z_mid) of the right wing from root to tip."""
    g = dim.geometry
    half = g.wingspan_m / 2
    t = np.tan(np.radians(g.dihedral_deg))
    y = np.array([0.0, 0.3 * half, 0.45 * half, 0.7 * half, 0.9 * half, half])
    inner = y <= 0.45 * half
    frac = np.clip((y - 0.45 * half) / (0.55 * half), 0, 1)
    chord = np.where(inner, g.root_chord_m, g.root_chord_m + (g.tip_chord_m - g.root_chord_m) * frac)
    thick = dim.wing_thickness_root_m + (dim.wing_thickness_tip_m - dim.wing_thickness_root_m) * (y / half)
    # Leading edge straight from the root LE to the tip LE; the taper is on the trailing edge.
    le = g.wing_root_le_x_m + (g.tip_le_x_m - g.wing_root_le_x_m) * (y / half)
    x_mid = le - chord / 2
    z_mid = g.wing_root_z_m - y * t
    return y, chord, thick, x_mid, z_mid


def wingtip_points_body_m(dim: CessnaDimensions | None = None) -> np.ndarray:
    """Wingtip reference points, (2, 3) body metres: row 0 the intruder's **left** tip, row 1 its right.

    The outermost point of each tip at mid-chord (and mid-thickness): the centre of the tip cap.
    """
    dim = dim or CessnaDimensions()
    y, _, _, x_mid, z_mid = _wing_geometry(dim)
    right = np.array([x_mid[-1], y[-1], z_mid[-1]])
    left = right * np.array([1.0, -1.0, 1.0])
    return np.stack([left, right])


def build_cessna172(dim: CessnaDimensions | None = None) -> Mesh:
    """Build the intruder mesh.

    Returns
    -------
    Mesh
        Vertices (V, 3) in the body frame (x nose, y right, z down), metres; faces with material ids
        indexing :data:`MATERIALS`.
    """
    dim = dim or CessnaDimensions()
    g = dim.geometry
    B = _Builder()
    L = g.length_m
    x_nose = g.nose_x_m                 # spinner tip
    x_tail = x_nose - L                 # rudder trailing edge
    # --- fuselage: lofted super-elliptic sections ---------------------------------------------
    n = 24
    st = np.array([  # x, half-width, half-height, z-centre
        [x_nose - 0.10, 0.05, 0.05, 0.0],
        [x_nose - 0.35, 0.30, 0.30, 0.0],
        [x_nose - 0.60, 0.48, 0.50, 0.02],
        [1.20, 0.55, 0.66, -0.10],
        [0.60, 0.56, 0.74, -0.16],
        [-0.40, 0.55, 0.72, -0.16],
        [-1.30, 0.45, 0.56, -0.14],
        [-2.80, 0.28, 0.34, -0.18],
        [-4.40, 0.14, 0.20, -0.25],
        [x_tail + 0.45, 0.07, 0.14, -0.28],
    ])
    ang = np.linspace(0, 2 * np.pi, n, endpoint=False)  # 0 = right side, pi/2 = bottom (z down)
    c, s = np.cos(ang), np.sin(ang)
    e = 2.5
    sc = np.sign(c) * np.abs(c) ** (2 / e)
    ss = np.sign(s) * np.abs(s) ** (2 / e)
    rings = np.array([[[x, hw * cc, zc + hh * sv] for cc, sv in zip(sc, ss)] for x, hw, hh, zc in st])
    verts, faces = _loft(rings[::-1])  # tail to nose, faces outward
    # materials: stripe along the sides, glass on the cabin windows
    mats = []
    nring = len(st)
    for fi, face in enumerate(faces):
        if fi >= (nring - 1) * n:
            mats.append(WHITE)
            continue
        seg, k = divmod(fi, n)
        xs = rings[::-1][seg:seg + 2, 0, 0].mean()
        a = (ang[k] + ang[(k + 1) % n]) / 2 if k < n - 1 else (ang[k] + 2 * np.pi) / 2
        side = np.cos(a)
        up = -np.sin(a)
        if -1.6 < xs < 1.3 and up > 0.35 and abs(side) > 0.25:
            mats.append(GLASS)
        elif 1.3 <= xs < 2.0 and up > 0.55:
            mats.append(GLASS)  # windscreen
        elif abs(up) < 0.22 and xs < 1.8:
            mats.append(STRIPE)
        else:
            mats.append(WHITE)
    B.add(verts, faces, mats, "fuselage")
    # --- wing ----------------------------------------------------------------------------------
    y, chord, thick, x_mid, z_mid = _wing_geometry(dim)
    for sign in (-1.0, 1.0):
        rings = []
        for yy, ch, th, xm, zm in zip(y, chord, thick, x_mid, z_mid):
            af = _airfoil_ring(ch, th)
            rings.append(np.stack([xm + af[:, 0], np.full(len(af), sign * yy), zm + af[:, 1]], -1))
        rings = np.array(rings)
        verts, faces = _loft(rings)
        if sign < 0:
            faces = [tuple(reversed(f)) for f in faces]
        B.add(verts, faces, WHITE, "wing")
        # struts: fuselage bottom side to wing underside at ~47% half-span
        ys = 0.47 * g.wingspan_m / 2
        zw = g.wing_root_z_m - ys * np.tan(np.radians(g.dihedral_deg)) + 0.06
        B.add(*_rod([0.15, sign * 0.50, 0.50], [0.05, sign * ys, zw], 0.035), WHITE, "strut")
        # main gear leg and wheel
        B.add(*_rod([-0.25, sign * 0.45, 0.55], [-0.35, sign * 1.20, 1.02], 0.04), WHITE, "gear")
        B.add(*_wheel([-0.35, sign * 1.25, g.height_m - 1.42 - 0.25], 0.25, 0.16), DARK, "wheel")
    # --- horizontal tail ---------------------------------------------------------------------
    hs = g.htail_span_m / 2
    for sign in (-1.0, 1.0):
        rings = []
        for yy, ch in ((0.0, 1.05), (hs, 0.62)):
            af = _airfoil_ring(ch, 0.08)
            xm = x_tail + 1.15 - ch / 2
            rings.append(np.stack([xm + af[:, 0], np.full(len(af), sign * yy), -0.25 + af[:, 1]], -1))
        verts, faces = _loft(np.array(rings))
        if sign < 0:
            faces = [tuple(reversed(f)) for f in faces]
        B.add(verts, faces, WHITE, "htail")
    # --- vertical fin (swept) ----------------------------------------------------------------
    z_bottom_wheel = g.height_m - 1.42  # wheel bottoms: z = +1.30 for the default height
    z_top = z_bottom_wheel - g.height_m  # fin top so that total height is height_m
    rings = []
    for zz, ch, xle in ((-0.25, 1.50, x_tail + 1.50), (z_top, 0.70, x_tail + 0.70)):
        af = _airfoil_ring(ch, 0.09)
        rings.append(np.stack([xle - ch / 2 + af[:, 0], af[:, 1], np.full(len(af), zz)], -1))
    verts, faces = _loft(np.array(rings))
    B.add(verts, faces, [STRIPE if i < len(faces) - 2 else WHITE for i in range(len(faces))], "fin")
    # --- nose gear ---------------------------------------------------------------------------
    B.add(*_rod([1.55, 0, 0.45], [1.60, 0, 1.05], 0.045), METAL, "gear")
    B.add(*_wheel([1.60, 0.0, z_bottom_wheel - 0.21], 0.21, 0.12), DARK, "wheel")
    # --- propeller: spinner and two twisted blades -------------------------------------------
    B.add(*_rod([x_nose - 0.35, 0, 0], [x_nose, 0, 0], 0.12, n=12), METAL, "spinner")
    for sign in (-1.0, 1.0):
        tw = np.radians(20.0)
        # blade along z (vertical), diameter 1.9 m
        Rb = np.array([[1, 0, 0], [0, np.cos(tw), -np.sin(tw)], [0, np.sin(tw), np.cos(tw)]])
        B.add(*_box([x_nose - 0.28, 0, sign * 0.52], [0.03, 0.13, 0.84], Rb), METAL, "propeller")
    return B.mesh()
