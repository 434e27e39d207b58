"""Reading the JSON files users hand over (transfer functions, cameras) with clear errors."""

from __future__ import annotations

import json
import os
from pathlib import Path

from .errors import SettingsError


def load_json(path: str | os.PathLike, what: str) -> object:
    """The parsed content of ``path``; a SettingsError naming the file and ``what`` it should be."""
    path = Path(path)
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise SettingsError(f"{path}: no such {what} file") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise SettingsError(f"{path}: not a readable JSON {what} ({e})") from None
