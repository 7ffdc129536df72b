"""The detector pictures of docs/DETECTOR.md, like the paper's Fig. 2. Run::

    .venv/bin/python benchmarks/detector_gallery.py

Each picture is three panels of ``flightapp.vision.overlay.panels`` on one rendered frame (the
second of a pair 1/30 s apart): (a) the grey image under the mask, the changed pixels (the
reflections, red) and their centroid (magenta cross); (b) the cleaned mask with the candidate
contours (orange) and the chosen one (green); (c) the frame with the chosen contour, the deck's
paint outline and the detected centre (cyan cross); the true centre is a blue circle. The last
picture is the paper's pipeline as written on the same frame as the first.
"""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from detector_dataset import Scene, render_scene
from reference_detectors import PaperDetector

from flightapp.vision.detector import BoatDetector
from flightapp.vision.overlay import CENTRE, TRUTH, panels

OUT = Path(__file__).resolve().parent.parent / "docs" / "images"
JPEG = [cv2.IMWRITE_JPEG_QUALITY, 85]
SCENES = {
    "detector_glints_beside.jpg": Scene(
        seed=7, height_m=10.0, u_frac=0.3, v_frac=0.55, heading_deg=60, sun_azimuth_deg=200,
        sun_elevation_deg=72, sea_state=2, wind_m_s=7.0,
    ),
    "detector_miss_in_glitter.jpg": Scene(
        seed=8, height_m=18.0, u_frac=0.55, v_frac=0.45, heading_deg=-30, sun_elevation_deg=78,
        sea_state=3, wind_m_s=9.0, jpeg_quality=60,
    ),
    "detector_tilted_wake.jpg": Scene(
        seed=9, height_m=8.0, u_frac=0.7, v_frac=0.3, heading_deg=150, roll_deg=14,
        pitch_deg=-9, boat_speed_m_s=4.0, sea_state=2, noise_sigma=4.0,
    ),
    "detector_half_out.jpg": Scene(
        seed=10, height_m=9.0, u_frac=0.97, v_frac=0.6, heading_deg=100, sea_state=1,
    ),
}  # fmt: skip


def truth_circle(img: np.ndarray, u: float, v: float, offset_x: int) -> None:
    cv2.circle(img, (round(u - 0.5) + offset_x, round(v - 0.5)), 9, TRUTH, 2)


def ours(scene: Scene) -> np.ndarray:
    sample = render_scene(scene)
    detector = BoatDetector()
    det = None
    for frame in sample.frames:
        det = detector.detect(frame)
    img = panels(sample.frames[-1], detector.last_trace, det)
    truth_circle(img, *sample.truth.centre_px, 2 * sample.frames[-1].shape[1])
    return img


def paper(scene: Scene) -> np.ndarray:
    """The paper's pipeline on the frame: its mask (a disc around the reflections' centroid),
    Canny edges after dilation and erosion, the largest contour and its centre."""
    sample = render_scene(scene)
    detector = PaperDetector("keep")
    det = None
    for frame in sample.frames:
        det = detector.detect(frame)
    frame = sample.frames[-1].copy()
    if det is not None and det.outline_px is not None:
        cv2.polylines(frame, [det.outline_px.reshape(-1, 1, 2)], True, (0, 255, 0), 2)
        c = (round(frame.shape[1] / 2 + det.dx_px), round(frame.shape[0] / 2 + det.dy_px))
        cv2.drawMarker(frame, c, CENTRE, cv2.MARKER_CROSS, 24, 2)
    truth_circle(frame, *sample.truth.centre_px, 0)
    cv2.putText(frame, "paper's pipeline", (8, 22), 0, 0.6, (255, 255, 255), 2, cv2.LINE_AA)
    return frame


def main() -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    for name, scene in SCENES.items():
        img = cv2.resize(ours(scene), None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA)
        cv2.imwrite(str(OUT / name), img, JPEG)
        print(OUT / name)
    first = next(iter(SCENES.values()))
    img = cv2.resize(paper(first), None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA)
    cv2.imwrite(str(OUT / "detector_paper_pipeline.jpg"), img, JPEG)
    print(OUT / "detector_paper_pipeline.jpg")


if __name__ == "__main__":
    main()
