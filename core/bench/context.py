"""What every section of a run shares: the configuration, one ray caster, the reference cache,
the datasets (loaded once), progress bars and the notes that end up in the report."""

from __future__ import annotations

import sys
from dataclasses import dataclass, field

from .config import BenchConfig
from .datasets import BY_KEY, Dataset, load
from .references import ReferenceCache
from .results import Machine


@dataclass
class BenchContext:
    config: BenchConfig
    raycaster: object  # core.gpu.Raycaster (imported lazily: moderngl)
    machine: Machine
    refs: ReferenceCache = field(default_factory=ReferenceCache)
    notes: list[str] = field(default_factory=list)
    progress_enabled: bool = True
    _datasets: dict[str, Dataset | None] = field(default_factory=dict)
    _skips: dict[str, str] = field(default_factory=dict)

    def dataset(self, key: str) -> Dataset | None:
        """The dataset ``key``, loaded once; None (and a note) when it cannot be had."""
        if key not in self._datasets:
            ds, why = load(BY_KEY[key])
            self._datasets[key] = ds
            if ds is None:
                self._skips[key] = why
                self.note(f"{BY_KEY[key].title} skipped: {why}")
        return self._datasets[key]

    def skip_reason(self, key: str) -> str | None:
        return self._skips.get(key)

    def forget(self, key: str) -> None:
        """Drops a big dataset (the Bunny stand-in is ~190 MB) and, with it, its GPU texture."""
        self._datasets.pop(key, None)

    def note(self, text: str) -> None:
        if text not in self.notes:
            self.notes.append(text)

    def progress(self, total: int, desc: str):
        from tqdm import tqdm

        return tqdm(total=total, desc=desc, unit="frame", leave=False, file=sys.stderr,
                    disable=not self.progress_enabled, dynamic_ncols=True)
