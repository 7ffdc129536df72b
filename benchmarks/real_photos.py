"""Real photographs for ``bench_detector_real.py``: labels, the frames that are scored, scoring.

Labels (boxes are kept as fractions of the image's width and height, so a label fits its image
whatever size the image is stored at):

- YOLO: one ``STEM.txt`` per image under the labels directory (searched recursively), one
  object a line, ``class cx cy w h`` normalised to 0..1; a YOLO segmentation or oriented-box
  line (``class x1 y1 x2 y2 x3 y3 ...``) is read as the box around its points. An empty file is
  an image without objects.
- COCO: one JSON file with ``images`` (``id``, ``file_name``, ``width``, ``height``),
  ``annotations`` (``image_id``, ``category_id``, ``bbox`` = ``[x, y, w, h]`` in pixels) and
  optionally ``categories`` (``id``, ``name``). Images are matched by the stem of
  ``file_name``.

A label file that is missing (unless told otherwise) or malformed raises ``LabelError``, whose
message starts with the file's path (and the line or the annotation where it went wrong).

Frames, all 640x480 (``FRAME_W`` x ``FRAME_H``), the flight camera's size and 4:3 aspect:

- ``full``: the whole photograph *letterboxed*: scaled uniformly to fit, centred, the rest
  padded with the photograph's median colour (a flat area at the water's own level, which
  neither the detector's bright mask nor an edge detector picks up; black bars would become the
  darkest class of the detector's water model);
- ``crop``: a 4:3 window centred on one labelled boat, sized so the boat's box fills
  ``fill`` of its area (enlarged, when the box is too elongated to fit at that fill, just
  enough to hold it), moved back inside the photograph where it crosses a border (clamped),
  padded with the median colour where it is larger than the photograph, resized to 640x480;
- ``water``: 4:3 windows that overlap no labelled box of any class, widths log-uniform from a
  tenth of the largest 4:3 window that fits (at least ``MIN_WATER_W_PX``) up to that window,
  placed uniformly; drawn from a generator seeded with ``(seed, crc32(stem))``, so a given
  seed gives the same windows whatever other images the set holds.

Scoring: a detection is a *hit* when its centre lies inside a scored box (any of them, edges
included); its *centre error* is the distance to the nearest scored box's centre, in frame
pixels; a *false detection* is a detection whose centre is in no scored box (every detection
on a water crop is one). Rates carry Wilson 95 % intervals.
"""

from __future__ import annotations

import json
import math
import zlib
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, cast

import cv2
import numpy as np
from numpy.typing import NDArray

U8 = NDArray[np.uint8]

FRAME_W, FRAME_H = 640, 480
ASPECT = FRAME_W / FRAME_H
IMAGE_EXTS = (".jpg", ".jpeg", ".png")
DEFAULT_FILLS = (0.05, 0.15, 0.30)
MIN_WATER_W_PX = 32.0
COORD_TOLERANCE = 0.02
"""How far outside 0..1 a normalised YOLO value may be (exporters round) before it is refused."""

Missing = Literal["error", "empty"]


class LabelError(ValueError):
    """A label file is missing or malformed; the message names the file first."""


class ImageError(ValueError):
    """An image cannot be read; the message names the file."""


# -- labels ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Box:
    """One labelled object, as fractions of the image's width and height (0..1)."""

    x0: float
    y0: float
    x1: float
    y1: float
    cls_id: int
    cls_name: str = ""

    def to_px(self, w: float, h: float) -> PxBox:
        return PxBox(self.x0 * w, self.y0 * h, self.x1 * w, self.y1 * h)

    def matches(self, classes: frozenset[str] | None) -> bool:
        """Whether this box is one of ``classes`` (ids or names; None: every class)."""
        return classes is None or str(self.cls_id) in classes or self.cls_name in classes


@dataclass(frozen=True)
class PxBox:
    """A box in pixels of some image (x right, y down; pixel i spans [i, i + 1))."""

    x0: float
    y0: float
    x1: float
    y1: float

    @property
    def w(self) -> float:
        return self.x1 - self.x0

    @property
    def h(self) -> float:
        return self.y1 - self.y0

    @property
    def area(self) -> float:
        return max(0.0, self.w) * max(0.0, self.h)

    @property
    def centre(self) -> tuple[float, float]:
        return (self.x0 + self.x1) / 2, (self.y0 + self.y1) / 2

    def contains(self, u: float, v: float) -> bool:
        return self.x0 <= u <= self.x1 and self.y0 <= v <= self.y1

    def overlaps(self, o: PxBox) -> bool:
        return self.x0 < o.x1 and o.x0 < self.x1 and self.y0 < o.y1 and o.y0 < self.y1

    def clip(self, w: float, h: float) -> PxBox | None:
        b = PxBox(max(0.0, self.x0), max(0.0, self.y0), min(w, self.x1), min(h, self.y1))
        return b if b.w > 0 and b.h > 0 else None


@dataclass(frozen=True)
class LabelledImage:
    path: Path
    boxes: tuple[Box, ...]
    label_file: Path | None
    """Where the boxes came from (None: no label file, read as no objects)."""

    @property
    def stem(self) -> str:
        return self.path.stem


def find_images(images_dir: Path) -> list[Path]:
    """Every .jpg/.jpeg/.png under ``images_dir`` (recursively), sorted by relative path.
    Raises ``ImageError`` for a missing directory or two images with the same stem (images are
    matched to labels by stem)."""
    if not images_dir.is_dir():
        raise ImageError(f"{images_dir}: not a directory")
    found = sorted(
        (p for p in images_dir.rglob("*") if p.is_file() and p.suffix.lower() in IMAGE_EXTS),
        key=lambda p: p.relative_to(images_dir).as_posix(),
    )
    seen: dict[str, Path] = {}
    for p in found:
        if p.stem in seen:
            raise ImageError(
                f"{p}: same stem as {seen[p.stem]} (images are matched to labels by stem)"
            )
        seen[p.stem] = p
    return found


def _finite(values: Iterable[str], where: str) -> list[float]:
    out = []
    for s in values:
        try:
            x = float(s)
        except ValueError:
            raise LabelError(f"{where}: {s!r} is not a number") from None
        if not math.isfinite(x):
            raise LabelError(f"{where}: {s!r} is not finite")
        out.append(x)
    return out


def _class_id(s: str, where: str) -> int:
    try:
        x = float(s)
    except ValueError:
        raise LabelError(f"{where}: class {s!r} is not an integer") from None
    if not x.is_integer() or x < 0:
        raise LabelError(f"{where}: class {s!r} is not a non-negative integer")
    return int(x)


def parse_yolo(path: Path) -> tuple[Box, ...]:
    """The boxes of one YOLO label file (see the module docstring). Raises ``LabelError``
    naming the file and the line."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise LabelError(f"{path}: label file not found") from None
    except (OSError, UnicodeDecodeError) as e:
        raise LabelError(f"{path}: cannot read label file: {e}") from None
    boxes = []
    lo, hi = -COORD_TOLERANCE, 1.0 + COORD_TOLERANCE
    for n, line in enumerate(text.splitlines(), start=1):
        fields = line.split()
        if not fields:
            continue
        where = f"{path}:{n}"
        polygon = len(fields) >= 7 and len(fields) % 2 == 1
        if len(fields) != 5 and not polygon:
            raise LabelError(
                f"{where}: expected 'class cx cy w h' (normalised 0..1), got {len(fields)} "
                f"fields: {line.strip()!r}"
            )
        cls = _class_id(fields[0], where)
        v = _finite(fields[1:], where)
        if any(not lo <= x <= hi for x in v):
            raise LabelError(
                f"{where}: coordinates must be normalised to 0..1 (pixels?): {line.strip()!r}"
            )
        if polygon:
            xs, ys = v[0::2], v[1::2]
            x0, x1, y0, y1 = min(xs), max(xs), min(ys), max(ys)
        else:
            cx, cy, w, h = v
            if w <= 0 or h <= 0:
                raise LabelError(f"{where}: box width and height must be > 0: {line.strip()!r}")
            x0, x1, y0, y1 = cx - w / 2, cx + w / 2, cy - h / 2, cy + h / 2
        x0, y0, x1, y1 = max(0.0, x0), max(0.0, y0), min(1.0, x1), min(1.0, y1)
        if x1 <= x0 or y1 <= y0:
            raise LabelError(f"{where}: empty box: {line.strip()!r}")
        boxes.append(Box(x0, y0, x1, y1, cls, str(cls)))
    return tuple(boxes)


def load_yolo(
    images: Sequence[Path], labels_dir: Path, missing: Missing = "error"
) -> list[LabelledImage]:
    """Match each image to ``labels_dir/**/STEM.txt`` and parse it. A missing label file is a
    ``LabelError`` naming the image and the file expected (``missing="empty"``: no objects)."""
    if not labels_dir.is_dir():
        raise LabelError(f"{labels_dir}: labels directory not found")
    index: dict[str, Path] = {}
    for p in sorted(labels_dir.rglob("*.txt")):
        if p.stem in index:
            raise LabelError(f"{p}: same stem as {index[p.stem]} (labels are matched by stem)")
        index[p.stem] = p
    out = []
    for img in images:
        lab = index.get(img.stem)
        if lab is None:
            if missing == "error":
                raise LabelError(
                    f"{labels_dir / (img.stem + '.txt')}: label file not found for {img}"
                )
            out.append(LabelledImage(img, (), None))
            continue
        out.append(LabelledImage(img, parse_yolo(lab), lab))
    return out


def parse_coco(path: Path) -> dict[str, tuple[Box, ...]]:
    """Boxes per image stem from a COCO JSON file (see the module docstring). Raises
    ``LabelError`` naming the file and the entry."""
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise LabelError(f"{path}: label file not found") from None
    except (OSError, UnicodeDecodeError) as e:
        raise LabelError(f"{path}: cannot read label file: {e}") from None
    except json.JSONDecodeError as e:
        raise LabelError(f"{path}: not valid JSON: {e}") from None
    if not isinstance(doc, dict):
        raise LabelError(f"{path}: expected a COCO object with 'images' and 'annotations'")
    for key in ("images", "annotations"):
        if not isinstance(doc.get(key), list):
            raise LabelError(f"{path}: no '{key}' list (not a COCO detection file?)")
    names: dict[int, str] = {}
    for i, c in enumerate(doc.get("categories") or []):
        if not isinstance(c, dict) or not isinstance(c.get("id"), int):
            raise LabelError(f"{path}: categories[{i}]: expected an object with an integer 'id'")
        names[c["id"]] = str(c.get("name", c["id"]))
    sizes: dict[Any, tuple[str, float, float]] = {}
    stems: dict[str, Any] = {}
    for i, im in enumerate(doc["images"]):
        where = f"{path}: images[{i}]"
        if not isinstance(im, dict) or "id" not in im or not isinstance(im.get("file_name"), str):
            raise LabelError(f"{where}: expected an object with 'id' and 'file_name'")
        w, h = im.get("width"), im.get("height")
        if not (isinstance(w, int | float) and isinstance(h, int | float) and w > 0 and h > 0):
            raise LabelError(f"{where} ({im['file_name']}): 'width' and 'height' must be > 0")
        stem = Path(im["file_name"].replace("\\", "/")).stem
        if stem in stems:
            raise LabelError(f"{where}: file_name stem {stem!r} appears twice")
        if im["id"] in sizes:
            raise LabelError(f"{where}: image id {im['id']!r} appears twice")
        stems[stem] = im["id"]
        sizes[im["id"]] = (stem, float(w), float(h))
    boxes: dict[str, list[Box]] = {stem: [] for stem in stems}
    for i, a in enumerate(doc["annotations"]):
        where = f"{path}: annotations[{i}]"
        if not isinstance(a, dict):
            raise LabelError(f"{where}: expected an object")
        if a.get("image_id") not in sizes:
            raise LabelError(f"{where}: image_id {a.get('image_id')!r} is not in 'images'")
        bbox = a.get("bbox")
        if not isinstance(bbox, list) or len(bbox) != 4:
            raise LabelError(f"{where}: 'bbox' must be [x, y, w, h], got {bbox!r}")
        if not all(isinstance(x, int | float) and math.isfinite(x) for x in bbox):
            raise LabelError(f"{where}: 'bbox' must hold 4 finite numbers, got {bbox!r}")
        x, y, bw, bh = (float(v) for v in bbox)
        if bw <= 0 or bh <= 0:
            raise LabelError(f"{where}: 'bbox' width and height must be > 0, got {bbox!r}")
        cat = a.get("category_id")
        if not isinstance(cat, int):
            raise LabelError(f"{where}: 'category_id' must be an integer, got {cat!r}")
        stem, w, h = sizes[a["image_id"]]
        x0, y0 = max(0.0, x / w), max(0.0, y / h)
        x1, y1 = min(1.0, (x + bw) / w), min(1.0, (y + bh) / h)
        if x1 <= x0 or y1 <= y0:
            raise LabelError(f"{where}: 'bbox' {bbox!r} lies outside its {w:g}x{h:g} image")
        boxes[stem].append(Box(x0, y0, x1, y1, cat, names.get(cat, str(cat))))
    return {k: tuple(v) for k, v in boxes.items()}


def load_coco(
    images: Sequence[Path], coco_file: Path, missing: Missing = "error"
) -> list[LabelledImage]:
    """Match each image to its entry in ``coco_file`` by stem. An image the file does not list
    is a ``LabelError`` (``missing="empty"``: no objects)."""
    table = parse_coco(coco_file)
    out = []
    for img in images:
        if img.stem not in table:
            if missing == "error":
                raise LabelError(f"{coco_file}: no entry in 'images' for {img}")
            out.append(LabelledImage(img, (), None))
            continue
        out.append(LabelledImage(img, table[img.stem], coco_file))
    return out


def load_labels(
    images_dir: Path, labels: Path, missing: Missing = "error"
) -> tuple[str, list[LabelledImage]]:
    """The images under ``images_dir`` with their boxes; ``labels`` is a directory of YOLO
    files or a COCO ``.json`` file. Returns the format's name ("yolo" or "coco") too."""
    images = find_images(images_dir)
    if labels.is_dir():
        return "yolo", load_yolo(images, labels, missing)
    if labels.suffix.lower() == ".json":
        return "coco", load_coco(images, labels, missing)
    if not labels.exists():
        raise LabelError(f"{labels}: label file or directory not found")
    raise LabelError(f"{labels}: expected a directory of YOLO .txt files or a COCO .json file")


def read_image(path: Path) -> U8:
    """BGR uint8 (EXIF orientation applied, as OpenCV does by default); ``ImageError`` if the
    file cannot be decoded."""
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None or img.size == 0:
        raise ImageError(f"{path}: cannot read the image")
    return cast(U8, img)


# -- frames ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Frame:
    """One 640x480 frame to score, with the boxes a detection may hit (frame pixels)."""

    kind: Literal["full", "crop", "water"]
    image: str
    pixels: U8
    boxes: tuple[PxBox, ...]
    rect: tuple[int, int, int, int]
    """The window of the photograph (x, y, w, h; may reach beyond it where padded)."""
    scale: float
    """Frame pixels per photograph pixel (above 1: the window was enlarged)."""
    fill: float | None = None
    """Crops: the share of the frame the boat's box was to fill..."""
    actual_fill: float | None = None
    """...and the share it does fill."""
    target: int | None = None
    """Crops: the index of the boat (in the photograph's labels) the window is centred on."""


def median_colour(img: U8) -> tuple[int, int, int]:
    """The photograph's median colour (from a downscaled copy: fast for 4K images)."""
    h, w = img.shape[:2]
    k = max(1, int(max(h, w) // 256))
    small = img[::k, ::k].reshape(-1, img.shape[2] if img.ndim == 3 else 1)
    m = np.median(small, axis=0)
    vals = [round(float(x)) for x in np.atleast_1d(m)]
    if len(vals) == 1:
        vals *= 3
    return vals[0], vals[1], vals[2]


def _resize(img: U8, w: int, h: int) -> U8:
    shrink = w * h < img.shape[1] * img.shape[0]
    interp = cv2.INTER_AREA if shrink else cv2.INTER_LINEAR
    return cast(U8, cv2.resize(img, (w, h), interpolation=interp))


def letterbox(img: U8, pad: tuple[int, int, int]) -> tuple[U8, float, float, float]:
    """``img`` scaled uniformly to fit 640x480, centred, padded with ``pad``. Returns the frame,
    the scale and the offsets (frame x = scale * x + ox)."""
    h, w = img.shape[:2]
    s = min(FRAME_W / w, FRAME_H / h)
    nw, nh = max(1, min(FRAME_W, round(w * s))), max(1, min(FRAME_H, round(h * s)))
    ox, oy = (FRAME_W - nw) // 2, (FRAME_H - nh) // 2
    frame = np.empty((FRAME_H, FRAME_W, 3), np.uint8)
    frame[:] = pad
    frame[oy : oy + nh, ox : ox + nw] = _resize(img, nw, nh)
    return frame, nw / w, float(ox), float(oy)


def crop_rect(box: PxBox, img_w: int, img_h: int, fill: float) -> tuple[int, int, int, int]:
    """The 4:3 window (x, y, w, h; integers) around ``box`` in which the box fills ``fill`` of
    the area: centred on the box, enlarged if the box would not fit, then shifted back inside
    the photograph along each axis where it fits (clamped), else centred on the box as far as
    the photograph allows (the rest is padding)."""
    if not 0 < fill < 1:
        raise ValueError(f"fill must be in (0, 1), got {fill}")
    area = box.area / fill
    cw = math.sqrt(area * ASPECT)
    ch = cw / ASPECT
    grow = max(1.0, box.w / cw, box.h / ch)
    cw, ch = cw * grow, ch * grow
    cx, cy = box.centre

    def place(c: float, size: float, limit: int) -> float:
        x0 = c - size / 2
        if size <= limit:
            return min(max(x0, 0.0), limit - size)
        return min(max(x0, limit - size), 0.0)  # larger than the photograph: pad the least

    iw, ih = max(1, round(cw)), max(1, round(ch))
    return round(place(cx, iw, img_w)), round(place(cy, ih, img_h)), iw, ih


def extract(img: U8, rect: tuple[int, int, int, int], pad: tuple[int, int, int]) -> U8:
    """The window ``rect`` of ``img`` (padded with ``pad`` beyond it) resized to 640x480."""
    x, y, w, h = rect
    ih, iw = img.shape[:2]
    sx0, sy0, sx1, sy1 = max(0, x), max(0, y), min(iw, x + w), min(ih, y + h)
    window = np.empty((h, w, 3), np.uint8)
    window[:] = pad
    if sx1 > sx0 and sy1 > sy0:
        window[sy0 - y : sy1 - y, sx0 - x : sx1 - x] = img[sy0:sy1, sx0:sx1]
    return _resize(window, FRAME_W, FRAME_H)


def map_boxes(
    boxes: Iterable[PxBox], sx: float, sy: float, ox: float, oy: float
) -> tuple[PxBox, ...]:
    """Boxes in photograph pixels -> frame pixels (x' = sx * x + ox), clipped to the frame;
    boxes outside it are dropped."""
    out = []
    for b in boxes:
        m = PxBox(b.x0 * sx + ox, b.y0 * sy + oy, b.x1 * sx + ox, b.y1 * sy + oy)
        c = m.clip(FRAME_W, FRAME_H)
        if c is not None:
            out.append(c)
    return tuple(out)


def image_rng(seed: int, stem: str, stream: int) -> np.random.Generator:
    """A generator for one photograph: the same for a given seed, stem and stream, whatever
    else the set holds."""
    return np.random.default_rng([seed, zlib.crc32(stem.encode("utf-8")), stream])


def water_rects(
    avoid: Sequence[PxBox], img_w: int, img_h: int, n: int, rng: np.random.Generator
) -> list[tuple[int, int, int, int]]:
    """Up to ``n`` 4:3 windows inside the photograph that overlap none of ``avoid`` (see the
    module docstring); fewer when 200 tries per window find no free place."""
    full_w = min(float(img_w), img_h * ASPECT)
    lo = min(full_w, max(MIN_WATER_W_PX, full_w / 10))
    out: list[tuple[int, int, int, int]] = []
    for _ in range(n):
        for _try in range(200):
            w = float(np.exp(rng.uniform(math.log(lo), math.log(full_w))))
            iw, ih = max(1, min(img_w, round(w))), max(1, min(img_h, round(w / ASPECT)))
            x = int(rng.integers(0, img_w - iw + 1))
            y = int(rng.integers(0, img_h - ih + 1))
            r = PxBox(x, y, x + iw, y + ih)
            if not any(r.overlaps(b) for b in avoid):
                out.append((x, y, iw, ih))
                break
    return out


@dataclass(frozen=True)
class FrameSettings:
    seed: int = 0
    fills: tuple[float, ...] = DEFAULT_FILLS
    classes: frozenset[str] | None = None
    """Class ids or names that are boats (None: every labelled class)."""
    max_boats_per_image: int = 3
    """Boats per photograph that crops are centred on (chosen with the seed)."""
    min_box_px: float = 8.0
    """Boats smaller than this (square root of the box's area, photograph pixels) get no
    crops: at 30 % fill they would be enlarged 40 times or more."""
    water_per_image: int = 2


@dataclass
class ImageFrames:
    frames: list[Frame] = field(default_factory=list)
    boats: int = 0
    small_boats: int = 0
    """Boats too small for crops (``min_box_px``)."""
    water_short: int = 0
    """Water windows asked for but not placed (no free place)."""


def frames_for_image(img: U8, li: LabelledImage, st: FrameSettings) -> ImageFrames:
    """The full frame, the crops on its boats and the water crops of one photograph."""
    h, w = img.shape[:2]
    pad = median_colour(img)
    all_px = [b.to_px(w, h) for b in li.boxes]
    boats = [i for i, b in enumerate(li.boxes) if b.matches(st.classes)]
    boat_px = [all_px[i] for i in boats]
    res = ImageFrames(boats=len(boats))
    frame, s, ox, oy = letterbox(img, pad)
    res.frames.append(
        Frame("full", li.stem, frame, map_boxes(boat_px, s, s, ox, oy), (0, 0, w, h), s)
    )
    usable = [i for i in boats if math.sqrt(all_px[i].area) >= st.min_box_px]
    res.small_boats = len(boats) - len(usable)
    rng = image_rng(st.seed, li.stem, 0)
    k = min(st.max_boats_per_image, len(usable))
    chosen = sorted(int(i) for i in rng.choice(usable, size=k, replace=False)) if k else []
    for i in chosen:
        for fill in st.fills:
            rect = crop_rect(all_px[i], w, h, fill)
            x, y, cw, ch = rect
            sx, sy = FRAME_W / cw, FRAME_H / ch
            boxes = map_boxes(boat_px, sx, sy, -x * sx, -y * sy)
            tb = map_boxes([all_px[i]], sx, sy, -x * sx, -y * sy)
            actual = tb[0].area / (FRAME_W * FRAME_H) if tb else 0.0
            res.frames.append(
                Frame(
                    "crop",
                    li.stem,
                    extract(img, rect, pad),
                    boxes,
                    rect,
                    math.sqrt(sx * sy),
                    fill,
                    actual,
                    i,
                )
            )
    rects = water_rects(all_px, w, h, st.water_per_image, image_rng(st.seed, li.stem, 1))
    res.water_short = st.water_per_image - len(rects)
    for rect in rects:
        res.frames.append(
            Frame("water", li.stem, extract(img, rect, pad), (), rect, FRAME_W / rect[2])
        )
    return res


# -- scoring --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Outcome:
    """One detector on one frame."""

    detected: bool
    u: float | None = None
    v: float | None = None
    """The detection's centre, frame pixels."""
    hit: bool = False
    err_px: float | None = None
    """Distance to the nearest scored box's centre (None: no detection or no box)."""
    time_s: float = math.nan

    @property
    def false_detection(self) -> bool:
        return self.detected and not self.hit


def score_centre(
    u: float | None, v: float | None, boxes: Sequence[PxBox], time_s: float
) -> Outcome:
    """Score a detection centre (None: no detection) against a frame's boxes."""
    if u is None or v is None:
        return Outcome(False, time_s=time_s)
    hit = any(b.contains(u, v) for b in boxes)
    err = min((math.hypot(u - b.centre[0], v - b.centre[1]) for b in boxes), default=None)
    return Outcome(True, u, v, hit, err, time_s)


def wilson(k: int, n: int, z: float = 1.959964) -> tuple[float, float] | None:
    """Wilson score interval for k successes in n trials (95 % by default); None for n = 0."""
    if n <= 0:
        return None
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return max(0.0, c - half), min(1.0, c + half)


def rate(k: int, n: int) -> dict[str, Any]:
    """``{"k", "n", "rate", "ci95"}`` (rate and interval None for n = 0)."""
    ci = wilson(k, n)
    return {
        "k": k,
        "n": n,
        "rate": k / n if n else None,
        "ci95": [round(ci[0], 4), round(ci[1], 4)] if ci else None,
    }


def quantiles(values: Sequence[float], qs: Sequence[tuple[str, float]]) -> dict[str, Any]:
    vals = [v for v in values if v is not None and math.isfinite(v)]
    out: dict[str, Any] = {"n": len(vals)}
    for name, q in qs:
        out[name] = round(float(np.percentile(vals, q)), 3) if vals else None
    return out


def summarise(frames: Sequence[Frame], outcomes: Sequence[Outcome]) -> dict[str, Any]:
    """Recall over the frames with a box, centre errors over their detections, false detections
    over every frame."""
    with_boats = [o for f, o in zip(frames, outcomes, strict=True) if f.boxes]
    return {
        "frames": len(frames),
        "frames_with_boats": len(with_boats),
        "boxes": sum(len(f.boxes) for f in frames),
        "detections": sum(o.detected for o in outcomes),
        "recall": rate(sum(o.hit for o in with_boats), len(with_boats)),
        "centre_error_px": quantiles(
            [o.err_px for o in with_boats if o.err_px is not None],
            (("median", 50), ("p95", 95)),
        ),
        "false_detections": rate(sum(o.false_detection for o in outcomes), len(frames)),
    }
