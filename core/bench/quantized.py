"""A ray caster whose pre-integration tables are stored in 8 bits per channel (RGBA8), as on
hardware of the paper's era and in many implementations since: the GPU builds the float table
as usual, then it is read back, rounded to 1/255 and re-uploaded as a normalized uint8 texture.
Kept here, not in core, so the renderer itself stays float-only."""

from __future__ import annotations

import numpy as np

from ..gpu.raycaster import _LRU, Raycaster, _clamp_linear, _tf_key
from ..shaders import preintegrate_defines


class Table8Raycaster(Raycaster):
    """Raycaster with 8-bit pre-integration tables (the full table only: the integral
    functions of preint-approx cannot be quantized this coarsely at all)."""

    def __init__(self, ctx=None) -> None:
        super().__init__(ctx)
        self._tables8 = _LRU(8)

    def _preint_texture(self, tf, tf_texture, unit: float, step: float, settings):
        n = settings.preint_table_size
        key = (_tf_key(tf), unit, settings.table_size, n, float(step), preintegrate_defines(settings))

        def make():
            exact = super(Table8Raycaster, self)._preint_texture(tf, tf_texture, unit, step, settings)
            table = np.frombuffer(exact.read(), dtype=np.float32)
            q = np.rint(np.clip(table, 0.0, 1.0) * 255.0).astype(np.uint8)
            tex = self.ctx.texture((n, n), 4, q.tobytes(), dtype="f1")
            _clamp_linear(self._mgl, tex)
            self.stats["table8_builds"] += 1
            return tex

        return self._tables8.get_or_make(key, make)

    def release(self) -> None:
        self._tables8.clear()
        super().release()
