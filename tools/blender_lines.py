"""The Blender lines VolRay supports, and which extension zip serves each.

Blender's Python changes between lines (3.11 up to 5.0, 3.13 from 5.1), and Blender 4.2's
extension installer must not be handed compiled wheels of another Python: 4.2.0 picks wheels
by platform alone (4.2.23 also by Python tag) and keeps one per name and version, so a cp313
moderngl can replace the cp311 one.
So the build makes one zip per Python, each with only that Python's compiled wheels and the
Blender range that runs that Python (tools/build_extension.py).
"""

from __future__ import annotations

import os
from dataclasses import dataclass


@dataclass(frozen=True)
class Line:
    """One Blender line: its newest bpy release on PyPI, the CPython it runs, and the numpy
    Blender bundles there (None: the numpy ``pip install bpy`` brings is Blender's).

    module_crashes_at_exit: the bpy *module* of this line ends every process that registered a
    Python property callback (any add-on's ``update=``) with SIGSEGV at interpreter exit, with or
    without VolRay: its WM_exit runs only when the bpy C module is collected, which such a
    callback prevents, and C++ static destructors then call into the finished interpreter. The
    Blender program quits through its own main loop instead. tests/blender/case_exit.py checks
    this against a control without VolRay; the test harness ends such processes with os._exit.
    """

    name: str
    bpy: str
    python: str
    numpy: str | None = None
    module_crashes_at_exit: bool = False


# Oldest first; the newest release of each line.
LINES = (
    Line("4.2", "4.2.23", "3.11", "1.26.4", module_crashes_at_exit=True),
    Line("4.5", "4.5.18", "3.11", "1.26.4"),
    Line("5.0", "5.0.1", "3.11", "1.26.4"),
    Line("5.1", "5.1.2", "3.13"),
    Line("5.2", "5.2.4", "3.13"),
    Line("5.3", "5.3.1", "3.13"),
)
PYTHONS = tuple(dict.fromkeys(line.python for line in LINES))
# What the tests run (CI included) unless told otherwise: the oldest and the newest line.
SELECTION_VARIABLE = "VOLRAY_BLENDER_LINES"


def line(name: str) -> Line:
    """The line called ``name`` ("4.2"); SystemExit naming the known ones otherwise."""
    for known in LINES:
        if known.name == name:
            return known
    raise SystemExit(f"no Blender line {name!r}; known: {', '.join(known.name for known in LINES)}")


def of_version(version: tuple[int, ...]) -> Line | None:
    """The line of a running bpy (``bpy.app.version``), None for one not in LINES."""
    name = f"{version[0]}.{version[1]}"
    return next((known for known in LINES if known.name == name), None)


def selected(spec: str | None = None) -> tuple[Line, ...]:
    """The lines ``spec`` names: "all", or names separated by commas ("4.2,5.0"); without one,
    VOLRAY_BLENDER_LINES, else the oldest and the newest line."""
    spec = (spec if spec is not None else os.environ.get(SELECTION_VARIABLE, "")).strip()
    if not spec:
        return (LINES[0], LINES[-1])
    if spec == "all":
        return LINES
    return tuple(line(name.strip()) for name in spec.split(",") if name.strip())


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
