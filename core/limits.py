"""The host-memory budget: how many bytes one volume (or one decoded stream) may claim.

Every reader checks the bytes a header claims against this budget *before* allocating, so a
100-byte file cannot ask for gigabytes. The default is a fraction of the memory available
now; ``VOLRAY_MEMORY_BUDGET`` (bytes, or with a K/M/G/T suffix) or :func:`set_memory_budget`
override it.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager

from .errors import SettingsError, VolumeFormatError

BUDGET_ENV = "VOLRAY_MEMORY_BUDGET"
# a volume may take this share of the memory available when it is read: the GPU upload and
# the table builds need room beside it
AVAILABLE_FRACTION = 0.5
# where the available memory cannot be read (not Linux, no sysconf)
FALLBACK_BUDGET = 4 << 30
_SUFFIXES = {"": 1, "K": 1 << 10, "M": 1 << 20, "G": 1 << 30, "T": 1 << 40}

_override: int | None = None


def parse_bytes(text: str, what: str = BUDGET_ENV) -> int:
    """'2G', '512M', '1000000' -> bytes; raises SettingsError naming ``what``."""
    cleaned = str(text).strip().upper().removesuffix("B").removesuffix("I")
    if not cleaned:
        raise SettingsError(f"{what}: expected a byte count such as 2G or 512M, got {text!r}")
    number, suffix = (cleaned[:-1], cleaned[-1]) if cleaned[-1:] in _SUFFIXES else (cleaned, "")
    try:
        value = float(number) * _SUFFIXES[suffix]
    except (ValueError, KeyError):
        raise SettingsError(f"{what}: expected a byte count such as 2G or 512M, got {text!r}") from None
    if not value >= 1 or value != value or value == float("inf"):
        raise SettingsError(f"{what}: the budget must be a positive byte count, got {text!r}")
    return int(value)


def available_memory() -> int | None:
    """Bytes of memory available now (Linux's MemAvailable, else physical pages), or None."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (AttributeError, ValueError, OSError):
        return None


def memory_budget() -> int:
    """The bytes one volume may claim now."""
    if _override is not None:
        return _override
    if os.environ.get(BUDGET_ENV):
        return parse_bytes(os.environ[BUDGET_ENV])
    available = available_memory()
    return int(available * AVAILABLE_FRACTION) if available else FALLBACK_BUDGET


def set_memory_budget(nbytes: int | None) -> None:
    """Overrides the budget for this process (None: back to the environment or the default)."""
    global _override
    if nbytes is not None and not (isinstance(nbytes, int) and nbytes > 0):
        raise SettingsError(f"memory budget must be a positive number of bytes, got {nbytes!r}")
    _override = nbytes


@contextmanager
def memory_budget_of(nbytes: int) -> Iterator[None]:
    """The budget is ``nbytes`` inside the block (for tests and embedding applications)."""
    global _override
    before = _override
    set_memory_budget(nbytes)
    try:
        yield
    finally:
        _override = before


def describe_bytes(nbytes: float) -> str:
    for unit, size in (("GiB", 1 << 30), ("MiB", 1 << 20), ("KiB", 1 << 10)):
        if nbytes >= size:
            return f"{nbytes / size:.2f} {unit}"
    return f"{int(nbytes)} bytes"


def check_claim(source: object, nbytes: int, what: str = "the volume") -> int:
    """Raises VolumeFormatError naming ``source`` when ``nbytes`` exceed the memory budget;
    returns ``nbytes``. Call it with the bytes a header claims, before allocating them."""
    budget = memory_budget()
    if nbytes > budget:
        raise VolumeFormatError(
            source, f"{what} claims {describe_bytes(nbytes)}, beyond the memory budget of "
            f"{describe_bytes(budget)} (set {BUDGET_ENV} to allow more)")
    return nbytes
