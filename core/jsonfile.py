"""Reading the JSON files users hand over (transfer functions, cameras) with clear errors."""

from __future__ import annotations

import json
import os
from pathlib import Path

from .errors import SettingsError
from .limits import describe_bytes

# a transfer function or camera is a few kilobytes; this leaves room for 100,000-point ramps
MAX_JSON_BYTES = 16 << 20


def load_json(path: str | os.PathLike, what: str) -> object:
    """The parsed content of ``path``; a SettingsError naming the file and ``what`` it should be."""
    path = Path(path)
    try:
        if path.stat().st_size > MAX_JSON_BYTES:
            raise SettingsError(f"{path}: {describe_bytes(path.stat().st_size)} is too big for a {what} "
                                f"file (at most {describe_bytes(MAX_JSON_BYTES)})")
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise SettingsError(f"{path}: no such {what} file") from None
    except RecursionError:
        raise SettingsError(f"{path}: not a readable JSON {what} (nested too deeply)") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise SettingsError(f"{path}: not a readable JSON {what} ({e})") from None
