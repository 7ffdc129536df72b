"""Malformed configuration fails fast and clearly: a ``ConfigError`` naming the file or the key
(``flightapp land``/``check``: exit code 2), never another exception, never a hang, and never a
connection to the vehicle."""

from __future__ import annotations

import contextlib
import os
import socket
import subprocess
import sys
from collections.abc import Iterator
from dataclasses import fields
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from flightapp.app import open_flight_log
from flightapp.config import AppConfig, load_config, parse_set
from flightapp.errors import ConfigError
from flightapp.safety.config import SafetyConfig
from flightapp.safety.types import SafetyAction
from flightapp.vision.detector_params import DetectorParams
from flightapp.yamlconfig import MAX_BYTES, MAX_DEPTH

ROOT = Path(__file__).resolve().parents[1]
BOAT = ROOT / "configs" / "boat.yaml"


def write(tmp_path: Path, text: str, name: str = "bad.yaml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def refused(path: Path | None, overrides: dict[str, Any] | None = None) -> str:
    """The ConfigError's message (fails the test if the config is accepted)."""
    with pytest.raises(ConfigError) as err:
        load_config(path, overrides)
    return str(err.value)


# ── the file itself ───────────────────────────────────────────────────────────────────────────


def test_the_shipped_config_still_loads() -> None:
    cfg = load_config(BOAT)
    assert cfg.vehicle.target_system_id is None
    assert cfg.safety_config().shutdown_action is SafetyAction.RETURN


def test_a_binary_file_is_refused_naming_it(tmp_path: Path) -> None:
    path = tmp_path / "actor.onnx"
    path.write_bytes(bytes(range(256)) * 4)
    msg = refused(path)
    assert str(path) in msg and "binary" in msg


def test_a_file_that_is_not_utf8_is_refused_naming_it(tmp_path: Path) -> None:
    path = tmp_path / "latin1.yaml"
    path.write_bytes("vehicle:\n  url: caf\xe9\n".encode("latin-1"))
    msg = refused(path)
    assert str(path) in msg and "not UTF-8" in msg


def test_a_file_larger_than_the_limit_is_refused(tmp_path: Path) -> None:
    path = write(tmp_path, "# " + "x" * MAX_BYTES + "\n")
    msg = refused(path)
    assert str(path) in msg and f"{MAX_BYTES}" in msg


def test_a_file_just_under_the_limit_is_read(tmp_path: Path) -> None:
    text = BOAT.read_text()
    path = write(tmp_path, text + "#" * (MAX_BYTES - len(text.encode()) - 1) + "\n")
    assert path.stat().st_size == MAX_BYTES
    assert load_config(path).vehicle.url == "udpin://0.0.0.0:14540"


@pytest.mark.skipif(not Path("/dev/zero").exists(), reason="no /dev/zero")
def test_dev_zero_is_refused_without_reading_it() -> None:
    msg = refused(Path("/dev/zero"))
    assert "/dev/zero" in msg and "not a regular file" in msg


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs")
@pytest.mark.timeout(20)  # an open() that blocks on the FIFO fails here instead of hanging
def test_a_fifo_without_a_writer_is_refused_without_blocking(tmp_path: Path) -> None:
    fifo = tmp_path / "config.fifo"
    os.mkfifo(fifo)
    msg = refused(fifo)
    assert str(fifo) in msg and "not a regular file" in msg


def test_a_directory_and_a_missing_file_are_refused_naming_them(tmp_path: Path) -> None:
    assert "is a directory" in refused(tmp_path)
    missing = tmp_path / "nope.yaml"
    assert str(missing) in refused(missing)


# ── YAML ──────────────────────────────────────────────────────────────────────────────────────

ALIAS_BOMB = "\n".join(
    [
        'a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]',
        *(
            f"{chr(98 + i)}: &{chr(98 + i)} [{', '.join([f'*{chr(97 + i)}'] * 9)}]"
            for i in range(8)
        ),
    ]
)


def test_an_alias_bomb_is_refused_at_its_first_alias(tmp_path: Path) -> None:
    msg = refused(write(tmp_path, ALIAS_BOMB))
    assert "alias *a" in msg and "line 2" in msg


def test_merge_keys_are_refused(tmp_path: Path) -> None:
    msg = refused(write(tmp_path, "vehicle:\n  <<: {system_id: 3}\n"))
    assert "merge keys" in msg and "line 2" in msg


def test_an_alias_in_a_set_value_is_refused() -> None:
    with pytest.raises(ConfigError, match=r"--set detector\.deck_aspect: .*alias"):
        parse_set(["detector.deck_aspect=[&x 1, *x]"])


@pytest.mark.parametrize(
    ("text", "key", "line", "first"),
    [
        ("vehicle:\n  system_id: 1\nvehicle:\n  system_id: 2\n", "vehicle", 3, 1),
        ("vehicle:\n  system_id: 1\n  url: udpin://0.0.0.0:1\n  system_id: 7\n", "system_id", 4, 2),
        ("detector:\n  deck_aspect: [1, 2]\n  open_px: 3\n  open_px: 3\n", "open_px", 4, 3),
        ("safety: {max_attempts: 3, max_attempts: 4}\n", "max_attempts", 1, 1),
        ("a:\n  b:\n    c:\n      d: 1\n      d: 2\n", "d", 5, 4),
    ],
)
def test_a_duplicate_key_at_any_depth_is_refused_with_both_lines(
    tmp_path: Path, text: str, key: str, line: int, first: int
) -> None:
    msg = refused(write(tmp_path, text))
    assert f"duplicate key {key!r}" in msg
    assert f"line {line}," in msg and f"first on line {first}" in msg


def test_nesting_deeper_than_the_limit_is_refused_not_a_recursion_error(tmp_path: Path) -> None:
    msg = refused(write(tmp_path, "[" * 10_000))
    assert f"deeper than {MAX_DEPTH}" in msg


@pytest.mark.parametrize(
    "text",
    [
        "log: {dir: 2001-02-30}\n",  # PyYAML's date() raises ValueError
        "vehicle: {system_id: " + "1" * 5000 + "}\n",  # int() refuses 5000 digits
        "vehicle: {url: \x07}\n",  # a control character
        "vehicle:\n\tsystem_id: 1\n",  # a tab
        "? [1, 2]\n: 3\n",  # a list as a key
        "a: !!python/object/apply:os.system [true]\n",
        "a: 1\n---\nb: 2\n",
    ],
)
def test_yaml_the_loader_cannot_turn_into_a_config_is_a_config_error(
    tmp_path: Path, text: str
) -> None:
    assert "bad.yaml" in refused(write(tmp_path, text))


@pytest.mark.parametrize("text", ["3\n", "[1, 2]\n", "just text\n"])
def test_a_document_that_is_not_a_mapping_is_refused(tmp_path: Path, text: str) -> None:
    assert "expected a mapping at the top level" in refused(write(tmp_path, text))


# ── types ─────────────────────────────────────────────────────────────────────────────────────


@pytest.mark.parametrize(
    ("key", "value"),
    [
        ("vehicle.system_id", True),
        ("vehicle.system_id", 1.0),
        ("vehicle.component_id", "195"),
        ("vehicle.target_system_id", True),
        ("camera.width_px", 640.0),
        ("log.plots", 1),
        ("log.plots", "yes"),
        ("mission.takeoff_alt_m", "10"),
        ("mission.takeoff_alt_m", True),
        ("safety.max_attempts", True),
        ("detector.require_deck", 1),
        ("detector.work_width_px", 320.0),
        ("detector.open_px", False),
    ],
)
def test_yaml_type_confusions_are_refused_naming_the_key(key: str, value: object) -> None:
    assert key in refused(None, {key: value})


def test_a_deck_hue_given_as_a_colour_name_names_the_detector_key(tmp_path: Path) -> None:
    msg = refused(write(tmp_path, 'detector:\n  deck_hue_deg: "amber"\n'))
    assert "detector.deck_hue_deg" in msg and "'amber'" in msg


NUMBER_KEYS = [
    "vehicle.connect_timeout_s",
    "vehicle.command_timeout_s",
    "camera.hfov_deg",
    "controller.p_gain_per_s",
    "controller.max_speed_m_s",
    "mission.takeoff_alt_m",
    "mission.flight_timeout_s",
    "mission.control_rate_hz",
    "detector.blur_sigma_px",
    "detector.change_threshold",
    "detector.max_texture",
    "detector.min_area_full_px",
    "safety.fence_radius_m",
    "safety.latency_s",
    "safety.battery_warn_v",
]


@pytest.mark.parametrize("key", NUMBER_KEYS)
@pytest.mark.parametrize("text", [".nan", ".inf", "-.inf"])
def test_nan_and_infinity_are_refused_naming_the_key(key: str, text: str) -> None:
    msg = refused(None, parse_set([f"{key}={text}"]))
    assert key in msg


@pytest.mark.parametrize("key", ["safety.fence_radius_m", "detector.max_texture"])
def test_an_integer_too_large_for_a_float_is_refused_not_an_overflow(key: str) -> None:
    assert key in refused(None, {key: 10**400})


# ── URLs ──────────────────────────────────────────────────────────────────────────────────────


@pytest.mark.parametrize(
    "url",
    [
        "udpin://0.0.0.0:14540",
        "udpout://127.0.0.1:14550",
        "tcpin://0.0.0.0:5760",
        "tcpout://192.168.1.20:5760",
        "serial:///dev/ttyAMA0:921600",
        "serial:///dev/ttyUSB0",
        "serial_flowcontrol:///dev/serial/by-id/usb-Holybro_Pixhawk6C-if00:57600",
        "serial://COM3:57600",
    ],
)
def test_every_vehicle_url_form_is_accepted(url: str) -> None:
    assert load_config(None, {"vehicle.url": url}).vehicle.url == url


@pytest.mark.parametrize(
    ("url", "why"),
    [
        ("udpin://not-an-ip:notaport", "not an IPv4 address"),
        ("udpin://0.0.0.0", "no port"),
        ("udpin://0.0.0.0:0", "1..65535"),
        ("udpin://0.0.0.0:65536", "1..65535"),
        ("udpin://0.0.0.0:+80", "1..65535"),
        ("udpout://localhost:14550", "not an IPv4 address"),
        ("tcpout://[::1]:5760", "not an IPv4 address"),
        ("udp://0.0.0.0:14540", "expected udpin://"),
        ("/dev/ttyAMA0", "expected udpin://"),
        ("", "expected udpin://"),
        ("serial://dev/ttyAMA0:921600", "not an absolute path"),
        ("serial:///dev/ttyAMA0:0", "baud rate"),
        ("serial:///dev/ttyAMA0:fast", "baud rate"),
        ("serial:///dev/ttyAMA0:-9600", "baud rate"),
        ("serial://:921600", "not an absolute path"),
    ],
)
def test_a_bad_vehicle_url_is_refused_naming_vehicle_url(url: str, why: str) -> None:
    msg = refused(None, {"vehicle.url": url})
    assert "vehicle.url" in msg and why in msg


@pytest.mark.parametrize(
    ("kind", "source"),
    [
        ("stub", "http://127.0.0.1:8554/stream"),
        ("mjpeg", "http://camera.local:8080/video"),
        ("url", "rtsp://10.0.0.2:8554/cam"),
        ("url", "https://camera.example/stream"),
        ("device", "/dev/video0"),
        ("device", "0"),
        ("file", "flight.mp4"),
        ("gstreamer", "v4l2src ! videoconvert ! appsink"),
    ],
)
def test_camera_sources_of_every_kind_are_accepted(kind: str, source: str) -> None:
    assert load_config(None, {"camera.kind": kind, "camera.source": source}).camera.source == source


@pytest.mark.parametrize(
    ("kind", "source"),
    [
        ("stub", "rtsp://127.0.0.1:8554/stream"),  # the stub serves MJPEG over HTTP
        ("mjpeg", "https://camera/stream"),  # read over plain HTTP
        ("url", "http://"),
        ("url", "rtsp:///cam"),
        ("url", "ftp://camera/stream"),
        ("url", "http://camera:99999/stream"),
        ("url", "camera/stream"),
        ("device", ""),
        ("file", "a\x00b"),
    ],
)
def test_a_bad_camera_source_is_refused_naming_camera_source(kind: str, source: str) -> None:
    assert "camera.source" in refused(None, {"camera.kind": kind, "camera.source": source})


# ── log.dir ───────────────────────────────────────────────────────────────────────────────────


def test_a_log_dir_that_is_a_file_is_refused_at_load(tmp_path: Path) -> None:
    afile = write(tmp_path, "x", "flights")
    assert "log.dir" in refused(None, {"log.dir": str(afile)})
    msg = refused(None, {"log.dir": str(afile / "sub")})
    assert "log.dir" in msg and f"inside {afile}" in msg


def test_loading_a_config_creates_no_log_dir(tmp_path: Path) -> None:
    load_config(None, {"log.dir": str(tmp_path / "a" / "b")})
    assert not (tmp_path / "a").exists()


@pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="needs /proc (unwritable even as root)")
def test_a_log_dir_that_cannot_be_created_is_a_config_error_naming_log_dir() -> None:
    cfg = load_config(None, {"log.dir": "/proc/flightapp-cannot-be-here"})
    with pytest.raises(ConfigError, match=r"log\.dir: cannot write flight logs in /proc/"):
        open_flight_log(cfg.log.dir)


def test_a_log_dir_that_can_be_created_opens_the_flight_log(tmp_path: Path) -> None:
    with open_flight_log(tmp_path / "flights") as flog:
        assert flog.directory.parent == tmp_path / "flights"
        assert (flog.directory / "events.jsonl").exists()


# ── detector.* and safety.* at load time ─────────────────────────────────────────────────────


@pytest.mark.parametrize(
    ("key", "value"),
    [
        ("blur_sigma_px", "abc"),
        ("blur_sigma_px", -0.1),
        ("open_px", -1),
        ("open_px", 2.5),
        ("change_threshold", 0),
        ("work_width_px", 31),
        ("work_width_px", 4097),
        ("flow_win_px", 2),
        ("flow_max_points", 100_000),
        ("flow_quality", 0.0),
        ("min_solidity", 1.5),
        ("min_ratio", 0.5),
        ("deck_aspect", [2.0, 1.0]),
        ("deck_aspect", None),
        ("deck_hue_deg", [10, 20, 30]),
        ("deck_hue_deg", [-5, 20]),
        ("require_deck", "yes"),
    ],
)
def test_a_bad_detector_value_fails_at_load_naming_its_key(key: str, value: object) -> None:
    msg = refused(None, {f"detector.{key}": value})
    assert f"detector.{key}" in msg and "expected" in msg


def test_an_unknown_detector_key_is_refused_with_a_suggestion() -> None:
    msg = refused(None, {"detector.blur_sigma": 2.0})
    assert "detector.blur_sigma: unknown key" in msg and "blur_sigma_px" in msg


def test_detector_overrides_are_normalised_and_built_as_loaded() -> None:
    cfg = load_config(
        None, parse_set(["detector.deck_hue_deg=[10, 30]", "detector.blur_sigma_px=2"])
    )
    assert cfg.detector == {"deck_hue_deg": (10.0, 30.0), "blur_sigma_px": 2.0}
    assert cfg.detector_params() == DetectorParams(deck_hue_deg=(10.0, 30.0), blur_sigma_px=2.0)
    grey = load_config(None, {"detector.deck_hue_deg": None}).detector_params()
    assert grey.deck_hue_deg is None


def test_every_detector_default_is_inside_its_own_bounds() -> None:
    defaults = DetectorParams()
    again = DetectorParams(**{f.name: getattr(defaults, f.name) for f in fields(DetectorParams)})
    assert again == defaults


@pytest.mark.parametrize(
    ("key", "value", "named"),
    [
        ("fence_radius_m", -1, "safety.fence_radius_m"),
        ("fence_radius_m", "30", "safety.fence_radius_m"),
        ("max_attempts", 2.5, "safety.max_attempts"),
        ("shutdown_action", "land", "safety.shutdown_action"),
        ("fence_action", 1, "safety.fence_action"),
        ("fence_min_alt_m", 45.0, "safety.fence_max_alt_m"),  # incoherent: names the rule's field
        ("fence_radiuss_m", 30.0, "safety.fence_radiuss_m"),
    ],
)
def test_a_bad_safety_value_fails_at_load_naming_safety_key(
    key: str, value: object, named: str
) -> None:
    msg = refused(None, {f"safety.{key}": value})
    assert f"{named}:" in msg


def test_safety_actions_are_given_as_text_and_built_as_actions() -> None:
    cfg = load_config(None, {"safety.fence_action": "hold", "safety.max_attempts": 3})
    safety = cfg.safety_config()
    assert safety.fence_action is SafetyAction.HOLD and safety.max_attempts == 3
    assert safety == SafetyConfig(fence_action=SafetyAction.HOLD, max_attempts=3)


# ── vehicle.target_system_id ─────────────────────────────────────────────────────────────────


def test_target_system_id_defaults_to_none_and_takes_1_to_255() -> None:
    assert load_config(None).vehicle.target_system_id is None
    assert load_config(None, {"vehicle.target_system_id": 7}).vehicle.target_system_id == 7
    assert load_config(None, {"vehicle.target_system_id": None}).vehicle.target_system_id is None


@pytest.mark.parametrize("value", [0, 256, -1, "1", 1.0])
def test_target_system_id_out_of_range_or_mistyped_is_refused(value: object) -> None:
    assert "vehicle.target_system_id" in refused(None, {"vehicle.target_system_id": value})


# ── fuzz: anything in, an AppConfig or a ConfigError out ─────────────────────────────────────


def _real_keys() -> list[str]:
    keys = []
    for section, info in AppConfig.model_fields.items():
        model = info.annotation
        if isinstance(model, type) and hasattr(model, "model_fields"):
            keys += [f"{section}.{name}" for name in model.model_fields]
    keys += [f"detector.{f.name}" for f in fields(DetectorParams)]
    keys += [f"safety.{f.name}" for f in fields(SafetyConfig)]
    return keys


REAL_KEYS = _real_keys()
INTERESTING = [
    "hold", "return", "land", "px4", "actor", "p", "url", "device", "stub", "/dev/video0",
    "http://", "http://127.0.0.1:8554/stream", "rtsp://h/x", "udpin://0.0.0.0:14540",
    "serial:///dev/ttyAMA0:921600", "udpin://0.0.0.0:", "serial://", "/", ".", "", "\x00",
    "out/flights", "README.md", "x" * 300,
]  # fmt: skip
SCALARS = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(),
    st.sampled_from([0, 1, 255, 256, 4096, -1, 2**63, 10**400, -(10**400)]),
    st.floats(),
    st.text(max_size=40),
    st.sampled_from(INTERESTING),
)
VALUES = st.recursive(
    SCALARS,
    lambda inner: (
        st.lists(inner, max_size=4)
        | st.dictionaries(
            st.sampled_from([*REAL_KEYS, "x", ""]) | st.text(max_size=8), inner, max_size=4
        )
    ),
    max_leaves=12,
)
FUZZ = settings(
    max_examples=200,
    deadline=None,
    database=None,  # nothing written into the work tree
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)


def _accepted_or_config_error(path: Path | None, overrides: dict[str, Any] | None) -> str | None:
    """Load; an accepted config must also build its parts (nothing left to fail later)."""
    try:
        cfg = load_config(path, overrides)
    except ConfigError as e:
        return str(e)
    cfg.detector_params()
    cfg.safety_config()
    return None


@FUZZ
@given(key=st.sampled_from(REAL_KEYS), value=VALUES)
def test_fuzz_any_value_at_a_real_key_gives_a_config_or_a_config_error_naming_it(
    key: str, value: object
) -> None:
    msg = _accepted_or_config_error(None, {key: value})
    if msg is not None:
        assert key.split(".")[0] + "." in msg, msg


@FUZZ
@given(
    sets=st.dictionaries(st.sampled_from(REAL_KEYS), VALUES, max_size=4).map(
        lambda d: [
            f"{k}={yaml.safe_dump(v, default_flow_style=True).strip()}" for k, v in d.items()
        ]
    )
)
def test_fuzz_set_options_give_a_config_or_a_config_error(sets: list[str]) -> None:
    try:
        overrides = parse_set(sets)
    except ConfigError:
        return
    _accepted_or_config_error(None, overrides)


YAML_TOKENS = [
    *":-[]{}&*!|>'\"#,?.%@` \n\t\\",
    *("a", "1", "0", "e", ".nan", ".inf", "true", "null", "<<", "!!binary", "\x00", "\ufeff"),
    *("vehicle", "safety", "detector", "log", "dir", "url", "system_id", "deck_hue_deg"),
]


@FUZZ
@given(
    text=st.lists(st.sampled_from(YAML_TOKENS), max_size=80).map("".join) | st.text(max_size=200)
)
def test_fuzz_random_yaml_text_gives_a_config_or_a_config_error(
    tmp_path_factory: pytest.TempPathFactory, text: str
) -> None:
    path = tmp_path_factory.getbasetemp() / "fuzz.yaml"
    path.write_text(text, encoding="utf-8")
    msg = _accepted_or_config_error(path, None)
    if msg is not None:
        assert str(path) in msg, msg


@FUZZ
@given(data=st.binary(max_size=300))
def test_fuzz_random_bytes_give_a_config_or_a_config_error(
    tmp_path_factory: pytest.TempPathFactory, data: bytes
) -> None:
    path = tmp_path_factory.getbasetemp() / "fuzz.bin"
    path.write_bytes(data)
    _accepted_or_config_error(path, None)


def _document(pairs: list[tuple[str, object]]) -> dict[str, Any]:
    doc: dict[str, Any] = {}
    for dotted, value in pairs:
        section, key = dotted.split(".", 1)
        doc.setdefault(section, {})[key] = value
    return doc


DOCUMENTS = st.lists(st.tuples(st.sampled_from(REAL_KEYS), VALUES), max_size=6).map(_document)


@FUZZ
@given(doc=DOCUMENTS | st.dictionaries(st.sampled_from([*AppConfig.model_fields, "x"]), VALUES))
def test_fuzz_random_documents_give_a_config_or_a_config_error(
    tmp_path_factory: pytest.TempPathFactory, doc: dict[str, Any]
) -> None:
    path = tmp_path_factory.getbasetemp() / "fuzz_doc.yaml"
    path.write_text(yaml.safe_dump(doc), encoding="utf-8")
    _accepted_or_config_error(path, None)


# ── the real command line ─────────────────────────────────────────────────────────────────────


@contextlib.contextmanager
def held_udp_port() -> Iterator[socket.socket]:
    """A loopback UDP socket of ours: a MAVSDK ``udpout`` connection would send HEARTBEATs to
    it within a second."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        yield s


def received(listener: socket.socket, wait_s: float) -> bool:
    listener.settimeout(wait_s)
    try:
        listener.recv(65535)
    except TimeoutError:
        return False
    return True


def run_cli(
    command: str, config: Path, listener: socket.socket, logs: Path, sets: dict[str, str]
) -> subprocess.CompletedProcess[str]:
    port = listener.getsockname()[1]
    overrides = {"vehicle.url": f"udpout://127.0.0.1:{port}", "log.dir": str(logs), **sets}
    cmd = [sys.executable, "-m", "flightapp", command, "--config", str(config)]
    for key, value in overrides.items():
        cmd += ["--set", f"{key}={value}"]
    # A generous bound (it takes about half a second): the test is not about speed, but a hang
    # or an endless read (/dev/zero, a FIFO) must fail it rather than stall the suite.
    return subprocess.run(
        cmd, capture_output=True, text=True, timeout=20, stdin=subprocess.DEVNULL, cwd=ROOT
    )


def _bad_case(tmp_path: Path, case: str) -> tuple[Path, dict[str, str], str]:
    """(config file, extra --set options, what stderr must name) for one malformed input."""
    if case == "binary":
        path = tmp_path / "binary.yaml"
        path.write_bytes(bytes(range(256)))
        return path, {}, str(path)
    if case == "dev_zero":
        return Path("/dev/zero"), {}, "/dev/zero"
    if case == "fifo":
        path = tmp_path / "config.fifo"
        os.mkfifo(path)
        return path, {}, str(path)
    if case == "alias_bomb":
        return write(tmp_path, ALIAS_BOMB), {}, "alias"
    if case == "duplicate":
        return write(tmp_path, "vehicle:\n  system_id: 1\n  system_id: 2\n"), {}, "'system_id'"
    if case == "bool_id":
        return write(tmp_path, "vehicle:\n  system_id: true\n"), {}, "vehicle.system_id"
    if case == "hue":
        return write(tmp_path, 'detector:\n  deck_hue_deg: "amber"\n'), {}, "detector.deck_hue_deg"
    if case == "blur":
        return write(tmp_path, 'detector:\n  blur_sigma_px: "abc"\n'), {}, "detector.blur_sigma_px"
    if case == "nan":
        return write(tmp_path, "safety:\n  fence_radius_m: .nan\n"), {}, "safety.fence_radius_m"
    if case == "url":
        return BOAT, {"vehicle.url": "udpin://not-an-ip:notaport"}, "vehicle.url"
    if case == "log_dir_file":
        afile = write(tmp_path, "not a directory", "flights")
        return BOAT, {"log.dir": str(afile)}, "log.dir"
    if case == "log_dir_unwritable":
        return BOAT, {"log.dir": "/proc/flightapp-no-logs-here"}, "log.dir"
    raise AssertionError(case)


CLI_CASES = [
    "binary",
    "dev_zero",
    "fifo",
    "alias_bomb",
    "duplicate",
    "bool_id",
    "hue",
    "blur",
    "nan",
    "url",
    "log_dir_file",
    "log_dir_unwritable",
]


@pytest.mark.parametrize("case", CLI_CASES)
def test_land_with_a_malformed_config_exits_2_naming_it_without_connecting(
    tmp_path: Path, case: str
) -> None:
    if case == "dev_zero" and not Path("/dev/zero").exists():
        pytest.skip("no /dev/zero")
    if case == "fifo" and not hasattr(os, "mkfifo"):
        pytest.skip("no FIFOs")
    if case == "log_dir_unwritable" and not Path("/proc/self").is_dir():
        pytest.skip("needs /proc")
    config, sets, named = _bad_case(tmp_path, case)
    logs = tmp_path / "logs"
    with held_udp_port() as listener:
        out = run_cli("land", config, listener, logs, sets)
        assert out.returncode == 2, out.stderr
        assert named in out.stderr, out.stderr
        assert "Traceback" not in out.stderr, out.stderr
        assert not received(listener, 0.5), "a MAVLink connection was attempted"
    assert not logs.exists(), "no flight log: nothing was started"


def test_check_with_a_malformed_config_exits_2_too(tmp_path: Path) -> None:
    with held_udp_port() as listener:
        out = run_cli("check", write(tmp_path, "vehicle: {system_id: true}\n"), listener,
                      tmp_path / "logs", {})  # fmt: skip
        assert out.returncode == 2 and "vehicle.system_id" in out.stderr, out.stderr
        assert not received(listener, 0.5)


def test_control_a_good_config_does_connect_so_the_listener_would_notice(tmp_path: Path) -> None:
    """The no-connection assertions above can fail: the same command with a good config sends
    MAVLink to the held port (it then times out connecting, exit code 1)."""
    video = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter.fourcc(*"MJPG"), 15.0, (640, 480))
    assert writer.isOpened()
    for i in range(15):
        writer.write(np.full((480, 640, 3), 10 * i, np.uint8))
    writer.release()
    sets = {
        "camera.kind": "file",
        "camera.source": str(video),
        "vehicle.connect_timeout_s": "3",
        "log.plots": "false",
    }
    with held_udp_port() as listener:
        out = run_cli("check", BOAT, listener, tmp_path / "logs", sets)
        assert received(listener, 0.1), out.stderr  # queued while it was connecting
    assert out.returncode == 1 and "no autopilot" in out.stderr, out.stderr
    assert (tmp_path / "logs").is_dir()


def test_an_unquoted_device_index_is_a_camera_source_but_a_bool_is_not() -> None:
    from flightapp.config import load_config

    cfg = load_config(None, {"camera.kind": "device", "camera.source": 0})
    assert cfg.camera.source == "0"
    with pytest.raises(ConfigError, match=r"camera\.source"):
        load_config(None, {"camera.kind": "device", "camera.source": True})
