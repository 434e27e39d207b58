"""A ray caster whose pre-integration tables are stored in 8 bits per channel (RGBA8), as on
hardware of the paper's era and in many implementations since: the GPU builds the float table
as usual, then it is read back, rounded to 1/255 and re-uploaded as a normalized uint8 texture
(core.gpu's ``table_bits=8`` option; the renderer's own default stays float)."""

from __future__ import annotations

from ..gpu import Raycaster

TABLE8_BITS = 8


class Table8Raycaster(Raycaster):
    """Raycaster with 8-bit pre-integration tables (the full table only: the integral
    functions of preint-approx cannot be quantized this coarsely at all)."""

    def __init__(self, ctx=None) -> None:
        super().__init__(ctx, table_bits=TABLE8_BITS)
