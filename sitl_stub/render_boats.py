"""Boat families as vertical prisms: the geometry of a ``BoatLook``.

A boat is a list of ``Part`` s in drawing order (the painter's algorithm, seen from above: lower
parts first; a part with ``sides=False`` is a flat decal lying on what was drawn before). The
landing deck is always centred on the boat's reference point (x = y = 0) at
``deck_height_m``, so the ground truth's centre is the deck centre for every family, as for the
original boat. Boat frame: x forward, y starboard, heights up from the waterline.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import cv2
import numpy as np
from numpy.typing import NDArray

from sitl_stub.boat import BoatParams
from sitl_stub.render_appearance import BoatLook, Colour, Family, luminance
from sitl_stub.render_boat import h_marking

F64 = NDArray[np.float64]

ALUMINIUM: Colour = (178.0, 178.0, 175.0)
ENGINE: Colour = (45.0, 45.0, 48.0)
WOOD: Colour = (105.0, 145.0, 180.0)
HULL_WHITE: Colour = (236.0, 238.0, 238.0)
LIGHT_GREY: Colour = (200.0, 202.0, 200.0)
GEAR: tuple[Colour, ...] = ((170.0, 100.0, 40.0), (40.0, 105.0, 230.0), (50.0, 50.0, 190.0))


@dataclass(frozen=True)
class Part:
    outline: F64
    """Convex outline (N, 2) in the boat frame."""
    z0: float
    z1: float
    bgr: Colour
    sides: bool = True
    gloss: float = 0.0
    casts: bool = False
    """Its shadow is drawn on the lower parts' tops (cabins, consoles, canopies)."""


@dataclass(frozen=True)
class BoatModel:
    parts: tuple[Part, ...]
    length_m: float
    beam_m: float
    deck_length_m: float
    deck_width_m: float
    deck_height_m: float
    cabin_height_m: float
    footprint: F64
    """Convex hull of every part (N, 2): the ground truth's outline."""


@dataclass
class _Shape:
    """What a family builder fills in."""

    look: BoatLook
    beam: float
    deck_h: float
    deck_l: float = 0.0
    deck_w: float = 0.0
    cabin_h: float = 0.0
    parts: list[Part] = field(default_factory=list)

    def prism(self, outline: F64, z0: float, z1: float, bgr: Colour, gloss: float = 0.0) -> None:
        self.parts.append(Part(outline, z0, z1, bgr, gloss=gloss))

    def caster(self, outline: F64, z0: float, z1: float, bgr: Colour, gloss: float = 0.0) -> None:
        self.parts.append(Part(outline, z0, z1, bgr, gloss=gloss, casts=True))

    def decal(self, outline: F64, z: float, bgr: Colour, gloss: float = 0.0) -> None:
        self.parts.append(Part(outline, z, z, bgr, sides=False, gloss=gloss))

    def deck(self, length: float, width: float, floor: Colour, always: bool = True) -> None:
        """The landing deck at ``deck_h``: paint, or (``always``) a non-slip patch, and the H."""
        self.deck_l, self.deck_w = length, width
        look, h = self.look, self.deck_h
        paint = look.deck_bgr if look.deck_bgr is not None else floor
        if look.deck_bgr is not None or always:
            self.decal(box(-length / 2, length / 2, width / 2), h, paint, 0.3 * look.gloss)
        if look.deck_mark:
            mark: Colour = (245.0, 245.0, 245.0) if luminance(paint) < 150 else (60.0, 60.0, 60.0)
            for m in h_marking(length, width):
                self.decal(m, h, mark)


def box(x0: float, x1: float, half_w: float, y: float = 0.0) -> F64:
    return np.array([[x0, y - half_w], [x1, y - half_w], [x1, y + half_w], [x0, y + half_w]])


def pointed(x0: float, x1: float, half_w: float, bow_len: float, y: float = 0.0) -> F64:
    """Square stern at x0, straight sides, a pointed bow of length ``bow_len`` ending at x1."""
    xb = max(x0, x1 - bow_len)
    return np.array(
        [[x0, y - half_w], [xb, y - half_w], [x1, y], [xb, y + half_w], [x0, y + half_w]]
    )


def rounded(x0: float, x1: float, half_w: float, bow_len: float, n: int = 6) -> F64:
    """Square stern, straight sides and an elliptical bow of length ``bow_len``."""
    xb = max(x0, x1 - bow_len)
    th = np.linspace(0.0, np.pi / 2, n)
    port = np.column_stack([xb + (x1 - xb) * np.sin(th), -half_w * np.cos(th)])
    stbd = port[::-1][1:] * [1.0, -1.0]
    return np.concatenate([[[x0, -half_w]], port, stbd, [[x0, half_w]]])


def disc(x: float, y: float, r: float, n: int = 10) -> F64:
    th = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    return np.column_stack([x + r * np.cos(th), y + r * np.sin(th)])


def half_width_at(outline: F64, x: float) -> float:
    """Half width of a convex outline symmetric about y = 0 at station x (0 outside it)."""
    ys = []
    for a, b in zip(outline, np.roll(outline, -1, axis=0), strict=True):
        if (a[0] - x) * (b[0] - x) <= 0 and a[0] != b[0]:
            ys.append(abs(a[1] + (b[1] - a[1]) * (x - a[0]) / (b[0] - a[0])))
    return max(ys) if ys else 0.0


def unpainted(hull: Colour) -> Colour:
    """Non-slip deck without paint: a little darker than a light hull, else light grey."""
    if luminance(hull) >= 150:
        return (hull[0] * 0.9, hull[1] * 0.9, hull[2] * 0.9)
    return LIGHT_GREY


def _workboat(look: BoatLook, rng: np.random.Generator) -> _Shape:
    """The original boat's proportions (7 m: 2.4 m beam, 2.6 x 2.0 m deck, 0.8 m freeboard)."""
    L, g = look.length_m, look.gloss
    s = _Shape(look, 0.343 * L, float(np.clip(0.8 * L / 7.0, 0.5, 1.2)))
    s.prism(pointed(-L / 2, L / 2, s.beam / 2, 0.6 * s.beam), 0.0, s.deck_h, look.hull_bgr, 0.5 * g)
    s.deck(min(2.6, 0.372 * L), min(2.0, 0.834 * s.beam), unpainted(look.hull_bgr))
    x0 = s.deck_l / 2 + 0.1
    if look.cabin_bgr is not None:
        s.cabin_h = 1.4
        s.caster(box(x0, x0 + L / 7.0, 0.8 * L / 7.0), s.deck_h, s.deck_h + 1.4, look.cabin_bgr, g)
    if look.canopy_bgr is not None:
        z = s.deck_h + 2.0
        s.caster(box(x0 - 0.05, x0 + 0.22 * L, 0.4 * s.beam), z, z + 0.05, look.canopy_bgr)
    return s


def _rib(look: BoatLook, rng: np.random.Generator) -> _Shape:
    L, g = look.length_m, look.gloss
    s = _Shape(look, min(3.0, 0.42 * L), 0.3)
    b, d, fl = s.beam, 0.17 * s.beam, s.deck_h
    floor = unpainted(HULL_WHITE)
    s.prism(rounded(-L / 2, L / 2, b / 2, 0.8 * b), 0.0, 0.5, look.hull_bgr, 0.4 * g)  # tubes
    s.decal(rounded(-L / 2 + 0.6 * d, L / 2 - d, b / 2 - d, 0.8 * b - d), fl, floor)
    s.deck(min(2.0, 0.3 * L), min(1.6, b - 2 * d - 0.2), floor, always=False)
    for y in (-0.25, 0.25) if rng.random() < 0.5 else (0.0,):
        s.prism(box(-L / 2 - 0.45, -L / 2 + 0.05, 0.2, y), fl, 1.0, ENGINE, 0.3)
    x0 = s.deck_l / 2 + 0.15
    s.cabin_h = 1.0
    s.caster(box(x0, x0 + 0.7, 0.35), fl, fl + 1.0, look.cabin_bgr or LIGHT_GREY, 0.5 * g)
    if look.canopy_bgr is not None:
        s.caster(box(x0 - 0.2, x0 + 1.3, min(0.8, b / 2 - d)), 2.2, 2.25, look.canopy_bgr)
    return s


def _skiff(look: BoatLook, rng: np.random.Generator) -> _Shape:
    L, g = look.length_m, look.gloss
    s = _Shape(look, 0.38 * L, 0.2)
    b, fl = s.beam, s.deck_h
    inner = pointed(-L / 2 + 0.1, L / 2 - 0.15, b / 2 - 0.1, 0.9 * b - 0.1)
    floor = unpainted(look.hull_bgr)
    s.prism(pointed(-L / 2, L / 2, b / 2, 0.9 * b), 0.0, 0.45, look.hull_bgr, 0.5 * g)
    s.decal(inner, fl, floor)
    s.deck(min(1.8, 0.3 * L), min(1.4, b - 0.5), floor, always=False)
    seat = WOOD if rng.random() < 0.5 else look.hull_bgr
    for x in (s.deck_l / 2 + 0.25, -s.deck_l / 2 - 0.25, 0.3 * L):
        half = half_width_at(inner, x + 0.12)
        if half > 0.2:
            s.prism(box(x - 0.12, x + 0.12, half), fl, 0.4, seat)
    s.prism(box(-L / 2 - 0.4, -L / 2 + 0.05, 0.18), fl, 0.9, ENGINE, 0.3)
    return s


def _pontoon(look: BoatLook, rng: np.random.Generator) -> _Shape:
    L = look.length_m
    s = _Shape(look, 2.5, 0.7)
    b, dh = s.beam, s.deck_h
    for side in (-1, 1):
        s.prism(
            pointed(-L / 2 + 0.2, L / 2, 0.3, 0.8, side * (b / 2 - 0.35)), 0.0, 0.45, ALUMINIUM, 0.7
        )
    floor = unpainted(look.hull_bgr) if rng.random() < 0.5 else (150.0, 160.0, 165.0)
    s.prism(box(-L / 2 + 0.2, L / 2 - 0.5, b / 2), 0.45, dh, look.hull_bgr)
    s.decal(box(-L / 2 + 0.25, L / 2 - 0.55, b / 2 - 0.05), dh, floor)
    s.deck(min(2.6, 0.35 * L), 1.2, floor, always=False)
    seat: Colour = (225.0, 230.0, 232.0) if rng.random() < 0.6 else (150.0, 180.0, 200.0)
    for x0, x1 in ((s.deck_l / 2 + 0.3, L / 2 - 0.8), (-L / 2 + 0.5, -s.deck_l / 2 - 0.3)):
        for side in (-1, 1) if x1 - x0 > 0.5 else ():
            s.prism(box(x0, x1, 0.27, side * (b / 2 - 0.4)), dh, dh + 0.4, seat)
    for side in (-1, 1):  # the fence along the sides
        s.prism(
            box(-L / 2 + 0.2, L / 2 - 0.5, 0.03, side * (b / 2 - 0.04)), dh, dh + 0.8, look.hull_bgr
        )
    if look.canopy_bgr is not None:
        x0 = s.deck_l / 2 + 0.2
        bimini = box(x0, min(L / 2 - 0.6, x0 + 2.2), b / 2 - 0.15)
        s.caster(bimini, dh + 1.6, dh + 1.65, look.canopy_bgr)
    return s


def _fishing(look: BoatLook, rng: np.random.Generator) -> _Shape:
    L, g = look.length_m, look.gloss
    s = _Shape(look, 0.32 * L, float(np.clip(0.09 * L, 0.8, 1.4)))
    b, dh = s.beam, s.deck_h
    hull = pointed(-L / 2, L / 2, b / 2, 0.7 * b)
    s.prism(hull, 0.0, dh, look.hull_bgr, 0.5 * g)
    floor: Colour = (150.0, 152.0, 150.0) if rng.random() < 0.5 else unpainted(look.hull_bgr)
    s.decal(pointed(-L / 2 + 0.15, L / 2 - 0.3, b / 2 - 0.15, 0.7 * b - 0.2), dh, floor)
    s.deck(min(2.6, 0.28 * L), min(2.0, 0.6 * b), floor)
    x0 = s.deck_l / 2 + 0.3
    x1 = x0 + 0.25 * L
    half = min(0.38 * b, 0.85 * half_width_at(hull, x1))
    s.cabin_h = 2.0
    s.caster(box(x0, x1, half), dh, dh + 2.0, look.cabin_bgr or HULL_WHITE, 0.6 * g)
    for _ in range(int(rng.integers(2, 5))):  # fish boxes aft
        gx = float(rng.uniform(-L / 2 + 0.5, -s.deck_l / 2 - 0.4))
        gy = float(rng.uniform(-b / 2 + 0.6, b / 2 - 0.6))
        s.prism(box(gx - 0.3, gx + 0.3, 0.2, gy), dh, dh + 0.3, GEAR[int(rng.integers(0, 3))])
    if rng.random() < 0.6:  # net reel
        s.prism(disc(-L / 2 + 0.9, 0.0, 0.5), dh, dh + 0.8, (40.0, 70.0, 40.0))
    if rng.random() < 0.5:  # stern gantry
        s.caster(box(-L / 2 + 0.2, -L / 2 + 0.35, b / 2 - 0.2), dh + 2.3, dh + 2.45, GEAR[1])
    return s


def _catamaran(look: BoatLook, rng: np.random.Generator) -> _Shape:
    L, g = look.length_m, look.gloss
    s = _Shape(look, min(5.0, 0.45 * L), 0.85)
    b, dh = s.beam, s.deck_h
    bh = 0.24 * b
    yc = b / 2 - bh / 2
    for side in (-1, 1):
        s.prism(
            pointed(-L / 2, L / 2, bh / 2, 1.6 * bh, side * yc), 0.0, 0.6, look.hull_bgr, 0.5 * g
        )
    floor = unpainted(look.hull_bgr)
    s.prism(box(-0.42 * L, 0.25 * L, yc + 0.3 * bh), 0.6, dh, look.hull_bgr)
    s.decal(box(-0.42 * L, 0.25 * L, yc + 0.3 * bh - 0.05), dh, floor)
    s.deck(min(2.6, 0.3 * L), min(2.0, 0.6 * b), floor)
    if look.cabin_bgr is not None:
        x0, s.cabin_h = s.deck_l / 2 + 0.2, 0.9
        s.caster(box(x0, min(0.25 * L, x0 + 0.15 * L), 0.25 * b), dh, dh + 0.9, look.cabin_bgr, g)
    if look.canopy_bgr is not None and -s.deck_l / 2 - 0.2 > -0.42 * L + 0.5:
        s.caster(box(-0.42 * L, -s.deck_l / 2 - 0.2, yc), dh + 1.8, dh + 1.85, look.canopy_bgr, 0.5)
    s.caster(box(0.25 * L - 0.4, 0.25 * L - 0.1, 0.15), dh, dh + 1.5, ENGINE)  # sensor mast
    return s


BUILDERS = {
    Family.WORKBOAT: _workboat,
    Family.RIB: _rib,
    Family.SKIFF: _skiff,
    Family.PONTOON: _pontoon,
    Family.FISHING: _fishing,
    Family.CATAMARAN: _catamaran,
}


def build_model(look: BoatLook) -> BoatModel:
    s = BUILDERS[look.family](look, np.random.default_rng(look.detail_seed))
    pts = np.concatenate([p.outline for p in s.parts]).astype(np.float32)
    footprint = cv2.convexHull(pts)[:, 0, :].astype(np.float64)
    return BoatModel(
        tuple(s.parts), look.length_m, s.beam, s.deck_l, s.deck_w, s.deck_h, s.cabin_h, footprint
    )


def dock_model(length: float, width: float, top: Colour) -> BoatModel:
    """A pier along +x from x = 0, with pilings along both sides."""
    parts = [Part(box(0.0, length, width / 2), 0.0, 0.9, top)]
    for x in np.arange(1.0, length, 5.0):
        for side in (-1, 1):
            piling = box(float(x) - 0.12, float(x) + 0.12, 0.12, side * (width / 2 + 0.1))
            parts.append(Part(piling, 0.0, 1.2, (50.0, 60.0, 70.0)))
    foot = box(0.0, length, width / 2 + 0.3)
    return BoatModel(tuple(parts), length, width, 0.0, 0.0, 0.9, 0.0, foot)


def buoy_model(radius: float, colour: Colour) -> BoatModel:
    outline = disc(0.0, 0.0, radius, 8)
    return BoatModel(
        (Part(outline, 0.0, 0.6 * radius + 0.2, colour, gloss=0.4),),
        2 * radius,
        2 * radius,
        0.0,
        0.0,
        0.5,
        0.0,
        outline,
    )


def model_boat_params(model: BoatModel, base: BoatParams) -> BoatParams:
    """``base`` with this boat's size: what the world's contact physics should use."""
    return replace(
        base,
        hull_length_m=model.length_m,
        hull_width_m=model.beam_m,
        deck_length_m=model.deck_length_m,
        deck_width_m=model.deck_width_m,
        deck_height_m=model.deck_height_m,
        cabin_height_m=model.cabin_height_m or base.cabin_height_m,
    )
