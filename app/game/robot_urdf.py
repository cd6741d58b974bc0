"""robot.urdf as plain data for drawing: the links' visual boxes and cylinders with their
poses and colours, read from the file the simulator loads (no pybullet here), so the robot
on screen has the simulated robot's dimensions."""

from __future__ import annotations

import functools
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

ROBOT_URDF = Path(__file__).with_name("assets") / "robot.urdf"


@dataclass(frozen=True)
class VisualPart:
    """One visual shape of the robot in the base frame (metres, radians)."""

    link: str
    shape: str
    """``box`` (``size`` is x, y, z) or ``cylinder`` (``size`` is radius, length)."""
    size: tuple[float, ...]
    xyz: tuple[float, float, float]
    rpy: tuple[float, float, float]
    rgba: tuple[float, float, float, float]


def _floats(text: str | None, n: int) -> tuple[float, ...]:
    return tuple(float(v) for v in (text or " ".join(["0"] * n)).split())


@functools.cache
def visual_parts(path: Path = ROBOT_URDF) -> tuple[VisualPart, ...]:
    """Every ``<visual>`` of the URDF, placed by its link's joint (fixed or continuous
    joints straight off ``base_link``, which is all the robot has)."""
    root = ET.parse(path).getroot()
    offsets = {"base_link": (0.0, 0.0, 0.0)}
    for joint in root.iter("joint"):
        origin = joint.find("origin")
        child = joint.find("child").get("link")  # type: ignore[union-attr]
        offsets[child] = _floats(None if origin is None else origin.get("xyz"), 3)  # type: ignore[assignment]
    parts = []
    for link in root.iter("link"):
        name = link.get("name", "")
        for visual in link.iter("visual"):
            origin = visual.find("origin")
            xyz = _floats(None if origin is None else origin.get("xyz"), 3)
            rpy = _floats(None if origin is None else origin.get("rpy"), 3)
            base = offsets.get(name, (0.0, 0.0, 0.0))
            geometry = visual.find("geometry")
            box, cylinder = geometry.find("box"), geometry.find("cylinder")  # type: ignore[union-attr]
            if box is not None:
                shape, size = "box", _floats(box.get("size"), 3)
            elif cylinder is not None:
                shape = "cylinder"
                size = (float(cylinder.get("radius", 0)), float(cylinder.get("length", 0)))
            else:
                continue
            color = visual.find("material/color")
            rgba = _floats(None if color is None else color.get("rgba"), 4)
            parts.append(
                VisualPart(
                    link=name,
                    shape=shape,
                    size=size,
                    xyz=tuple(a + b for a, b in zip(base, xyz, strict=True)),  # type: ignore[arg-type]
                    rpy=rpy,  # type: ignore[arg-type]
                    rgba=rgba,  # type: ignore[arg-type]
                )
            )
    return tuple(parts)
