"""Domain randomisation of the rendered scene, as plain data: the boat, the water, the exposure,
the surroundings and the lens. Drawn from a seed, or set key by key.

``RenderParams.appearance = None`` (the default) keeps the renderer's original look byte for
byte. An ``Appearance`` switches to the styled path (``render_styled``): boat families with
sun-shaded faces, specular highlights and the cabin's shadow on the deck, any water colour and
brightness, a fixed or automatic exposure that clips a bright hull, whitecaps, distractors
(shoreline with sand, a dock with moored boats, buoys, a second boat) and camera effects.

``sample_appearance(seed, randomise=True, **keys)`` draws every key that is not given; with
``randomise=False`` the keys not given take ``DEFAULTS`` (the original boat's colours on the
original water). Every value is drawn from the seed in a fixed order whether or not it is then
overridden, so fixing one key never changes the others. The keys are those of ``KEYS``; the
scenario's ``appearance`` section (``sitl_stub/scenario.py``) passes them through.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Any

import numpy as np

Colour = tuple[float, float, float]
"""BGR grey levels at exposure 1 in full sun (an albedo, before shading)."""


class Family(enum.StrEnum):
    WORKBOAT = "workboat"
    """The original boat: pointed hull, landing deck amidships, a cabin forward of it."""
    RIB = "rib"
    """Rigid inflatable: tubes around a floor, a console, outboards, maybe a T-top."""
    SKIFF = "skiff"
    """Small open boat: gunwale, floor, thwart seats, an outboard."""
    PONTOON = "pontoon"
    """Platform on two aluminium tubes: fence, couches, often a bimini."""
    FISHING = "fishing"
    """Fishing boat: high bulwarks, wheelhouse, gear (boxes, net reel, gantry) aft."""
    CATAMARAN = "catamaran"
    """Two hulls and a bridge deck (a USV or a small cat): maybe a pod, a solar roof."""


FAMILY_LENGTH_M: dict[Family, tuple[float, float]] = {
    Family.WORKBOAT: (5.0, 10.0),
    Family.RIB: (3.5, 8.0),
    Family.SKIFF: (3.0, 6.0),
    Family.PONTOON: (5.0, 8.5),
    Family.FISHING: (7.0, 15.0),
    Family.CATAMARAN: (4.0, 12.0),
}

HULL_COLOURS: dict[str, Colour] = {
    "white": (236.0, 238.0, 238.0),
    "light_grey": (212.0, 214.0, 214.0),
    "dark": (58.0, 60.0, 62.0),
    "red": (48.0, 48.0, 178.0),
    "blue": (150.0, 88.0, 36.0),
}
PAINTS: dict[str, Colour] = {
    "amber": (60.0, 150.0, 225.0),
    "orange": (40.0, 105.0, 230.0),
    "yellow": (60.0, 200.0, 230.0),
    "red": (50.0, 50.0, 190.0),
    "green": (60.0, 140.0, 60.0),
    "dark_green": (45.0, 85.0, 40.0),
    "blue": (170.0, 100.0, 40.0),
    "navy": (95.0, 50.0, 30.0),
    "steel_blue": (130.0, 95.0, 60.0),
    "teal": (140.0, 140.0, 40.0),
    "grey": (140.0, 140.0, 138.0),
    "white": (235.0, 235.0, 235.0),
    "black": (40.0, 40.0, 42.0),
    "tan": (140.0, 175.0, 200.0),
    "brown": (60.0, 90.0, 120.0),
}
WATER_COLOURS: dict[str, Colour] = {
    "original": (78.0, 70.0, 28.0),
    "ocean": (118.0, 76.0, 32.0),
    "teal": (105.0, 100.0, 40.0),
    "green": (70.0, 105.0, 60.0),
    "brown": (60.0, 95.0, 115.0),
    "grey": (100.0, 100.0, 95.0),
}
"""Hues of the sea at their own grey; ``water_grey`` sets the grey (the colour difference grows
with its square root)."""


def luminance(bgr: Colour) -> float:
    return 0.114 * bgr[0] + 0.587 * bgr[1] + 0.299 * bgr[2]


@dataclass(frozen=True)
class BoatLook:
    """One boat's family, size and colours (its geometry follows in ``render_boats``)."""

    family: Family = Family.WORKBOAT
    length_m: float = 7.0
    hull_bgr: Colour = HULL_COLOURS["light_grey"]
    deck_bgr: Colour | None = PAINTS["amber"]
    """Paint of the landing deck; None: unpainted (non-slip in a hull-like grey or white)."""
    deck_mark: bool = True
    """A white (or, on a light deck, dark) H on the deck."""
    cabin_bgr: Colour | None = PAINTS["steel_blue"]
    """Cabin, console, wheelhouse or pod; None: none (families without one ignore it)."""
    canopy_bgr: Colour | None = None
    """T-top, bimini or roof over part of the boat (never over the landing deck)."""
    gloss: float = 0.6
    """Strength of the specular highlight on gelcoat and paint (0-1)."""
    detail_seed: int = 0
    """Places the family's gear (boxes, seats, engines)."""


@dataclass(frozen=True)
class Appearance:
    """Everything the styled renderer draws differently. See the module docstring."""

    target: BoatLook = BoatLook()
    water_bgr: Colour = WATER_COLOURS["original"]
    """Water colour at exposure 1 before wave shading (its luminance is the water's grey)."""
    exposure: float = 1.0
    """Fixed exposure factor (0.5-2) on everything; colours clip at 255."""
    auto_exposure: float | None = None
    """Target mean grey of the frame: the exposure is set per frame to reach it (clamped to
    0.5-2) from a meter of the sea, the shore and the boat's share of the image. None (or a key
    value <= 0): ``exposure``."""
    whitecaps: float | None = None
    """Share of the sea under breaking-wave foam; None: by sea state (0 below 4, 2 % at 4,
    5 % at 5), with wind streaks at 5."""
    shoreline: bool = False
    """A shore with wet and dry sand, a surf line and land behind it, 1-20 m beyond the
    target's keep-out circle (half its length plus 3 m)."""
    dock: bool = False
    """A pier (from the shore, or a floating one) with 2-4 boats moored along it."""
    buoys: int = 0
    second_boat: BoatLook | None = None
    """Another boat of its own look, 3-25 m beyond the keep-out: a distractor, never the
    target."""
    second_boat_speed_m_s: float = 0.0
    anchor_ne_m: tuple[float, float] | None = None
    """Where the distractors are placed around (north, east); None: the target's position in
    the first rendered frame."""
    motion_blur_px: float = 0.0
    """Length of a linear motion blur (0-9 px)."""
    motion_blur_deg: float = 0.0
    """Its direction in the image, degrees from the +u axis."""
    distortion_k1: float = 0.0
    """Radial lens distortion, -0.15..0.1 (< 0 barrel): x_image = zoom x (1 + k1 |x|^2) with x
    the pinhole point over the focal length and a zoom that keeps the corners. The ground truth
    is distorted the same way."""
    seed: int = 0
    """Places the distractors and the foam."""


DEFAULTS: dict[str, Any] = {
    "family": "workboat",
    "length_m": None,  # None: the family's own default (the original 7 m for the workboat)
    "hull": "light_grey",
    "deck": "amber",
    "deck_mark": True,
    "cabin": "steel_blue",
    "canopy": "none",
    "gloss": 0.6,
    "water": "original",
    "water_grey": luminance(WATER_COLOURS["original"]),
    "exposure": 1.0,
    "auto_exposure": None,
    "whitecaps": None,
    "shoreline": False,
    "dock": False,
    "buoys": 0,
    "second_boat": False,
    "second_boat_speed_m_s": 0.0,
    "motion_blur_px": 0.0,
    "motion_blur_deg": 0.0,
    "distortion_k1": 0.0,
}
KEYS = tuple(DEFAULTS)
DEFAULT_LENGTH_M: dict[Family, float] = {
    Family.WORKBOAT: 7.0,
    Family.RIB: 5.5,
    Family.SKIFF: 4.5,
    Family.PONTOON: 7.0,
    Family.FISHING: 11.0,
    Family.CATAMARAN: 7.0,
}


def colour(value: str | Colour | None, table: dict[str, Colour]) -> Colour | None:
    """A palette name, an explicit BGR triple, or None / "none"."""
    if value is None or value == "none":
        return None
    if isinstance(value, str):
        if value not in table:
            raise ValueError(f"unknown colour {value!r}: one of {', '.join(table)} or none")
        return table[value]
    if len(value) != 3 or not all(0 <= float(c) <= 255 for c in value):
        raise ValueError(f"a colour is a BGR triple in 0..255, got {value!r}")
    return (float(value[0]), float(value[1]), float(value[2]))


def _pick(rng: np.random.Generator, options: list[Any], weights: list[float]) -> Any:
    p = np.asarray(weights, np.float64)
    return options[int(rng.choice(len(options), p=p / p.sum()))]


def _draw_boat(rng: np.random.Generator, family: Family | None = None) -> dict[str, Any]:
    """Random values for the boat keys (always the same number of draws)."""
    fam = _pick(rng, list(Family), [1.0] * len(Family))
    fam = family or fam
    lo, hi = FAMILY_LENGTH_M[fam]
    length = float(np.exp(rng.uniform(np.log(lo), np.log(hi))))
    hull = _pick(rng, list(HULL_COLOURS), [0.4, 0.2, 0.15, 0.1, 0.15])
    painted = rng.random() < 0.55
    paint = _pick(rng, list(PAINTS), [1.0] * len(PAINTS))
    mark = rng.random() < (0.3 if painted else 0.1)
    cabin_kind = rng.random()
    cabin = "white" if cabin_kind < 0.35 else _pick(rng, list(PAINTS), [1.0] * len(PAINTS))
    has_cabin = rng.random() < {Family.FISHING: 1.0, Family.WORKBOAT: 0.9}.get(fam, 0.5)
    canopy_p = {Family.RIB: 0.5, Family.PONTOON: 0.7, Family.CATAMARAN: 0.3}.get(fam, 0.15)
    canopy = _pick(
        rng, ["navy", "blue", "white", "grey", "tan", "red", "dark_green", "black"], [1] * 8
    )
    has_canopy = rng.random() < canopy_p
    return {
        "family": fam.value,
        "length_m": length,
        "hull": hull,
        "deck": paint if painted else "none",
        "deck_mark": bool(mark),
        "cabin": cabin if has_cabin else "none",
        "canopy": canopy if has_canopy else "none",
        "gloss": float(rng.uniform(0.2, 0.9)),
        "detail_seed": int(rng.integers(0, 2**31)),
    }


def _draw_scene(rng: np.random.Generator) -> dict[str, Any]:
    final = rng.uniform(95, 135) if rng.random() < 0.6 else rng.uniform(40, 160)
    factor = float(np.exp(rng.uniform(np.log(0.5), np.log(2.0))))
    water_grey = float(np.clip(final / factor, 25.0, 140.0))
    auto = rng.random() < 0.5
    buoys = int(rng.integers(1, 7)) if rng.random() < 0.4 else 0
    blur = float(rng.uniform(2.0, 9.0)) if rng.random() < 0.3 else 0.0
    k1 = float(rng.uniform(-0.15, 0.05)) if rng.random() < 0.3 else 0.0
    return {
        "water": _pick(rng, list(WATER_COLOURS), [0.5, 1.0, 1.0, 1.0, 0.6, 0.6]),
        "water_grey": water_grey,
        "exposure": float(np.clip(final / water_grey, 0.5, 2.0)),
        "auto_exposure": float(final) if auto else None,
        "whitecaps": None,
        "shoreline": bool(rng.random() < 0.3),
        "dock": bool(rng.random() < 0.2),
        "buoys": buoys,
        "second_boat": bool(rng.random() < 0.25),
        "second_boat_speed_m_s": float(rng.uniform(0.0, 4.0)) if rng.random() < 0.5 else 0.0,
        "motion_blur_px": blur,
        "motion_blur_deg": float(rng.uniform(0.0, 180.0)),
        "distortion_k1": k1,
    }


def boat_look(values: dict[str, Any]) -> BoatLook:
    fam = Family(values["family"])
    length = values.get("length_m")
    return BoatLook(
        family=fam,
        length_m=float(DEFAULT_LENGTH_M[fam] if length is None else length),
        hull_bgr=colour(values["hull"], HULL_COLOURS) or HULL_COLOURS["white"],
        deck_bgr=colour(values["deck"], PAINTS),
        deck_mark=bool(values["deck_mark"]),
        cabin_bgr=colour(values["cabin"], PAINTS),
        canopy_bgr=colour(values["canopy"], PAINTS),
        gloss=float(values["gloss"]),
        detail_seed=int(values.get("detail_seed", 0)),
    )


def sample_appearance(seed: int, randomise: bool = True, **keys: Any) -> Appearance:
    """The appearance for ``seed``: keys given are kept as given (``length_m=None``: the
    family's default length; ``family=None``: not given), the others drawn (``randomise``) or
    taken from ``DEFAULTS``. Unknown keys raise ``ValueError`` naming them."""
    unknown = sorted(set(keys) - set(KEYS))
    if unknown:
        raise ValueError(f"unknown appearance keys {unknown}: known are {', '.join(KEYS)}")
    rng = np.random.default_rng([seed, 0xB0A7])
    family = Family(keys["family"]) if keys.get("family") is not None else None
    drawn = {**_draw_boat(rng, family), **_draw_scene(rng)}
    second = _draw_boat(rng)
    placement_seed = int(rng.integers(0, 2**31))
    base = drawn if randomise else {**DEFAULTS, "detail_seed": drawn["detail_seed"]}
    if keys.get("family") is None:
        keys.pop("family", None)
    elif not randomise and "length_m" not in keys:
        base["length_m"] = None  # the given family's default length
    values = {**base, **keys}
    for name in ("exposure", "water_grey"):
        values[name] = float(values[name])
    if not 0.5 <= values["exposure"] <= 2.0:
        raise ValueError(f"exposure: a factor in 0.5..2, got {values['exposure']!r}")
    for name, lo, hi in (("motion_blur_px", 0.0, 9.0), ("distortion_k1", -0.15, 0.1)):
        if not lo <= float(values[name]) <= hi:
            raise ValueError(f"{name}: {lo:g}..{hi:g}, got {values[name]!r}")
    if values["auto_exposure"] is not None and values["auto_exposure"] <= 0:
        values["auto_exposure"] = None
    hue = colour(values["water"], WATER_COLOURS)
    assert hue is not None
    y0, y = luminance(hue), values["water_grey"]
    chroma = np.sqrt(y / y0)  # brighter water is greyer: its colour grows slower than its grey
    water = tuple(float(y + (c - y0) * chroma) for c in hue)
    return Appearance(
        target=boat_look(values),
        water_bgr=(water[0], water[1], water[2]),
        exposure=values["exposure"],
        auto_exposure=None if values["auto_exposure"] is None else float(values["auto_exposure"]),
        whitecaps=None if values["whitecaps"] is None else float(values["whitecaps"]),
        shoreline=bool(values["shoreline"]),
        dock=bool(values["dock"]),
        buoys=int(values["buoys"]),
        second_boat=boat_look(second) if values["second_boat"] else None,
        second_boat_speed_m_s=float(values["second_boat_speed_m_s"]),
        motion_blur_px=float(values["motion_blur_px"]),
        motion_blur_deg=float(values["motion_blur_deg"]),
        distortion_k1=float(values["distortion_k1"]),
        seed=placement_seed,
    )
