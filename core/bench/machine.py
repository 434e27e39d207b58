"""What the numbers were measured on: every table in the report carries this caption."""

from __future__ import annotations

import os
import platform
from importlib import metadata

from .results import Machine


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown CPU"


def _version(package: str) -> str | None:
    try:
        return metadata.version(package)
    except metadata.PackageNotFoundError:
        return None


def machine_info(raycaster) -> Machine:
    """CPU, cores, GL renderer and how frames are timed, for the report and the JSON."""
    info = raycaster.ctx.info
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cores = os.cpu_count() or 1
    return Machine(
        cpu=cpu_model(),
        cores=cores,
        os=f"{platform.system()} {platform.release()}",
        python=platform.python_version(),
        gl_renderer=raycaster.renderer_name,
        gl_version=info.get("GL_VERSION", "unknown"),
        gl_vendor=info.get("GL_VENDOR", "unknown"),
        software_renderer=bool(raycaster.software),
        timing_method=raycaster.timing_method,
        packages={p: _version(p) for p in ("numpy", "moderngl", "matplotlib", "vtk")},
    )


def caption(machine: Machine, extra: str = "") -> str:
    """One italic line under a table: the machine, the GL renderer and the timing method."""
    text = (f"Machine: {machine.cpu}, {machine.cores} cores; GL renderer: "
            f"{machine.gl_renderer} ({machine.gl_version}); timing: {machine.timing_method}")
    return f"_{text}{'; ' + extra if extra else ''}._"
