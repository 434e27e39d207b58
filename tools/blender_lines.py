"""The Blender lines VolRay supports, and which extension zip serves each.

Blender's Python changes between lines (3.11 up to 5.0, 3.13 from 5.1), and Blender 4.2's
extension installer must not be handed compiled wheels of another Python (it de-duplicates
the wheels it is given by name and version, so a cp313 moderngl can replace the cp311 one).
So the build makes one zip per Python, each with only that Python's compiled wheels and the
Blender range that runs that Python (tools/build_extension.py).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Line:
    """One Blender line: its newest bpy release on PyPI, the CPython it runs, and the numpy
    Blender bundles there (None: the numpy ``pip install bpy`` brings is Blender's)."""

    name: str
    bpy: str
    python: str
    numpy: str | None = None


# Oldest first; the newest release of each line.
LINES = (
    Line("4.2", "4.2.23", "3.11", "1.26.4"),
    Line("4.5", "4.5.18", "3.11", "1.26.4"),
    Line("5.0", "5.0.1", "3.11", "1.26.4"),
    Line("5.1", "5.1.2", "3.13"),
    Line("5.2", "5.2.4", "3.13"),
    Line("5.3", "5.3.1", "3.13"),
)
PYTHONS = tuple(dict.fromkeys(line.python for line in LINES))


def line(name: str) -> Line:
    """The line called ``name`` ("4.2"); SystemExit naming the known ones otherwise."""
    for known in LINES:
        if known.name == name:
            return known
    raise SystemExit(f"no Blender line {name!r}; known: {', '.join(known.name for known in LINES)}")


def blender_range(python: str) -> tuple[str, str | None]:
    """(blender_version_min, blender_version_max) of the zip for ``python``: from the first
    line that runs it up to, excluding (every line's installer treats the maximum as
    exclusive), the first line of the next Python; no maximum for the newest Python."""
    names = [known.name for known in LINES if known.python == python]
    if not names:
        raise SystemExit(f"no Blender line runs Python {python}")
    later = PYTHONS[PYTHONS.index(python) + 1:]
    next_first = next((known.name for known in LINES if known.python in later), None)
    return names[0] + ".0", next_first + ".0" if next_first else None


def python_tag(python: str) -> str:
    """``cp311`` for ``3.11``: the wheel tag and the zip name's suffix."""
    return "cp" + python.replace(".", "")
