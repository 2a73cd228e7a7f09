"""The one map YAML reader, :func:`trackplan.planner.maps.parse_ros_yaml`: what it refuses
before constructing anything, the bounds it applies, and that both callers (the ROS upload's
:meth:`OccupancyGrid.from_ros_upload` and the file loader :meth:`OccupancyGrid.from_ros_yaml`)
share it."""

from __future__ import annotations

import io
import time

import numpy as np
import pytest
from PIL import Image

from trackplan.planner.errors import MapError, echo, echo_text
from trackplan.planner.maps import (
    MAX_YAML_BYTES,
    OccupancyGrid,
    RosMapKeys,
    parse_ros_yaml,
)

BOMB = (
    'a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]\n'
    + "".join(f"{n}: &{n} [" + ",".join([f"*{p}"] * 9) + "]\n"
              for p, n in zip("abcdefgh", "bcdefghi", strict=True))
)


def png() -> bytes:
    buf = io.BytesIO()
    Image.fromarray(np.full((2, 3), 254, np.uint8)).save(buf, format="PNG")
    return buf.getvalue()


def test_a_plain_map_yaml_is_read() -> None:
    keys = parse_ros_yaml("image: m.pgm\nresolution: 0.05\norigin: [-1.0, 2, 0.5]\nnegate: 1\n"
                          "occupied_thresh: 0.7\nfree_thresh: 0.2\nmode: scale\nextra: [1]\n",
                          require_image=True)
    assert keys == RosMapKeys(image="m.pgm", resolution=0.05, origin=(-1.0, 2.0, 0.5),
                              negate=True, occupied_thresh=0.7, free_thresh=0.2, mode="scale")
    assert parse_ros_yaml(b"resolution: 1\norigin: [0, 0, 0]\n").image is None


@pytest.mark.parametrize("key", ["origin", "resolution", "mode", "negate", "free_thresh"])
def test_aliases_are_refused_before_anything_expands(key: str) -> None:
    base = {"resolution": "0.05", "origin": "[0, 0, 0]"}
    base.pop(key, None)
    text = BOMB + "".join(f"{k}: {v}\n" for k, v in base.items()) + f"{key}: *i\n"
    t0 = time.monotonic()
    with pytest.raises(MapError, match="anchor|alias") as info:
        parse_ros_yaml(text, field_prefix="yaml.")
    assert time.monotonic() - t0 < 1.0 and len(str(info.value)) < 300
    # An alias alone (no anchor seen first in the same key) names its key.
    with pytest.raises(MapError, match="alias") as info:
        parse_ros_yaml("resolution: 1\norigin: [0, 0, 0]\nmode: *x\n", field_prefix="yaml.")
    assert info.value.field == "yaml.mode"


@pytest.mark.parametrize(("text", "field"), [
    ("resolution: " + "9" * 400 + "\norigin: [0, 0, 0]\n", "resolution"),
    ("resolution: " + "9" * 5000 + "\norigin: [0, 0, 0]\n", "resolution"),
    ("resolution: 1\norigin: " + "[" * 2000 + "]" * 2000 + "\n", "origin"),
    ("resolution: 1\norigin: [0, 0, 0]\nnegate: " + "{a: " * 50 + "1" + "}" * 50 + "\n",
     "negate"),
    ("resolution: 1e300\norigin: [0, 0, 0]\n", "resolution"),
    ("resolution: 1\norigin: [0, 0, 1.0e+9]\n", "origin"),
    ("resolution: yes\norigin: [0, 0, 0]\n", "resolution"),
    ("resolution: 1\norigin: [0, 0, 0]\nmode: 7\n", "mode"),
    ("origin: [0, 0, 0]\n", "resolution"),
    ("- 1\n", "map"),
    ("<<: {resolution: 1}\norigin: [0, 0, 0]\n", "map"),
    ("resolution: 1\norigin: [0, 0, 0]\n---\nresolution: 2\n", "map"),
])
def test_refusals_name_the_key(text: str, field: str) -> None:
    with pytest.raises(MapError) as info:
        parse_ros_yaml(text)
    assert info.value.field == field, str(info.value)
    assert len(str(info.value)) < 600


@pytest.mark.parametrize("filler", [
    "x: [" + "1," * 30000 + "1]\n",  # one long flow list
    "x:\n" + "- 1\n" * 15000,  # one long block list
    "#" * 60000 + "\n",  # a long comment
    "".join(f'k{i}: "{"a" * 1000}"\n' for i in range(60)),  # many long strings
])
def test_any_text_within_the_size_limit_is_read_or_refused_quickly(filler: str) -> None:
    text = "resolution: 1\norigin: [0, 0, 0]\n" + filler
    assert len(text) <= MAX_YAML_BYTES
    t0 = time.monotonic()
    try:
        parse_ros_yaml(text)
    except MapError as exc:
        assert "more than 1000 values" in str(exc) and exc.field == "x"
    assert time.monotonic() - t0 < 1.5


def test_size_and_type_limits() -> None:
    with pytest.raises(MapError, match="more than the limit"):
        parse_ros_yaml(b"#" * (MAX_YAML_BYTES + 1))
    with pytest.raises(MapError, match="UTF-8"):
        parse_ros_yaml(b"resolution: \xff\n")
    with pytest.raises(MapError, match="expected the YAML text"):
        parse_ros_yaml(12)  # type: ignore[arg-type]


def test_both_callers_share_the_reader(tmp_path) -> None:
    (tmp_path / "m.png").write_bytes(png())
    text = f"image: m.png\nresolution: 0.5\norigin: [1, 2, 0]\n{BOMB}"
    (tmp_path / "m.yaml").write_text(text)
    with pytest.raises(MapError, match="anchor") as info:
        OccupancyGrid.from_ros_yaml(tmp_path / "m.yaml")
    assert info.value.field == "a"
    with pytest.raises(MapError, match="anchor") as info:
        OccupancyGrid.from_ros_upload(text.encode(), png())
    assert info.value.field == "yaml.a"
    good = "image: m.png\nresolution: 0.5\norigin: [1, 2, 0]\n"
    (tmp_path / "g.yaml").write_text(good)
    assert (OccupancyGrid.from_ros_yaml(tmp_path / "g.yaml").content_hash()
            == OccupancyGrid.from_ros_upload(good, png()).content_hash())


def test_image_errors_carry_no_heap_address() -> None:
    with pytest.raises(MapError) as info:
        OccupancyGrid.from_ros_upload(b"resolution: 1\norigin: [0, 0, 0]\n", b"garbage",
                                      image_name="site.pgm")
    assert "0x" not in str(info.value) and "site.pgm" in str(info.value)


def test_echo_is_bounded_whatever_it_is_given() -> None:
    nested: list = [1]
    for _ in range(30):
        nested = [nested] * 9  # 9^30 leaves if expanded
    for value in (nested, 10**5000, "x" * 10**6, b"\0" * 10**6, {"k": list(range(10**5))}):
        t0 = time.monotonic()
        assert len(echo(value)) <= 300
        assert time.monotonic() - t0 < 0.5
    assert echo(0.05) == "0.05" and echo("fuzzy") == "'fuzzy'"
    assert len(echo_text("y" * 10**5)) <= 210
